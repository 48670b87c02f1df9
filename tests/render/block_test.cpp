// A block's value ranges (render/block.h): compute_value_ranges against their definition, voxel
// by voxel, for every voxel type, partial edge blocks and the awkward float values.

#include "render/block.h"
#include "render/block_layout.h"

#include <catch2/catch.hpp>

#include <algorithm>
#include <cstdint>
#include <cstring>
#include <limits>

using namespace tessera::render;

namespace {

// A value per global voxel from a hash; floats also get signed zeros, NaN and infinities.
double voxel_value(std::int64_t x, std::int64_t y, std::int64_t z, ScalarType type) {
    std::uint64_t h =
        std::uint64_t(x) * 73856093u ^ std::uint64_t(y) * 19349663u ^ std::uint64_t(z) * 83492791u;
    h ^= h >> 13;
    h *= 0x9E3779B97F4A7C15ull;
    h ^= h >> 29;
    switch (type) {
        case ScalarType::UInt8:
            return double(h % 256);
        case ScalarType::UInt16:
            return double(h % 65536);
        case ScalarType::Float32:
            break;
    }
    switch (h % 17) {
        case 0:
            return 0.0;
        case 1:
            return -0.0;
        case 2:
            return std::numeric_limits<double>::quiet_NaN();
        case 3:
            return (h >> 8) % 2 ? std::numeric_limits<double>::infinity()
                                : -std::numeric_limits<double>::infinity();
        default:
            return (double((h >> 8) % 20001) - 10000.0) / 7.0;
    }
}

BlockData filled_block(const BlockExtent& e, ScalarType type) {
    BlockData b = allocate_block(e, type);
    const Index3 d = e.voxel_dims();
    for (std::int64_t k = 0; k < d[2]; ++k)
        for (std::int64_t j = 0; j < d[1]; ++j)
            for (std::int64_t i = 0; i < d[0]; ++i) {
                const double v =
                    voxel_value(e.voxel_lo[0] + i, e.voxel_lo[1] + j, e.voxel_lo[2] + k, type);
                const auto at = static_cast<size_t>(i + d[0] * (j + d[1] * k));
                switch (type) {
                    case ScalarType::UInt8:
                        reinterpret_cast<std::uint8_t*>(b.storage->data())[at] =
                            static_cast<std::uint8_t>(v);
                        break;
                    case ScalarType::UInt16:
                        reinterpret_cast<std::uint16_t*>(b.storage->data())[at] =
                            static_cast<std::uint16_t>(v);
                        break;
                    case ScalarType::Float32:
                        reinterpret_cast<float*>(b.storage->data())[at] = static_cast<float>(v);
                        break;
                }
            }
    return b;
}

float voxel_at(const BlockData& b, std::int64_t x, std::int64_t y, std::int64_t z) {
    const BlockExtent& e = b.extent;
    const Index3 d = e.voxel_dims();
    const auto at = static_cast<size_t>((x - e.voxel_lo[0]) +
                                        d[0] * ((y - e.voxel_lo[1]) + d[1] * (z - e.voxel_lo[2])));
    switch (b.type) {
        case ScalarType::UInt8:
            return float(reinterpret_cast<const std::uint8_t*>(b.data)[at]);
        case ScalarType::UInt16:
            return float(reinterpret_cast<const std::uint16_t*>(b.data)[at]);
        case ScalarType::Float32:
            break;
    }
    return reinterpret_cast<const float*>(b.data)[at];
}

bool same_bits(float a, float b) { return std::memcmp(&a, &b, sizeof(float)) == 0; }

}  // namespace

TEST_CASE("a macro-cell's range is its voxels' up to its +1 faces, to the bit", "[render][block]") {
    for (ScalarType type : {ScalarType::UInt8, ScalarType::UInt16, ScalarType::Float32}) {
        // Blocks of 16 and 20 with partial edge blocks: macro-cells cut short at the block's end.
        const VolumeDesc desc{{37, 29, 23}, {1, 1, 1}, type};
        for (Index3 size : {Index3{16, 16, 16}, Index3{20, 12, 9}}) {
            const BlockLayout layout(desc, size);
            for (const BlockExtent& e : layout.extents()) {
                BlockData b = filled_block(e, type);
                compute_value_ranges(b);
                CAPTURE(to_string(type), size[0], size[1], size[2], e.id);
                REQUIRE(b.macro_grid == macro_grid_of(e));
                const Index3 g = b.macro_grid;
                const float inf = std::numeric_limits<float>::infinity();
                ValueRange all{inf, -inf};
                for (std::int64_t mk = 0; mk < g[2]; ++mk)
                    for (std::int64_t mj = 0; mj < g[1]; ++mj)
                        for (std::int64_t mi = 0; mi < g[0]; ++mi) {
                            // Voxels [m * 8, m * 8 + 8] from cell_lo, clipped to cell_hi, in
                            // raster order (std::min keeps the first of equal values).
                            ValueRange want{inf, -inf};
                            const std::int64_t m[3] = {mi, mj, mk};
                            std::int64_t lo[3], hi[3];
                            for (int a = 0; a < 3; ++a) {
                                lo[a] = e.cell_lo[a] + m[a] * kMacroCellSize;
                                hi[a] = std::min(lo[a] + kMacroCellSize, e.cell_hi[a]);
                            }
                            for (std::int64_t z = lo[2]; z <= hi[2]; ++z)
                                for (std::int64_t y = lo[1]; y <= hi[1]; ++y)
                                    for (std::int64_t x = lo[0]; x <= hi[0]; ++x) {
                                        const float v = voxel_at(b, x, y, z);
                                        want.min = std::min(want.min, v);
                                        want.max = std::max(want.max, v);
                                    }
                            const ValueRange& got =
                                b.macro_ranges[static_cast<size_t>(mi + g[0] * (mj + g[1] * mk))];
                            CAPTURE(mi, mj, mk, want.min, want.max, got.min, got.max);
                            CHECK(same_bits(got.min, want.min));
                            CHECK(same_bits(got.max, want.max));
                            all.min = std::min(all.min, want.min);
                            all.max = std::max(all.max, want.max);
                        }
                CHECK(same_bits(b.range.min, all.min));
                CHECK(same_bits(b.range.max, all.max));
            }
        }
    }
}
