// Offline mode (FrameRenderer with a VolumeSource, composite/block_cache.h): frames equal the
// in-situ frames exactly, for every memory bound, rank and thread count; the bound holds; blocks
// are reused between frames and prefetched (with tile stealing, also the blocks of the tiles a
// rank may steal, in room its own blocks leave); a read error fails the frame with its message.

#include "composite/frame_renderer.h"
#include "local_cluster.h"

#include "render/bricked_volume.h"
#include "render/procedural_volume.h"
#include "runtime/input_error.h"

#include <catch2/catch.hpp>

#include <atomic>
#include <cstdio>
#include <filesystem>
#include <memory>
#include <mutex>
#include <set>
#include <stdexcept>

using namespace tessera;
using namespace tessera::composite;
using render::Vec3;
using test::ClusterRun;

namespace {

using test::jet_tf;

FrameSettings orbit_frame(const render::VolumeDesc& desc, double angle) {
    FrameSettings s;
    const Vec3 centre = desc.world_extent() * 0.5;
    const double radius = render::length(desc.world_extent()) * 0.5;
    const Vec3 dir{std::cos(angle), std::sin(angle), 0.4};
    s.camera = {centre + render::normalize(dir) * (radius * 2.6), centre, {0, 0, 1}, 30};
    s.width = 96;
    s.height = 72;
    s.tile_width = 32;
    s.tile_height = 24;
    s.transfer_function = jet_tf();
    s.step_world = 0.5;
    s.termination_alpha = 0.99f;  // every optimization on: offline must not change the picture
    return s;
}

// The largest block's memory (interior blocks carry ghosts on every side).
std::int64_t largest_block(const render::VolumeDesc& desc, render::Index3 bs) {
    std::int64_t most = 0;
    render::BlockLayout layout(desc, bs);
    for (const render::BlockExtent& e : layout.extents())
        most = std::max(most, render::block_memory_bytes(e, desc.type));
    return most;
}

std::vector<FrameSettings> orbit(const render::VolumeDesc& desc, int frames) {
    std::vector<FrameSettings> out;
    for (int f = 0; f < frames; ++f)
        out.push_back(orbit_frame(desc, 2 * 3.14159265358979 * f / frames));
    return out;
}

// Writes `volume` as a bricked file (.tsb, with its stored ranges) of `block_size` blocks under the
// temporary directory; returns its path.
std::string write_bricked(const render::VolumeSource& volume, render::Index3 block_size,
                          const std::string& name) {
    const std::string path = (std::filesystem::temp_directory_path() / name).string();
    render::BrickedWriter writer(path, volume.desc(), block_size);
    for (const render::BlockExtent& e : writer.layout().extents())
        writer.write_block(volume.load_block(e));
    writer.commit();
    return path;
}

// Counts load_block() calls, records which blocks they read, and can fail one block's reads.
class CountingSource : public render::VolumeSource {
  public:
    explicit CountingSource(const render::VolumeSource& inner) : inner_(inner) {}
    const render::VolumeDesc& desc() const override { return inner_.desc(); }
    render::BlockData load_block(const render::BlockExtent& e) const override {
        ++loads;
        {
            std::lock_guard lock(mutex_);
            read_.insert(e.id);
        }
        if (e.id == fail_block)
            throw InputError("test.raw: short read at byte 42 (block " + std::to_string(e.id) +
                             ")");
        return inner_.load_block(e);
    }
    std::optional<render::ValueRange> stored_range(const render::BlockExtent& e) const override {
        return inner_.stored_range(e);
    }
    std::optional<std::vector<render::ValueRange>> stored_macro_ranges(
        const render::BlockExtent& e) const override {
        return inner_.stored_macro_ranges(e);
    }
    std::string name() const override { return "counting " + inner_.name(); }
    // The blocks read so far.
    std::set<std::int32_t> read() const {
        std::lock_guard lock(mutex_);
        return read_;
    }
    mutable std::atomic<int> loads{0};
    std::int32_t fail_block = -1;

  private:
    const render::VolumeSource& inner_;
    mutable std::mutex mutex_;
    mutable std::set<std::int32_t> read_;
};

}  // namespace

