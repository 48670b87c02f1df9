// BlockCache's read hook (composite/block_cache.h, load/prefetch `prepare`): called once per
// read, after the block is resident and before the renders waiting for it run; the block stays
// resident while it runs, whatever else needs the room; its errors are dropped. And the order
// of evictions: least recently used first, a cold prefetch before any block that was used. And
// the caches of one node's ranks sharing their blocks (share_node): borrowed, pinned, evicted.

#include "composite/block_cache.h"

#include "render/procedural_volume.h"

#include <catch2/catch.hpp>

#include <atomic>
#include <condition_variable>
#include <cstdlib>
#include <cstring>
#include <mutex>
#include <stdexcept>
#include <thread>

using namespace tessera;
using namespace tessera::composite;

namespace {

struct Volume {
    render::ProceduralVolume source{{{32, 32, 32}, {1, 1, 1}, render::ScalarType::UInt8}};
    render::BlockLayout layout{source.desc(), {16, 16, 16}};
    std::vector<std::int32_t> ids() const {
        std::vector<std::int32_t> out;
        for (std::int32_t id = 0; id < layout.num_blocks(); ++id) out.push_back(id);
        return out;
    }
    std::int64_t largest() const {
        std::int64_t most = 0;
        for (const render::BlockExtent& e : layout.extents())
            most = std::max(most, render::block_memory_bytes(e, source.desc().type));
        return most;
    }
};

const std::function<bool()> never = [] { return false; };

// cache.load(id) on a thread of its own, for the tests of what a load waits for.
struct BackgroundLoad {
    BackgroundLoad(BlockCache& cache, std::int32_t id)
        : thread([this, &cache, id] {
              cache.load(id, never);
              done = true;
          }) {}
    ~BackgroundLoad() {
        if (thread.joinable()) thread.join();
    }
    // Whether it has not read the block 100 ms on (a load that cannot have room never would).
    bool still_waiting() {
        std::this_thread::sleep_for(std::chrono::milliseconds(100));
        return !done.load();
    }
    std::atomic<bool> done{false};
    std::thread thread;
};

// One render's use of block `id`: pinned, read if it is not resident, and ended.
void use(BlockCache& cache, std::int32_t id) {
    bool need_load = false;
    if (!cache.begin_use(
            id, [] {}, need_load))
        cache.load(id, never);
    cache.end_use(id);
}

// One node's memory in this process: every cache (rank) gets a NodeMemory of its own over the
// same parts, as ranks of one node do. publish() has nothing to wait for with one thread.
class Parts : public NodeMemory {
  public:
    using Memory = std::vector<std::shared_ptr<std::byte>>;
    explicit Parts(std::shared_ptr<Memory> memory) : memory_(std::move(memory)) {}
    std::byte* part(int index) const override { return memory_->at(size_t(index)).get(); }
    void publish() override {}

  private:
    std::shared_ptr<Memory> memory_;
};

// The parts of `ranks` caches of `layout` under `bound` each, page-rounded.
std::shared_ptr<Parts::Memory> parts_of(const render::BlockLayout& layout, int ranks,
                                        std::int64_t bound) {
    const std::size_t bytes = (BlockCache::node_part_bytes(layout, bound) + 4095) / 4096 * 4096;
    auto memory = std::make_shared<Parts::Memory>();
    for (int r = 0; r < ranks; ++r) {
        memory->emplace_back(static_cast<std::byte*>(std::aligned_alloc(4096, bytes)),
                             [](std::byte* p) { std::free(p); });
        if (!memory->back()) throw std::bad_alloc();
    }
    return memory;
}

// `ranks` caches of every block of `layout` under `bound` each, sharing as one node.
std::vector<std::unique_ptr<BlockCache>> node_of(const render::VolumeSource& source,
                                                 const render::BlockLayout& layout, int ranks,
                                                 std::int64_t bound) {
    const std::shared_ptr<Parts::Memory> memory = parts_of(layout, ranks, bound);
    std::vector<std::int32_t> ids;
    for (std::int32_t id = 0; id < layout.num_blocks(); ++id) ids.push_back(id);
    std::vector<std::unique_ptr<BlockCache>> out;
    for (int r = 0; r < ranks; ++r) {
        out.push_back(std::make_unique<BlockCache>(source, layout, ids, bound));
        out.back()->share_node(std::make_unique<Parts>(memory), r, ranks, layout);
    }
    return out;
}

std::vector<std::unique_ptr<BlockCache>> node_of(const Volume& v, int ranks, std::int64_t bound) {
    return node_of(v.source, v.layout, ranks, bound);
}

// Whether `data` holds block `id`'s voxels, as the source reads them.
bool holds_voxels(const Volume& v, std::int32_t id, const render::BlockData& data) {
    const render::BlockData want = v.source.load_block(v.layout.extent(id));
    const render::Index3 d = want.extent.voxel_dims();
    const auto bytes = static_cast<size_t>(d[0] * d[1] * d[2]) * render::scalar_size(want.type);
    return data.extent.id == id && std::memcmp(data.data, want.data, bytes) == 0 &&
           data.range.min == want.range.min && data.range.max == want.range.max &&
           data.macro_ranges.size() == want.macro_ranges.size() &&
           std::equal(want.macro_ranges.begin(), want.macro_ranges.end(), data.macro_ranges.begin(),
                      [](render::ValueRange a, render::ValueRange b) {
                          return a.min == b.min && a.max == b.max;
                      });
}

}  // namespace

