#include "render/sample_range.h"

#include <algorithm>
#include <cmath>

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
    auto k = static_cast<std::int64_t>(std::ceil(q));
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
    SampleRange range{0, max_samples};
    for (int a = 0; a < 3; ++a) {
        double e = eye[a], d = dir[a], lo = box.lo[a], hi = box.hi[a];
        std::int64_t begin, end;
        if (d == 0) {
            // Parallel to the slab: all samples or none, by the same half-open rule.
            if (e >= lo && e < hi) continue;
            return SampleRange{};
        }
        double inv = 1.0 / d;
        double t_lo = (lo - e) * inv;
        double t_hi = (hi - e) * inv;
        if (d > 0) {
            // Position in [lo, hi)  <=>  t in [t_lo, t_hi).
            begin = first_at_or_after(t_lo, dt, false, max_samples);
            end = first_at_or_after(t_hi, dt, false, max_samples);
        } else {
            // Position in [lo, hi)  <=>  t in (t_hi, t_lo].
            begin = first_at_or_after(t_hi, dt, true, max_samples);
            end = first_at_or_after(t_lo, dt, true, max_samples);
        }
        range.begin = std::max(range.begin, begin);
        range.end = std::min(range.end, end);
        if (range.empty()) return SampleRange{};
    }
    return range;
}

}  // namespace tessera::render
