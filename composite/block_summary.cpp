#include "composite/block_summary.h"

#include "runtime/check.h"

#include <algorithm>
#include <cmath>
#include <type_traits>

namespace tessera::composite {
namespace {

constexpr std::int64_t kMaxCoarseCells = std::int64_t(1) << 18;

// The histogram bin of `v` within `r` (a value in the range): in double, and bin 0 unless the
// width is finite and positive (an infinite voxel or a range past the float range gives inf / inf).
int bin_of(float v, const render::ValueRange& r) {
    const double width = double(r.max) - double(r.min);
    const double at = (double(v) - double(r.min)) / width * kHistogramBins;
    return width > 0 && std::isfinite(width) && std::isfinite(at)
               ? static_cast<int>(std::min(at, double(kHistogramBins - 1)))
               : 0;
}

template <typename T>
void fill_histograms(const render::BlockData& block, int group, const render::Index3& c,
                     BlockSummary& s) {
    const render::BlockExtent& e = block.extent;
    const render::Index3 d = e.voxel_dims();
    const T* voxels = reinterpret_cast<const T*>(block.data);
    const std::int64_t edge = std::int64_t(group) * render::kMacroCellSize;
    const std::int64_t nx = e.cell_hi[0] - e.cell_lo[0];
    // Integer voxels: per coarse cell whose range is whole numbers with at most as many values
    // as the cell has voxels, the bin of every value in it (bin_of once per value, not per voxel);
    // -1 for the others, which take bin_of per voxel.
    std::vector<std::int64_t> table_at(s.coarse.size(), -1);
    std::vector<std::uint8_t> table;
    if constexpr (std::is_integral_v<T>) {
        for (size_t cell = 0; cell < s.coarse.size(); ++cell) {
            const render::ValueRange& r = s.coarse[cell];
            const bool whole = r.min == std::floor(r.min) && r.max == std::floor(r.max);
            if (!whole || !(r.min <= r.max) ||
                double(r.max) - double(r.min) + 1 > double(edge * edge * edge))
                continue;
            table_at[cell] = static_cast<std::int64_t>(table.size());
            for (auto v = static_cast<std::int64_t>(r.min); v <= static_cast<std::int64_t>(r.max);
                 ++v)
                table.push_back(static_cast<std::uint8_t>(bin_of(static_cast<float>(v), r)));
        }
    }
    std::vector<std::uint64_t> counts(s.histogram.size(), 0);
    for (std::int64_t k = e.cell_lo[2]; k < e.cell_hi[2]; ++k) {
        const std::int64_t ck = (k - e.cell_lo[2]) / edge;
        for (std::int64_t j = e.cell_lo[1]; j < e.cell_hi[1]; ++j) {
            const std::int64_t cj = (j - e.cell_lo[1]) / edge;
            const T* row = voxels + (e.cell_lo[0] - e.voxel_lo[0]) +
                           d[0] * ((j - e.voxel_lo[1]) + d[1] * (k - e.voxel_lo[2]));
            // One coarse cell's stretch of the row at a time.
            for (std::int64_t i0 = 0, ci = 0; i0 < nx; i0 += edge, ++ci) {
                const std::int64_t i1 = std::min(i0 + edge, nx);
                const auto cell = static_cast<size_t>(ci + c[0] * (cj + c[1] * ck));
                const render::ValueRange r = s.coarse[cell];
                std::uint64_t* bins = counts.data() + cell * kHistogramBins;
                if (table_at[cell] >= 0) {
                    const std::uint8_t* t = table.data() + table_at[cell];
                    const auto lo = static_cast<std::int64_t>(r.min);
                    const auto hi = static_cast<std::int64_t>(r.max);
                    for (std::int64_t i = i0; i < i1; ++i) {
                        const auto v = static_cast<std::int64_t>(row[i]);
                        if (v >= lo && v <= hi) ++bins[t[v - lo]];
                    }
                    continue;
                }
                for (std::int64_t i = i0; i < i1; ++i) {
                    const auto v = static_cast<float>(row[i]);
                    if (!(v >= r.min && v <= r.max)) continue;  // NaN
                    ++bins[bin_of(v, r)];
                }
            }
        }
    }
    for (size_t cell = 0; cell < s.coarse.size(); ++cell) {
        std::uint64_t total = 0;
        for (int b = 0; b < kHistogramBins; ++b) total += counts[cell * kHistogramBins + size_t(b)];
        if (total == 0) continue;  // keep the uniform guess
        for (int b = 0; b < kHistogramBins; ++b) {
            s.histogram[cell * kHistogramBins + size_t(b)] = static_cast<std::uint8_t>(
                (counts[cell * kHistogramBins + size_t(b)] * 255 + total / 2) / total);
        }
    }
}

}  // namespace

int summary_group(const render::BlockLayout& layout) {
    std::int64_t macro = 0;
    for (std::int32_t id = 0; id < layout.num_blocks(); ++id) {
        const render::Index3 g = render::macro_grid_of(layout.extent(id));
        macro += g[0] * g[1] * g[2];
    }
    int group = 1;
    while (macro > kMaxCoarseCells * group * group * group) group *= 2;
    return group;
}

render::Index3 coarse_grid_of(const render::BlockExtent& extent, int group) {
    const render::Index3 m = render::macro_grid_of(extent);
    return {(m[0] + group - 1) / group, (m[1] + group - 1) / group, (m[2] + group - 1) / group};
}

BlockSummary summarize(const render::BlockData& block, int group) {
    const render::Index3 m = block.macro_grid;
    TESSERA_CHECK_EQ(static_cast<std::int64_t>(block.macro_ranges.size()), m[0] * m[1] * m[2],
                     "macro ranges of block {}", block.extent.id);
    const render::Index3 c = coarse_grid_of(block.extent, group);
    BlockSummary s;
    s.range = block.range;
    s.coarse.assign(static_cast<size_t>(c[0] * c[1] * c[2]), render::ValueRange{1e30f, -1e30f});
    for (std::int64_t k = 0; k < m[2]; ++k) {
        for (std::int64_t j = 0; j < m[1]; ++j) {
            for (std::int64_t i = 0; i < m[0]; ++i) {
                const render::ValueRange& r =
                    block.macro_ranges[static_cast<size_t>(i + m[0] * (j + m[1] * k))];
                render::ValueRange& to = s.coarse[static_cast<size_t>(
                    i / group + c[0] * (j / group + c[1] * (k / group)))];
                to.min = std::min(to.min, r.min);
                to.max = std::max(to.max, r.max);
            }
        }
    }
    s.histogram.assign(s.coarse.size() * kHistogramBins, std::uint8_t(255 / kHistogramBins));
    if (block.data) {
        switch (block.type) {
            case render::ScalarType::UInt8:
                fill_histograms<std::uint8_t>(block, group, c, s);
                break;
            case render::ScalarType::UInt16:
                fill_histograms<std::uint16_t>(block, group, c, s);
                break;
            case render::ScalarType::Float32:
                fill_histograms<float>(block, group, c, s);
                break;
        }
    }
    return s;
}

std::optional<BlockSummary> stored_summary(const render::VolumeSource& source,
                                           const render::BlockExtent& extent, int group) {
    auto range = source.stored_range(extent);
    auto macro = range ? source.stored_macro_ranges(extent) : std::nullopt;
    if (!range || !macro) return std::nullopt;
    render::BlockData shape;  // the ranges only, as a loaded block would carry them
    shape.extent = extent;
    shape.range = *range;
    shape.macro_grid = render::macro_grid_of(extent);
    shape.macro_ranges = std::move(*macro);
    return summarize(shape, group);
}

}  // namespace tessera::composite
