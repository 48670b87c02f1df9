#include "composite/node_blocks.h"

#include "runtime/check.h"

#include <algorithm>
#include <cstring>
#include <limits>

namespace tessera::composite {
namespace {

constexpr std::size_t kAlign = 64;  // a block's start in its part: the SIMD kernels' alignment

std::size_t round_up(std::size_t v, std::size_t to) { return (v + to - 1) / to * to; }

// Where a shared block lives in its reader's part: the voxels (with their SIMD padding), then
// the block's value range and its macro-cell ranges; the next block starts 64-byte aligned.
struct Region {
    std::size_t offset = 0;  // in the reader's part
    std::size_t voxel_bytes = 0;
    std::size_t macro_cells = 0;
    std::size_t ranges_offset() const {
        return round_up(voxel_bytes + render::kSimdPaddingBytes, alignof(render::ValueRange));
    }
    std::size_t bytes() const {
        return round_up(ranges_offset() + (1 + macro_cells) * sizeof(render::ValueRange), kAlign);
    }
};

Region region_of(const render::BlockExtent& e, render::ScalarType type) {
    const render::Index3 d = e.voxel_dims();
    const render::Index3 m = render::macro_grid_of(e);
    Region r;
    r.voxel_bytes = static_cast<std::size_t>(d[0] * d[1] * d[2]) * render::scalar_size(type);
    r.macro_cells = static_cast<std::size_t>(m[0] * m[1] * m[2]);
    return r;
}

// Reads block `e` into `at` (its region), voxels straight into place where the source allocates
// them with allocate_block (otherwise copied), then its ranges after them.
void read_into(const render::VolumeSource& source, const render::BlockExtent& e,
               const Region& region, std::byte* at) {
    render::BlockData block;
    {
        render::ScopedBlockPlacement place(e.id, region.voxel_bytes, at);
        block = source.load_block(e);
        if (!place.taken() || block.data != at) {
            // A source's own memory (or a view of memory it keeps): as many voxels, copied.
            TESSERA_CHECK(!block.storage || block.storage->size() == region.voxel_bytes,
                          "block {}: {} voxel bytes loaded, {} expected", e.id,
                          block.storage ? block.storage->size() : 0, region.voxel_bytes);
            TESSERA_CHECK(block.data != nullptr, "block {}: no voxels loaded", e.id);
            std::memcpy(at, block.data, region.voxel_bytes);
            std::memset(at + region.voxel_bytes, 0, render::kSimdPaddingBytes);
        }
    }
    TESSERA_CHECK_EQ(block.macro_ranges.size(), region.macro_cells, "block {}", e.id);
    auto* ranges = reinterpret_cast<render::ValueRange*>(at + region.ranges_offset());
    ranges[0] = block.range;
    std::memcpy(ranges + 1, block.macro_ranges.data(),
                region.macro_cells * sizeof(render::ValueRange));
}

// The block in the node's memory at `at`.
render::BlockData view_of(const render::BlockExtent& e, render::ScalarType type,
                          const Region& region, std::byte* at, bool mine) {
    render::BlockData b;
    b.extent = e;
    b.type = type;
    b.data = at;
    b.padded = true;
    // The reader's block counts its bytes (BlockCache counts blocks with storage); the view
    // never frees them.
    if (mine) b.storage = std::make_shared<render::VoxelStorage>(at, region.voxel_bytes);
    const auto* ranges = reinterpret_cast<const render::ValueRange*>(at + region.ranges_offset());
    b.range = ranges[0];
    b.macro_grid = render::macro_grid_of(e);
    b.macro_ranges.assign(ranges + 1, ranges + 1 + region.macro_cells);
    return b;
}

}  // namespace

NodeBlocks load_node_blocks(Transport& transport, const render::VolumeSource& source,
                            const render::BlockLayout& layout, const Holdings& holdings,
                            runtime::Scheduler& scheduler, bool share) {
    const int rank = transport.rank();
    const std::vector<int> node = share ? transport.node_ranks() : std::vector<int>{rank};
    const render::ScalarType type = source.desc().type;
    // Every rank of the node computes the same readers and regions.
    const auto n = static_cast<size_t>(layout.num_blocks());
    std::vector<int> reader(n, -1);  // index into `node` for shared blocks, else -1
    std::vector<Region> regions(n);
    std::vector<std::size_t> part_bytes(node.size(), 0);
    std::vector<std::uint64_t> to_read(node.size(), 0);  // voxel bytes, for the choice
    for (size_t id = 0; id < n; ++id) {
        std::vector<int> holders;
        for (size_t i = 0; i < node.size(); ++i) {
            if (holdings.holds(node[i], static_cast<std::int32_t>(id))) holders.push_back(int(i));
        }
        if (holders.size() < 2) continue;
        Region r = region_of(layout.extent(static_cast<std::int32_t>(id)), type);
        int best = holders[0];
        for (int h : holders) {
            if (to_read[size_t(h)] < to_read[size_t(best)]) best = h;
        }
        r.offset = part_bytes[size_t(best)];
        part_bytes[size_t(best)] += r.bytes();
        to_read[size_t(best)] += r.voxel_bytes;
        reader[id] = best;
        regions[id] = r;
    }
    size_t me = 0;
    while (me < node.size() && node[me] != rank) ++me;
    TESSERA_CHECK(me < node.size(), "rank {} not among its node's ranks", rank);
    bool any_shared = false;
    for (int r : reader) any_shared |= r >= 0;

    NodeBlocks out;
    if (any_shared) out.memory = transport.allocate_node_memory(part_bytes[me]);
    if (!out.memory) {
        std::fill(reader.begin(), reader.end(), -1);  // the whole node reads privately
    } else {
        out.shared_bytes = static_cast<std::int64_t>(part_bytes[me]);
    }
    const std::vector<std::int32_t> mine = holdings.held_by(rank);
    std::vector<render::BlockData> own(mine.size());  // blocks read into this rank's memory
    runtime::TaskGroup group;
    for (size_t i = 0; i < mine.size(); ++i) {
        const std::int32_t id = mine[i];
        if (reader[size_t(id)] >= 0) continue;
        runtime::TaskInfo info{runtime::TaskKind::Load, -1, -1, id, 0, false};
        scheduler.spawn(group, info, [&, i, id] { own[i] = source.load_block(layout.extent(id)); });
        ++out.blocks_read;
    }
    for (size_t id = 0; id < n; ++id) {
        if (reader[id] != static_cast<int>(me)) continue;
        runtime::TaskInfo info{runtime::TaskKind::Load,       -1, -1,
                               static_cast<std::int32_t>(id), 0,  false};
        std::byte* at = out.memory->part(static_cast<int>(me)) + regions[id].offset;
        scheduler.spawn(group, info, [&, id, at] {
            read_into(source, layout.extent(static_cast<std::int32_t>(id)), regions[id], at);
        });
        ++out.blocks_read;
    }
    group.wait();
    if (out.memory) out.memory->publish();  // every reader of the node is done
    out.blocks.reserve(mine.size());
    for (size_t i = 0; i < mine.size(); ++i) {
        const std::int32_t id = mine[i];
        const int r = reader[size_t(id)];
        if (r < 0) {
            out.blocks.push_back(std::move(own[i]));
            continue;
        }
        out.blocks.push_back(view_of(layout.extent(id), type, regions[size_t(id)],
                                     out.memory->part(r) + regions[size_t(id)].offset,
                                     r == static_cast<int>(me)));
        ++out.shared_blocks;
    }
    return out;
}

}  // namespace tessera::composite