TEST_CASE("a load prepares the block it read before the renders waiting for it run",
          "[composite][block_cache]") {
    Volume v;
    BlockCache cache(v.source, v.layout, v.ids(), 0);
    std::vector<std::int32_t> prepared;
    bool prepared_when_ready = false;
    bool need_load = false;
    REQUIRE_FALSE(cache.begin_use(
        3, [&] { prepared_when_ready = prepared.size() == 1; }, need_load));
    REQUIRE(need_load);
    cache.load(3, never, [&](std::int32_t id) {
        CHECK(cache.is_resident(id));
        CHECK(cache.data(id).extent.id == id);
        prepared.push_back(id);
    });
    CHECK(prepared == std::vector<std::int32_t>{3});
    CHECK(prepared_when_ready);
    // Resident now: a second load reads nothing and prepares nothing.
    cache.load(3, never, [&](std::int32_t id) { prepared.push_back(id); });
    CHECK(prepared.size() == 1);
    cache.end_use(3);
    cache.end_frame();
}

TEST_CASE("a prepare that throws leaves the block resident and still releases its waiters",
          "[composite][block_cache]") {
    Volume v;
    BlockCache cache(v.source, v.layout, v.ids(), 0);
    bool ready = false;
    bool need_load = false;
    REQUIRE_FALSE(cache.begin_use(
        1, [&] { ready = true; }, need_load));
    REQUIRE_NOTHROW(
        cache.load(1, never, [](std::int32_t) { throw std::runtime_error("hull build failed"); }));
    CHECK(ready);
    CHECK(cache.is_resident(1));
    std::vector<bool> keep(size_t(v.layout.num_blocks()), false);
    CHECK(cache.prefetch(2, keep, [](std::int32_t) { throw std::runtime_error("again"); }));
    CHECK(cache.is_resident(2));
    cache.end_use(1);
    cache.end_frame();
}

TEST_CASE("a prefetched block is not evicted while it is prepared", "[composite][block_cache]") {
    Volume v;
    // Room for one block: the load of another must wait for the prepare to end.
    BlockCache cache(v.source, v.layout, v.ids(), v.largest());
    std::mutex m;
    std::condition_variable cv;
    bool preparing = false, release = false;
    const std::vector<bool> keep(size_t(v.layout.num_blocks()), false);
    std::thread prefetcher([&] {
        cache.prefetch(0, keep, [&](std::int32_t) {
            std::unique_lock lock(m);
            preparing = true;
            cv.notify_all();
            cv.wait(lock, [&] { return release; });
        });
    });
    {
        std::unique_lock lock(m);
        cv.wait(lock, [&] { return preparing; });
    }
    // CHECK, not REQUIRE, from here until the threads are joined: a REQUIRE would unwind past
    // them.
    bool need_load = false;
    CHECK_FALSE(cache.begin_use(
        5, [] {}, need_load));
    CHECK(need_load);
    BackgroundLoad loader(cache, 5);
    // Block 0 is the only one that could make room, and it is being prepared: however long
    // this waits, block 5 cannot be read yet.
    CHECK(loader.still_waiting());
    CHECK(cache.is_resident(0));
    CHECK_FALSE(cache.is_resident(5));
    {
        std::lock_guard lock(m);
        release = true;
    }
    cv.notify_all();
    prefetcher.join();
    loader.thread.join();
    CHECK(loader.done.load());
    CHECK(cache.is_resident(5));
    CHECK_FALSE(cache.is_resident(0));  // evicted for it, once prepared
    cache.end_use(5);
    cache.end_frame();
}

