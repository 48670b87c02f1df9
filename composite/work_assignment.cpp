#include "composite/work_assignment.h"

#include "composite/distribution.h"
#include "runtime/check.h"

#include <algorithm>
#include <functional>
#include <numeric>

namespace tessera::composite {

namespace {

// True if a tile's positions (`who`: their ranks) are not all one rank's: a cut falls in it.
bool crosses_ranks(const std::vector<std::int32_t>& who) {
    return std::adjacent_find(who.begin(), who.end(), std::not_equal_to<>()) != who.end();
}

double sum(const std::vector<double>& costs) {
    return std::accumulate(costs.begin(), costs.end(), 0.0);
}

}  // namespace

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

void Holdings::bound_residency(std::int64_t max_bytes, std::vector<std::int64_t> block_bytes) {
    TESSERA_CHECK(max_bytes >= 0, "resident bound {}", max_bytes);
    TESSERA_CHECK(max_bytes == 0 || block_bytes.size() == owners_.size(), "{} block sizes for {}",
                  block_bytes.size(), owners_.size());
    resident_bound_ = max_bytes;
    block_bytes_ = max_bytes > 0 ? std::move(block_bytes) : std::vector<std::int64_t>{};
}

Assignment assign_frame(FramePlan& plan, const Holdings& holdings, int num_ranks,
                        const CostModel& costs, const FrameSettings& settings,
                        const std::vector<double>* shares) {
    if (num_ranks == 1) return assign_work(plan, holdings, num_ranks, nullptr, false);
    FrameCosts c = costs.estimate(plan, settings, stop_alpha(settings));
    Assignment a = assign_work(plan, holdings, num_ranks, &c, settings.balance, shares);
    if (!settings.balance || !settings.split_heavy_tiles || !holdings.can_balance()) return a;
    // Only the tiles a thief and their holder may meet at: the last of each rank's schedule.
    const std::vector<bool> tail = schedule_tails(plan, a, kSplitTail);
    const int split = split_heavy_tiles(plan, c, costs, settings, num_ranks, &tail);
    // The second cut may move a little (the parts' estimates are not the tile's to the last
    // sample); its tails are not looked at again.
    if (split > 0) a = assign_work(plan, holdings, num_ranks, &c, settings.balance, shares);
    a.tiles_split = split;
    return a;
}

std::vector<bool> schedule_tails(const FramePlan& plan, const Assignment& assignment,
                                 double share) {
    std::vector<bool> tail(plan.tiles.size(), false);
    if (assignment.tile_cost.empty()) return tail;
    const std::vector<std::int64_t> schedule = tile_schedule(plan, assignment);
    std::vector<int> tiles(plan.tiles.size());
    for (size_t t = 0; t < tiles.size(); ++t) tiles[size_t(schedule[t])] = static_cast<int>(t);
    std::vector<double> taken(assignment.cost.size(), 0.0);  // per rank, its tiles marked so far
    for (auto it = tiles.rbegin(); it != tiles.rend(); ++it) {
        const auto t = size_t(*it);
        const std::vector<std::int32_t>& who = assignment.rank[t];
        if (who.empty() || crosses_ranks(who)) continue;
        const auto r = size_t(who[0]);
        if (!(taken[r] < share * assignment.cost[r])) continue;
        tail[t] = true;
        taken[r] += assignment.tile_cost[t];
    }
    return tail;
}

int split_heavy_tiles(FramePlan& plan, FrameCosts& costs, const CostModel& model,
                      const FrameSettings& settings, int num_ranks, const std::vector<bool>* only) {
    TESSERA_CHECK_EQ(costs.cost.size(), plan.tiles.size(), "tiles of the estimate");
    TESSERA_CHECK(!only || only->size() == plan.tiles.size(), "{} tiles marked of {}",
                  only ? only->size() : 0, plan.tiles.size());
    if (num_ranks <= 1 || !(costs.total > 0)) return 0;
    const double limit = kMaxTileShare * costs.total / double(num_ranks);
    std::vector<bool> may = only ? *only : std::vector<bool>(plan.tiles.size(), true);
    const float stop = stop_alpha(settings);
    int split = 0;
    for (bool again = true; again;) {
        again = false;
        std::vector<render::Rect> tiles;
        std::vector<std::vector<std::int32_t>> orders;
        std::vector<std::vector<double>> cost;
        std::vector<size_t> fresh;  // the new tiles, to estimate
        std::vector<bool> next_may;
        tiles.reserve(plan.tiles.size());
        for (size_t t = 0; t < plan.tiles.size(); ++t) {
            const render::Rect r = plan.tiles[t];
            const int nx = r.width() >= 2 * kMinSplitTile ? 2 : 1;
            const int ny = r.height() >= 2 * kMinSplitTile ? 2 : 1;
            const size_t after = tiles.size() + (plan.tiles.size() - t) + size_t(nx * ny - 1);
            if (!may[t] || nx * ny == 1 || after > size_t(kMaxSplitTiles) ||
                !(sum(costs.cost[t]) > limit)) {
                next_may.push_back(false);
                tiles.push_back(r);
                orders.push_back(std::move(plan.orders[t]));
                cost.push_back(std::move(costs.cost[t]));
                continue;
            }
            const int xm = r.x0 + r.width() / 2, ym = r.y0 + r.height() / 2;
            for (int j = 0; j < ny; ++j) {
                for (int i = 0; i < nx; ++i) {
                    const render::Rect child{i == 0 ? r.x0 : xm, j == 0 ? r.y0 : ym,
                                             nx == 1 || i == 1 ? r.x1 : xm,
                                             ny == 1 || j == 1 ? r.y1 : ym};
                    // The parent's order, front to back, less the blocks that miss the child.
                    std::vector<std::int32_t> order;
                    for (std::int32_t id : plan.orders[t]) {
                        if (!render::intersect(plan.footprints[size_t(id)], child).empty())
                            order.push_back(id);
                    }
                    fresh.push_back(tiles.size());
                    next_may.push_back(true);
                    tiles.push_back(child);
                    orders.push_back(std::move(order));
                    cost.emplace_back();
                }
            }
            ++split;
            again = true;
        }
        plan.tiles = std::move(tiles);
        plan.orders = std::move(orders);
        may = std::move(next_may);
        for (size_t t : fresh) cost[t] = model.estimate_tile(plan, int(t), settings, stop);
        costs.cost = std::move(cost);
    }
    costs.total = 0;
    for (const std::vector<double>& c : costs.cost) costs.total += sum(c);
    return split;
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
    for (size_t t = 0; t < crosses.size(); ++t) crosses[t] = crosses_ranks(assignment.rank[t]);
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

std::vector<int> stealable_tiles(const FramePlan& plan, const Assignment& assignment,
                                 const Holdings& holdings, int rank, int slots,
                                 const std::vector<std::int64_t>& schedule) {
    std::vector<int> tiles;
    const size_t n = std::min(plan.orders.size(), size_t(std::max(slots, 0)));
    for (size_t t = 0; t < n; ++t) {
        const std::vector<std::int32_t>& order = plan.orders[t];
        const std::vector<std::int32_t>& who = assignment.rank[t];
        if (order.empty() || who[0] == rank) continue;
        if (crosses_ranks(who)) continue;  // a tile a cut falls in stays where it is
        if (std::all_of(order.begin(), order.end(),
                        [&](std::int32_t b) { return holdings.holds(rank, b); }))
            tiles.push_back(static_cast<int>(t));
    }
    std::stable_sort(tiles.begin(), tiles.end(),
                     [&](int a, int b) { return schedule[size_t(a)] > schedule[size_t(b)]; });
    return tiles;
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

// The block bytes that runs of a sequence of items need: each distinct block once.
class RunBytes {
  public:
    RunBytes(const std::vector<std::int32_t>& block_of_item,
             const std::vector<std::int64_t>& block_bytes, std::int64_t bound)
        : block_(block_of_item),
          bytes_(block_bytes),
          bound_(bound),
          stamp_(block_bytes.size(), 0) {}

    // Whether items [s, e) fit within the bound.
    bool fits(size_t s, size_t e) { return extend(s, e, +1) == e; }
    // The largest e >= s such that items [s, e) fit.
    size_t reach(size_t s) { return extend(s, block_.size(), +1); }
    // The smallest s <= e such that items [s, e) fit.
    size_t reach_back(size_t e) { return extend(e, 0, -1); }

  private:
    // From `from` towards `to` (step +1: items from, from + 1, ...; -1: items from - 1, ...),
    // while the blocks fit; returns where it stopped.
    size_t extend(size_t from, size_t to, int step) {
        ++now_;
        std::int64_t sum = 0;
        size_t k = from;
        while (k != to) {
            const auto b = static_cast<size_t>(block_[step > 0 ? k : k - 1]);
            if (stamp_[b] != now_) {
                if (sum + bytes_[b] > bound_) break;
                stamp_[b] = now_;
                sum += bytes_[b];
            }
            k = step > 0 ? k + 1 : k - 1;
        }
        return k;
    }

    const std::vector<std::int32_t>& block_;
    const std::vector<std::int64_t>& bytes_;
    const std::int64_t bound_;
    std::vector<std::uint64_t> stamp_;
    std::uint64_t now_ = 0;
};

// Moves `cut` (cut[r] begins rank r's run of the items whose blocks are `block_of_item`) so that
// every run's blocks fit within `bound`, if any cut allows that; otherwise, or if they fit
// already, leaves it. Each cut in turn goes as near as the fit allows to its rank's share of the
// cost that the runs before it left: a rank that must take less (or more) than its share moves
// the difference onto the ranks after it, evenly by their shares.
void fit_runs(std::vector<size_t>& cut, const std::vector<double>& prefix,
              const std::vector<std::int32_t>& block_of_item,
              const std::vector<std::int64_t>& block_bytes, std::int64_t bound,
              const std::vector<double>& shares) {
    const size_t ranks = cut.size() - 1, n = block_of_item.size();
    RunBytes runs(block_of_item, block_bytes, bound);
    bool all_fit = true;
    for (size_t r = 0; r < ranks && all_fit; ++r) all_fit = runs.fits(cut[r], cut[r + 1]);
    if (all_fit) return;
    // low[r]: the earliest rank r's run may begin so that ranks r.. can cover the rest.
    std::vector<size_t> low(ranks + 1, n);
    for (size_t r = ranks - 1; r >= 1; --r) low[r] = runs.reach_back(low[r + 1]);
    if (runs.reach_back(low[1]) > 0) return;  // no cut fits every run
    double left = 1;  // the shares of rank r - 1 and after
    for (size_t r = 1; r < ranks; ++r) {
        const size_t from = cut[r - 1];
        const size_t lo = std::max(low[r], from), hi = runs.reach(from);
        TESSERA_CHECK(lo <= hi, "runs fit from {} to {}, the rest needs {}", from, hi, low[r]);
        const double target =
            prefix[from] + (prefix.back() - prefix[from]) * std::min(1.0, shares[r - 1] / left);
        left -= shares[r - 1];
        cut[r] = nearest_cut(prefix, target, lo, hi);
    }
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
    if (image_parallel && holdings.resident_bound() > 0) {
        std::vector<std::int32_t> block_of_item(items.size());
        for (size_t k = 0; k < items.size(); ++k) {
            block_of_item[k] = plan.orders[size_t(items[k].tile)][size_t(items[k].position)];
        }
        fit_runs(cut, prefix, block_of_item, holdings.block_bytes(), holdings.resident_bound(),
                 shares ? *shares : std::vector<double>(size_t(ranks), 1.0 / ranks));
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
