// The MPI transport (composite/mpi_transport.h) under real MPI: run by ctest as mpirun -np 2
// and 3. What its statistics and trace promise, checked at the moment a caller can read them.

#include "composite/mpi_transport.h"

#include <mpi.h>
#include <catch2/catch.hpp>

#include <atomic>
#include <chrono>
#include <thread>
#include <vector>

using namespace tessera;
using namespace tessera::composite;

namespace {

// A tile of w x h pixels for `frame`, the shape FrameRenderer sends to the output rank.
Message tile_message(int frame, int tile, int w, int h) {
    render::PartialImage image(render::Rect{0, 0, w, h});
    for (size_t i = 0; i < image.rgba.size(); ++i) image.rgba[i] = float(i % 7) * 0.125f;
    return Message::tile_image(frame, tile, std::move(image));
}

// Waits (sleeping) until `done` holds, at most `limit`.
template <typename Pred>
bool wait_until(Pred done, std::chrono::seconds limit = std::chrono::seconds(30)) {
    const auto end = std::chrono::steady_clock::now() + limit;
    while (!done()) {
        if (std::chrono::steady_clock::now() > end) return false;
        std::this_thread::sleep_for(std::chrono::milliseconds(1));
    }
    return true;
}

}  // namespace

// The statistics are read right after the last frame, when the progress agent may not have
// posted that frame's last messages yet (issue 12: tiles put one-sided were counted only when
// posted, so --stats missed them whenever the agent was late). So every byte must be counted by
// the time send() returns. Empty tiles (0 pixels, a 44-byte header) are what the race lost.
TEST_CASE("bytes_sent and packets_sent count a message as soon as send() returns",
          "[composite][mpi_transport]") {
    const bool one_sided = GENERATE(true, false);
    constexpr int kWidth = 64, kHeight = 48;
    MpiTransport transport(0, one_sided ? std::size_t(kWidth) * kHeight * 4 : 0, 0);
    const int rank = transport.rank(), size = transport.num_ranks();
    REQUIRE(size >= 2);
    const int frame = one_sided ? 0 : 1;
    // Senders (rank > 0) send these to the output rank 0, the way tiles travel.
    const std::vector<std::pair<int, int>> shapes = {{0, 0},   {16, 16}, {0, 0},
                                                     {64, 48}, {1, 1},   {0, 0}};
    transport.frame_begun();  // messages are taken in inside frames
    std::atomic<int> received{0};
    transport.set_handler([&](Message&& m) {
        CHECK(m.frame == frame);
        received.fetch_add(1);
    });
    if (rank == 0) {
        float* frame_buffer =
            one_sided ? transport.open_frame_buffer(frame, kWidth, kHeight) : nullptr;
        CHECK((frame_buffer != nullptr) == one_sided);
    }
    MPI_Barrier(MPI_COMM_WORLD);  // the frame buffer is open before any tile is sent
    if (rank > 0) {
        const TransportStats before = transport.stats();
        std::int64_t expected = 0;
        for (size_t i = 0; i < shapes.size(); ++i) {
            Message m = tile_message(frame, int(i), shapes[i].first, shapes[i].second);
            expected += static_cast<std::int64_t>(encoded_size(m));
            transport.send(0, std::move(m));
            // No wait: this is where the old count lost the bytes the agent had not posted yet.
            const TransportStats now = transport.stats();
            CAPTURE(one_sided, i);
            CHECK(now.bytes_sent - before.bytes_sent == expected);
            CHECK(now.messages_sent - before.messages_sent == std::int64_t(i + 1));
        }
    } else {
        const int expected = static_cast<int>(shapes.size()) * (size - 1);
        CHECK(wait_until([&] { return received.load() == expected; }));
        if (one_sided) transport.close_frame_buffer(frame);
        CHECK(transport.stats().messages_received == expected);
    }
    MPI_Barrier(MPI_COMM_WORLD);
    transport.frame_ended();
    transport.clear_handler();
}