TEST_CASE(
    "offline frames equal in-situ frames exactly for every memory bound, rank and thread count",
    "[composite][offline]") {
    render::ProceduralVolume volume({{64, 64, 80}, {1, 1, 1}, render::ScalarType::UInt8});
    const render::Index3 bs{16, 16, 16};
    const std::vector<FrameSettings> frames = orbit(volume.desc(), 4);
    const int ranks = GENERATE(1, 3);
    const int threads = GENERATE(1, 2);
    CAPTURE(ranks, threads);
    ClusterRun insitu = test::run_cluster(volume, {ranks, threads, bs}, frames);
    const std::int64_t block = largest_block(volume.desc(), bs);
    // The blocks the transfer function leaves non-empty: the caches share where the bound is
    // short of them (FrameRenderer::share_cache).
    const render::BlockLayout layout(volume.desc(), bs);
    const render::TransferLut lut(frames[0].transfer_function, frames[0].step_world);
    std::int64_t non_empty = 0;
    for (const render::BlockExtent& e : layout.extents()) {
        const render::BlockData b = volume.load_block(e);
        if (!lut.is_transparent(b.range.min, b.range.max))
            non_empty += render::block_memory_bytes(e, volume.desc().type);
    }
    REQUIRE(6 * block < non_empty);
    REQUIRE(64 * block >= non_empty);
    // Replication 1: each rank reads its own blocks; ranks: any rank may read any block (as the
    // CLI renders offline), and under a bound the ranks' caches share as one node's
    // (BlockCache::share_node), so that ranks render blocks from each other's caches.
    for (std::int64_t bound : {std::int64_t(0), 64 * block, 6 * block, block}) {
        for (int io : {0, 2}) {
            if (bound > 0 && io == 0) continue;  // a bound needs I/O threads (tested below)
            for (int replication : {1, ranks}) {
                if (replication > 1 && bound == 0) continue;  // nothing is shared without a bound
                CAPTURE(bound / block, io, replication);
                test::ClusterConfig c{ranks, threads, bs};
                c.offline = true;
                c.max_block_memory = bound;
                c.io_threads = io;
                c.replication = replication;
                ClusterRun offline = test::run_cluster(volume, c, frames);
                for (size_t f = 0; f < frames.size(); ++f) {
                    CAPTURE(f);
                    REQUIRE(offline.frames[f] == insitu.frames[f]);
                    for (const FrameStats& st : offline.frame_stats[f]) {
                        if (bound > 0) CHECK(st.cache.peak_resident_bytes <= bound);
                    }
                }
                for (int r = 0; r < ranks; ++r) {
                    CAPTURE(r);
                    CHECK(offline.cache_shared[size_t(r)] ==
                          (ranks > 1 && replication > 1 && bound > 0 && bound < non_empty));
                }
            }
        }
    }
}

TEST_CASE(
    "a bricked copy renders offline exactly like the in-situ original and reads no empty block",
    "[composite][offline]") {
    render::ProceduralVolume volume({{64, 64, 80}, {1, 1, 1}, render::ScalarType::UInt8});
    const render::Index3 bs{16, 16, 16};
    const std::string path = write_bricked(volume, bs, "tessera_offline_test.tsb");
    render::BrickedVolume bricked(path);
    CountingSource counting(bricked);
    const std::vector<FrameSettings> frames = orbit(volume.desc(), 1);
    ClusterRun insitu = test::run_cluster(volume, {2, 2, bs}, frames);
    test::ClusterConfig c{2, 2, bs};
    c.offline = true;
    c.io_threads = 1;
    ClusterRun offline = test::run_cluster(counting, c, frames);
    REQUIRE(offline.frames[0] == insitu.frames[0]);
    // Ranges come from the header: only blocks the frame may render are read (by its loads or
    // its prefetch), each once, never an empty one.
    std::int64_t reads = 0;
    for (const FrameStats& st : offline.frame_stats[0]) {
        CHECK(st.cache.misses == st.cache.loads);
        reads += st.cache.loads + st.cache.prefetches;
    }
    render::TransferLut lut(frames[0].transfer_function, frames[0].step_world);
    render::BlockLayout layout(volume.desc(), bs);
    int empty = 0;
    for (const render::BlockExtent& e : layout.extents()) {
        auto r = bricked.stored_range(e);
        REQUIRE(r);
        empty += lut.is_transparent(r->min, r->max);
    }
    REQUIRE(empty > 0);
    CHECK(counting.loads.load() == reads);
    CHECK(reads <= layout.num_blocks() - empty);
    std::remove(path.c_str());
}