TEST_CASE("a cold prefetch is evicted before every block used, and like any other once used",
          "[composite][block_cache]") {
    Volume v;
    // Room for three blocks.
    BlockCache cache(v.source, v.layout, v.ids(), 3 * v.largest());
    const std::vector<bool> keep(size_t(v.layout.num_blocks()), false);
    use(cache, 0);
    use(cache, 1);
    REQUIRE(cache.prefetch(2, keep, {}, true));  // read last, yet the least recently used
    use(cache, 3);  // needs room: evicts the cold block, not block 0
    CHECK_FALSE(cache.is_resident(2));
    CHECK(cache.is_resident(0));
    CHECK(cache.is_resident(1));
    // A warm prefetch is the most recently used: the next read evicts block 0.
    REQUIRE(cache.prefetch(4, keep, {}, false));
    CHECK_FALSE(cache.is_resident(0));
    // Once used, a cold block is stamped like the others: read cold (evicting the oldest,
    // block 1), used, then the next read evicts the oldest other block (3), not it.
    REQUIRE(cache.prefetch(5, keep, {}, true));
    CHECK_FALSE(cache.is_resident(1));
    use(cache, 5);
    use(cache, 6);
    CHECK_FALSE(cache.is_resident(3));
    CHECK(cache.is_resident(4));
    CHECK(cache.is_resident(5));
    cache.end_frame();
}

TEST_CASE("cold blocks are evicted in the order they were read", "[composite][block_cache]") {
    Volume v;
    BlockCache cache(v.source, v.layout, v.ids(), 3 * v.largest());
    const std::vector<bool> keep(size_t(v.layout.num_blocks()), false);
    REQUIRE(cache.prefetch(1, keep, {}, true));
    REQUIRE(cache.prefetch(0, keep, {}, true));
    REQUIRE(cache.prefetch(2, keep, {}, false));
    use(cache, 3);  // evicts the older cold block (1), not the lower id (0)
    CHECK_FALSE(cache.is_resident(1));
    CHECK(cache.is_resident(0));
    // warm() makes a cold block one that was used now: block 2 goes next, then 0.
    cache.warm(0);
    use(cache, 4);
    CHECK_FALSE(cache.is_resident(2));
    CHECK(cache.is_resident(0));
    use(cache, 5);
    CHECK_FALSE(cache.is_resident(3));
    CHECK(cache.is_resident(0));
    cache.end_frame();
}

TEST_CASE("a block resident in one rank's cache of a node is rendered by another from there",
          "[composite][block_cache]") {
    Volume v;
    auto node = node_of(v, 3, 2 * v.largest());
    BlockCache &a = *node[0], &b = *node[1], &c = *node[2];
    use(a, 3);
    CHECK(a.take_stats().loads == 1);
    CHECK(b.on_node(3));
    CHECK_FALSE(b.is_resident(3));
    CHECK_FALSE(b.on_node(4));  // nobody has it
    bool need_load = false;
    REQUIRE(b.begin_use(
        3, [] {}, need_load));
    CHECK_FALSE(need_load);
    // b's use sees a's copy, the source's voxels and ranges, and b read nothing.
    CHECK(b.data(3).data == a.data(3).data);
    CHECK(holds_voxels(v, 3, b.data(3)));
    // A third rank borrows the same copy meanwhile.
    REQUIRE(c.begin_use(
        3, [] {}, need_load));
    CHECK(c.data(3).data == a.data(3).data);
    c.end_use(3);
    // While borrowed, b does not read the block over the copy it renders from.
    const std::vector<bool> keep(size_t(v.layout.num_blocks()), false);
    CHECK_FALSE(b.prefetch(3, keep));
    b.end_use(3);
    const CacheStats st = b.take_stats();
    CHECK(st.borrows == 1);
    CHECK(st.loads == 0);
    CHECK(st.prefetches == 0);
    CHECK(st.bytes_read == 0);
    CHECK(st.resident_bytes == 0);  // a's memory, not b's
    for (auto& cache : node) cache->end_frame();
}

