#include "composite/cost_estimate.h"

#include "runtime/check.h"

#include <algorithm>
#include <cmath>

namespace tessera::composite {
namespace {

// Pixels per estimation ray along each axis (at least one ray per tile).
constexpr int kRaySpacing = 20;
// Costs in samples: a live ray entering a block, each pixel of a (tile, block) rectangle (ray
// set-up, the copy of the rays between blocks), and each pixel of a finished tile's rectangle
// for the rank that delivers it (its crop and transfer). Chosen so that the ranks' costs as
// their render tasks take them (task times regressed on samples, live rays and rectangle
// pixels) come out nearest equal over np 2 orbits of brain, brain_opaque and default.toml
// (docs/compositing.md, "The estimate").
constexpr double kEntryCost = 4;
constexpr double kPixelCost = 3;
constexpr double kDeliverCost = 2;

// ln(x) for x in (0, 1] with plain arithmetic (deterministic, unlike std::log): x = m 2^e with
// m in [0.5, 1), ln m = 2 atanh((m - 1) / (m + 1)) by its series (|z| <= 1/3: 12 terms give
// 1e-12).
double det_log(double x) {
    int e = 0;
    const double m = std::frexp(x, &e);
    const double z = (m - 1) / (m + 1), z2 = z * z;
    double term = z, sum = 0;
    for (int k = 1; k <= 23; k += 2) {
        sum += term / k;
        term *= z2;
    }
    return 2 * sum + e * 0.69314718055994530942;
}

// Ray parameter interval [t0, t1) inside `box`; empty when t1 <= t0.
void slab(const render::Box3& box, render::Vec3 eye, render::Vec3 dir, double& t0, double& t1) {
    t0 = 0;
    t1 = 1e300;
    for (int a = 0; a < 3; ++a) {
        if (dir[a] == 0) {
            if (eye[a] < box.lo[a] || eye[a] >= box.hi[a]) t1 = -1;
            continue;
        }
        const double inv = 1.0 / dir[a];
        double n = (box.lo[a] - eye[a]) * inv, f = (box.hi[a] - eye[a]) * inv;
        if (n > f) std::swap(n, f);
        t0 = std::max(t0, n);
        t1 = std::min(t1, f);
    }
}

}  // namespace

CostModel::CostModel(const render::BlockLayout& layout, std::vector<BlockSummary> summaries,
                     int group)
    : layout_(layout), summaries_(std::move(summaries)), group_(group) {
    TESSERA_CHECK_EQ(static_cast<std::int32_t>(summaries_.size()), layout_.num_blocks(),
                     "summaries against blocks");
    for (std::int32_t id = 0; id < layout_.num_blocks(); ++id) {
        grids_.push_back(coarse_grid_of(layout_.extent(id), group_));
        const render::Index3& g = grids_.back();
        TESSERA_CHECK_EQ(static_cast<std::int64_t>(summaries_[size_t(id)].coarse.size()),
                         g[0] * g[1] * g[2], "coarse ranges of block {}", id);
    }
    cells_.resize(summaries_.size());
}

void CostModel::set_table(const render::TransferLut& lut) {
    constexpr int n = render::TransferLut::kLutSize;
    // Prefix sums of ln(1 - alpha) per sample over the table's entries.
    std::vector<double> prefix(n + 1, 0.0);
    for (int i = 0; i < n; ++i) {
        const double alpha = std::min(double(lut.entry(i)[3]), 1.0 - 1e-9);
        prefix[size_t(i) + 1] = prefix[size_t(i)] + det_log(1.0 - alpha);
    }
    auto mean_log = [&](float lo, float hi) {
        const int i0 = lut.index(lo), i1 = lut.index(hi);
        return (prefix[size_t(i1) + 1] - prefix[size_t(i0)]) / double(i1 - i0 + 1);
    };
    for (size_t id = 0; id < summaries_.size(); ++id) {
        const BlockSummary& s = summaries_[id];
        std::vector<Cell>& cells = cells_[id];
        cells.resize(s.coarse.size());
        for (size_t c = 0; c < s.coarse.size(); ++c) {
            const render::ValueRange& r = s.coarse[c];
            Cell& cell = cells[c];
            cell.transparent = lut.is_transparent(r.min, r.max);
            cell.log_transmittance = 0;
            if (cell.transparent) continue;
            // The cell's samples drawn from its histogram: the expected ln(1 - alpha) per sample.
            // A range past the float range (infinite voxels) has no bins: its mean over all.
            const float width = (r.max - r.min) / kHistogramBins;
            if (!std::isfinite(width)) {
                cell.log_transmittance = mean_log(r.min, r.max);
                continue;
            }
            double sum = 0, weights = 0;
            for (int b = 0; b < kHistogramBins; ++b) {
                const double f = s.histogram[c * kHistogramBins + size_t(b)];
                if (f == 0) continue;
                sum += f * mean_log(r.min + width * float(b), r.min + width * float(b + 1));
                weights += f;
            }
            cell.log_transmittance = weights > 0 ? sum / weights : mean_log(r.min, r.max);
        }
    }
    has_table_ = true;
}

FrameCosts CostModel::estimate(const FramePlan& plan, const FrameSettings& settings,
                               float stop_alpha) const {
    FrameCosts out;
    out.cost.resize(plan.tiles.size());
    for (size_t t = 0; t < plan.tiles.size(); ++t) {
        out.cost[t] = estimate_tile(plan, static_cast<int>(t), settings, stop_alpha);
        for (double c : out.cost[t]) out.total += c;
    }
    return out;
}

std::vector<double> CostModel::estimate_tile(const FramePlan& plan, int tile_index,
                                             const FrameSettings& settings,
                                             float stop_alpha) const {
    TESSERA_CHECK(has_table_, "CostModel::estimate before set_table");
    const render::Vec3 spacing = layout_.volume().spacing;
    render::Vec3 cell_world;
    for (int a = 0; a < 3; ++a)
        cell_world[a] = double(group_ * render::kMacroCellSize) * spacing[a];
    const double dt = 0.5 * std::min({cell_world.x, cell_world.y, cell_world.z});
    // A ray stops once its ln(transmittance) is at or below ln(1 - stop).
    const double stop_log = stop_alpha >= 1 ? -1e300 : det_log(1.0 - double(stop_alpha));
    const render::Vec3 eye = plan.view.eye();

    TESSERA_CHECK(tile_index >= 0 && size_t(tile_index) < plan.tiles.size(), "tile {} of {}",
                  tile_index, plan.tiles.size());
    const auto t = static_cast<size_t>(tile_index);
    const std::vector<std::int32_t>& order = plan.orders[t];
    std::vector<double> cost(order.size(), 0.0);
    if (order.empty()) return cost;
    const render::Rect tile = plan.tiles[t];
    std::vector<render::Rect> rects(order.size());
    for (size_t p = 0; p < order.size(); ++p) {
        rects[p] = plan.rect(tile_index, order[p]);
        cost[p] = kPixelCost * double(rects[p].width()) * double(rects[p].height());
    }
    render::Rect chain;
    for (const render::Rect& r : rects) chain = chain.width() > 0 ? render::unite(chain, r) : r;
    cost.back() += kDeliverCost * double(chain.width()) * double(chain.height());
    const int kx = std::max(1, (tile.width() + kRaySpacing / 2) / kRaySpacing);
    const int ky = std::max(1, (tile.height() + kRaySpacing / 2) / kRaySpacing);
    const double weight = double(tile.width()) * double(tile.height()) / double(kx * ky);
    for (int j = 0; j < ky; ++j) {
        const int py = tile.y0 + (2 * j + 1) * tile.height() / (2 * ky);
        for (int i = 0; i < kx; ++i) {
            const int px = tile.x0 + (2 * i + 1) * tile.width() / (2 * kx);
            const render::Vec3 dir = plan.view.ray_direction(px, py);
            double log_t = 0;
            for (size_t p = 0; p < order.size() && log_t > stop_log; ++p) {
                const render::Rect& r = rects[p];
                if (px < r.x0 || px >= r.x1 || py < r.y0 || py >= r.y1) continue;
                const std::int32_t id = order[p];
                const render::Box3& box = layout_.extent(id).world;
                double t0, t1;
                slab(box, eye, dir, t0, t1);
                if (t1 <= t0) continue;
                const render::Index3& g = grids_[size_t(id)];
                const std::vector<Cell>& cells = cells_[size_t(id)];
                double samples = 0;
                // An integer step count: s += dt could stop advancing for a dt below
                // the ulp of s (a distant camera, tiny spacing).
                const double span = std::min(t1 - t0, 1e9 * dt);
                const auto steps = static_cast<std::int64_t>(std::ceil(span / dt));
                for (std::int64_t n_step = 0; n_step < steps && log_t > stop_log; ++n_step) {
                    const double s = t0 + double(n_step) * dt;
                    const double len = std::min(dt, t1 - s);
                    const render::Vec3 at = eye + dir * (s + 0.5 * len);
                    render::Index3 c;
                    for (int a = 0; a < 3; ++a) {
                        const double v = (at[a] - box.lo[a]) / cell_world[a];
                        c[a] =
                            v >= 0
                                ? static_cast<std::int64_t>(std::min(v, double(g[size_t(a)] - 1)))
                                : 0;
                    }
                    const Cell& cell =
                        cells[static_cast<size_t>(c[0] + g[0] * (c[1] + g[1] * c[2]))];
                    if (cell.transparent) continue;
                    const double n = len / settings.step_world;
                    samples += n;
                    log_t += n * cell.log_transmittance;
                }
                cost[p] += weight * (kEntryCost + samples);
            }
        }
    }
    return cost;
}

}  // namespace tessera::composite
