#pragma once
// Who renders what in a frame: cross-rank load balancing that every rank computes on its own,
// from what all ranks know (the layout, the blocks' summaries, the camera), with no message.
//
// Holdings say which blocks a rank can render. Every block has one owner (distribution.h); with
// replication R (contiguous distribution), rank r also holds the blocks of the owner runs next
// to its own, R runs of the Morton curve in all, so each block is on up to R ranks; offline any
// rank may read any block. A frame's (tile, position) render items are then laid out (with every
// block on every rank tile by tile, in row order; otherwise block by block along the Morton
// curve, a block's items by tile) and cut into one run per rank with its share of the estimated
// cost (cost_estimate.h; equal shares, or measured ones: balance_feedback.h), each cut moved as
// far as needed into what both ranks beside it hold, and offline under a memory bound so that
// every run's blocks fit it where some cut allows that. Contiguous runs of the curve keep a rank's
// blocks few and compact (few chains cross ranks, offline few reads), and an orbit moves the cuts a
// little from frame to frame, so the cache keeps a rank's blocks. With R = 1 the cuts cannot move:
// every block is rendered by its owner, the static assignment.
//
// The assignment decides only who renders; the frame does not depend on it (chains are
// bit-identical whoever marches them).

#include "composite/cost_estimate.h"
#include "composite/frame_plan.h"
#include "render/block_layout.h"

#include <cstdint>
#include <vector>

namespace tessera::composite {

class Holdings {
  public:
    // Every block on its owner only (owners[id] for every block): no balancing. Implicit, so
    // that an owner map is a Holdings wherever one is asked for.
    Holdings(std::vector<std::int32_t> owners);  // NOLINT(google-explicit-constructor)
    // The contiguous distribution over `num_ranks` with each rank holding `replication` owner
    // runs (1 <= replication <= num_ranks): its own and its neighbours'.
    static Holdings replicated(const render::BlockLayout& layout, int num_ranks, int replication);
    // Any rank may render any block (offline: every rank can read the volume); owners are the
    // contiguous distribution's.
    static Holdings any_rank(const render::BlockLayout& layout, int num_ranks);

    // The owner of every block (the rank that reports its summary; in-situ, the rank that
    // loads it first).
    const std::vector<std::int32_t>& owners() const { return owners_; }
    // Ranks that hold each block (1 = owners only).
    int replication() const { return replication_; }
    // True if some block is held by more than one rank, so that work can move.
    bool can_balance() const { return replication_ > 1; }
    bool holds(int rank, std::int32_t block) const;
    // The rank count the holdings were made for (replicated / any_rank; 0 for an owner map).
    int ranks() const { return static_cast<int>(first_.size()); }
    // The blocks `rank` holds, ascending ids.
    std::vector<std::int32_t> held_by(int rank) const;

    // Offline under a memory bound: every rank keeps at most `max_bytes` of blocks resident,
    // block id taking block_bytes[id] (render::block_memory_bytes). assign_work then cuts so
    // that no rank's run needs more, where some cut allows it. 0: no bound.
    void bound_residency(std::int64_t max_bytes, std::vector<std::int64_t> block_bytes);
    std::int64_t resident_bound() const { return resident_bound_; }
    const std::vector<std::int64_t>& block_bytes() const { return block_bytes_; }

    // Morton curve order (curve()[i] = block id) and per rank the curve interval it holds
    // [first, last); empty unless can_balance().
    const std::vector<std::int32_t>& curve() const { return curve_; }
    std::int32_t first(int rank) const { return first_[size_t(rank)]; }
    std::int32_t last(int rank) const { return last_[size_t(rank)]; }

  private:
    Holdings() = default;

