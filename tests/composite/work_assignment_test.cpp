// Cross-rank load balancing (composite/work_assignment.h, composite/cost_estimate.h): who renders
// what, computed by every rank alone. Pure checks of the assignment and the estimate, then frames
// rendered by simulated ranks (LocalCluster).

#include "composite/work_assignment.h"
#include "composite/block_ranges.h"
#include "composite/block_summary.h"
#include "composite/cost_estimate.h"
#include "composite/distribution.h"
#include "composite/frame_plan.h"
#include "local_cluster.h"
#include "render/procedural_volume.h"
#include "render/raw_volume.h"

#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <limits>
#include <numeric>

namespace tessera::composite {
namespace {

using render::Vec3;

using test::jet_tf;
using test::orbit_frame;

// A brain-like transfer function: faint cortex, opaque white matter.
render::TransferFunction brain_tf() {
    render::TransferFunction tf;
    tf.color = {{0, 0, 0, 0}, {60, 0.9, 0.6, 0.5}, {110, 1, 0.9, 0.8}, {255, 1, 1, 1}};
    tf.opacity = {{0, 0}, {40, 0}, {70, 0.02}, {100, 0.4}, {255, 0.9}};
    return tf;
}

// Every block's summary, as the ranks exchange them.
struct Model {
    render::BlockLayout layout;
    std::vector<BlockSummary> summaries;
    int group;
    Model(const render::VolumeSource& source, render::Index3 block_size)
        : layout(source.desc(), block_size), group(summary_group(layout)) {
        for (const render::BlockExtent& e : layout.extents())
            summaries.push_back(summarize(source.load_block(e), group));
    }
};

// One frame of `model` under `s`: its plan and estimate (`costs`' table set for `s`).
struct EstimatedFrame {
    FramePlan plan;
    FrameCosts costs;
};
EstimatedFrame estimate_frame(const Model& model, CostModel& costs, const FrameSettings& s) {
    render::TransferLut lut(s.transfer_function, s.step_world);
    costs.set_table(lut);
    FramePlan plan(model.layout, ranges_of(model.summaries), lut, s);
    FrameCosts c = costs.estimate(plan, s, stop_alpha(s));
    return {std::move(plan), std::move(c)};
}

double max_over_mean(const std::vector<double>& costs) {
    const double mean = std::accumulate(costs.begin(), costs.end(), 0.0) / double(costs.size());
    return *std::max_element(costs.begin(), costs.end()) / mean;
}

}  // namespace

TEST_CASE("a summary's histograms count every voxel of its coarse cells in equal bins",
          "[composite][work_assignment]") {
    for (render::ScalarType type :
         {render::ScalarType::UInt8, render::ScalarType::UInt16, render::ScalarType::Float32}) {
        render::ProceduralVolume volume({{45, 37, 29}, {1, 1, 1}, type});
        const render::BlockLayout layout(volume.desc(), {24, 24, 24});
        for (int group : {1, 2}) {
            const std::int64_t edge = group * render::kMacroCellSize;
            for (const render::BlockExtent& e : layout.extents()) {
                const render::BlockData b = volume.load_block(e);
                const BlockSummary s = summarize(b, group);
                CAPTURE(render::to_string(type), group, e.id);
                const render::Index3 c = coarse_grid_of(e, group);
                REQUIRE(s.coarse.size() == size_t(c[0] * c[1] * c[2]));
                REQUIRE(s.histogram.size() == s.coarse.size() * kHistogramBins);
                // The coarse ranges: the union of their macro-cells'.
                const render::Index3 m = b.macro_grid;
                for (std::int64_t k = 0; k < m[2]; ++k)
                    for (std::int64_t j = 0; j < m[1]; ++j)
                        for (std::int64_t i = 0; i < m[0]; ++i) {
                            const render::ValueRange& r =
                                b.macro_ranges[size_t(i + m[0] * (j + m[1] * k))];
                            const render::ValueRange& to = s.coarse[size_t(
                                i / group + c[0] * (j / group + c[1] * (k / group)))];
                            CHECK(to.min <= r.min);
                            CHECK(to.max >= r.max);
                        }
                // Each voxel of cells [cell_lo, cell_hi) in its coarse cell's bin, bin b of 16
                // holding the values min + [b, b + 1) / 16 of the range (the maximum in bin 15).
                std::vector<std::uint64_t> counts(s.histogram.size(), 0);
                const render::Index3 d = e.voxel_dims();
                for (std::int64_t z = e.cell_lo[2]; z < e.cell_hi[2]; ++z)
                    for (std::int64_t y = e.cell_lo[1]; y < e.cell_hi[1]; ++y)
                        for (std::int64_t x = e.cell_lo[0]; x < e.cell_hi[0]; ++x) {
                            const auto at =
                                size_t((x - e.voxel_lo[0]) +
                                       d[0] * ((y - e.voxel_lo[1]) + d[1] * (z - e.voxel_lo[2])));
                            float v = 0;
                            if (type == render::ScalarType::UInt8)
                                v = float(reinterpret_cast<const std::uint8_t*>(b.data)[at]);
                            else if (type == render::ScalarType::UInt16)
                                v = float(reinterpret_cast<const std::uint16_t*>(b.data)[at]);
                            else
                                v = reinterpret_cast<const float*>(b.data)[at];
                            const auto cell = size_t((x - e.cell_lo[0]) / edge +
                                                     c[0] * ((y - e.cell_lo[1]) / edge +
                                                             c[1] * ((z - e.cell_lo[2]) / edge)));
                            const render::ValueRange& r = s.coarse[cell];
                            REQUIRE(v >= r.min);
                            REQUIRE(v <= r.max);
                            const double width = double(r.max) - double(r.min);
                            const int bin =
                                width > 0 ? std::min(int((double(v) - r.min) / width * 16), 15) : 0;
                            ++counts[cell * kHistogramBins + size_t(bin)];
                        }
                for (size_t cell = 0; cell < s.coarse.size(); ++cell) {
                    std::uint64_t total = 0;
                    for (int bin = 0; bin < kHistogramBins; ++bin)
                        total += counts[cell * kHistogramBins + size_t(bin)];
                    for (int bin = 0; bin < kHistogramBins; ++bin) {
                        const size_t at = cell * kHistogramBins + size_t(bin);
                        const std::uint64_t want = total == 0
                                                       ? 255 / kHistogramBins
                                                       : (counts[at] * 255 + total / 2) / total;
                        CAPTURE(cell, bin, total);
                        CHECK(s.histogram[at] == want);
                    }
                }
            }
        }
    }
}

TEST_CASE("every position goes to a rank that holds its block, the same on every call",
          "[composite][work_assignment]") {
    render::ProceduralVolume volume({{48, 40, 56}, {1, 1, 1}, render::ScalarType::UInt8});
    const Model model(volume, {16, 16, 16});
    CostModel costs(model.layout, model.summaries, model.group);
    for (int ranks : {1, 2, 3, 4, 7}) {
        for (int replication : {1, 2, ranks}) {
            if (replication > ranks) continue;
            const Holdings holdings = Holdings::replicated(model.layout, ranks, replication);
            const std::vector<std::int32_t> owners =
                assign_blocks(model.layout, ranks, Distribution::Contiguous);
            CHECK(holdings.owners() == owners);
            // Each rank holds `replication` owner runs: its own among them.
            for (int r = 0; r < ranks; ++r) {
                std::vector<int> runs;
                for (std::int32_t id : holdings.held_by(r)) {
                    if (std::find(runs.begin(), runs.end(), owners[size_t(id)]) == runs.end())
                        runs.push_back(owners[size_t(id)]);
                }
                CHECK(static_cast<int>(runs.size()) == replication);
                CHECK(std::find(runs.begin(), runs.end(), r) != runs.end());
            }
            for (std::int32_t id = 0; id < model.layout.num_blocks(); ++id)
                CHECK(holdings.holds(owners[size_t(id)], id));
            for (double angle : {0.3, 2.0, 4.4}) {
                const FrameSettings s = orbit_frame(volume.desc(), angle, 80, 60, 16, jet_tf());
                const auto [plan, c] = estimate_frame(model, costs, s);
                const Assignment a = assign_work(plan, holdings, ranks, &c, true);
                const Assignment again = assign_work(plan, holdings, ranks, &c, true);
                CAPTURE(ranks, replication, angle);
                CHECK(a.rank == again.rank);
                CHECK(costs.estimate(plan, s, stop_alpha(s)).cost == c.cost);
                const Assignment fixed = assign_work(plan, holdings, ranks, &c, false);
                double assigned = 0;
                for (size_t t = 0; t < plan.orders.size(); ++t) {
                    for (size_t p = 0; p < plan.orders[t].size(); ++p) {
                        const std::int32_t id = plan.orders[t][p];
                        REQUIRE(a.rank[t][p] >= 0);
                        REQUIRE(a.rank[t][p] < ranks);
                        CHECK(holdings.holds(a.rank[t][p], id));
                        CHECK(fixed.rank[t][p] == owners[size_t(id)]);
                        if (replication == 1) CHECK(a.rank[t][p] == owners[size_t(id)]);
                        assigned += c.cost[t][p];
                    }
                }
                CHECK(std::accumulate(a.cost.begin(), a.cost.end(), 0.0) ==
                      Approx(assigned).epsilon(1e-9));
                CHECK(c.total == Approx(assigned).epsilon(1e-9));
            }
        }
    }
}

TEST_CASE("the schedule puts the chains that cross ranks first, then the longest, ties by index",
          "[composite][work_assignment]") {
    render::ProceduralVolume volume({{48, 40, 56}, {1, 1, 1}, render::ScalarType::UInt8});
    const Model model(volume, {16, 16, 16});
    CostModel costs(model.layout, model.summaries, model.group);
    int telling = 0;  // frames where longest-first alone would put a local tile first
    for (int ranks : {1, 2, 3, 5}) {
        for (int replication : {1, ranks}) {
            const Holdings holdings = Holdings::replicated(model.layout, ranks, replication);
            for (double angle : {0.3, 2.0, 4.4}) {
                const FrameSettings s = orbit_frame(volume.desc(), angle, 80, 60, 16, jet_tf());
                const auto [plan, c] = estimate_frame(model, costs, s);
                const Assignment a = assign_work(plan, holdings, ranks, &c, true);
                const std::vector<std::int64_t> place = tile_schedule(plan, a);
                CAPTURE(ranks, replication, angle);
                REQUIRE(place.size() == plan.tiles.size());
                // A permutation of the tiles.
                std::vector<std::int64_t> sorted = place;
                std::sort(sorted.begin(), sorted.end());
                for (size_t i = 0; i < sorted.size(); ++i)
                    CHECK(sorted[i] == static_cast<std::int64_t>(i));
                auto crosses = [&](size_t t) {
                    for (size_t p = 1; p < a.rank[t].size(); ++p)
                        if (a.rank[t][p] != a.rank[t][p - 1]) return true;
                    return false;
                };
                bool tells = false;
                for (size_t t = 0; t < place.size(); ++t) {
                    for (size_t u = 0; u < place.size(); ++u) {
                        if (u == t) continue;
                        const bool longer = plan.orders[t].size() != plan.orders[u].size()
                                                ? plan.orders[t].size() > plan.orders[u].size()
                                                : t < u;
                        const bool first = crosses(t) != crosses(u) ? crosses(t) : longer;
                        CHECK((place[t] < place[u]) == first);
                        tells = tells || (!crosses(t) && crosses(u) && longer);
                    }
                }
                telling += tells;
                CHECK(tile_schedule(plan, a) == place);
            }
        }
    }
    // Some frames tell the two orders apart: the old longest-first schedule fails this test.
    CHECK(telling > 0);
}

TEST_CASE("a rank may steal the others' whole tiles whose blocks it holds, the last reached first",
          "[composite][work_assignment][tile_stealing]") {
    render::ProceduralVolume volume({{48, 40, 56}, {1, 1, 1}, render::ScalarType::UInt8});
    const Model model(volume, {16, 16, 16});
    CostModel costs(model.layout, model.summaries, model.group);
    int some = 0, held_out = 0, slotted_out = 0, crossed_out = 0;
    for (int ranks : {2, 3, 4}) {
        for (int replication : {1, 2, ranks}) {
            if (replication > ranks) continue;
            const Holdings holdings = Holdings::replicated(model.layout, ranks, replication);
            for (double angle : {0.3, 2.0, 4.4}) {
                const FrameSettings s = orbit_frame(volume.desc(), angle, 80, 60, 8, jet_tf());
                const auto [plan, c] = estimate_frame(model, costs, s);
                const Assignment a = assign_work(plan, holdings, ranks, &c, true);
                const std::vector<std::int64_t> schedule = tile_schedule(plan, a);
                for (int rank = 0; rank < ranks; ++rank) {
                    for (int slots : {1 << 20, static_cast<int>(plan.tiles.size()) / 2}) {
                        CAPTURE(ranks, replication, angle, rank, slots);
                        const std::vector<int> got =
                            stealable_tiles(plan, a, holdings, rank, slots, schedule);
                        std::vector<int> want;
                        for (int t = 0; t < static_cast<int>(plan.tiles.size()); ++t) {
                            const auto& order = plan.orders[size_t(t)];
                            const auto& who = a.rank[size_t(t)];
                            if (order.empty() || who[0] == rank) continue;
                            if (std::any_of(who.begin(), who.end(),
                                            [&](std::int32_t r) { return r != who[0]; })) {
                                ++crossed_out;
                                continue;
                            }
                            const bool held = std::all_of(
                                order.begin(), order.end(),
                                [&](std::int32_t b) { return holdings.holds(rank, b); });
                            held_out += !held;
                            if (!held) continue;
                            if (t >= slots) {
                                ++slotted_out;
                                continue;
                            }
                            want.push_back(t);
                        }
                        std::sort(want.begin(), want.end(), [&](int x, int y) {
                            return schedule[size_t(x)] > schedule[size_t(y)];
                        });
                        CHECK(got == want);
                        some += !got.empty();
                    }
                }
            }
        }
    }
    // The cases tell the filters apart: some tiles are left out for their blocks, some for
    // their slots, some because a cut falls in them, and some ranks have tiles to take.
    CHECK(some > 0);
    CHECK(held_out > 0);
    CHECK(slotted_out > 0);
    CHECK(crossed_out > 0);
}

TEST_CASE("measured shares move the cut: each rank's estimated cost follows its share",
          "[composite][work_assignment]") {
    render::ProceduralVolume volume({{48, 40, 56}, {1, 1, 1}, render::ScalarType::UInt8});
    const Model model(volume, {16, 16, 16});
    CostModel costs(model.layout, model.summaries, model.group);
    const FrameSettings s = orbit_frame(volume.desc(), 1.1, 160, 120, 16, jet_tf());
    const auto [plan, c] = estimate_frame(model, costs, s);
    double largest = 0;  // a cut lands on an item boundary: each run is off by at most one item
    for (const auto& tile : c.cost)
        for (double v : tile) largest = std::max(largest, v);
    for (const std::vector<double>& shares :
         {std::vector<double>{0.3, 0.7}, std::vector<double>{0.5, 0.2, 0.3},
          std::vector<double>{0.1, 0.4, 0.4, 0.1}}) {
        const int ranks = static_cast<int>(shares.size());
        for (int replication : {ranks, 2}) {
            const Holdings holdings = Holdings::replicated(model.layout, ranks, replication);
            const Assignment a = assign_work(plan, holdings, ranks, &c, true, &shares);
            CAPTURE(ranks, replication);
            CHECK(std::accumulate(a.cost.begin(), a.cost.end(), 0.0) ==
                  Approx(c.total).epsilon(1e-9));
            for (size_t t = 0; t < plan.orders.size(); ++t) {
                for (size_t p = 0; p < plan.orders[t].size(); ++p)
                    CHECK(holdings.holds(a.rank[t][p], plan.orders[t][p]));
            }
            // Every block on every rank: the cut is free, so the costs follow the shares.
            if (replication == ranks) {
                for (int r = 0; r < ranks; ++r)
                    CHECK(std::abs(a.cost[size_t(r)] - shares[size_t(r)] * c.total) <=
                          2 * largest + 1e-9 * c.total);
            }
        }
    }
}

namespace {

// The items of a frame as the cut with every block on every rank lays them out: tile by tile,
// a tile's positions in order; the block of each.
std::vector<std::int32_t> blocks_in_tile_order(const FramePlan& plan) {
    std::vector<std::int32_t> blocks;
    for (const auto& order : plan.orders) blocks.insert(blocks.end(), order.begin(), order.end());
    return blocks;
}

// The bytes of the distinct blocks of items [s, e).
std::int64_t run_bytes(const std::vector<std::int32_t>& blocks,
                       const std::vector<std::int64_t>& bytes, size_t s, size_t e) {
    std::vector<bool> seen(bytes.size(), false);
    std::int64_t sum = 0;
    for (size_t k = s; k < e; ++k) {
        if (!seen[size_t(blocks[k])]) sum += bytes[size_t(blocks[k])];
        seen[size_t(blocks[k])] = true;
    }
    return sum;
}

// Whether some cut of the items into `ranks` runs (any lengths, empty ones too) fits every run
// within `bound`: every cut tried (memo[k][s]: whether k runs can cover the items from s).
bool some_cut_fits(const std::vector<std::int32_t>& blocks, const std::vector<std::int64_t>& bytes,
                   std::int64_t bound, int ranks) {
    const size_t n = blocks.size();
    std::vector<std::vector<char>> memo(size_t(ranks) + 1, std::vector<char>(n + 1, 0));
    memo[0][n] = 1;
    for (int k = 1; k <= ranks; ++k) {
        for (size_t from = 0; from <= n; ++from) {
            std::vector<bool> seen(bytes.size(), false);
            std::int64_t sum = 0;
            for (size_t e = from;; ++e) {  // run [from, e), then k - 1 runs from e
                if (memo[size_t(k) - 1][e]) {
                    memo[size_t(k)][from] = 1;
                    break;
                }
                if (e == n) break;
                if (!seen[size_t(blocks[e])]) sum += bytes[size_t(blocks[e])];
                seen[size_t(blocks[e])] = true;
                if (sum > bound) break;
            }
        }
    }
    return memo[size_t(ranks)][0] != 0;
}

}  // namespace

TEST_CASE("under a resident bound every rank's blocks fit when some cut allows it, else as before",
          "[composite][work_assignment]") {
    render::ProceduralVolume volume({{48, 40, 56}, {1, 1, 1}, render::ScalarType::UInt8});
    const Model model(volume, {16, 16, 16});
    CostModel costs(model.layout, model.summaries, model.group);
    std::vector<std::int64_t> bytes;
    for (const render::BlockExtent& e : model.layout.extents())
        bytes.push_back(render::block_memory_bytes(e, volume.desc().type));
    const std::int64_t block = *std::max_element(bytes.begin(), bytes.end());
    // The cases met, each of which must occur: the balanced cut fits; it does not, but another
    // does (with 2 ranks, one of several); none does.
    int moved = 0, choices = 0, kept = 0, infeasible = 0;
    for (const std::vector<double>& shares :
         {std::vector<double>{0.5, 0.5}, std::vector<double>{0.3, 0.7},
          std::vector<double>{0.7, 0.3}, std::vector<double>{0.2, 0.5, 0.3},
          std::vector<double>{0.25, 0.25, 0.25, 0.25}}) {
        const int ranks = static_cast<int>(shares.size());
        for (double angle : {0.3, 1.1, 2.0, 2.7, 3.5, 4.4, 5.0, 5.6}) {
            const FrameSettings s = orbit_frame(volume.desc(), angle, 80, 60, 16, jet_tf());
            const auto [plan, c] = estimate_frame(model, costs, s);
            const std::vector<std::int32_t> blocks = blocks_in_tile_order(plan);
            const Holdings free_cut = Holdings::any_rank(model.layout, ranks);
            const Assignment balanced = assign_work(plan, free_cut, ranks, &c, true, &shares);
            for (int in_blocks = 1; in_blocks <= 24; ++in_blocks) {
                const std::int64_t bound = in_blocks * block;
                Holdings bounded = Holdings::any_rank(model.layout, ranks);
                bounded.bound_residency(bound, bytes);
                const Assignment a = assign_work(plan, bounded, ranks, &c, true, &shares);
                CAPTURE(shares, angle, in_blocks);
                // Each rank renders one run of the items, the runs in rank order.
                std::vector<size_t> begin(size_t(ranks) + 1, blocks.size());
                std::vector<std::int32_t> who;
                for (const auto& tile : a.rank) who.insert(who.end(), tile.begin(), tile.end());
                REQUIRE(std::is_sorted(who.begin(), who.end()));
                for (int r = ranks - 1; r >= 0; --r) {
                    const auto first = std::lower_bound(who.begin(), who.end(), r);
                    begin[size_t(r)] =
                        std::min(begin[size_t(r) + 1], static_cast<size_t>(first - who.begin()));
                }
                CHECK(std::accumulate(a.cost.begin(), a.cost.end(), 0.0) ==
                      Approx(c.total).epsilon(1e-9));
                bool balanced_fits = true;
                {
                    size_t k = 0;
                    std::vector<std::int32_t> flat;
                    for (const auto& tile : balanced.rank)
                        flat.insert(flat.end(), tile.begin(), tile.end());
                    for (int r = 0; r < ranks; ++r) {
                        const size_t e = static_cast<size_t>(
                            std::upper_bound(flat.begin(), flat.end(), r) - flat.begin());
                        balanced_fits = balanced_fits && run_bytes(blocks, bytes, k, e) <= bound;
                        k = e;
                    }
                }
                if (balanced_fits) {
                    CHECK(a.rank == balanced.rank);  // nothing to move
                    ++kept;
                } else if (some_cut_fits(blocks, bytes, bound, ranks)) {
                    for (int r = 0; r < ranks; ++r)
                        CHECK(run_bytes(blocks, bytes, begin[size_t(r)], begin[size_t(r) + 1]) <=
                              bound);
                    ++moved;
                    if (ranks == 2) {
                        // The fitting cut nearest the rank's share in cost.
                        const double target = c.total * shares[0];
                        std::vector<double> prefix(1, 0.0);
                        for (size_t t = 0; t < c.cost.size(); ++t)
                            for (double v : c.cost[t]) prefix.push_back(prefix.back() + v);
                        int fitting = 0;
                        for (size_t k = 0; k <= blocks.size(); ++k) {
                            if (run_bytes(blocks, bytes, 0, k) <= bound &&
                                run_bytes(blocks, bytes, k, blocks.size()) <= bound) {
                                CHECK(std::abs(prefix[begin[1]] - target) <=
                                      std::abs(prefix[k] - target) + 1e-9 * c.total);
                                ++fitting;
                            }
                        }
                        if (fitting > 1) ++choices;
                    }
                } else {
                    CHECK(a.rank == balanced.rank);  // no cut fits: the balanced one stays
                    ++infeasible;
                }
            }
        }
    }
    CHECK(moved > 0);
    CHECK(choices > 0);
    CHECK(kept > 0);
    CHECK(infeasible > 0);
}

TEST_CASE("transparent cells cost no samples, faint ones all of theirs, opaque ones stop the rays",
          "[composite][work_assignment]") {
    render::ProceduralVolume volume({{48, 48, 48}, {1, 1, 1}, render::ScalarType::UInt8});
    const Model model(volume, {16, 16, 16});
    CostModel costs(model.layout, model.summaries, model.group);
    FrameSettings s = orbit_frame(volume.desc(), 0.5, 64, 48, 16, jet_tf());
    s.skip_empty_blocks = false;  // every block in the plan, even the transparent ones
    auto total = [&](const render::TransferFunction& tf) {
        s.transfer_function = tf;
        return estimate_frame(model, costs, s).costs.total;
    };
    render::TransferFunction clear;
    clear.color = {{0, 1, 1, 1}, {255, 1, 1, 1}};
    clear.opacity = {{0, 0}, {255, 0}};
    render::TransferFunction faint = clear, opaque = clear;
    faint.opacity = {{0, 0.001}, {255, 0.001}};
    opaque.opacity = {{0, 1}, {255, 1}};
    const double none = total(clear), through = total(faint), stopped = total(opaque);
    CAPTURE(none, through, stopped);
    // `none` is the pixels' and ray entries' share: rays through a faint volume add every sample
    // on their way, rays into an opaque one stop in the first cells.
    CHECK(through > 1.3 * none);
    CHECK(stopped - none < (through - none) / 5);
}

TEST_CASE("with every block on every rank the largest estimated share is at most 1.15x the mean",
          "[composite][work_assignment]") {
    struct Scene {
        const char* name;
        std::unique_ptr<render::VolumeSource> source;
        render::Index3 block_size;
        render::TransferFunction tf;
    };
    std::vector<Scene> scenes;
    scenes.push_back({"jet 128^3",
                      std::make_unique<render::ProceduralVolume>(render::VolumeDesc{
                          {128, 128, 128}, {1, 1, 1}, render::ScalarType::UInt8}),
                      {32, 32, 32},
                      jet_tf()});
    if (std::filesystem::exists(TESSERA_BRAIN_RAW)) {
        scenes.push_back(
            {"brain",
             std::make_unique<render::RawVolume>(
                 TESSERA_BRAIN_RAW,
                 render::VolumeDesc{{301, 370, 316}, {0.5, 0.5, 0.5}, render::ScalarType::UInt8}),
             {128, 128, 128},
             brain_tf()});
    }
    for (const Scene& scene : scenes) {
        const Model model(*scene.source, scene.block_size);
        CostModel costs(model.layout, model.summaries, model.group);
        for (int ranks : {4, 8, 16, 64}) {
            const Holdings holdings = Holdings::any_rank(model.layout, ranks);
            for (int f = 0; f < 6; ++f) {
                // Tiles of 64: at 16 ranks and more the balancing splits them.
                const FrameSettings s =
                    tiles_for_balance(orbit_frame(scene.source->desc(), 2 * 3.14159265 * f / 6, 480,
                                                  270, 64, scene.tf),
                                      ranks);
                auto [plan, c] = estimate_frame(model, costs, s);
                const Assignment a = assign_frame(plan, holdings, ranks, costs, s);
                CAPTURE(scene.name, ranks, f);
                CHECK(max_over_mean(a.cost) <= 1.15);
            }
        }
    }
}

TEST_CASE("heavy tiles are split: the parts cover the tile and keep its blocks in order",
          "[composite][work_assignment]") {
    render::ProceduralVolume volume({{128, 128, 128}, {1, 1, 1}, render::ScalarType::UInt8});
    const Model model(volume, {32, 32, 32});
    CostModel costs(model.layout, model.summaries, model.group);
    auto sum = [](const std::vector<double>& v) {
        return std::accumulate(v.begin(), v.end(), 0.0);
    };
    for (int ranks : {2, 4, 16}) {
        for (int f = 0; f < 3; ++f) {
            // 64-pixel tiles, some of them (near the jet's core) far above 3 % of a rank's share.
            const FrameSettings s =
                orbit_frame(volume.desc(), 0.3 + 2.1 * f, 320, 240, 64, jet_tf());
            auto [plan, c] = estimate_frame(model, costs, s);
            const FramePlan before = plan;
            const FrameCosts before_costs = c;
            const double limit = kMaxTileShare * c.total / ranks;
            const int split = split_heavy_tiles(plan, c, costs, s, ranks);
            CAPTURE(ranks, f, split, plan.tiles.size());
            CHECK(split > 0);
            REQUIRE(c.cost.size() == plan.tiles.size());
            REQUIRE(plan.orders.size() == plan.tiles.size());
            // Every pixel in exactly one tile.
            std::vector<int> cover(size_t(s.width) * size_t(s.height), 0);
            for (const render::Rect& t : plan.tiles) {
                for (int y = t.y0; y < t.y1; ++y)
                    for (int x = t.x0; x < t.x1; ++x)
                        ++cover[size_t(y) * size_t(s.width) + size_t(x)];
            }
            CHECK(std::all_of(cover.begin(), cover.end(), [](int n) { return n == 1; }));
            double total = 0;
            for (size_t t = 0; t < plan.tiles.size(); ++t) {
                const render::Rect tile = plan.tiles[t];
                CAPTURE(t);
                // Inside one tile of before, with the blocks of its order that meet it, in order.
                const auto parent =
                    std::find_if(before.tiles.begin(), before.tiles.end(),
                                 [&](const render::Rect& p) { return render::contains(p, tile); });
                REQUIRE(parent != before.tiles.end());
                std::vector<std::int32_t> expected;
                for (std::int32_t id : before.orders[size_t(parent - before.tiles.begin())]) {
                    if (!render::intersect(plan.footprints[size_t(id)], tile).empty())
                        expected.push_back(id);
                }
                CHECK(plan.orders[t] == expected);
                CHECK(tile.width() >= std::min(kMinSplitTile, parent->width()));
                CHECK(tile.height() >= std::min(kMinSplitTile, parent->height()));
                // Its costs are its own estimate; one above the limit cannot be split further.
                CHECK(c.cost[t] == costs.estimate_tile(plan, int(t), s, stop_alpha(s)));
                if (sum(c.cost[t]) > limit) {
                    CHECK(tile.width() < 2 * kMinSplitTile);
                    CHECK(tile.height() < 2 * kMinSplitTile);
                }
                total += sum(c.cost[t]);
            }
            CHECK(c.total == total);
            // A tile at or below the limit is kept as it was; one above it is not.
            auto kept = [&](const FramePlan& p, size_t b) {
                return std::find(p.tiles.begin(), p.tiles.end(), before.tiles[b]) != p.tiles.end();
            };
            auto splits = [&](size_t b) {
                const render::Rect r = before.tiles[b];
                return sum(before_costs.cost[b]) > limit &&
                       (r.width() >= 2 * kMinSplitTile || r.height() >= 2 * kMinSplitTile);
            };
            for (size_t b = 0; b < before.tiles.size(); ++b) {
                CAPTURE(b);
                CHECK(kept(plan, b) == !splits(b));
            }
            // Only the marked tiles split: here every other one.
            std::vector<bool> only(before.tiles.size(), false);
            for (size_t b = 0; b < only.size(); b += 2) only[b] = true;
            auto [marked, cm] = estimate_frame(model, costs, s);
            const int split_marked = split_heavy_tiles(marked, cm, costs, s, ranks, &only);
            CHECK(split_marked > 0);
            CHECK(split_marked < split);
            for (size_t b = 0; b < before.tiles.size(); ++b) {
                CAPTURE(b);
                CHECK(kept(marked, b) == (!only[b] || !splits(b)));
            }
            // The renderers' path: cut, split the tails, cut again.
            const Holdings holdings = Holdings::any_rank(model.layout, ranks);
            auto [framed, cf] = estimate_frame(model, costs, s);
            const Assignment a = assign_frame(framed, holdings, ranks, costs, s);
            auto [manual, cmn] = estimate_frame(model, costs, s);
            const Assignment first = assign_work(manual, holdings, ranks, &cmn, true);
            const std::vector<bool> tail = schedule_tails(manual, first, kSplitTail);
            const int split_tail = split_heavy_tiles(manual, cmn, costs, s, ranks, &tail);
            const Assignment second = assign_work(manual, holdings, ranks, &cmn, true);
            CHECK(a.tiles_split == split_tail);
            CHECK(split_tail <= split);
            CHECK(framed.tiles == manual.tiles);
            CHECK(framed.orders == manual.orders);
            CHECK(a.rank == second.rank);
            CHECK(a.cost == second.cost);
            // The same tiles on every call (every rank's), and none with one rank.
            auto [again, c2] = estimate_frame(model, costs, s);
            CHECK(split_heavy_tiles(again, c2, costs, s, ranks) == split);
            CHECK(again.tiles == plan.tiles);
            CHECK(again.orders == plan.orders);
            auto [one, c1] = estimate_frame(model, costs, s);
            CHECK(split_heavy_tiles(one, c1, costs, s, 1) == 0);
            CHECK(one.tiles == before.tiles);
        }
    }
}

TEST_CASE("a rank's tail is its last whole tiles in the schedule up to a share of its cost",
          "[composite][work_assignment]") {
    render::ProceduralVolume volume({{128, 128, 128}, {1, 1, 1}, render::ScalarType::UInt8});
    const Model model(volume, {32, 32, 32});
    CostModel costs(model.layout, model.summaries, model.group);
    for (int ranks : {2, 3, 8}) {
        const Holdings holdings = Holdings::any_rank(model.layout, ranks);
        for (double share : {0.0, 0.3, 1.0}) {
            const FrameSettings s = orbit_frame(volume.desc(), 1.2, 320, 240, 16, jet_tf());
            const auto [plan, c] = estimate_frame(model, costs, s);
            const Assignment a = assign_work(plan, holdings, ranks, &c, true);
            const std::vector<bool> tail = schedule_tails(plan, a, share);
            const std::vector<std::int64_t> schedule = tile_schedule(plan, a);
            REQUIRE(tail.size() == plan.tiles.size());
            for (int r = 0; r < ranks; ++r) {
                // r's whole tiles, the last in the schedule first.
                std::vector<int> whole;
                for (size_t t = 0; t < plan.tiles.size(); ++t) {
                    const auto& who = a.rank[t];
                    if (!who.empty() &&
                        std::all_of(who.begin(), who.end(), [&](std::int32_t w) { return w == r; }))
                        whole.push_back(int(t));
                }
                std::sort(whole.begin(), whole.end(),
                          [&](int x, int y) { return schedule[size_t(x)] > schedule[size_t(y)]; });
                double before = 0;  // the cost of the tiles after this one
                CAPTURE(ranks, share, r);
                for (int t : whole) {
                    CHECK(tail[size_t(t)] == (before < share * a.cost[size_t(r)]));
                    before += a.tile_cost[size_t(t)];
                }
            }
            // Tiles a cut falls in, and tiles with no block, are nobody's tail.
            for (size_t t = 0; t < plan.tiles.size(); ++t) {
                const auto& who = a.rank[t];
                if (who.empty() ||
                    std::adjacent_find(who.begin(), who.end(), std::not_equal_to<>()) != who.end())
                    CHECK_FALSE(tail[t]);
            }
        }
    }
}

TEST_CASE("frames with heavy tiles split equal the single-rank frames",
          "[composite][work_assignment]") {
    render::ProceduralVolume volume({{64, 56, 72}, {1, 1, 1}, render::ScalarType::UInt8});
    const render::Index3 bs{16, 16, 16};
    // 512 x 384 in tiles of 32: the 192 tiles that 2 ranks need, so only the heavy ones split.
    std::vector<FrameSettings> frames;
    for (double angle : {0.4, 3.9})
        frames.push_back(orbit_frame(volume.desc(), angle, 512, 384, 32, jet_tf()));
    const test::ClusterRun reference = test::run_cluster(volume, {1, 1, bs}, frames);
    for (bool split : {true, false}) {
        std::vector<FrameSettings> f = frames;
        for (FrameSettings& s : f) s.split_heavy_tiles = split;
        test::ClusterConfig c{2, 1, bs};
        c.replication = 2;
        const test::ClusterRun run = test::run_cluster(volume, c, f);
        for (size_t i = 0; i < frames.size(); ++i) {
            CAPTURE(split, i);
            CHECK(run.frames[i] == reference.frames[i]);
            for (const FrameStats& st : run.frame_stats[i]) {
                CHECK((st.tiles_split > 0) == split);
                CHECK(st.tiles_split == run.frame_stats[i][0].tiles_split);
            }
        }
    }
}

TEST_CASE("frames do not depend on who renders: replication, balancing and rank counts",
          "[composite][work_assignment]") {
    render::ProceduralVolume volume({{64, 56, 72}, {1, 1, 1}, render::ScalarType::UInt8});
    const render::Index3 bs{16, 16, 16};
    std::vector<FrameSettings> frames;
    for (double angle : {0.4, 2.1, 3.9})
        frames.push_back(orbit_frame(volume.desc(), angle, 96, 72, 16, jet_tf()));
    const test::ClusterRun reference = test::run_cluster(volume, {1, 1, bs}, frames);
    for (int ranks : {2, 3, 4}) {
        for (int replication : {1, 2, ranks}) {
            if (replication > ranks) continue;
            for (bool balance : {true, false}) {
                std::vector<FrameSettings> f = frames;
                for (FrameSettings& s : f) s.balance = balance;
                test::ClusterConfig c{ranks, 2, bs};
                c.replication = replication;
                const test::ClusterRun run = test::run_cluster(volume, c, f);
                CAPTURE(ranks, replication, balance);
                for (size_t i = 0; i < frames.size(); ++i)
                    CHECK(run.frames[i] == reference.frames[i]);
            }
        }
    }
}

TEST_CASE("with every block on every rank the ranks take near-equal numbers of samples",
          "[composite][work_assignment]") {
    render::ProceduralVolume volume({{96, 96, 96}, {1, 1, 1}, render::ScalarType::UInt8});
    const render::Index3 bs{32, 32, 32};
    std::vector<FrameSettings> frames;
    for (int f = 0; f < 4; ++f) {
        frames.push_back(orbit_frame(volume.desc(), 1.5 * f, 256, 192, 16, jet_tf()));
        frames.back().tile_stealing = false;  // which tiles are stolen depends on timing
    }
    for (int ranks : {2, 4}) {
        test::ClusterConfig c{ranks, 1, bs};
        c.replication = ranks;
        const test::ClusterRun balanced = test::run_cluster(volume, c, frames);
        for (size_t f = 0; f < frames.size(); ++f) {
            std::vector<double> samples, estimated;
            for (const FrameStats& st : balanced.frame_stats[f]) {
                samples.push_back(double(st.samples));
                estimated.push_back(st.estimated_cost);
            }
            CAPTURE(ranks, f, samples, estimated);
            // Samples are a pure function of the assignment: no timing in this check.
            CHECK(max_over_mean(samples) <= 1.3);
            CHECK(max_over_mean(estimated) <= 1.15);
        }
    }
}

}  // namespace tessera::composite

