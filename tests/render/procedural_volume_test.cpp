#include "render/procedural_volume.h"

#include <catch2/catch.hpp>

#include <cstring>

using namespace tessera::render;

TEST_CASE("a block of the procedural volume holds the same voxels as the whole volume",
          "[render][procedural_volume]") {
    ProceduralVolume volume({{48, 40, 64}, {1, 1, 1}, ScalarType::UInt8});
    BlockLayout whole(volume.desc(), {1000, 1000, 1000});
    BlockLayout parts(volume.desc(), {13, 17, 20});
    BlockData all = volume.load_block(whole.extent(0));
    const auto* ref = reinterpret_cast<const std::uint8_t*>(all.data);
    for (const BlockExtent& e : parts.extents()) {
        BlockData b = volume.load_block(e);
        const auto* v = reinterpret_cast<const std::uint8_t*>(b.data);
        Index3 d = e.voxel_dims();
        for (std::int64_t k = 0; k < d[2]; ++k)
            for (std::int64_t j = 0; j < d[1]; ++j)
                for (std::int64_t i = 0; i < d[0]; ++i) {
                    auto gi = e.voxel_lo[0] + i, gj = e.voxel_lo[1] + j, gk = e.voxel_lo[2] + k;
                    REQUIRE(v[i + d[0] * (j + d[1] * k)] == ref[gi + 48 * (gj + 40 * gk)]);
                }
    }
}

TEST_CASE("the procedural jet has empty air, a transparent fringe and a dense core",
          "[render][procedural_volume]") {
    ProceduralVolume volume({{64, 64, 64}, {1, 1, 1}, ScalarType::UInt8});
    BlockLayout layout(volume.desc(), {1000, 1000, 1000});
    BlockData all = volume.load_block(layout.extent(0));
    const auto* v = reinterpret_cast<const std::uint8_t*>(all.data);
    std::int64_t zero = 0, low = 0, high = 0;
    for (std::int64_t i = 0; i < 64 * 64 * 64; ++i) {
        zero += v[i] == 0;
        low += v[i] > 0 && v[i] < 60;
        high += v[i] > 150;
    }
    CHECK(zero > 64 * 64 * 64 / 3);
    CHECK(low > 1000);
    CHECK(high > 100);
    CHECK(all.range.min == 0);
    CHECK(all.range.max > 150);
}
