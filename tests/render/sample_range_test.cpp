#include "render/sample_range.h"
#include "render/block_layout.h"

#include <catch2/catch.hpp>

#include <random>

using namespace tessera::render;

TEST_CASE("every lattice sample of a ray has exactly one owner block", "[render][sample_range]") {
    VolumeDesc desc{{61, 45, 38}, {1.0, 0.7, 1.3}, ScalarType::UInt8};
    auto bs = GENERATE(5, 16, 37);
    BlockLayout layout(desc, {bs, bs + 1, bs});
    Box3 whole{{0, 0, 0}, desc.world_extent()};
    std::mt19937 rng(42);
    std::uniform_real_distribution<double> u(-1, 1);
    const double dt = 0.35;
    for (int trial = 0; trial < 300; ++trial) {
        Vec3 eye{u(rng) * 150 + 30, u(rng) * 150 + 15, u(rng) * 150 + 25};
        if (trial % 5 == 0) eye = {30 + u(rng) * 20, 15 + u(rng) * 10, 25 + u(rng) * 10};  // inside
        Vec3 dir = normalize(Vec3{u(rng), u(rng), u(rng)});
        if (trial % 7 == 0) dir = normalize(Vec3{0, u(rng), u(rng)});  // parallel to a slab
        SampleRange all = sample_range(eye, dir, whole, dt);
        std::vector<int> owners(static_cast<size_t>(all.empty() ? 0 : all.end - all.begin), 0);
        for (const BlockExtent& e : layout.extents()) {
            SampleRange r = sample_range(eye, dir, e.world, dt);
            if (r.empty()) continue;
            CAPTURE(trial, e.id, r.begin, r.end, all.begin, all.end);
            REQUIRE(r.begin >= all.begin);
            REQUIRE(r.end <= all.end);
            for (auto k = r.begin; k < r.end; ++k) ++owners[static_cast<size_t>(k - all.begin)];
        }
        for (size_t i = 0; i < owners.size(); ++i) {
            CAPTURE(trial, i);
            REQUIRE(owners[i] == 1);
        }
    }
}

TEST_CASE("a ray that misses the box owns no samples", "[render][sample_range]") {
    Box3 box{{0, 0, 0}, {1, 1, 1}};
    CHECK(sample_range({5, 5, 5}, normalize(Vec3{1, 1, 1}), box, 0.1).empty());
    CHECK(sample_range({0.5, 0.5, -1}, Vec3{0, 0, 1}, box, 0.1).end -
              sample_range({0.5, 0.5, -1}, Vec3{0, 0, 1}, box, 0.1).begin ==
          10);
}

TEST_CASE("the sample range is exactly the samples whose t lies in every slab's interval",
          "[render][sample_range]") {
    // Brute force over k with the documented rule: t = k*dt in [t_lo, t_hi) for a positive
    // direction component, in (t_hi, t_lo] for a negative one. Eyes on a coarse lattice so that
    // slab boundaries often fall exactly on samples (ties between strict and non-strict bounds).
    std::mt19937 rng(7);
    std::uniform_int_distribution<int> cell(-8, 24);
    std::uniform_real_distribution<double> u(-1, 1);
    const double dt = 0.25;
    const Box3 box{{2, 3, 4}, {10, 9, 12}};
    const std::int64_t max_samples = 400;
    for (int trial = 0; trial < 3000; ++trial) {
        const Vec3 eye{cell(rng) * 0.5, cell(rng) * 0.5, cell(rng) * 0.5};
        Vec3 dir = trial % 3 == 0
                       ? Vec3{double(cell(rng) % 3), double(cell(rng) % 3), double(cell(rng) % 3)}
                       : Vec3{u(rng), u(rng), u(rng)};
        if (dir.x == 0 && dir.y == 0 && dir.z == 0) dir.x = 1;
        std::int64_t first = -1, last = -1, count = 0;
        for (std::int64_t k = 0; k < max_samples; ++k) {
            const double t = double(k) * dt;
            bool inside = true;
            for (int a = 0; a < 3; ++a) {
                const double d = dir[a];
                if (d == 0) {
                    inside = inside && eye[a] >= box.lo[a] && eye[a] < box.hi[a];
                    continue;
                }
                const double t_lo = (box.lo[a] - eye[a]) * (1.0 / d),
                             t_hi = (box.hi[a] - eye[a]) * (1.0 / d);
                inside = inside && (d > 0 ? (t >= t_lo && t < t_hi) : (t > t_hi && t <= t_lo));
            }
            if (!inside) continue;
            if (first < 0) first = k;
            last = k;
            ++count;
        }
        const SampleRange r = sample_range(eye, dir, box, dt, max_samples);
        CAPTURE(trial, eye.x, eye.y, eye.z, dir.x, dir.y, dir.z, r.begin, r.end, first, last);
        if (count == 0) {
            REQUIRE(r.empty());
        } else {
            REQUIRE(count == last - first + 1);  // contiguous
            REQUIRE(r.begin == first);
            REQUIRE(r.end == last + 1);
        }
    }
}