TEST_CASE("a block another rank's use pins is not evicted until the use ends, then read anew",
          "[composite][block_cache]") {
    Volume v;
    // Room for one block per rank.
    auto node = node_of(v, 2, v.largest());
    BlockCache &a = *node[0], &b = *node[1];
    const std::vector<bool> keep(size_t(v.layout.num_blocks()), false);
    use(a, 3);
    bool need_load = false;
    REQUIRE(b.begin_use(
        3, [] {}, need_load));
    // a has room only by evicting block 3, which b renders from.
    CHECK_FALSE(a.prefetch(4, keep));
    CHECK(a.is_resident(3));
    CHECK(holds_voxels(v, 3, b.data(3)));
    b.end_use(3);
    REQUIRE(a.prefetch(4, keep));
    CHECK_FALSE(a.is_resident(3));
    CHECK(a.is_resident(4));
    // Gone from the node: b reads it itself, into its own part.
    CHECK_FALSE(b.on_node(3));
    CHECK_FALSE(b.begin_use(
        3, [] {}, need_load));
    CHECK(need_load);
    b.load(3, never);
    CHECK(b.is_resident(3));
    CHECK(holds_voxels(v, 3, b.data(3)));
    b.end_use(3);
    const CacheStats st = b.take_stats();
    CHECK(st.loads == 1);
    CHECK(st.resident_bytes > 0);  // in b's own memory now
    // And a now borrows it from b.
    REQUIRE(a.begin_use(
        3, [] {}, need_load));
    CHECK(a.data(3).data == b.data(3).data);
    a.end_use(3);
    a.end_frame();
    b.end_frame();
}

TEST_CASE("a block read again by its owner is borrowed from its new place, not the old one",
          "[composite][block_cache]") {
    Volume v;
    auto node = node_of(v, 2, 2 * v.largest());
    BlockCache &a = *node[0], &b = *node[1];
    use(a, 3);
    use(b, 3);  // borrowed, and given back
    const std::byte* first = a.data(3).data;
    // a evicts block 3 (the least recently used) for block 5, then reads it again: into the
    // place block 4 leaves, while block 5 now fills its old one.
    use(a, 4);
    use(a, 5);
    REQUIRE_FALSE(a.is_resident(3));
    use(a, 3);
    REQUIRE(a.is_resident(3));
    REQUIRE(a.data(3).data != first);
    bool need_load = false;
    REQUIRE(b.begin_use(
        3, [] {}, need_load));
    CHECK(b.data(3).data == a.data(3).data);
    CHECK(holds_voxels(v, 3, b.data(3)));
    b.end_use(3);
    CHECK(b.take_stats().borrows == 2);
    a.end_frame();
    b.end_frame();
}

TEST_CASE("a load that needs the room of a block another rank renders from waits for its use",
          "[composite][block_cache]") {
    Volume v;
    auto node = node_of(v, 2, v.largest());  // room for one block per rank
    BlockCache &a = *node[0], &b = *node[1];
    use(a, 3);
    bool need_load = false;
    REQUIRE(b.begin_use(
        3, [] {}, need_load));
    REQUIRE_FALSE(a.begin_use(
        4, [] {}, need_load));
    REQUIRE(need_load);
    BackgroundLoad loader(a, 4);
    // Block 3 is the only one a can evict, and b's use pins it: however long this waits, block
    // 4 cannot be read yet.
    CHECK(loader.still_waiting());
    CHECK(a.is_resident(3));
    CHECK(holds_voxels(v, 3, b.data(3)));
    b.end_use(3);  // the load sees the pin gone at its next look (it polls)
    loader.thread.join();
    CHECK(loader.done.load());
    CHECK(a.is_resident(4));
    CHECK_FALSE(a.is_resident(3));
    CHECK_FALSE(b.on_node(3));
    a.end_use(4);
    a.end_frame();
    b.end_frame();
}

