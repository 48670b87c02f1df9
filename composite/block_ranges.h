#pragma once
// Every block's value range, known to every rank: what empty-block skipping needs before any
// plan. Shared by FrameRenderer and BspRenderer.

#include "composite/block_summary.h"
#include "composite/transport.h"
#include "render/block.h"
#include "render/block_layout.h"
#include "render/transfer_function.h"

#include <cstdint>
#include <map>
#include <vector>

namespace tessera::composite {

// Collective over `transport`: each rank gives the summaries of the blocks it reports
// (cost_estimate.h, coarse grids with `group`); returns every block's (index = block id). Every
// block must be reported by exactly one rank, with the coarse grid its extent has (checked: a
// broken invariant aborts).
std::vector<BlockSummary> exchange_block_summaries(
    Transport& transport, const std::map<std::int32_t, BlockSummary>& local,
    const render::BlockLayout& layout, int group);

// The value ranges of `summaries` (index = block id).
std::vector<render::ValueRange> ranges_of(const std::vector<BlockSummary>& summaries);

// Blocks that `tf` at `step_world` makes fully transparent.
int count_empty_blocks(const std::vector<render::ValueRange>& ranges,
                       const render::TransferFunction& tf, double step_world);

}  // namespace tessera::composite
