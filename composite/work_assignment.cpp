#include "composite/work_assignment.h"

#include "composite/distribution.h"
#include "runtime/check.h"

#include <algorithm>
#include <functional>

namespace tessera::composite {

Holdings::Holdings(std::vector<std::int32_t> owners) : owners_(std::move(owners)) {}

Holdings Holdings::replicated(const render::BlockLayout& layout, int num_ranks, int replication) {
    TESSERA_CHECK(replication >= 1 && replication <= num_ranks, "replication {} over {} ranks",
                  replication, num_ranks);
    Holdings h;
    h.replication_ = replication;
    h.owners_ = assign_blocks(layout, num_ranks, Distribution::Contiguous);
    if (replication == 1) return h;
    const std::int32_t n = layout.num_blocks();
    h.curve_ = morton_curve(layout);
    h.position_.assign(size_t(n), 0);
    for (std::int32_t i = 0; i < n; ++i) h.position_[size_t(h.curve_[size_t(i)])] = i;
    for (int r = 0; r < num_ranks; ++r) {
        // R owner runs around r's own, shifted inwards at the ends so every rank holds R.
        const int w = std::clamp(r - (replication - 1) / 2, 0, num_ranks - replication);
        h.first_.push_back(run_begin(n, num_ranks, w));
        h.last_.push_back(run_begin(n, num_ranks, w + replication));
    }
    return h;
}

Holdings Holdings::any_rank(const render::BlockLayout& layout, int num_ranks) {
    return replicated(layout, num_ranks, num_ranks);
}

bool Holdings::holds(int rank, std::int32_t block) const {
    if (replication_ == 1) return owners_[size_t(block)] == rank;
    const std::int32_t i = position_[size_t(block)];
    return i >= first_[size_t(rank)] && i < last_[size_t(rank)];
}

std::vector<std::int32_t> Holdings::held_by(int rank) const {
    std::vector<std::int32_t> out;
    for (std::int32_t id = 0; id < static_cast<std::int32_t>(owners_.size()); ++id) {
        if (holds(rank, id)) out.push_back(id);
    }
    return out;
}

Assignment assign_frame(const FramePlan& plan, const Holdings& holdings, int num_ranks,
                        const CostModel& costs, const FrameSettings& settings,
                        const std::vector<double>* shares) {
    if (num_ranks == 1) return assign_work(plan, holdings, num_ranks, nullptr, false);
    const FrameCosts c = costs.estimate(plan, settings, stop_alpha(settings));
    return assign_work(plan, holdings, num_ranks, &c, settings.balance, shares);
}

FrameSettings tiles_for_balance(const FrameSettings& settings, int num_ranks) {
    FrameSettings s = settings;
    if (num_ranks <= 1 || !s.balance) return s;
    auto tiles = [&](int w, int h) {
        return std::int64_t((s.width + w - 1) / w) * ((s.height + h - 1) / h);
    };
    const std::int64_t wanted = std::int64_t(kMinTilesPerRank) * num_ranks;
    for (int k = 2; tiles(s.tile_width, s.tile_height) < wanted; ++k) {
        const int w = (settings.tile_width + k - 1) / k, h = (settings.tile_height + k - 1) / k;
        if (w < 8 || h < 8) break;
        s.tile_width = w;
        s.tile_height = h;
    }
    return s;
}

std::vector<std::int64_t> tile_schedule(const FramePlan& plan, const Assignment& assignment) {
    TESSERA_CHECK_EQ(assignment.rank.size(), plan.orders.size(), "tiles of the assignment");
    std::vector<bool> crosses(plan.orders.size(), false);
    for (size_t t = 0; t < crosses.size(); ++t) {
        const std::vector<std::int32_t>& who = assignment.rank[t];
        crosses[t] = std::adjacent_find(who.begin(), who.end(), std::not_equal_to<>()) != who.end();
    }
    std::vector<int> tiles(plan.tiles.size());
    for (size_t t = 0; t < tiles.size(); ++t) tiles[t] = static_cast<int>(t);
    std::stable_sort(tiles.begin(), tiles.end(), [&](int a, int b) {
        if (crosses[size_t(a)] != crosses[size_t(b)]) return bool(crosses[size_t(a)]);
        return plan.orders[size_t(a)].size() > plan.orders[size_t(b)].size();
    });
    std::vector<std::int64_t> place(tiles.size());
    for (size_t i = 0; i < tiles.size(); ++i)
        place[size_t(tiles[i])] = static_cast<std::int64_t>(i);
    return place;
}

namespace {

// The item index k in [lo, hi] whose prefix cost (items before k) is nearest `target`.
size_t nearest_cut(const std::vector<double>& prefix, double target, size_t lo, size_t hi) {
    auto it = std::lower_bound(prefix.begin(), prefix.end(), target);
    size_t k = static_cast<size_t>(it - prefix.begin());
    if (k >= prefix.size()) k = prefix.size() - 1;
    if (k > 0 && target - prefix[k - 1] < prefix[k] - target) --k;
    return std::clamp(k, lo, hi);
}

}  // namespace

Assignment assign_work(const FramePlan& plan, const Holdings& holdings, int num_ranks,
                       const FrameCosts* costs, bool balance, const std::vector<double>* shares) {
    const int ranks = num_ranks;
    TESSERA_CHECK(!shares || shares->size() == size_t(ranks), "{} shares for {} ranks",
                  shares ? shares->size() : 0, ranks);

    Assignment a;
    a.cost.assign(size_t(ranks), 0.0);
    a.rank.resize(plan.orders.size());
    if (costs) a.tile_cost.assign(plan.orders.size(), 0.0);
    for (size_t t = 0; t < plan.orders.size(); ++t) {
        const auto& order = plan.orders[t];
        a.rank[t].resize(order.size());
        for (size_t p = 0; p < order.size(); ++p) {
            const std::int32_t o = holdings.owners()[size_t(order[p])];
            a.rank[t][p] = o;
            if (costs) {
                a.cost[size_t(o)] += costs->cost[t][p];
                a.tile_cost[t] += costs->cost[t][p];
            }
        }
    }
    if (!costs || !balance || !holdings.can_balance()) return a;
    TESSERA_CHECK_EQ(holdings.ranks(), num_ranks, "ranks of the holdings");

    struct Item {
        std::int32_t tile, position;
        double cost;
    };
    std::vector<Item> items;
    // Block by block: begin[i] is the number of items before curve position i.
    std::vector<std::int64_t> begin;
    const bool image_parallel = holdings.replication() == ranks;
    if (image_parallel) {
        // Every rank holds every block: whole tiles, row by row, so that chains stay on one rank
        // (a cut inside a tile hands its rays on once).
        for (size_t t = 0; t < plan.orders.size(); ++t) {
            for (size_t p = 0; p < plan.orders[t].size(); ++p) {
                items.push_back({static_cast<std::int32_t>(t), static_cast<std::int32_t>(p),
                                 costs->cost[t][p]});
            }
        }
    } else {
        // Block by block along the curve, a block's items by tile: the cuts stay within what
        // the ranks beside them hold.
        const std::vector<std::int32_t>& curve = holdings.curve();
        std::vector<std::int32_t> place(curve.size());
        for (size_t i = 0; i < curve.size(); ++i)
            place[size_t(curve[i])] = static_cast<std::int32_t>(i);
        begin.assign(curve.size() + 1, 0);
        for (const auto& order : plan.orders) {
            for (std::int32_t id : order) ++begin[size_t(place[size_t(id)]) + 1];
        }
        for (size_t i = 0; i < curve.size(); ++i) begin[i + 1] += begin[i];
        items.resize(static_cast<size_t>(begin.back()));
        std::vector<std::int64_t> fill(begin.begin(), begin.end() - 1);
        for (size_t t = 0; t < plan.orders.size(); ++t) {
            const auto& order = plan.orders[t];
            for (size_t p = 0; p < order.size(); ++p) {
                items[size_t(fill[size_t(place[size_t(order[p])])]++)] = {
                    static_cast<std::int32_t>(t), static_cast<std::int32_t>(p), costs->cost[t][p]};
            }
        }
    }
    std::vector<double> prefix(items.size() + 1, 0.0);
    for (size_t k = 0; k < items.size(); ++k) prefix[k + 1] = prefix[k] + items[k].cost;

    // Cut r starts rank r's run: near r/ranks of the total (or the shares of the ranks before
    // r), within what r and r - 1 both hold.
    std::vector<size_t> cut(size_t(ranks) + 1, 0);
    cut[size_t(ranks)] = items.size();
    double before = 0;  // shares of the ranks before r
    for (int r = 1; r < ranks; ++r) {
        before += shares ? (*shares)[size_t(r) - 1] : 1.0 / ranks;
        const auto lo = image_parallel ? 0 : static_cast<size_t>(begin[size_t(holdings.first(r))]);
        const auto hi = image_parallel ? items.size()
                                       : static_cast<size_t>(begin[size_t(holdings.last(r - 1))]);
        const double target = shares ? prefix.back() * before : prefix.back() * r / ranks;
        cut[size_t(r)] = nearest_cut(prefix, target, lo, hi);
        TESSERA_CHECK(cut[size_t(r)] >= cut[size_t(r) - 1], "cut {} before cut {}", r, r - 1);
    }
    std::fill(a.cost.begin(), a.cost.end(), 0.0);
    for (int r = 0; r < ranks; ++r) {
        for (size_t k = cut[size_t(r)]; k < cut[size_t(r) + 1]; ++k) {
            a.rank[size_t(items[k].tile)][size_t(items[k].position)] = r;
        }
        a.cost[size_t(r)] = prefix[cut[size_t(r) + 1]] - prefix[cut[size_t(r)]];
    }
    return a;
}

}  // namespace tessera::composite