// The trace's send events and the statistics describe the same bytes: once the agent has posted
// everything (here: once the receiver has it all), the events add up to exactly bytes_sent.
TEST_CASE("the progress lane's send events add up to bytes_sent", "[composite][mpi_transport]") {
    MpiTransport transport(0, std::size_t(32) * 32 * 4, 0);
    transport.enable_trace();
    transport.frame_begun();
    const int rank = transport.rank(), size = transport.num_ranks();
    std::atomic<int> received{0};
    transport.set_handler([&](Message&&) { received.fetch_add(1); });
    if (rank == 0) transport.open_frame_buffer(3, 32, 32);
    MPI_Barrier(MPI_COMM_WORLD);
    // Every rank sends rays to continue to its successor; the others send tiles to rank 0.
    transport.send(
        (rank + 1) % size,
        Message::continuation(3, 0, {1}, render::PartialImage(render::Rect{2, 3, 9, 11})));
    if (rank > 0) transport.send(0, tile_message(3, rank, 32, 32));
    const int expected = 1 + (rank == 0 ? size - 1 : 0);
    CHECK(wait_until([&] { return received.load() == expected; }));
    if (rank == 0) transport.close_frame_buffer(3);
    MPI_Barrier(MPI_COMM_WORLD);  // every message was received, so every send was posted
    std::int64_t traced = 0;
    int sends = 0;
    for (const runtime::TraceEvent& e : transport.take_trace()) {
        if (e.info.kind != runtime::TaskKind::Send) continue;
        traced += e.bytes;
        ++sends;
    }
    CHECK(sends == transport.stats().messages_sent);
    CHECK(traced == transport.stats().bytes_sent);
    transport.frame_ended();
    transport.clear_handler();
}

// After drain() every message any rank sent is counted by its receiver as well: late messages
// (a cancel racing with the end of a frame) are counted before the statistics are read.
TEST_CASE("after drain() the ranks' sent and received counts add up",
          "[composite][mpi_transport]") {
    MpiTransport transport(0, 0, 0);
    const int rank = transport.rank(), size = transport.num_ranks();
    transport.set_handler([](Message&&) {});
    // Every rank sends to every other rank: cancels (header only) and rays to continue.
    for (int dest = 0; dest < size; ++dest) {
        if (dest == rank) continue;
        for (int i = 0; i < 20; ++i) {
            transport.send(
                dest, i % 2 ? Message::cancel(0, i, {0, 1})
                            : Message::continuation(0, i, {1}, render::PartialImage({0, 0, i, 3})));
        }
    }
    transport.drain();  // no wait for delivery before it: it must do the waiting
    const TransportStats s = transport.stats();
    std::int64_t mine[4] = {s.bytes_sent, s.bytes_received, s.messages_sent, s.messages_received};
    std::int64_t sums[4] = {0, 0, 0, 0};
    MPI_Allreduce(mine, sums, 4, MPI_INT64_T, MPI_SUM, MPI_COMM_WORLD);
    CHECK(sums[0] == sums[1]);
    CHECK(sums[2] == sums[3]);
    CHECK(sums[2] == std::int64_t(size) * (size - 1) * 20);
    transport.clear_handler();
}

// Between frames an idle renderer costs nothing: with nothing in flight the progress agent
// blocks until there is work, instead of polling every 200 us - 2 ms (issue 15). A message sent
// to a rank between its frames waits in MPI until that rank begins a frame.
TEST_CASE("between frames the progress agent blocks until there is work",
          "[composite][mpi_transport]") {
    MpiTransport transport(0, 0, 0);
    const int rank = transport.rank();
    REQUIRE(transport.num_ranks() >= 2);
    std::atomic<int> received{0};
    transport.set_handler([&](Message&&) { received.fetch_add(1); });
    transport.all_gather({});  // every agent has started and gone idle
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
    const std::int64_t before = transport.agent_wakeups();
    if (rank == 1) transport.send(0, tile_message(3, 0, 4, 4));
    std::this_thread::sleep_for(std::chrono::milliseconds(300));
    if (rank == 0) {
        // Not a timing bound: an agent that polled would have taken the message in by now.
        CHECK(transport.agent_wakeups() - before <= 2);  // spurious wake-ups aside
        CHECK(received.load() == 0);
        transport.frame_begun();
        CHECK(wait_until([&] { return received.load() == 1; }));
        transport.frame_ended();
    }
    transport.drain();
}

