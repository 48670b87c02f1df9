#include "composite/block_ranges.h"

#include "runtime/check.h"

#include <cstring>

namespace tessera::composite {

std::vector<render::ValueRange> exchange_block_ranges(
    Transport& transport, const std::map<std::int32_t, render::ValueRange>& local,
    std::int32_t num_blocks) {
    // (id, min, max) triples, 12 bytes each.
    std::vector<std::byte> mine;
    for (const auto& [id, range] : local) {
        struct {
            std::int32_t id;
            float min, max;
        } entry{id, range.min, range.max};
        const auto* p = reinterpret_cast<const std::byte*>(&entry);
        mine.insert(mine.end(), p, p + sizeof(entry));
    }
    std::vector<render::ValueRange> ranges(static_cast<size_t>(num_blocks),
                                           render::ValueRange{0, 0});
    std::vector<int> seen(static_cast<size_t>(num_blocks), 0);
    for (const std::vector<std::byte>& bytes : transport.all_gather(mine)) {
        for (size_t off = 0; off + 12 <= bytes.size(); off += 12) {
            std::int32_t id;
            float range[2];
            std::memcpy(&id, bytes.data() + off, 4);
            std::memcpy(range, bytes.data() + off + 4, 8);
            TESSERA_CHECK(id >= 0 && id < num_blocks, "bad block id {}", id);
            ranges[static_cast<size_t>(id)] = {range[0], range[1]};
            ++seen[static_cast<size_t>(id)];
        }
    }
    for (std::int32_t id = 0; id < num_blocks; ++id) {
        TESSERA_CHECK_EQ(seen[static_cast<size_t>(id)], 1, "the ranks reporting block {}", id);
    }
    return ranges;
}

int count_empty_blocks(const std::vector<render::ValueRange>& ranges,
                       const render::TransferFunction& tf, double step_world) {
    const render::TransferLut lut(tf, step_world);
    int empty = 0;
    for (const render::ValueRange& r : ranges) empty += lut.is_transparent(r.min, r.max);
    return empty;
}

}  // namespace tessera::composite
