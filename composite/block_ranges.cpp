#include "composite/block_ranges.h"

#include "runtime/check.h"

#include <cstring>

namespace tessera::composite {

namespace {

void put(std::vector<std::byte>& out, const void* p, size_t n) {
    const auto* b = static_cast<const std::byte*>(p);
    out.insert(out.end(), b, b + n);
}

}  // namespace

std::vector<BlockSummary> exchange_block_summaries(
    Transport& transport, const std::map<std::int32_t, BlockSummary>& local,
    const render::BlockLayout& layout, int group) {
    // Per block: id (int32), range (2 float32), coarse count (int64), coarse ranges, histograms.
    std::vector<std::byte> mine;
    for (const auto& [id, s] : local) {
        const auto count = static_cast<std::int64_t>(s.coarse.size());
        put(mine, &id, 4);
        put(mine, &s.range, 8);
        put(mine, &count, 8);
        put(mine, s.coarse.data(), s.coarse.size() * sizeof(render::ValueRange));
        TESSERA_CHECK_EQ(s.histogram.size(), s.coarse.size() * kHistogramBins,
                         "histograms of block {}", id);
        put(mine, s.histogram.data(), s.histogram.size());
    }
    const std::int32_t num_blocks = layout.num_blocks();
    std::vector<BlockSummary> out(static_cast<size_t>(num_blocks));
    std::vector<int> seen(static_cast<size_t>(num_blocks), 0);
    for (const std::vector<std::byte>& bytes : transport.all_gather(mine)) {
        size_t off = 0;
        while (off < bytes.size()) {
            TESSERA_CHECK(off + 20 <= bytes.size(), "truncated block summary");
            std::int32_t id;
            std::int64_t count;
            std::memcpy(&id, bytes.data() + off, 4);
            TESSERA_CHECK(id >= 0 && id < num_blocks, "bad block id {}", id);
            BlockSummary& s = out[static_cast<size_t>(id)];
            std::memcpy(&s.range, bytes.data() + off + 4, 8);
            std::memcpy(&count, bytes.data() + off + 12, 8);
            const render::Index3 g = coarse_grid_of(layout.extent(id), group);
            TESSERA_CHECK_EQ(count, g[0] * g[1] * g[2], "coarse ranges of block {}", id);
            off += 20;
            const size_t n = static_cast<size_t>(count) * sizeof(render::ValueRange);
            const size_t h = static_cast<size_t>(count) * kHistogramBins;
            TESSERA_CHECK(off + n + h <= bytes.size(), "truncated block summary of block {}", id);
            s.coarse.resize(static_cast<size_t>(count));
            std::memcpy(s.coarse.data(), bytes.data() + off, n);
            s.histogram.resize(h);
            std::memcpy(s.histogram.data(), bytes.data() + off + n, h);
            off += n + h;
            ++seen[static_cast<size_t>(id)];
        }
    }
    for (std::int32_t id = 0; id < num_blocks; ++id) {
        TESSERA_CHECK_EQ(seen[static_cast<size_t>(id)], 1, "the ranks reporting block {}", id);
    }
    return out;
}

std::vector<render::ValueRange> ranges_of(const std::vector<BlockSummary>& summaries) {
    std::vector<render::ValueRange> out;
    out.reserve(summaries.size());
    for (const BlockSummary& s : summaries) out.push_back(s.range);
    return out;
}

int count_empty_blocks(const std::vector<render::ValueRange>& ranges,
                       const render::TransferFunction& tf, double step_world) {
    const render::TransferLut lut(tf, step_world);
    int empty = 0;
    for (const render::ValueRange& r : ranges) empty += lut.is_transparent(r.min, r.max);
    return empty;
}

}  // namespace tessera::composite
