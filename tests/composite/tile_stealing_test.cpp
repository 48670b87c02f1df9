// Tile stealing (frame_renderer.h): a rank whose workers run out of work takes whole tiles that
// another rank was assigned and has not started, by a claim on that rank's slot for the tile
// (Transport::claim). The frame must not change, and every tile must be rendered exactly once.

#include "local_cluster.h"

#include "composite/in_process_transport.h"
#include "render/procedural_volume.h"

#include <catch2/catch.hpp>

#include <array>
#include <atomic>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <memory>
#include <mutex>
#include <numeric>
#include <thread>

namespace tessera::composite {
namespace {

using Claim = Transport::Claim;

// Every call forwarded to `inner`, except claim(), which a test may hold back or watch.
class ForwardingTransport : public Transport {
  public:
    explicit ForwardingTransport(Transport& inner) : inner_(inner) {}
    int rank() const override { return inner_.rank(); }
    int num_ranks() const override { return inner_.num_ranks(); }
    void set_handler(Handler handler) override { inner_.set_handler(std::move(handler)); }
    void clear_handler() override { inner_.clear_handler(); }
    void send(int dest, Message&& message) override { inner_.send(dest, std::move(message)); }
    std::vector<std::vector<std::byte>> all_gather(const std::vector<std::byte>& mine) override {
        return inner_.all_gather(mine);
    }
    std::vector<int> node_ranks() const override { return inner_.node_ranks(); }
    std::unique_ptr<NodeMemory> allocate_node_memory(std::size_t bytes) override {
        return inner_.allocate_node_memory(bytes);
    }
    void abort_job(const std::string& message, int exit_code) override {
        inner_.abort_job(message, exit_code);
    }
    bool job_failed() const override { return inner_.job_failed(); }
    TransportStats stats() const override { return inner_.stats(); }
    void drain() override { inner_.drain(); }
    int claim_slots() const override { return inner_.claim_slots(); }
    void begin_claims(int frame) override { inner_.begin_claims(frame); }
    Claim claim(int holder, int slot, int frame) override {
        return inner_.claim(holder, slot, frame);
    }
    bool taken(int slot, int frame) override { return inner_.taken(slot, frame); }

  protected:
    Transport& inner_;
};

// Rank 0 may not start any tile of its own until rank 1 has taken one of rank 0's (or a minute
// passed, which the test then reports): so a tile is stolen whatever the timing.
struct HeldBack {
    std::mutex mutex;
    std::condition_variable cv;
    bool taken = false;
};

class HoldingTransport : public ForwardingTransport {
  public:
    HoldingTransport(Transport& inner, HeldBack& held) : ForwardingTransport(inner), held_(held) {}
    Claim claim(int holder, int slot, int frame) override {
        if (rank() == 0 && holder == 0) {
            std::unique_lock lock(held_.mutex);
            held_.cv.wait_for(lock, std::chrono::minutes(1), [&] { return held_.taken; });
        }
        const Claim c = inner_.claim(holder, slot, frame);
        if (rank() == 1 && holder == 0 && c == Claim::Won) {
            std::lock_guard lock(held_.mutex);
            held_.taken = true;
            held_.cv.notify_all();
        }
        return c;
    }

  private:
    HeldBack& held_;
};

// Reads of rank 0's blocks take 0-3 ms (pseudo-random from the block and the count of reads
// so far, so the delays differ run to run), so that its chains wait for blocks further along
// while a thief is idle.
class SlowSource : public render::VolumeSource {
  public:
    explicit SlowSource(const render::VolumeSource& inner) : inner_(inner) {}
    const render::VolumeDesc& desc() const override { return inner_.desc(); }
    render::BlockData load_block(const render::BlockExtent& e) const override {
        const unsigned n = reads_++;
        std::this_thread::sleep_for(std::chrono::microseconds((e.id * 7919u + n * 104729u) % 3000));
        return inner_.load_block(e);
    }
    std::string name() const override { return "slow " + inner_.name(); }

