#include "render/block_layout.h"
#include "runtime/input_error.h"

#include <catch2/catch.hpp>

using namespace tessera;
using namespace tessera::render;

TEST_CASE("blocks partition the cells exactly, with smaller edge blocks",
          "[render][block_layout]") {
    auto bs = GENERATE(1, 7, 37, 64, 1000);
    VolumeDesc desc{{101, 50, 13}, {0.5, 1.0, 2.0}, ScalarType::UInt8};
    BlockLayout layout(desc, {bs, bs, bs});
    CAPTURE(bs);
    std::vector<int> covered(100 * 49 * 12, 0);
    for (const BlockExtent& e : layout.extents()) {
        for (int a = 0; a < 3; ++a) {
            REQUIRE(e.cell_hi[a] > e.cell_lo[a]);
            REQUIRE(e.cell_hi[a] - e.cell_lo[a] <= bs);
            REQUIRE(e.voxel_lo[a] == std::max<std::int64_t>(e.cell_lo[a] - kGhostVoxels, 0));
            REQUIRE(e.voxel_hi[a] ==
                    std::min<std::int64_t>(e.cell_hi[a] + 1 + kGhostVoxels, desc.dims[a]));
            REQUIRE(e.world.lo[a] == e.cell_lo[a] * desc.spacing[a]);
        }
        REQUIRE(layout.id_of(e.coord) == e.id);
        for (auto k = e.cell_lo[2]; k < e.cell_hi[2]; ++k)
            for (auto j = e.cell_lo[1]; j < e.cell_hi[1]; ++j)
                for (auto i = e.cell_lo[0]; i < e.cell_hi[0]; ++i)
                    ++covered[i + 100 * (j + 49 * k)];
    }
    for (int c : covered) REQUIRE(c == 1);
}

TEST_CASE("a block size of zero or below is rejected naming the key and value",
          "[render][block_layout]") {
    VolumeDesc desc{{10, 10, 10}, {1, 1, 1}, ScalarType::UInt8};
    auto bad = GENERATE(0, -3);
    try {
        BlockLayout layout(desc, {8, bad, 8}, "decomposition.block_size");
        FAIL("no exception");
    } catch (const InputError& e) {
        std::string what = e.what();
        CHECK_THAT(what, Catch::Contains("decomposition.block_size"));
        CHECK_THAT(what, Catch::Contains(std::to_string(bad)));
    }
}
