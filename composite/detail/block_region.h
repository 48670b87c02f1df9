#pragma once
// A block laid out in memory that the ranks of one node map (node_blocks.cpp: in-situ replicas;
// block_cache.cpp: offline caches that share): its voxels with their SIMD padding, then its value
// range and its macro-cells' ranges, in whole 64-byte lines (the SIMD kernels' alignment for the
// next block).

#include "render/block.h"
#include "runtime/check.h"

#include <cstddef>
#include <cstring>

namespace tessera::composite::detail {

struct BlockRegion {
    std::size_t voxel_bytes = 0;
    std::size_t macro_cells = 0;
    std::size_t ranges_offset() const {
        const std::size_t a = alignof(render::ValueRange);
        return (voxel_bytes + render::kSimdPaddingBytes + a - 1) / a * a;
    }
    std::size_t bytes() const {
        return (ranges_offset() + (1 + macro_cells) * sizeof(render::ValueRange) + 63) / 64 * 64;
    }
};

inline BlockRegion region_of(const render::BlockExtent& e, render::ScalarType type) {
    const render::Index3 d = e.voxel_dims();
    const render::Index3 m = render::macro_grid_of(e);
    return {static_cast<std::size_t>(d[0] * d[1] * d[2]) * render::scalar_size(type),
            static_cast<std::size_t>(m[0] * m[1] * m[2])};
}

// Writes `block` into its region at `at`: the voxels copied unless they are there already (a
// source that allocated them in place, ScopedBlockPlacement), the padding zeroed, then the ranges.
inline void store_block(const render::BlockData& block, const BlockRegion& region, std::byte* at) {
    const std::int32_t id = block.extent.id;
    if (block.data != at) {
        // A source's own memory (or a view of memory it keeps): as many voxels, copied.
        TESSERA_CHECK(!block.storage || block.storage->size() == region.voxel_bytes,
                      "block {}: {} voxel bytes loaded, {} expected", id,
                      block.storage ? block.storage->size() : 0, region.voxel_bytes);
        TESSERA_CHECK(block.data != nullptr, "block {}: no voxels loaded", id);
        std::memcpy(at, block.data, region.voxel_bytes);
        std::memset(at + region.voxel_bytes, 0, render::kSimdPaddingBytes);
    }
    TESSERA_CHECK_EQ(block.macro_ranges.size(), region.macro_cells, "block {}", id);
    auto* ranges = reinterpret_cast<render::ValueRange*>(at + region.ranges_offset());
    ranges[0] = block.range;
    std::memcpy(ranges + 1, block.macro_ranges.data(),
                region.macro_cells * sizeof(render::ValueRange));
}

// The block stored at `at`. `owned`: with a (placed) storage, so that it counts the bytes (a
// BlockCache counts blocks with storage); either way the view never frees them.
inline render::BlockData block_at(const render::BlockExtent& e, render::ScalarType type,
                                  const BlockRegion& region, std::byte* at, bool owned) {
    render::BlockData b;
    b.extent = e;
    b.type = type;
    b.data = at;
    b.padded = true;
    if (owned) b.storage = std::make_shared<render::VoxelStorage>(at, region.voxel_bytes);
    const auto* ranges = reinterpret_cast<const render::ValueRange*>(at + region.ranges_offset());
    b.range = ranges[0];
    b.macro_grid = render::macro_grid_of(e);
    b.macro_ranges.assign(ranges + 1, ranges + 1 + region.macro_cells);
    return b;
}

}  // namespace tessera::composite::detail