  private:
    const render::VolumeSource& inner_;
    mutable std::atomic<unsigned> reads_{0};
};

}  // namespace

TEST_CASE("a slot is won by its frame's first claim; later ones learn if its holder claimed it",
          "[composite][tile_stealing]") {
    InProcessHub hub(3);
    Transport& r0 = hub.endpoint(0);
    Transport& r1 = hub.endpoint(1);
    Transport& r2 = hub.endpoint(2);
    REQUIRE(r0.claim_slots() > 0);
    // Not before the holder has begun the frame.
    CHECK(r1.claim(0, 5, 0) == Claim::NotYet);
    for (Transport* r : {&r0, &r1, &r2}) r->begin_claims(0);
    // Taken by another rank first.
    CHECK(r1.claim(0, 5, 0) == Claim::Won);
    CHECK(r2.claim(0, 5, 0) == Claim::ByOther);
    CHECK(r0.claim(0, 5, 0) == Claim::ByOther);
    // The holder has claimed it now (too late): its work has come this far.
    CHECK(r2.claim(0, 5, 0) == Claim::ByHolder);
    // By its holder first.
    CHECK(r0.claim(0, 6, 0) == Claim::Won);
    CHECK(r1.claim(0, 6, 0) == Claim::ByHolder);
    CHECK(r2.claim(0, 6, 0) == Claim::ByHolder);
    // Slots are the holder's: rank 1's slot 5 is another one.
    CHECK(r0.claim(1, 5, 0) == Claim::Won);
    // A later frame finds every slot free, and skipped frames change nothing.
    CHECK(r0.claim(0, 5, 1) == Claim::Won);
    // A rank a frame ahead of the holder takes nothing of that frame: the holder's claims of
    // the frame before (here slot 7 of frame 0, which it has not claimed) must still win.
    CHECK(r2.claim(0, 7, 1) == Claim::NotYet);
    CHECK(r0.claim(0, 7, 0) == Claim::Won);
    r0.begin_claims(3);
    CHECK(r2.claim(0, 6, 3) == Claim::Won);
    CHECK(r0.claim(0, 6, 3) == Claim::ByOther);
    CHECK(r0.claim(0, 7, 3) == Claim::Won);
}

TEST_CASE("concurrent claims of a slot: exactly one wins each frame",
          "[composite][tile_stealing]") {
    constexpr int kRanks = 4, kSlots = 64, kFrames = 20;
    InProcessHub hub(kRanks);
    std::vector<std::vector<int>> wins(kRanks, std::vector<int>(size_t(kRanks) * kSlots, 0));
    for (int f = 0; f < kFrames; ++f) {
        for (int r = 0; r < kRanks; ++r) hub.endpoint(r).begin_claims(f);
        std::vector<std::thread> threads;
        for (int r = 0; r < kRanks; ++r) {
            threads.emplace_back([&, r] {
                for (int i = 0; i < kRanks * kSlots; ++i) {
                    const int k = (i + r * 37) % (kRanks * kSlots);  // each its own order
                    if (hub.endpoint(r).claim(k / kSlots, k % kSlots, f) == Claim::Won)
                        ++wins[size_t(r)][size_t(k)];
                }
            });
        }
        for (std::thread& t : threads) t.join();
    }
    for (int k = 0; k < kRanks * kSlots; ++k) {
        int total = 0;
        for (int r = 0; r < kRanks; ++r) total += wins[size_t(r)][size_t(k)];
        CAPTURE(k);
        CHECK(total == kFrames);
    }
}

TEST_CASE("a rank takes tiles another has not started, and the frame stays the same",
          "[composite][tile_stealing]") {
    render::ProceduralVolume volume({{96, 80, 72}, {1, 1, 1}, render::ScalarType::UInt8});
    const render::Index3 bs{32, 32, 32};
    // Even tiles of 16 pixels, and tiles of 32 of which the heavy ones at the end of each rank's
    // part are split (split_heavy_tiles): the tiles a thief takes first.
    for (const auto& [width, height, tile] : {std::array<int, 3>{192, 144, 16}, {512, 384, 32}}) {
        const std::vector<FrameSettings> frames = {
            test::orbit_frame(volume.desc(), 0.7, width, height, tile, test::jet_tf()),
            test::orbit_frame(volume.desc(), 2.6, width, height, tile, test::jet_tf())};
        const test::ClusterRun reference = test::run_cluster(volume, {1, 1, bs}, frames);
        for (bool offline : {false, true}) {
            HeldBack held;
            test::ClusterConfig c{2, 1, bs};
            c.replication = 2;
            c.offline = offline;
            c.transport = [&](int, Transport& endpoint) -> std::unique_ptr<Transport> {
                return std::make_unique<HoldingTransport>(endpoint, held);
            };
            const test::ClusterRun run = test::run_cluster(volume, c, frames);
            test::ClusterConfig plain{2, 1, bs};
            plain.replication = 2;
            plain.offline = offline;
            std::vector<FrameSettings> fixed = frames;
            for (FrameSettings& s : fixed) s.tile_stealing = false;
            const test::ClusterRun without = test::run_cluster(volume, plain, fixed);
            CAPTURE(width, offline);
            CHECK(held.taken);
            CHECK((run.frame_stats[0][0].tiles_split > 0) == (tile == 32));
            // Frame 0 was held back (offline: every block was read at set-up, with no bound to
            // evict it, so a stolen tile finds its blocks resident); frame 1 may or may not steal.
            CHECK(run.frame_stats[0][1].tiles_stolen >= 1);
            for (size_t f = 0; f < frames.size(); ++f) {
                CAPTURE(f);
                CHECK(run.frames[f] == reference.frames[f]);
                CHECK(without.frames[f] == reference.frames[f]);
                const std::vector<FrameStats>& st = run.frame_stats[f];
                const std::vector<FrameStats>& ref = without.frame_stats[f];
                CHECK(ref[0].tiles_stolen + ref[1].tiles_stolen == 0);
                // Every position rendered or skipped once, wherever: the same samples in all.
                CHECK(st[0].samples + st[1].samples == ref[0].samples + ref[1].samples);
                // The estimate moves with the stolen tiles: the ranks' parts still sum to the
                // whole.
                CHECK(st[0].estimated_cost + st[1].estimated_cost ==
                      Approx(ref[0].estimated_cost + ref[1].estimated_cost).epsilon(1e-9));
            }
        }
    }
}

TEST_CASE("stealing under a memory bound with one rank reading slowly keeps every frame",
          "[composite][tile_stealing][offline]") {
    // 1 MiB holds every block, 96 KiB about a fifth of the visible ones. Under a bound each
    // render task pins one block, so a rank renders the front of its chains
    // while the blocks behind are read, and claims a tile only once the rest is on the node: a
    // thief may take a tile its holder has begun, whose work the holder then drops. Whatever
    // the timing, every tile is delivered once, by the rank that claimed it, and the frames do
    // not change.
    render::ProceduralVolume volume({{96, 80, 72}, {1, 1, 1}, render::ScalarType::UInt8});
    const render::Index3 bs{16, 16, 16};
    std::vector<FrameSettings> frames;
    for (double angle : {0.4, 1.1, 2.9, 4.6})
        frames.push_back(test::orbit_frame(volume.desc(), angle, 160, 120, 16, test::jet_tf()));
    const test::ClusterRun reference = test::run_cluster(volume, {1, 1, bs}, frames);
    const SlowSource slow(volume);
    for (int ranks : {2, 3}) {
        for (std::int64_t bound : {std::int64_t(1) << 20, std::int64_t(96) << 10}) {
            test::ClusterConfig c{ranks, 1, bs};
            c.offline = true;
            c.io_threads = 2;
            c.replication = ranks;  // any rank may read any block, as offline in the CLI
            c.max_block_memory = bound;
            c.rank_sources.assign(size_t(ranks), &volume);
            c.rank_sources[0] = &slow;
            const test::ClusterRun run = test::run_cluster(volume, c, frames);
            std::vector<FrameSettings> fixed = frames;
            for (FrameSettings& st : fixed) st.tile_stealing = false;
            test::ClusterConfig plain = c;
            plain.rank_sources.clear();
            const test::ClusterRun without = test::run_cluster(volume, plain, fixed);
            CAPTURE(ranks, bound);
            for (size_t f = 0; f < frames.size(); ++f) {
                CAPTURE(f);
                CHECK(run.frames[f] == reference.frames[f]);
                CHECK(without.frames[f] == reference.frames[f]);
                std::int64_t samples = 0, samples_without = 0;
                double cost = 0, cost_without = 0;
                for (const FrameStats& st : run.frame_stats[f]) {
                    samples += st.samples;
                    cost += st.estimated_cost;
                    CHECK(st.cache.peak_resident_bytes <= bound);
                }
                for (const FrameStats& st : without.frame_stats[f]) {
                    samples_without += st.samples;
                    cost_without += st.estimated_cost;
                }
                // A dropped begun tile's samples count where they were taken: never fewer.
                CHECK(samples >= samples_without);
                CHECK(cost == Approx(cost_without).epsilon(1e-9));
            }
        }
    }
}

TEST_CASE("stealing at 3 and 4 ranks with several workers keeps every frame",
          "[composite][tile_stealing]") {
    render::ProceduralVolume volume({{80, 72, 64}, {1, 1, 1}, render::ScalarType::UInt8});
    const render::Index3 bs{16, 16, 16};
    std::vector<FrameSettings> frames;
    for (double angle : {0.3, 1.9, 4.0})
        frames.push_back(test::orbit_frame(volume.desc(), angle, 128, 96, 16, test::jet_tf()));
    const test::ClusterRun reference = test::run_cluster(volume, {1, 1, bs}, frames);
    for (int ranks : {3, 4}) {
        for (int threads : {1, 2}) {
            test::ClusterConfig c{ranks, threads, bs};
            c.replication = ranks;
            const test::ClusterRun run = test::run_cluster(volume, c, frames);
            std::vector<FrameSettings> fixed = frames;
            for (FrameSettings& s : fixed) s.tile_stealing = false;
            const test::ClusterRun without = test::run_cluster(volume, c, fixed);
            CAPTURE(ranks, threads);
            for (size_t f = 0; f < frames.size(); ++f) {
                CAPTURE(f);
                CHECK(run.frames[f] == reference.frames[f]);
                std::int64_t samples = 0, samples_without = 0;
                for (const FrameStats& st : run.frame_stats[f]) samples += st.samples;
                for (const FrameStats& st : without.frame_stats[f]) samples_without += st.samples;
                CHECK(samples == samples_without);
            }
        }
    }
}

}  // namespace tessera::composite