// MPI counts are int: past 2^31 - 1 bytes a message goes as one element of a derived datatype
// and the receiver sizes it with MPI_Get_elements_x (issue 17). Tagged [large]: about 8 GiB of
// memory between the two ranks, so ctest runs these apart, at np 2 (mpi.transport_large).
TEST_CASE("a message of more than 2 GiB arrives whole", "[composite][mpi_transport][large]") {
    MpiTransport transport(0, 0, 0);
    const int rank = transport.rank();
    REQUIRE(transport.num_ranks() >= 2);
    constexpr int kWidth = 16384, kHeight = 8200;  // 2.15e9 bytes of pixels: past INT_MAX
    transport.frame_begun();
    std::atomic<int> received{0};
    std::atomic<bool> whole{false};
    transport.set_handler([&](Message&& m) {
        bool ok = m.image.rect == render::Rect{0, 0, kWidth, kHeight} &&
                  m.image.rgba.size() == size_t(kWidth) * kHeight * 4;
        // Spot checks over the whole payload (the pattern tile_message writes).
        for (size_t i = 0; ok && i < m.image.rgba.size(); i += 999983) {
            ok = m.image.rgba[i] == float(i % 7) * 0.125f;
        }
        ok = ok && m.image.rgba.back() == float((m.image.rgba.size() - 1) % 7) * 0.125f;
        whole = ok;
        received.fetch_add(1);
    });
    MPI_Barrier(MPI_COMM_WORLD);
    if (rank == 1) {
        Message m = tile_message(0, 3, kWidth, kHeight);
        REQUIRE(encoded_size(m) > std::size_t(std::numeric_limits<int>::max()));
        transport.send(0, std::move(m));
    }
    if (rank == 0) {
        // Filling, encoding, moving and decoding 2 GiB takes seconds to tens of seconds on a
        // busy 2-core host (first touch of fresh pages): a bound, not a time being measured.
        CHECK(wait_until([&] { return received.load() == 1; }, std::chrono::seconds(240)));
        CHECK(whole.load());
        CHECK(transport.stats().bytes_received > std::numeric_limits<int>::max());
    }
    transport.drain();
    transport.frame_ended();
    transport.clear_handler();
}

TEST_CASE("all_gather of more than 2 GiB in all gives every rank every rank's bytes",
          "[composite][mpi_transport][large]") {
    MpiTransport transport(0, 0, 0);
    const int rank = transport.rank(), size = transport.num_ranks();
    // Rank 1 gives 2^31 + 5 bytes, the others a few: the total passes INT_MAX.
    const std::size_t big = (std::size_t(1) << 31) + 5;
    std::vector<std::byte> mine(rank == 1 ? big : std::size_t(rank) + 3);
    for (std::size_t i = 0; i < mine.size(); i += 4093) mine[i] = std::byte(i % 251 + rank);
    mine.back() = std::byte(77 + rank);
    const std::vector<std::vector<std::byte>> all = transport.all_gather(mine);
    REQUIRE(all.size() == size_t(size));
    for (int r = 0; r < size; ++r) {
        const auto& got = all[size_t(r)];
        CAPTURE(r);
        REQUIRE(got.size() == (r == 1 ? big : std::size_t(r) + 3));
        CHECK(got.back() == std::byte(77 + r));
        bool ok = true;
        for (std::size_t i = 0; ok && i + 1 < got.size(); i += 4093) {
            ok = got[i] == std::byte(i % 251 + r);
        }
        CHECK(ok);
    }
}

// Frame reports (the measured load balancing): every rank gets every rank's values of a frame,
// in rank order, two frames after posting them, with frames left untaken completed by the
// destructor; a frame that was not posted gives nothing.
TEST_CASE("frame reports reach every rank, by rank, without a barrier",
          "[composite][mpi_transport]") {
    MpiTransport transport(0, 0, 0);
    const int rank = transport.rank(), size = transport.num_ranks();
    REQUIRE(size >= 2);
    CHECK(transport.take_frame_reports(-2).empty());
    constexpr int kFrames = 6;
    for (int f = 0; f < kFrames; ++f) {
        transport.post_frame_report(f, {double(rank), double(f), 0.5 * rank + f});
        if (f < 2) continue;
        const std::vector<std::vector<double>> all = transport.take_frame_reports(f - 2);
        REQUIRE(all.size() == size_t(size));
        for (int q = 0; q < size; ++q) {
            CAPTURE(f, q);
            CHECK(all[size_t(q)] == std::vector<double>{double(q), double(f - 2), 0.5 * q + f - 2});
        }
        CHECK(transport.take_frame_reports(f - 2).empty());  // taken once
    }
    // Frames kFrames - 2 and kFrames - 1 stay posted: the destructor completes them.
}

