#include "render/block.h"

#include "runtime/check.h"

#include <algorithm>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <new>

#include <sys/mman.h>
#include <limits>

namespace tessera::render {

namespace {
constexpr std::size_t kHuge = std::size_t(2) << 20;
constexpr std::size_t kPage = 4096;
// From this size on, voxels get their own mapping: unmapped (returned to the system) when the
// block is freed, so that an out-of-core cache that loads and evicts blocks keeps its resident
// set at what it holds, instead of a heap's high-water mark.
constexpr std::size_t kMapped = std::size_t(64) << 10;

std::size_t round_up(std::size_t v, std::size_t to) { return (v + to - 1) / to * to; }

// VoxelStorage's allocation for `bytes` of voxels: padded, rounded to pages when mapped.
std::size_t storage_allocation(std::size_t bytes) {
    const std::size_t total = bytes + kSimdPaddingBytes;
    return total >= kMapped ? round_up(total, kPage) : round_up(total, 64);
}
}  // namespace

VoxelStorage::VoxelStorage(std::size_t bytes, bool zero) : size_(bytes) {
    const std::size_t total = bytes + kSimdPaddingBytes;
    allocated_ = storage_allocation(bytes);
    if (total < kMapped) {
        data_ = static_cast<std::byte*>(std::aligned_alloc(64, allocated_));
        if (!data_) throw std::bad_alloc();
        if (zero) {
            std::memset(data_, 0, total);
        } else {
            std::memset(data_ + bytes, 0, kSimdPaddingBytes);
        }
        return;
    }
    // Map 2 MiB more than needed, keep a 2 MiB aligned window (fresh pages are zero, so there is
    // nothing to clear), and advise huge pages for the whole 2 MiB chunks before the first touch:
    // rays cross many pages, and 4 KiB pages make a large block TLB-bound. The tail stays on
    // small pages, so the resident size is the allocation, not the next 2 MiB multiple.
    const std::size_t span = allocated_ + kHuge;
    void* p = ::mmap(nullptr, span, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS, -1, 0);
    if (p == MAP_FAILED) throw std::bad_alloc();
    auto* base = static_cast<std::byte*>(p);
    auto* aligned =
        reinterpret_cast<std::byte*>(round_up(reinterpret_cast<std::uintptr_t>(base), kHuge));
    if (aligned > base) ::munmap(base, static_cast<std::size_t>(aligned - base));
    const std::size_t tail = static_cast<std::size_t>(base + span - (aligned + allocated_));
    if (tail > 0) ::munmap(aligned + allocated_, tail);
    data_ = aligned;
    mapped_ = true;
    if (allocated_ >= kHuge) ::madvise(data_, allocated_ / kHuge * kHuge, MADV_HUGEPAGE);
}

VoxelStorage::VoxelStorage(std::byte* memory, std::size_t bytes)
    : data_(memory), size_(bytes), allocated_(bytes + kSimdPaddingBytes), owned_(false) {}

VoxelStorage::~VoxelStorage() {
    if (!owned_) return;
    if (mapped_) {
        ::munmap(data_, allocated_);
    } else {
        std::free(data_);
    }
}

namespace {
thread_local ScopedBlockPlacement* t_placement = nullptr;
}  // namespace

ScopedBlockPlacement::ScopedBlockPlacement(std::int32_t id, std::size_t bytes, std::byte* memory)
    : id_(id), bytes_(bytes), memory_(memory) {
    TESSERA_CHECK(t_placement == nullptr, "a block placement is already active on this thread");
    t_placement = this;
}

ScopedBlockPlacement::~ScopedBlockPlacement() { t_placement = nullptr; }

struct BlockPlacementAccess {
    // The placed storage for (id, bytes) if the thread's placement is for it and unused.
    static std::shared_ptr<VoxelStorage> take(std::int32_t id, std::size_t bytes, bool zero) {
        ScopedBlockPlacement* p = t_placement;
        if (!p || p->taken_ || p->id_ != id || p->bytes_ != bytes) return nullptr;
        p->taken_ = true;
        // As the owned storage: voxels zeroed unless the reader fills them all, padding zeroed.
        std::memset(p->memory_ + (zero ? 0 : bytes), 0,
                    zero ? bytes + kSimdPaddingBytes : kSimdPaddingBytes);
        return std::make_shared<VoxelStorage>(p->memory_, bytes);
    }
};

BlockData allocate_block(const BlockExtent& extent, ScalarType type, bool zero) {
    BlockData block;
    block.extent = extent;
    block.type = type;
    Index3 d = extent.voxel_dims();
    auto bytes = static_cast<size_t>(d[0] * d[1] * d[2]) * scalar_size(type);
    block.storage = BlockPlacementAccess::take(extent.id, bytes, zero);
    if (!block.storage) block.storage = std::make_shared<VoxelStorage>(bytes, zero);
    block.data = block.storage->data();
    block.padded = true;
    return block;
}

namespace {

template <typename T>
void compute_ranges(BlockData& block) {
    const BlockExtent& e = block.extent;
    Index3 d = e.voxel_dims();
    const T* voxels = reinterpret_cast<const T*>(block.data);
    Index3 cells{e.cell_hi[0] - e.cell_lo[0], e.cell_hi[1] - e.cell_lo[1],
                 e.cell_hi[2] - e.cell_lo[2]};
    for (int a = 0; a < 3; ++a)
        block.macro_grid[a] = (cells[a] + kMacroCellSize - 1) / kMacroCellSize;
    const Index3 g = block.macro_grid;
    const float inf = std::numeric_limits<float>::infinity();
    block.macro_ranges.assign(static_cast<size_t>(g[0] * g[1] * g[2]), ValueRange{inf, -inf});
    // A voxel on a macro-cell face belongs to both neighbours' ranges (both interpolate from it):
    // macro-cell m reads the voxels [m * kMacroCellSize, m * kMacroCellSize + kMacroCellSize] of
    // each axis (cell units from cell_lo), clipped to the block's cells. Row by row: each row's
    // range per macro-cell segment, then folded into the macro-cells whose faces hold the row.
    // The values reach every range in the same order as voxel by voxel, so even the sign of a
    // zero bound is the same (std::min keeps the first of equal values).
    std::vector<ValueRange> row_ranges(static_cast<size_t>(g[0]));
    for (std::int64_t k = 0; k <= cells[2]; ++k) {
        const std::int64_t mk0 = std::max<std::int64_t>((k - 1) / kMacroCellSize, 0);
        const std::int64_t mk1 = std::min(k / kMacroCellSize, g[2] - 1);
        for (std::int64_t j = 0; j <= cells[1]; ++j) {
            const std::int64_t mj0 = std::max<std::int64_t>((j - 1) / kMacroCellSize, 0);
            const std::int64_t mj1 = std::min(j / kMacroCellSize, g[1] - 1);
            const T* row = voxels + (e.cell_lo[0] - e.voxel_lo[0]) +
                           d[0] * ((e.cell_lo[1] + j - e.voxel_lo[1]) +
                                   d[1] * (e.cell_lo[2] + k - e.voxel_lo[2]));
            for (std::int64_t mi = 0; mi < g[0]; ++mi) {
                const std::int64_t i1 = std::min(mi * kMacroCellSize + kMacroCellSize, cells[0]);
                float lo = inf, hi = -inf;
                for (std::int64_t i = mi * kMacroCellSize; i <= i1; ++i) {
                    const auto v = static_cast<float>(row[i]);
                    lo = std::min(lo, v);
                    hi = std::max(hi, v);
                }
                row_ranges[static_cast<size_t>(mi)] = {lo, hi};
            }
            for (std::int64_t mk = mk0; mk <= mk1; ++mk) {
                for (std::int64_t mj = mj0; mj <= mj1; ++mj) {
                    ValueRange* to =
                        block.macro_ranges.data() + static_cast<size_t>(g[0] * (mj + g[1] * mk));
                    for (std::int64_t mi = 0; mi < g[0]; ++mi) {
                        const ValueRange& r = row_ranges[static_cast<size_t>(mi)];
                        to[mi].min = std::min(to[mi].min, r.min);
                        to[mi].max = std::max(to[mi].max, r.max);
                    }
                }
            }
        }
    }
    ValueRange all{inf, -inf};
    for (const ValueRange& r : block.macro_ranges) {
        all.min = std::min(all.min, r.min);
        all.max = std::max(all.max, r.max);
    }
    block.range = all;
}

}  // namespace

Index3 macro_grid_of(const BlockExtent& e) {
    Index3 grid;
    for (int a = 0; a < 3; ++a)
        grid[a] = (e.cell_hi[a] - e.cell_lo[a] + kMacroCellSize - 1) / kMacroCellSize;
    return grid;
}

std::int64_t block_memory_bytes(const BlockExtent& extent, ScalarType type) {
    const Index3 d = extent.voxel_dims();
    const auto voxel_bytes = static_cast<std::size_t>(d[0] * d[1] * d[2]) * scalar_size(type);
    std::int64_t macro = 1;
    for (int a = 0; a < 3; ++a) {
        macro *= (extent.cell_hi[a] - extent.cell_lo[a] + kMacroCellSize - 1) / kMacroCellSize;
    }
    return static_cast<std::int64_t>(storage_allocation(voxel_bytes)) +
           macro * static_cast<std::int64_t>(sizeof(ValueRange));
}

void compute_value_ranges(BlockData& block) {
    switch (block.type) {
        case ScalarType::UInt8:
            compute_ranges<std::uint8_t>(block);
            break;
        case ScalarType::UInt16:
            compute_ranges<std::uint16_t>(block);
            break;
        case ScalarType::Float32:
            compute_ranges<float>(block);
            break;
    }
}

}  // namespace tessera::render
