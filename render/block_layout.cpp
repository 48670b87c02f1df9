#include "render/block_layout.h"

#include "runtime/input_error.h"

#include <algorithm>

namespace tessera::render {

double BlockLayout::count_blocks(const VolumeDesc& desc, Index3 block_size) {
    // In double: the product of three grid sizes of up to 2^40 overflows 64 bits. Written so
    // that no block size overflows (cells + size - 1 would, for sizes near 2^63).
    double count = 1;
    for (int a = 0; a < 3; ++a) {
        const std::int64_t cells = desc.dims[a] - 1;
        count *= double(cells / block_size[a] + (cells % block_size[a] != 0 ? 1 : 0));
    }
    return count;
}

BlockLayout::BlockLayout(const VolumeDesc& desc, Index3 block_size, const std::string& source)
    : desc_(desc), block_size_(block_size) {
    for (int a = 0; a < 3; ++a) {
        if (block_size[a] < 1) {
            throw InputError(fmt::format("{} = [{}, {}, {}]; expected positive integers", source,
                                         block_size[0], block_size[1], block_size[2]));
        }
    }
    Index3 cells{desc.dims[0] - 1, desc.dims[1] - 1, desc.dims[2] - 1};
    // Written so that no block size overflows (cells + size - 1 would, for sizes near 2^63).
    for (int a = 0; a < 3; ++a)
        grid_[a] = cells[a] / block_size[a] + (cells[a] % block_size[a] != 0 ? 1 : 0);
    const double count = count_blocks(desc, block_size);
    if (count > double(kMaxBlocks)) {
        throw InputError(fmt::format(
            "{} = [{}, {}, {}] gives {:.0f} blocks; expected at most 2^24 = {} (every rank keeps "
            "every block's extent and summary: more blocks cost gigabytes on each rank before "
            "any voxel)",
            source, block_size[0], block_size[1], block_size[2], count, kMaxBlocks));
    }
    extents_.reserve(static_cast<size_t>(count));
    for (std::int64_t k = 0; k < grid_[2]; ++k) {
        for (std::int64_t j = 0; j < grid_[1]; ++j) {
            for (std::int64_t i = 0; i < grid_[0]; ++i) {
                BlockExtent e;
                e.id = static_cast<std::int32_t>(extents_.size());
                e.coord = {i, j, k};
                for (int a = 0; a < 3; ++a) {
                    e.cell_lo[a] = e.coord[a] * block_size[a];
                    e.cell_hi[a] = std::min(e.cell_lo[a] + block_size[a], cells[a]);
                    e.voxel_lo[a] = std::max<std::int64_t>(e.cell_lo[a] - kGhostVoxels, 0);
                    e.voxel_hi[a] =
                        std::min<std::int64_t>(e.cell_hi[a] + 1 + kGhostVoxels, desc.dims[a]);
                    e.world.lo[a] = static_cast<double>(e.cell_lo[a]) * desc.spacing[a];
                    e.world.hi[a] = static_cast<double>(e.cell_hi[a]) * desc.spacing[a];
                }
                extents_.push_back(e);
            }
        }
    }
}

Vec3 BlockLayout::block_world_size() const {
    return {block_size_[0] * desc_.spacing.x, block_size_[1] * desc_.spacing.y,
            block_size_[2] * desc_.spacing.z};
}

}  // namespace tessera::render
