#pragma once
// The voxels of one block, ghosts included, plus what skipping needs: the value range of the
// voxels its cells interpolate from, and per macro-cell value ranges.

#include "render/block_layout.h"
#include "render/volume.h"

#include <cstdint>
#include <memory>
#include <vector>

namespace tessera::render {

// Readable bytes after a block's last voxel that SIMD gathers may touch (32-bit loads of 8- and
// 16-bit voxels read up to 3 bytes past the voxel).
inline constexpr std::size_t kSimdPaddingBytes = 16;

// Cells per macro-cell edge for empty-space skipping inside a block.
inline constexpr std::int64_t kMacroCellSize = 8;

// Owned, zero-initialized voxel memory followed by kSimdPaddingBytes of readable padding. From
// 64 KiB on it is its own mapping, 2 MiB aligned with huge pages advised for its whole 2 MiB
// chunks, and unmapped when freed (block.cpp says why). size() excludes the padding. With
// zero = false only the padding is zeroed (for a reader that fills every voxel at once).
class VoxelStorage {
  public:
    explicit VoxelStorage(std::size_t bytes, bool zero = true);
    // `bytes` of voxels at `memory`, which the caller keeps alive, followed by kSimdPaddingBytes
    // it keeps readable (memory shared by a node's ranks: composite/node_blocks.h). Neither
    // written nor freed here.
    VoxelStorage(std::byte* memory, std::size_t bytes);
    ~VoxelStorage();
    VoxelStorage(const VoxelStorage&) = delete;
    VoxelStorage& operator=(const VoxelStorage&) = delete;
    std::byte* data() { return data_; }
    const std::byte* data() const { return data_; }
    std::size_t size() const { return size_; }

  private:
    std::byte* data_ = nullptr;
    std::size_t size_ = 0;
    std::size_t allocated_ = 0;
    bool mapped_ = false;  // its own mmap (large blocks) rather than the heap
    bool owned_ = true;  // false: placed in memory the caller manages
};

// While alive, the next allocate_block() on the calling thread for block `id` with `bytes` of
// voxels takes `memory` (VoxelStorage's placed form) instead of allocating; any other
// allocation, and any after that one, allocates as usual. Lets a loader put a source's block
// straight into memory it manages without a copy, whatever the source. One per thread at a time.
class ScopedBlockPlacement {
  public:
    ScopedBlockPlacement(std::int32_t id, std::size_t bytes, std::byte* memory);
    ~ScopedBlockPlacement();
    ScopedBlockPlacement(const ScopedBlockPlacement&) = delete;
    ScopedBlockPlacement& operator=(const ScopedBlockPlacement&) = delete;
    // True once allocate_block took the memory.
    bool taken() const { return taken_; }

  private:
    friend struct BlockPlacementAccess;
    std::int32_t id_;
    std::size_t bytes_;
    std::byte* memory_;
    bool taken_ = false;
};

struct ValueRange {
    float min = 0;
    float max = 0;
};

// Voxel storage of a block: x fastest, then y, then z, over extent.voxel_lo..voxel_hi.
// The bytes are either owned (`storage`) or a view of memory the application keeps alive
// (in-situ zero-copy): `data` always points at the first voxel.
struct BlockData {
    BlockExtent extent;
    ScalarType type = ScalarType::UInt8;
    const std::byte* data = nullptr;
    std::shared_ptr<VoxelStorage> storage;
    // True if kSimdPaddingBytes after the last voxel are readable (owned storage always is).
    bool padded = false;
    // Range of the voxels [cell_lo, cell_hi] (everything trilinear interpolation inside the
    // block's box can touch).
    ValueRange range;
    // Per macro-cell ranges, macro grid x fastest; macro-cell m covers cells
    // [cell_lo + m*kMacroCellSize, ...) clipped to the block and reads voxels up to its +1 face.
    Index3 macro_grid{0, 0, 0};
    std::vector<ValueRange> macro_ranges;
};

// Allocates owned storage for `extent`'s voxels (zero-filled unless zero = false), with SIMD
// padding.
BlockData allocate_block(const BlockExtent& extent, ScalarType type, bool zero = true);

// The macro grid of `extent` (macro-cells per axis, as compute_value_ranges sets it).
Index3 macro_grid_of(const BlockExtent& extent);

// Computes `range` and `macro_ranges` from the voxels. Call after the voxels are filled.
void compute_value_ranges(BlockData& block);

// Heap bytes a loaded block of `extent` holds: its voxel allocation (rounded as VoxelStorage
// rounds it) plus its macro-cell ranges. What a memory bound on loaded blocks counts.
std::int64_t block_memory_bytes(const BlockExtent& extent, ScalarType type);

}  // namespace tessera::render
