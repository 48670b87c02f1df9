#pragma once
// The regular decomposition of a volume into blocks. Blocks partition the volume's CELLS (the
// (n-1) intervals between voxel centres per axis): block (i, j, k) owns cells
// [i*bs, min((i+1)*bs, n-1)) on x and likewise on y and z, so edge blocks may be smaller. Its
// world box is half-open, [c0*s, c1*s), which gives every sample point exactly one owner block.
// For trilinear interpolation a block needs the voxels [c0, c1] (its "+1" face is a ghost layer);
// blocks carry kGhostVoxels more on each side (clipped to the volume) for gradients.
//
// Every rank builds the same layout from the same description, so the layout is global knowledge.

#include "render/math.h"
#include "render/volume.h"

#include <cstdint>
#include <vector>

namespace tessera::render {

inline constexpr std::int64_t kGhostVoxels = 1;

struct BlockExtent {
    std::int32_t id = -1;
    Index3 coord{0, 0, 0};  // block grid coordinate
    Index3 cell_lo{0, 0, 0};  // first owned cell
    Index3 cell_hi{0, 0, 0};  // one past the last owned cell
    Index3 voxel_lo{0, 0, 0};  // first stored voxel (ghosts included)
    Index3 voxel_hi{0, 0, 0};  // one past the last stored voxel
    Box3 world;  // [cell_lo*s, cell_hi*s)

    Index3 voxel_dims() const {
        return {voxel_hi[0] - voxel_lo[0], voxel_hi[1] - voxel_lo[1], voxel_hi[2] - voxel_lo[2]};
    }
};

// The most blocks a layout may have (BlockLayout throws InputError beyond it).
constexpr std::int64_t kMaxBlocks = std::int64_t(1) << 24;

class BlockLayout {
  public:
    // Throws InputError naming `source` if a block size is < 1. Block sizes larger than the volume
    // give one block along that axis.
    BlockLayout(const VolumeDesc& desc, Index3 block_size,
                const std::string& source = "block_size");

    const VolumeDesc& volume() const { return desc_; }
    Index3 block_size() const { return block_size_; }
    Index3 grid() const { return grid_; }
    std::int32_t num_blocks() const { return static_cast<std::int32_t>(extents_.size()); }
    const BlockExtent& extent(std::int32_t id) const { return extents_[static_cast<size_t>(id)]; }
    const std::vector<BlockExtent>& extents() const { return extents_; }
    // Block id of grid coordinate (i, j, k): i + gx*(j + gy*k).
    std::int32_t id_of(Index3 coord) const {
        return static_cast<std::int32_t>(coord[0] + grid_[0] * (coord[1] + grid_[1] * coord[2]));
    }
    // World-space width of a full block along each axis (block_size * spacing).
    Vec3 block_world_size() const;

    // The number of blocks BlockLayout(desc, block_size) would have, without building it (in
    // double: up to 2^120 for dims of 2^40 per axis); block sizes must be >= 1.
    static double count_blocks(const VolumeDesc& desc, Index3 block_size);

  private:
    VolumeDesc desc_;
    Index3 block_size_;
    Index3 grid_;
    std::vector<BlockExtent> extents_;
};

}  // namespace tessera::render