TEST_CASE(
    "blocks stay resident between frames when they fit, and are evicted and reloaded when not",
    "[composite][offline]") {
    render::ProceduralVolume volume({{64, 64, 80}, {1, 1, 1}, render::ScalarType::UInt8});
    const render::Index3 bs{16, 16, 16};
    const std::vector<FrameSettings> frames = orbit(volume.desc(), 6);
    test::ClusterConfig c{1, 2, bs};
    c.offline = true;
    c.io_threads = 1;
    // No bound: the range pass loads every block once and nothing is read again.
    CountingSource all(volume);
    ClusterRun unbounded = test::run_cluster(all, c, frames);
    const int blocks = render::BlockLayout(volume.desc(), bs).num_blocks();
    CHECK(all.loads.load() == blocks);
    for (const auto& per_rank : unbounded.frame_stats) CHECK(per_rank[0].cache.misses == 0);
    // A bound of a few blocks: misses, evictions, and (from frame 1 on) prefetches within it.
    c.max_block_memory = 8 * largest_block(volume.desc(), bs);
    CountingSource some(volume);
    ClusterRun bounded = test::run_cluster(some, c, frames);
    std::int64_t misses = 0, evictions = 0, hits = 0;
    for (const auto& per_rank : bounded.frame_stats) {
        misses += per_rank[0].cache.misses;
        evictions += per_rank[0].cache.evictions;
        hits += per_rank[0].cache.hits;
        CHECK(per_rank[0].cache.peak_resident_bytes <= c.max_block_memory);
    }
    CHECK(misses > 0);
    CHECK(evictions > 0);
    CHECK(hits > 0);
    for (size_t f = 0; f < frames.size(); ++f) REQUIRE(bounded.frames[f] == unbounded.frames[f]);
}

TEST_CASE("the next frame's blocks are prefetched while a frame renders", "[composite][offline]") {
    render::ProceduralVolume volume({{64, 64, 80}, {1, 1, 1}, render::ScalarType::UInt8});
    const render::Index3 bs{16, 16, 16};
    const std::string path = write_bricked(volume, bs, "tessera_prefetch_test.tsb");
    render::BrickedVolume bricked(path);
    CountingSource counting(bricked);
    // Two close-up views of different parts of the plume: frame 1 needs blocks frame 0 did not.
    FrameSettings a = orbit_frame(volume.desc(), 0.3), b = orbit_frame(volume.desc(), 2.5);
    for (FrameSettings* s : {&a, &b}) s->camera.fov_deg = 12;
    a.camera.look_at = {32, 32, 20};
    b.camera.look_at = {32, 32, 60};
    render::BlockLayout layout(volume.desc(), bs);
    std::vector<std::int32_t> owners(static_cast<size_t>(layout.num_blocks()), 0);
    composite::InProcessHub hub(1);
    runtime::Scheduler scheduler({2, true, 1});
    static render::EmbreeDevice device;
    FrameRenderer renderer(layout, owners, counting, 0, hub.endpoint(0), scheduler, device, 0);
    FrameResult first = renderer.render_frame(0, a, &b);
    renderer.wait_for_prefetch();
    FrameResult second = renderer.render_frame(1, b);
    const std::int64_t prefetched = first.stats.cache.prefetches + second.stats.cache.prefetches;
    CAPTURE(first.stats.cache.misses, second.stats.cache.hits, second.stats.cache.misses,
            prefetched);
    CHECK(prefetched > 0);
    CHECK(second.stats.cache.misses == 0);  // everything frame 1 needed was read ahead
    CHECK(counting.loads.load() == first.stats.cache.misses + prefetched);
    // And the frames are the in-situ frames.
    ClusterRun insitu = test::run_cluster(volume, {1, 1, bs}, std::vector<FrameSettings>{a, b});
    CHECK(first.rgba == insitu.frames[0]);
    CHECK(second.rgba == insitu.frames[1]);
    std::remove(path.c_str());
}

