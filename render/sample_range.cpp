#include "render/sample_range.h"

#include <algorithm>
#include <cmath>
#include <limits>

namespace tessera::render {
namespace {

// Smallest k with k*dt >= t (strict: k*dt > t), clamped to [0, limit].
std::int64_t first_at_or_after(double t, double dt, bool strict, std::int64_t limit) {
    if (!(t > 0)) {
        if (strict && t == 0) return 1;
        return 0;
    }
    double q = t / dt;
    if (q >= static_cast<double>(limit)) return limit;
    auto k = static_cast<std::int64_t>(q);  // q > 0: truncation, then up to the ceiling
    k += static_cast<double>(k) < q;
    auto passes = [&](std::int64_t c) {
        double tc = static_cast<double>(c) * dt;
        return strict ? tc > t : tc >= t;
    };
    while (k > 0 && passes(k - 1)) --k;
    while (!passes(k)) ++k;
    return std::min(k, limit);
}

}  // namespace

SampleRange sample_range(Vec3 eye, Vec3 dir, const Box3& box, double dt, std::int64_t max_samples) {
    return sample_range(eye, dir, Vec3{1.0 / dir.x, 1.0 / dir.y, 1.0 / dir.z}, box, dt,
                        max_samples);
}

SampleRange sample_range(Vec3 eye, Vec3 dir, Vec3 inv_dir, const Box3& box, double dt,
                         std::int64_t max_samples) {
    // Each axis bounds the samples from below by "k*dt >= t" (or "> t", strict) and from above
    // likewise. first_at_or_after is monotone in t, and at equal t the strict bound is the
    // tighter one, so intersecting the axes' ranges equals one call at the largest lower bound
    // (strict winning ties) and one at the smallest upper bound (non-strict winning ties).
    double t_begin = -1, t_end = std::numeric_limits<double>::infinity();
    bool strict_begin = false, strict_end = false;
    for (int a = 0; a < 3; ++a) {
        double e = eye[a], d = dir[a], lo = box.lo[a], hi = box.hi[a];
        if (d == 0) {
            // Parallel to the slab: all samples or none, by the same half-open rule.
            if (e >= lo && e < hi) continue;
            return SampleRange{};
        }
        const double inv = inv_dir[a];
        double t_lo = (lo - e) * inv;
        double t_hi = (hi - e) * inv;
        // Position in [lo, hi)  <=>  t in [t_lo, t_hi) for d > 0, t in (t_hi, t_lo] for d < 0.
        const double enter = d > 0 ? t_lo : t_hi, leave = d > 0 ? t_hi : t_lo;
        const bool strict = d < 0;
        if (enter > t_begin || (enter == t_begin && strict)) t_begin = enter, strict_begin = strict;
        if (leave < t_end || (leave == t_end && !strict)) t_end = leave, strict_end = strict;
    }
    // A ray that misses the box: first_at_or_after is monotone in t, so t_begin > t_end gives
    // begin >= end (equal t goes the exact way below, where strictness decides).
    if (t_begin > t_end) return SampleRange{};
    SampleRange range{first_at_or_after(t_begin, dt, strict_begin, max_samples),
                      t_end == std::numeric_limits<double>::infinity()
                          ? max_samples
                          : first_at_or_after(t_end, dt, strict_end, max_samples)};
    if (range.empty()) return SampleRange{};
    return range;
}

}  // namespace tessera::render
