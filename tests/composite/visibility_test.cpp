#include "composite/visibility.h"
#include "render/sample_range.h"

#include <catch2/catch.hpp>

#include <map>
#include <random>

using namespace tessera;
using namespace tessera::composite;
using render::Vec3;

TEST_CASE("tiles cover the image exactly once with smaller edge tiles", "[composite][visibility]") {
    auto tiles = make_tiles(130, 95, 61, 47);
    CHECK(tiles.size() == 9);
    std::int64_t area = 0;
    for (const auto& t : tiles) area += t.area();
    CHECK(area == 130 * 95);
    CHECK(tiles.back().width() == 130 - 122);
}

TEST_CASE("the Manhattan order puts every block before the blocks it occludes",
          "[composite][visibility]") {
    // Along random rays, the blocks a ray passes through (in ray order) must appear in the same
    // order in the tile's visibility order, for cameras outside and inside the volume.
    render::VolumeDesc desc{{81, 61, 41}, {1, 1.5, 1}, render::ScalarType::UInt8};
    render::BlockLayout layout(desc, {16, 13, 9});
    std::mt19937 rng(7);
    std::uniform_real_distribution<double> u(0, 1);
    for (int trial = 0; trial < 40; ++trial) {
        Vec3 eye = trial % 4 == 0
                       ? Vec3{u(rng) * 80, u(rng) * 90, u(rng) * 40}
                       : Vec3{u(rng) * 400 - 160, u(rng) * 400 - 110, u(rng) * 300 - 130};
        render::Camera cam{eye, {40, 45, 20}, {0, 0, 1}, 60};
        render::CameraView view(cam, 64, 48);
        std::vector<render::Rect> footprints;
        std::vector<std::int32_t> all;
        for (const auto& e : layout.extents()) {
            footprints.push_back(view.footprint(e.world));
            all.push_back(e.id);
        }
        auto tiles = make_tiles(64, 48, 64, 48);
        auto orders = visibility_orders(layout, footprints, all, tiles, 64, 48, eye);
        std::map<std::int32_t, size_t> rank_of;
        for (size_t i = 0; i < orders[0].size(); ++i) rank_of[orders[0][i]] = i;
        for (int py = 0; py < 48; py += 3) {
            for (int px = 0; px < 64; px += 3) {
                Vec3 dir = view.ray_direction(px, py);
                std::vector<std::pair<std::int64_t, std::int32_t>> hits;
                for (const auto& e : layout.extents()) {
                    auto r = render::sample_range(eye, dir, e.world, 0.25);
                    if (!r.empty()) hits.emplace_back(r.begin, e.id);
                }
                std::sort(hits.begin(), hits.end());
                for (const auto& hit : hits) REQUIRE(rank_of.count(hit.second) == 1);
                for (size_t i = 1; i < hits.size(); ++i) {
                    CAPTURE(trial, px, py, hits[i - 1].second, hits[i].second);
                    REQUIRE(rank_of[hits[i - 1].second] < rank_of[hits[i].second]);
                }
            }
        }
    }
}
