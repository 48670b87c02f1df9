#pragma once
// Which lattice samples along a ray belong to a box. Samples sit at t_k = k * dt (k >= 0) from
// the eye for every block, so the lattice is global; a box [lo, hi) owns the samples whose points
// lie in it. The per-axis interval ends are computed with the same expression for the shared face
// of two neighbouring boxes, and integer sample bounds are derived with exact comparisons, so
// every sample point has exactly one owner block (no seam: nothing sampled twice or never).

#include "render/math.h"

#include <cstdint>

namespace tessera::render {

struct SampleRange {
    std::int64_t begin = 0;  // first sample index k
    std::int64_t end = 0;  // one past the last
    bool empty() const { return begin >= end; }
};

// Samples k in [0, max_samples) with eye + (k*dt)*dir inside the half-open box.
SampleRange sample_range(Vec3 eye, Vec3 dir, const Box3& box, double dt,
                         std::int64_t max_samples = std::int64_t(1) << 40);

// The same, with inv_dir[a] = 1.0 / dir[a] computed once by a caller that asks for many boxes
// along one ray (bit-identical results).
SampleRange sample_range(Vec3 eye, Vec3 dir, Vec3 inv_dir, const Box3& box, double dt,
                         std::int64_t max_samples = std::int64_t(1) << 40);

}  // namespace tessera::render