TEST_CASE(
    "with tile stealing a rank also reads ahead the blocks of tiles it may steal, in room "
    "its own blocks leave",
    "[composite][offline][tile_stealing]") {
    render::ProceduralVolume volume({{64, 64, 80}, {1, 1, 1}, render::ScalarType::UInt8});
    const render::Index3 bs{16, 16, 16};
    const std::string path = write_bricked(volume, bs, "tessera_steal_read_ahead_test.tsb");
    render::BrickedVolume bricked(path);  // stored ranges: no block is read to learn them
    const int ranks = GENERATE(2, 3);
    CAPTURE(ranks);
    // The same view twice: frame 1 needs exactly the blocks frame 0 did.
    struct Run {
        std::vector<std::set<std::int32_t>> read;
        ClusterRun frames;
    };
    auto run = [&](bool stealing, std::int64_t bound) {
        FrameSettings s = orbit_frame(volume.desc(), 0.7);
        s.tile_stealing = stealing;
        test::ClusterConfig c{ranks, 1, bs};
        c.offline = true;
        c.io_threads = 1;  // reads the queued prefetches lowest key first
        c.replication = ranks;  // any rank may read any block, as offline in the CLI
        c.max_block_memory = bound;
        c.drain_prefetch = true;  // frame 0's prefetch is all read before frame 1 begins
        // Private caches, as on ranks of different nodes (one node's ranks borrow instead).
        c.node_shared_blocks = false;
        std::vector<std::unique_ptr<CountingSource>> sources;
        for (int r = 0; r < ranks; ++r) {
            sources.push_back(std::make_unique<CountingSource>(bricked));
            c.rank_sources.push_back(sources.back().get());
        }
        Run out;
        out.frames = test::run_cluster(bricked, c, std::vector<FrameSettings>{s, s});
        for (const auto& source : sources) out.read.push_back(source->read());
        return out;
    };
    const Run without = run(false, 0);
    const Run with = run(true, 0);
    size_t extra = 0;
    for (size_t r = 0; r < size_t(ranks); ++r) {
        CAPTURE(r, without.read[r].size(), with.read[r].size());
        // Its own blocks, and more: some of the other ranks' (their last tiles').
        CHECK(std::includes(with.read[r].begin(), with.read[r].end(), without.read[r].begin(),
                            without.read[r].end()));
        for (std::int32_t id : with.read[r]) {
            if (without.read[r].count(id)) continue;
            CAPTURE(id);
            bool others = false;
            for (size_t o = 0; o < size_t(ranks); ++o)
                others |= o != r && without.read[o].count(id);
            CHECK(others);
        }
        extra += with.read[r].size() - without.read[r].size();
    }
    CHECK(extra > 0);
    for (size_t f = 0; f < 2; ++f) CHECK(with.frames.frames[f] == without.frames.frames[f]);
    // Under a bound that fits the larger part and no more: what it reads ahead takes only room,
    // so the second frame finds every block of its own resident.
    std::int64_t bound = 0;
    for (const FrameStats& st : without.frames.frame_stats[1])
        bound = std::max(bound, st.cache.peak_resident_bytes);
    const Run bounded = run(true, bound);
    size_t bounded_extra = 0;
    for (size_t r = 0; r < size_t(ranks); ++r) {
        CAPTURE(r, bound);
        const FrameStats& second = bounded.frames.frame_stats[1][r];
        CHECK(second.cache.misses == 0);
        CHECK(second.cache.peak_resident_bytes <= bound);
        CHECK(std::includes(bounded.read[r].begin(), bounded.read[r].end(), without.read[r].begin(),
                            without.read[r].end()));
        bounded_extra += bounded.read[r].size() - without.read[r].size();
    }
    CHECK(bounded_extra <= extra);
    for (size_t f = 0; f < 2; ++f) CHECK(bounded.frames.frames[f] == without.frames.frames[f]);
    std::remove(path.c_str());
}

TEST_CASE("a bound smaller than one block is an input error naming the key and both sizes",
          "[composite][offline]") {
    render::ProceduralVolume volume({{64, 64, 80}, {1, 1, 1}, render::ScalarType::UInt8});
    test::ClusterConfig c{1, 1, {32, 32, 32}};
    c.offline = true;
    c.io_threads = 1;
    c.max_block_memory = 1000;
    try {
        test::run_cluster(volume, c, orbit(volume.desc(), 1));
        FAIL("no exception");
    } catch (const InputError& e) {
        const std::string what = e.what();
        CAPTURE(what);
        CHECK(what.find("runtime.max_block_memory = 1000 bytes") != std::string::npos);
        CHECK(what.find("is less than one block: block 0") != std::string::npos);
    }
}

TEST_CASE("a memory bound without I/O threads is refused naming both settings",
          "[composite][offline]") {
    render::ProceduralVolume volume({{64, 64, 80}, {1, 1, 1}, render::ScalarType::UInt8});
    test::ClusterConfig c{1, 2, {16, 16, 16}};
    c.offline = true;
    c.max_block_memory = 1 << 24;
    c.io_threads = 0;
    CHECK_THROWS_WITH(
        test::run_cluster(volume, c, orbit(volume.desc(), 1)),
        Catch::Contains("runtime.max_block_memory = 16777216 bytes needs runtime.io_threads >= 1"));
}

TEST_CASE("a block that cannot be read fails the offline frame with the reader's message",
          "[composite][offline]") {
    render::ProceduralVolume volume({{64, 64, 80}, {1, 1, 1}, render::ScalarType::UInt8});
    const std::string path = write_bricked(volume, {16, 16, 16}, "tessera_offline_fail.tsb");
    render::BrickedVolume bricked(path);
    CountingSource failing(bricked);
    // A block in the middle of the plume: visible and not empty.
    render::BlockLayout layout(volume.desc(), {16, 16, 16});
    failing.fail_block = layout.id_of({2, 2, 2});
    const int ranks = GENERATE(1, 2);
    test::ClusterConfig c{ranks, 2, {16, 16, 16}};
    c.offline = true;
    c.io_threads = 1;
    CHECK_THROWS_WITH(test::run_cluster(failing, c, orbit(volume.desc(), 2)),
                      Catch::Contains("short read") || Catch::Contains("failed"));
    std::remove(path.c_str());
}