TEST_CASE("a node-shared cache holds blocks of unequal sizes as a private one does",
          "[composite][block_cache]") {
    // 40^3 in 16^3 blocks: interior, face and thin edge blocks (16 + ghosts, 8 + ghosts).
    render::ProceduralVolume source({{40, 40, 40}, {1, 1, 1}, render::ScalarType::UInt8});
    render::BlockLayout layout(source.desc(), {16, 16, 16});
    std::vector<std::int32_t> ids;
    std::int64_t all = 0, largest = 0;
    for (std::int32_t id = 0; id < layout.num_blocks(); ++id) {
        ids.push_back(id);
        const std::int64_t b = render::block_memory_bytes(layout.extent(id), source.desc().type);
        all += b;
        largest = std::max(largest, b);
    }
    REQUIRE(all < largest * layout.num_blocks());  // the sizes differ
    // A bound that holds the blocks after the first two, and no fixed number of the largest.
    const std::int64_t bound = all -
                               render::block_memory_bytes(layout.extent(0), source.desc().type) -
                               render::block_memory_bytes(layout.extent(1), source.desc().type);
    REQUIRE(bound / largest < layout.num_blocks() - 2);
    BlockCache own(source, layout, ids, bound);
    auto node = node_of(source, layout, 2, bound);
    for (BlockCache* cache : {&own, node[0].get()}) {
        for (std::int32_t id : ids) use(*cache, id);
        // Every block after the first two is resident: the first two were evicted for them.
        for (std::int32_t id : ids) CHECK(cache->is_resident(id) == (id >= 2));
        CHECK(cache->take_stats().peak_resident_bytes <= bound);
        cache->end_frame();
    }
}

TEST_CASE("blocks resident before the caches share move into the node's memory",
          "[composite][block_cache]") {
    Volume v;
    const std::int64_t bound = 2 * v.largest();
    BlockCache a(v.source, v.layout, v.ids(), bound), b(v.source, v.layout, v.ids(), bound);
    use(a, 3);  // as the set-up's range pass keeps what fits
    const std::byte* before = a.data(3).data;
    const std::shared_ptr<Parts::Memory> memory = parts_of(v.layout, 2, bound);
    use(a, 4);
    a.share_node(std::make_unique<Parts>(memory), 0, 2, v.layout);
    b.share_node(std::make_unique<Parts>(memory), 1, 2, v.layout);
    REQUIRE(a.is_resident(3));
    REQUIRE(a.is_resident(4));
    bool need_load = false;
    REQUIRE(a.begin_use(
        3, [] {}, need_load));
    const std::byte* part = (*memory)[0].get();
    CHECK(a.data(3).data != before);
    CHECK(a.data(3).data >= part);
    CHECK(a.data(3).data < part + BlockCache::node_part_bytes(v.layout, bound));
    CHECK(holds_voxels(v, 3, a.data(3)));
    REQUIRE(b.begin_use(
        3, [] {}, need_load));
    CHECK(b.data(3).data == a.data(3).data);
    b.end_use(3);
    a.end_use(3);
    // Counted once each, as before.
    const auto type = v.source.desc().type;
    CHECK(a.take_stats().resident_bytes ==
          render::block_memory_bytes(v.layout.extent(3), type) +
              render::block_memory_bytes(v.layout.extent(4), type));
    CHECK(b.take_stats().resident_bytes == 0);
    a.end_frame();
    b.end_frame();
}

TEST_CASE("drop_resident evicts every block no use holds", "[composite][block_cache]") {
    Volume v;
    BlockCache cache(v.source, v.layout, v.ids(), 0);
    use(cache, 3);
    use(cache, 4);
    bool need_load = false;
    if (!cache.begin_use(
            5, [] {}, need_load))
        cache.load(5, never);
    cache.drop_resident();
    CHECK_FALSE(cache.is_resident(3));
    CHECK_FALSE(cache.is_resident(4));
    CHECK(cache.is_resident(5));  // in use
    cache.end_use(5);
    const auto type = v.source.desc().type;
    CHECK(cache.take_stats().resident_bytes ==
          render::block_memory_bytes(v.layout.extent(5), type));
    cache.end_frame();
}