// Transport::taken: a rank reads from its own window which of its slots another rank claimed in
// a frame, and that its own claims and other frames' do not count.
TEST_CASE("taken: a rank sees which of its slots another rank claimed in the frame",
          "[composite][mpi_transport]") {
    MpiTransport transport(0, 0, 0);
    const int rank = transport.rank(), size = transport.num_ranks();
    REQUIRE(size >= 2);
    constexpr int kSlots = 64;
    const int next = (rank + 1) % size;
    for (int f = 0; f < 3; ++f) {
        transport.begin_claims(f);
        MPI_Barrier(MPI_COMM_WORLD);  // every rank has begun frame f
        // The next rank's slots 3k + f are taken here; this rank claims its own slots 3k + 1 + f
        // first, so the next rank's claims of those lose.
        for (int s = f + 1; s < kSlots; s += 3)
            CHECK(transport.claim(rank, s, f) == Transport::Claim::Won);
        MPI_Barrier(MPI_COMM_WORLD);
        for (int s = f; s < kSlots; s += 3) {
            CHECK(transport.claim(next, s, f) == Transport::Claim::Won);
            CHECK(transport.claim(next, s + 1 < kSlots ? s + 1 : s, f) != Transport::Claim::Won);
        }
        MPI_Barrier(MPI_COMM_WORLD);  // every claim of frame f is made
        for (int s = 0; s < kSlots; ++s) {
            CAPTURE(f, s);
            CHECK(transport.taken(s, f) == (s % 3 == f % 3));
            CHECK(!transport.taken(s, f + 1));
        }
        MPI_Barrier(MPI_COMM_WORLD);  // checked before frame f + 1 begins
    }
}

// Tile stealing's claims (Transport::claim): every rank claims every slot of every rank, two
// threads each, in orders of their own; per frame each slot has exactly one winner, and a
// claim that lost to the holder says so.
TEST_CASE("claims: one winner per slot and frame, from any thread of any rank",
          "[composite][mpi_transport]") {
    MpiTransport transport(0, 0, 0);
    const int rank = transport.rank(), size = transport.num_ranks();
    REQUIRE(size >= 2);
    REQUIRE(transport.claim_slots() >= 64);
    constexpr int kSlots = 64, kFrames = 5, kThreads = 2;
    const int all = size * kSlots;
    std::vector<int> wins(size_t(all) * kFrames, 0);
    std::atomic<int> wrong{0};
    for (int f = 0; f < kFrames; ++f) {
        transport.begin_claims(f);
        MPI_Barrier(MPI_COMM_WORLD);  // every rank has begun frame f
        std::vector<std::thread> threads;
        for (int t = 0; t < kThreads; ++t) {
            threads.emplace_back([&, t] {
                for (int i = t; i < all; i += kThreads) {
                    const int k = (i + rank * 29 + f * 7) % all;
                    const int holder = k / kSlots;
                    const Transport::Claim c = transport.claim(holder, k % kSlots, f);
                    if (c == Transport::Claim::NotYet) ++wrong;
                    if (c == Transport::Claim::Won) ++wins[size_t(f) * all + size_t(k)];
                    // The holder never learns that it claimed before itself.
                    if (holder == rank && c == Transport::Claim::ByHolder) ++wrong;
                }
            });
        }
        for (std::thread& th : threads) th.join();
        MPI_Barrier(MPI_COMM_WORLD);  // every claim of frame f before any of f + 1
    }
    CHECK(wrong == 0);
    std::vector<int> total(wins.size(), 0);
    MPI_Allreduce(wins.data(), total.data(), int(wins.size()), MPI_INT, MPI_SUM, MPI_COMM_WORLD);
    for (size_t i = 0; i < total.size(); ++i) {
        CAPTURE(i);
        REQUIRE(total[i] == 1);
    }
}
