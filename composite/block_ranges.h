#pragma once
// Every block's value range, known to every rank: what empty-block skipping needs before any
// plan. Shared by FrameRenderer and BspRenderer.

#include "composite/transport.h"
#include "render/block.h"
#include "render/transfer_function.h"

#include <cstdint>
#include <map>
#include <vector>

namespace tessera::composite {

// Collective over `transport`: each rank gives the ranges of its own blocks; returns all
// `num_blocks` ranges (index = block id). Every block must be reported by exactly one rank
// (checked: a broken invariant aborts).
std::vector<render::ValueRange> exchange_block_ranges(
    Transport& transport, const std::map<std::int32_t, render::ValueRange>& local,
    std::int32_t num_blocks);

// Blocks that `tf` at `step_world` makes fully transparent.
int count_empty_blocks(const std::vector<render::ValueRange>& ranges,
                       const render::TransferFunction& tf, double step_world);

}  // namespace tessera::composite
