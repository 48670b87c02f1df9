#pragma once
// What every rank knows of every block before any frame: its value range and a coarse grid of
// value ranges (the block's 8^3-cell macro-cell ranges merged in groups of `group`^3). Empty-block
// skipping reads the range, the cost estimate (cost_estimate.h) the coarse grid. Exchanged once
// at set-up (block_ranges.h).

#include "render/block.h"
#include "render/block_layout.h"
#include "render/volume_source.h"

#include <cstdint>
#include <optional>
#include <vector>

namespace tessera::composite {

// Bins of a coarse cell's value histogram, over the cell's own range.
constexpr int kHistogramBins = 16;

// One block's value statistics as every rank knows them.
struct BlockSummary {
    render::ValueRange range;  // BlockData::range
    std::vector<render::ValueRange> coarse;  // coarse grid (coarse_grid_of), x fastest
    // Per coarse cell, kHistogramBins fractions of its voxels (in 1/255, rounded) in equal bins
    // over the cell's range. Where the voxels were not read (a range stored in the file) every
    // bin holds the same.
    std::vector<std::uint8_t> histogram;
};

// Macro-cells per coarse-cell edge for `layout`: the smallest power of two that keeps the
// volume's coarse cells at most 2^18 (about 2 MiB of ranges on every rank).
int summary_group(const render::BlockLayout& layout);
// The coarse grid of `extent` with `group` macro-cells per coarse-cell edge.
render::Index3 coarse_grid_of(const render::BlockExtent& extent, int group);
// A block's summary from its macro-cell ranges (BlockData::macro_grid / macro_ranges), with the
// histograms from its voxels if it has them (data != nullptr), else uniform. Each voxel counts
// in the one cell whose lower corner it is, so a block's ghosts and far faces are not counted.
BlockSummary summarize(const render::BlockData& block, int group);

// The summary of `extent` from what `source` stores (its range and macro-cell ranges, read
// without the voxels; histograms uniform), or nullopt if it stores either not.
std::optional<BlockSummary> stored_summary(const render::VolumeSource& source,
                                           const render::BlockExtent& extent, int group);

}  // namespace tessera::composite
