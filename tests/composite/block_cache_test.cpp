// BlockCache's read hook (composite/block_cache.h, load/prefetch `prepare`): called once per
// read, after the block is resident and before the renders waiting for it run; the block stays
// resident while it runs, whatever else needs the room; its errors are dropped. And the order
// of evictions: least recently used first, a cold prefetch before any block that was used.

#include "composite/block_cache.h"

#include "render/procedural_volume.h"

#include <catch2/catch.hpp>

#include <atomic>
#include <condition_variable>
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

// One render's use of block `id`: pinned, read if it is not resident, and ended.
void use(BlockCache& cache, std::int32_t id) {
    bool need_load = false;
    if (!cache.begin_use(
            id, [] {}, need_load))
        cache.load(id, never);
    cache.end_use(id);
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
    std::atomic<bool> loaded{false};
    std::thread loader([&] {
        cache.load(5, never);
        loaded = true;
    });
    // Block 0 is the only one that could make room, and it is being prepared: however long
    // this waits, block 5 cannot be read yet.
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
    CHECK_FALSE(loaded.load());
    CHECK(cache.is_resident(0));
    CHECK_FALSE(cache.is_resident(5));
    {
        std::lock_guard lock(m);
        release = true;
    }
    cv.notify_all();
    prefetcher.join();
    loader.join();
    CHECK(loaded.load());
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
