#include "composite/node_blocks.h"

#include "composite/detail/block_region.h"

#include "runtime/check.h"

#include <algorithm>
#include <limits>

namespace tessera::composite {
namespace {

// Where a shared block lives in its reader's part (detail/block_region.h).
struct Region : detail::BlockRegion {
    std::size_t offset = 0;  // in the reader's part
};

Region region_of(const render::BlockExtent& e, render::ScalarType type) {
    Region r;
    static_cast<detail::BlockRegion&>(r) = detail::region_of(e, type);
    return r;
}

// Reads block `e` into `at` (its region), voxels straight into place where the source allocates
// them with allocate_block (otherwise copied), then its ranges after them.
void read_into(const render::VolumeSource& source, const render::BlockExtent& e,
               const Region& region, std::byte* at) {
    render::ScopedBlockPlacement place(e.id, region.voxel_bytes, at);
    detail::store_block(source.load_block(e), region, at);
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
        // The reader's block counts its bytes; the others' are views.
        out.blocks.push_back(detail::block_at(layout.extent(id), type, regions[size_t(id)],
                                              out.memory->part(r) + regions[size_t(id)].offset,
                                              r == static_cast<int>(me)));
        ++out.shared_blocks;
    }
    return out;
}

}  // namespace tessera::composite