namespace tessera::composite {

TEST_CASE(
    "non-finite voxels give finite estimates: NaN cells cost nothing, infinite ranges no crash",
    "[composite][work_assignment]") {
    const render::VolumeDesc desc{{33, 33, 33}, {1, 1, 1}, render::ScalarType::Float32};
    const render::BlockLayout layout(desc, {16, 16, 16});
    const int group = summary_group(layout);
    const float nan = std::numeric_limits<float>::quiet_NaN();
    const float inf = std::numeric_limits<float>::infinity();
    std::vector<BlockSummary> summaries;
    for (const render::BlockExtent& e : layout.extents()) {
        render::BlockData b = render::allocate_block(e, desc.type);
        auto* v = reinterpret_cast<float*>(b.storage->data());
        const render::Index3 d = e.voxel_dims();
        for (std::int64_t i = 0; i < d[0] * d[1] * d[2]; ++i) {
            // Block 0 all NaN; block 1 with +inf and -inf voxels among finite ones; the rest a
            // ramp with a range past the float range in block 2.
            if (e.id == 0) {
                v[i] = nan;
            } else if (e.id == 1) {
                v[i] = i % 7 == 0 ? inf : (i % 11 == 0 ? -inf : 0.5f);
            } else if (e.id == 2) {
                v[i] = i % 2 ? 3e38f : -3e38f;
            } else {
                v[i] = float(i % 100) / 100.0f;
            }
        }
        render::compute_value_ranges(b);
        summaries.push_back(summarize(b, group));
    }
    CostModel costs(layout, summaries, group);
    render::TransferFunction tf;
    tf.color = {{0, 1, 1, 1}, {1, 1, 1, 1}};
    tf.opacity = {{0, 0.2}, {1, 0.8}};
    FrameSettings s = orbit_frame(desc, 0.7, 64, 48, 16, tf);
    s.skip_empty_blocks = false;
    render::TransferLut lut(tf, s.step_world);
    costs.set_table(lut);
    const FramePlan plan(layout, ranges_of(summaries), lut, s);
    const FrameCosts c = costs.estimate(plan, s, stop_alpha(s));
    CHECK(std::isfinite(c.total));
    CHECK(c.total > 0);
    for (const auto& tile : c.cost)
        for (double v : tile) CHECK(std::isfinite(v));
    const Assignment a = assign_work(plan, Holdings::any_rank(layout, 3), 3, &c, true);
    for (double v : a.cost) CHECK(std::isfinite(v));
}

}  // namespace tessera::composite
