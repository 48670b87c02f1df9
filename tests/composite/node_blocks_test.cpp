// Blocks read once per node (composite/node_blocks.h), with simulated ranks: one process is one
// node, so every replica is shared.

#include "composite/node_blocks.h"

#include "composite/in_process_transport.h"
#include "render/procedural_volume.h"
#include "runtime/scheduler.h"

#include <catch2/catch.hpp>

#include <cstring>
#include <exception>
#include <thread>

using namespace tessera;

namespace {

// Loads each block on a thread of its own, as a source that does not allocate with
// allocate_block on the calling thread would: the loader must then copy it into place.
class ElsewhereSource : public render::ForwardingSource {
  public:
    using ForwardingSource::ForwardingSource;
    render::BlockData load_block(const render::BlockExtent& extent) const override {
        render::BlockData block;
        std::thread([&] { block = inner().load_block(extent); }).join();
        return block;
    }
};

struct Loaded {
    std::vector<composite::NodeBlocks> ranks;
};

Loaded load_all(const render::VolumeSource& source, const render::BlockLayout& layout,
                const composite::Holdings& holdings, int num_ranks, bool share) {
    composite::InProcessHub hub(num_ranks);
    Loaded out;
    out.ranks.resize(static_cast<size_t>(num_ranks));
    std::vector<std::exception_ptr> errors(static_cast<size_t>(num_ranks));
    std::vector<std::thread> threads;
    for (int r = 0; r < num_ranks; ++r) {
        threads.emplace_back([&, r] {
            try {
                runtime::Scheduler scheduler({2, false, 0});
                out.ranks[size_t(r)] = composite::load_node_blocks(hub.endpoint(r), source, layout,
                                                                   holdings, scheduler, share);
            } catch (...) {
                errors[size_t(r)] = std::current_exception();
                hub.endpoint(r).abort_job("failed", 1);
            }
        });
    }
    for (std::thread& t : threads) t.join();
    for (const std::exception_ptr& e : errors) {
        if (e) std::rethrow_exception(e);
    }
    return out;
}

// The block as the source gives it: same voxels, padding zero, same ranges.
void require_same(const render::VolumeSource& source, const render::BlockData& b) {
    const render::BlockData want = source.load_block(b.extent);
    const std::size_t bytes = want.storage->size();
    REQUIRE(b.type == want.type);
    REQUIRE(b.padded);
    REQUIRE(std::memcmp(b.data, want.data, bytes) == 0);
    for (std::size_t i = 0; i < render::kSimdPaddingBytes; ++i)
        REQUIRE(b.data[bytes + i] == std::byte{0});
    REQUIRE(b.range.min == want.range.min);
    REQUIRE(b.range.max == want.range.max);
    REQUIRE(b.macro_grid == want.macro_grid);
    REQUIRE(b.macro_ranges.size() == want.macro_ranges.size());
    for (size_t i = 0; i < want.macro_ranges.size(); ++i) {
        REQUIRE(b.macro_ranges[i].min == want.macro_ranges[i].min);
        REQUIRE(b.macro_ranges[i].max == want.macro_ranges[i].max);
    }
}

}  // namespace

TEST_CASE("replicas are read once per node and are the source's blocks",
          "[composite][node_blocks]") {
    const auto type = GENERATE(render::ScalarType::UInt8, render::ScalarType::UInt16,
                               render::ScalarType::Float32);
    const bool copying = GENERATE(false, true);
    auto procedural = std::make_shared<render::ProceduralVolume>(
        render::VolumeDesc{{45, 38, 29}, {1, 1, 1}, type});
    ElsewhereSource elsewhere(procedural);
    const render::VolumeSource& source =
        copying ? static_cast<const render::VolumeSource&>(elsewhere) : *procedural;
    render::BlockLayout layout(source.desc(), {16, 16, 16});  // 3 x 3 x 2, edge blocks smaller
    const int num_ranks = 3;
    const int replication = GENERATE(2, 3);
    const auto holdings = composite::Holdings::replicated(layout, num_ranks, replication);
    CAPTURE(render::to_string(type), copying, replication);

    const Loaded shared = load_all(source, layout, holdings, num_ranks, true);
    int read = 0;
    std::vector<int> readers(static_cast<size_t>(layout.num_blocks()), 0);
    std::int64_t most = 0, least = std::numeric_limits<std::int64_t>::max();
    for (int r = 0; r < num_ranks; ++r) {
        const composite::NodeBlocks& nb = shared.ranks[size_t(r)];
        REQUIRE(nb.memory != nullptr);
        const std::vector<std::int32_t> held = holdings.held_by(r);
        REQUIRE(nb.blocks.size() == held.size());
        for (size_t i = 0; i < held.size(); ++i) {
            const render::BlockData& b = nb.blocks[i];
            REQUIRE(b.extent.id == held[i]);
            require_same(source, b);
            // Storage (what BlockCache counts as the rank's memory) only on the rank that read it.
            if (b.storage) ++readers[size_t(b.extent.id)];
        }
        read += nb.blocks_read;
        most = std::max(most, nb.shared_bytes);
        least = std::min(least, nb.shared_bytes);
    }
    // Every block is held by at least two ranks here, so each is read exactly once.
    REQUIRE(read == layout.num_blocks());
    for (int n : readers) REQUIRE(n == 1);
    // The reads are spread: no rank's part exceeds another's by more than the largest block.
    REQUIRE(most - least <= 17 * 17 * 17 * 4 + 4096);
    REQUIRE(least > 0);
}

TEST_CASE("without sharing, or with blocks on one rank each, every rank reads its own",
          "[composite][node_blocks]") {
    render::ProceduralVolume source({{40, 40, 40}, {1, 1, 1}, render::ScalarType::UInt8});
    render::BlockLayout layout(source.desc(), {16, 16, 16});
    const int num_ranks = 3;
    const bool share = GENERATE(false, true);
    // Replication 3 without sharing; replication 1 (owners only) with it.
    const auto holdings = share ? composite::Holdings::replicated(layout, num_ranks, 1)
                                : composite::Holdings::replicated(layout, num_ranks, 3);
    CAPTURE(share);
    const Loaded loaded = load_all(source, layout, holdings, num_ranks, share);
    for (int r = 0; r < num_ranks; ++r) {
        const composite::NodeBlocks& nb = loaded.ranks[size_t(r)];
        REQUIRE(nb.memory == nullptr);
        REQUIRE(nb.shared_blocks == 0);
        REQUIRE(nb.shared_bytes == 0);
        REQUIRE(nb.blocks_read == static_cast<int>(holdings.held_by(r).size()));
        for (const render::BlockData& b : nb.blocks) {
            REQUIRE(b.storage != nullptr);
            require_same(source, b);
        }
    }
}
