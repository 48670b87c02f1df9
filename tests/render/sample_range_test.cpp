#include "render/block_layout.h"
#include "render/sample_range.h"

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
              sample_range({0.5, 0.5, -1}, Vec3{0, 0, 1}, box, 0.1).begin == 10);
}