    int replication_ = 1;
    std::vector<std::int32_t> owners_;
    std::vector<std::int32_t> curve_, position_;  // position_[id]: the block's place on the curve
    std::vector<std::int32_t> first_, last_;
    std::int64_t resident_bound_ = 0;
    std::vector<std::int64_t> block_bytes_;
};

// One frame's assignment.
struct Assignment {
    // rank[tile][position]: who renders that position of the tile's order.
    std::vector<std::vector<std::int32_t>> rank;
    // Per rank: its estimated cost (cost_estimate.h units: samples), 0 without an estimate.
    std::vector<double> cost;
    // Per tile: the estimated cost of all its positions (empty without an estimate).
    std::vector<double> tile_cost;
    // Tiles split_heavy_tiles split (each into up to 4; counted at every level).
    int tiles_split = 0;
};

// The frame's assignment as both compositing schemes make it: with one rank nothing is estimated
// (every position is rank 0's); otherwise `costs` (its table set for `settings`) estimates the
// frame and assign_work cuts it, with settings.balance and `shares`. Where the holdings can
// balance, with settings.balance and settings.split_heavy_tiles, the heavy tiles at the end of
// each rank's schedule are then split in `plan` (schedule_tails, split_heavy_tiles) and, if any
// was, the frame is cut again. Every rank that plans the same frame gets the same tiles.
Assignment assign_frame(FramePlan& plan, const Holdings& holdings, int num_ranks,
                        const CostModel& costs, const FrameSettings& settings,
                        const std::vector<double>* shares = nullptr);

// Tile stealing moves whole tiles, so two ranks end about one tile apart: the tile at which the
// thief, taking the holder's tiles from the end of its schedule, meets the holder, rendering
// from the front. The heaviest tile was 7-10 % of a rank's share on default.toml and
// jet1024.toml at np 2 (a 14 ms tile left last on a rank put a frame of default.toml at 1.12),
// while uniformly finer tiles cost every tile (jet1024 at 16 pixels: median frame 0.173 -> 0.192
// s), as did splitting every tile above 2 % (38-60 a frame, frames 3-6 % slower). So only the
// tiles in the last kSplitTail of each rank's estimated cost (in the schedule's order) whose own
// cost is above kMaxTileShare of the mean rank's are split: 4-10 a frame on those configs.
constexpr double kSplitTail = 0.3;
constexpr double kMaxTileShare = 0.03;
// Tiles are split no smaller than this (pixels, each side) ...
constexpr int kMinSplitTile = 16;
// ... nor beyond this many tiles in a frame.
constexpr int kMaxSplitTiles = 16384;

// Per tile: true for the whole tiles (every position one rank's) that come last in their rank's
// part of tile_schedule, from the end until they add up to `share` of the rank's estimated cost
// (the tile that reaches it included). All false without an estimate.
std::vector<bool> schedule_tails(const FramePlan& plan, const Assignment& assignment, double share);

// Splits each tile of `plan` (of those `only` marks, if given) whose estimated cost in `costs` is
// above kMaxTileShare of the mean rank's into 2 x 2 (halves along a side under 2 x
// kMinSplitTile; not below it), again for the parts that are still above it, in place: a split
// tile's parts take its place in the tile list, row by row, each with the blocks of the tile's
// order that meet it, in the same order (the order its own plan would give), and `costs`
// estimates them anew (CostModel::estimate_tile). The frame's pixels do not depend on the tiles.
// Returns the number of tiles split.
int split_heavy_tiles(FramePlan& plan, FrameCosts& costs, const CostModel& model,
                      const FrameSettings& settings, int num_ranks,
                      const std::vector<bool>* only = nullptr);

// The order in which the ranks work on a frame's tiles, as each tile's place in it (the render
// tasks' priority key, lower first): the tiles whose chains pass from rank to rank under
// `assignment` first, since a peer waits for their rays (with every block on every rank only the
// tiles a cut falls in), then the others; within each, the tiles with the most blocks first
// (their chains are the longest), ties by index. The same on every rank, so a rank finishes its
// part of tiles in the order its peers continue them.
std::vector<std::int64_t> tile_schedule(const FramePlan& plan, const Assignment& assignment);

// The tiles `rank` may steal from their holders in a frame (tile stealing, frame_renderer.h):
// those of the first `slots` tiles (the transport's claim slots) that show a block, whose every
// position `assignment` gives to one other rank, and whose every block `holdings` lets `rank`
// render; the tiles their holders reach last first (`schedule`, from tile_schedule).
std::vector<int> stealable_tiles(const FramePlan& plan, const Assignment& assignment,
                                 const Holdings& holdings, int rank, int slots,
                                 const std::vector<std::int64_t>& schedule);

// Tiles per rank below which balancing splits the frame's tiles (tiles_for_balance). Tile
// stealing evens the ranks' busy times to about one tile's time, and only a part of the tiles
// show any block (default.toml at np 2: 43 of 135 tiles of 128 pixels, each ~10 ms, busy times
// within 1.13-1.21 in the worst frame; split to 64 pixels, 138 tiles, within 1.07-1.10).
constexpr int kMinTilesPerRank = 96;

// `settings` with its tiles split evenly (each into k x k, k as small as gives at least
// kMinTilesPerRank tiles per rank, tiles no smaller than 8 pixels) when balancing spreads a frame
// over more ranks than its tiles allow; else unchanged. The frame's pixels do not depend on the
// tiles.
FrameSettings tiles_for_balance(const FrameSettings& settings, int num_ranks);

// The assignment of `plan`'s items over `num_ranks` ranks under `holdings` (made for as many
// ranks). `costs` may be null; then, without `balance`, or when the holdings cannot balance,
// every position goes to its block's owner. `shares` (null: equal) is each rank's share of the
// estimated cost, positive and summing to 1 (balance_feedback.h): rank r's run starts at the
// item boundary nearest shares[0] + ... + shares[r - 1] of the total. With every block on every
// rank and a resident bound (Holdings::bound_residency), a cut that leaves some rank's run more
// block bytes than the bound is moved, if any cut fits every run: each cut in turn as near as
// the runs' fit allows to its rank's share of what the ranks before it left (fit_runs).
Assignment assign_work(const FramePlan& plan, const Holdings& holdings, int num_ranks,
                       const FrameCosts* costs, bool balance,
                       const std::vector<double>* shares = nullptr);

}  // namespace tessera::composite
