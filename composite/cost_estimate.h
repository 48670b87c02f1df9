#pragma once
// What a frame's render work will cost, estimated the same way on every rank before any of it
// runs: the input of the cross-rank load balancing (work_assignment.h).
//
// Every rank knows, for every block, a coarse grid of value ranges (block_summary.h, exchanged
// once at set-up).
// Per frame the estimator casts a few rays per tile (about one per 20x20 pixels, at least one
// per tile) through those grids in the tile's visibility order, the way the chains march them:
// a coarse cell whose range the transfer function makes transparent costs nothing (empty-space
// skipping), any other cell costs its length in samples and absorbs as samples drawn from its
// value histogram would (the expected ln(1 - alpha) per sample), and a ray stops costing once
// its estimated alpha reaches
// the frame's stop alpha (early termination and opacity culling). Each ray's cost per block
// stands for the pixels around it; a (tile, position) pair also costs its rectangle's pixels.
//
// Deterministic: plain arithmetic in a fixed order (its own logarithm, no threads, built
// without floating-point contraction), so ranks running the same binary compute bit-identical
// estimates, and from them identical assignments, without any message.

#include "composite/block_summary.h"
#include "composite/frame.h"
#include "composite/frame_plan.h"
#include "render/block.h"
#include "render/block_layout.h"
#include "render/transfer_function.h"

#include <cstdint>
#include <vector>

namespace tessera::composite {

// Estimated costs of one frame, in samples: cost[tile][position] follows the plan's orders.
struct FrameCosts {
    std::vector<std::vector<double>> cost;
    double total = 0;
};

// The estimator. Holds every block's summary (index = block id); immutable after construction,
// so any thread may call estimate().
class CostModel {
  public:
    CostModel(const render::BlockLayout& layout, std::vector<BlockSummary> summaries, int group);

    // Derives each coarse cell's transparency and expected absorption under `lut` (the table of
    // the frames' transfer function at their step). Call before the first estimate and whenever
    // the table changes; not concurrently with estimate().
    void set_table(const render::TransferLut& lut);

    // The costs of the frame `plan` describes (under the table of set_table), rays stopping at
    // `stop_alpha`.
    FrameCosts estimate(const FramePlan& plan, const FrameSettings& settings,
                        float stop_alpha) const;
    // The costs of tile `tile` of `plan` alone (FrameCosts::cost[tile] of estimate()).
    std::vector<double> estimate_tile(const FramePlan& plan, int tile,
                                      const FrameSettings& settings, float stop_alpha) const;

    int group() const { return group_; }
    const std::vector<BlockSummary>& summaries() const { return summaries_; }

  private:
    struct Cell {
        bool transparent = true;  // the table makes its whole range transparent
        double log_transmittance = 0;  // expected ln(1 - alpha) of one sample in it
    };
    const render::BlockLayout& layout_;
    std::vector<BlockSummary> summaries_;
    std::vector<render::Index3> grids_;  // coarse grid per block
    int group_;
    std::vector<std::vector<Cell>> cells_;  // per block, under the table of set_table
    bool has_table_ = false;
};

}  // namespace tessera::composite
