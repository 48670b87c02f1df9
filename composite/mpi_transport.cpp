#include "composite/mpi_transport.h"

#include "composite/detail/handler_slot.h"

#include "runtime/check.h"
#include "runtime/log.h"
#include "runtime/thread_name.h"

#include <mpi.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <chrono>
#include <condition_variable>
#include <cstdlib>
#include <cstring>
#include <deque>
#include <exception>
#include <limits>
#include <map>
#include <mutex>
#include <stdexcept>
#include <thread>

#include <sys/mman.h>
#include <sys/statvfs.h>

// glibc before 2.35 does not name them; kernels before 5.14 refuse them (populate_pages).
#ifndef MADV_POPULATE_READ
#define MADV_POPULATE_READ 22
#endif
#ifndef MADV_POPULATE_WRITE
#define MADV_POPULATE_WRITE 23
#endif

namespace tessera::composite {
namespace {

constexpr int kTagMessage = 7301;

std::string mpi_error(int code) {
    char text[MPI_MAX_ERROR_STRING];
    int length = 0;
    MPI_Error_string(code, text, &length);
    return std::string(text, static_cast<size_t>(length));
}

// Turns an MPI failure into an exception naming the call, the rank and the peer.
void check_mpi(int code, const char* call, int rank, int peer) {
    if (code != MPI_SUCCESS) {
        throw std::runtime_error(fmt::format("{} failed on rank {} (peer {}, tag {}): {}", call,
                                             rank, peer, kTagMessage, mpi_error(code)));
    }
}

// For teardown, where an exception cannot go: logs a failed call's error and goes on.
void report_mpi(int code, const char* call, int rank) {
    if (code == MPI_SUCCESS) return;
    logger("composite")->error("{} failed on rank {}: {}", call, rank, mpi_error(code));
}

std::atomic<bool> g_session_active{false};

// Completes a non-blocking request without burning a core: blocking MPI calls busy-poll, which
// on a shared node steals the CPU from ranks still rendering. Sleeps 50 us .. 2 ms between tests.
void wait_without_spinning(MPI_Request& request, const char* call, int rank) {
    auto sleep = std::chrono::microseconds(50);
    for (;;) {
        int done = 0;
        check_mpi(MPI_Test(&request, &done, MPI_STATUS_IGNORE), call, rank, -1);
        if (done) return;
        std::this_thread::sleep_for(sleep);
        sleep = std::min(sleep * 2, std::chrono::microseconds(2000));
    }
}

// A barrier over `comm` that waits asleep (see wait_without_spinning).
void barrier_without_spinning(MPI_Comm comm, int rank) {
    MPI_Request request;
    check_mpi(MPI_Ibarrier(comm, &request), "MPI_Ibarrier", rank, -1);
    wait_without_spinning(request, "MPI_Ibarrier", rank);
}

// `bytes` bytes as an MPI (count, datatype) pair whatever their number: MPI counts are int, so
// past INT_MAX bytes the buffer is described as one element of a derived type (blocks of
// kLargeChunk bytes and the remainder) instead of a count that would wrap. The type is freed by
// the destructor; MPI lets the operations that use it complete after that.
class ByteCount {
  public:
    static constexpr std::int64_t kLargeChunk = std::int64_t(1) << 30;

    ByteCount(std::int64_t bytes, int rank) {
        if (bytes <= std::numeric_limits<int>::max()) {
            count_ = static_cast<int>(bytes);
            return;
        }
        const std::int64_t chunks = bytes / kLargeChunk, rest = bytes % kLargeChunk;
        MPI_Datatype chunk, body;
        check_mpi(MPI_Type_contiguous(static_cast<int>(kLargeChunk), MPI_BYTE, &chunk),
                  "MPI_Type_contiguous", rank, -1);
        check_mpi(MPI_Type_contiguous(static_cast<int>(chunks), chunk, &body),
                  "MPI_Type_contiguous", rank, -1);
        if (rest > 0) {
            int lengths[2] = {1, static_cast<int>(rest)};
            MPI_Aint displacements[2] = {0, static_cast<MPI_Aint>(chunks * kLargeChunk)};
            MPI_Datatype types[2] = {body, MPI_BYTE};
            check_mpi(MPI_Type_create_struct(2, lengths, displacements, types, &type_),
                      "MPI_Type_create_struct", rank, -1);
            MPI_Type_free(&body);
        } else {
            type_ = body;
        }
        MPI_Type_free(&chunk);
        check_mpi(MPI_Type_commit(&type_), "MPI_Type_commit", rank, -1);
        count_ = 1;
        derived_ = true;
    }
    ~ByteCount() {
        if (derived_) MPI_Type_free(&type_);
    }
    ByteCount(const ByteCount&) = delete;
    ByteCount& operator=(const ByteCount&) = delete;

    int count() const { return count_; }
    MPI_Datatype type() const { return type_; }

  private:
    int count_ = 0;
    MPI_Datatype type_ = MPI_BYTE;
    bool derived_ = false;
};

}  // namespace

MpiSession::MpiSession(int* argc, char*** argv) {
    int initialized = 0;
    check_mpi(MPI_Initialized(&initialized), "MPI_Initialized", -1, -1);
    int provided = 0;
    if (!initialized) {
        check_mpi(MPI_Init_thread(argc, argv, MPI_THREAD_MULTIPLE, &provided), "MPI_Init_thread",
                  -1, -1);
        owns_ = true;
    } else {
        check_mpi(MPI_Query_thread(&provided), "MPI_Query_thread", -1, -1);
    }
    // Errors come back as codes and become exceptions (check_mpi), never silent aborts.
    check_mpi(MPI_Comm_set_errhandler(MPI_COMM_WORLD, MPI_ERRORS_RETURN), "MPI_Comm_set_errhandler",
              -1, -1);
    check_mpi(MPI_Comm_rank(MPI_COMM_WORLD, &rank_), "MPI_Comm_rank", -1, -1);
    check_mpi(MPI_Comm_size(MPI_COMM_WORLD, &size_), "MPI_Comm_size", rank_, -1);
    g_session_active = true;
    if (provided < MPI_THREAD_MULTIPLE) {
        throw std::runtime_error(fmt::format(
            "MPI provides thread level {}; Tessera needs MPI_THREAD_MULTIPLE ({}) because its "
            "progress agent and the application thread call MPI concurrently",
            provided, MPI_THREAD_MULTIPLE));
    }
}

MpiSession::~MpiSession() {
    if (owns_) {
        g_session_active = false;
        report_mpi(MPI_Finalize(), "MPI_Finalize", rank_);
    }
}

void MpiSession::abort(int exit_code) {
    MPI_Abort(MPI_COMM_WORLD, exit_code);  // does not return; if it did, nothing else would help
    std::abort();
}
bool MpiSession::is_active() { return g_session_active.load(); }
void MpiSession::barrier() { barrier_without_spinning(MPI_COMM_WORLD, rank_); }

namespace {

// Maps the pages of [p, p + bytes) with one madvise (MADV_POPULATE_READ or _WRITE) rather than
// a fault per 4 KiB page: shared memory gets no huge pages here, and each fault traps into this
// VM's hypervisor. False if the kernel refused (before 5.14); the pages then fault in on use.
bool populate_pages(void* p, std::size_t bytes, int advice) {
    constexpr std::uintptr_t kPage = 4096;
    const auto begin = reinterpret_cast<std::uintptr_t>(p);
    const std::uintptr_t first = (begin + kPage - 1) / kPage * kPage;
    const std::uintptr_t last = (begin + bytes) / kPage * kPage;
    if (last <= first) return true;
    return ::madvise(reinterpret_cast<void*>(first), last - first, advice) == 0;
}

// A shared-memory window over one node's ranks, locked (MPI_MODE_NOCHECK) for its lifetime so
// that MPI_Win_sync orders each rank's plain loads and stores around the node's barrier.
class MpiNodeMemory : public NodeMemory {
  public:
    MpiNodeMemory(MPI_Comm node_comm, std::size_t bytes, int rank) : rank_(rank) {
        // MPI_Win_allocate_shared busy-polls until the node's last rank arrives: wait for it
        // asleep first.
        barrier_without_spinning(node_comm, rank);
        MPI_Info info;
        check_mpi(MPI_Info_create(&info), "MPI_Info_create", rank, -1);
        // Each part on pages of its own, first touched by the rank that fills it.
        MPI_Info_set(info, "alloc_shared_noncontig", "true");
        void* base = nullptr;
        const int code = MPI_Win_allocate_shared(static_cast<MPI_Aint>(bytes), 1, info, node_comm,
                                                 &base, &window_);
        MPI_Info_free(&info);
        check_mpi(code, "MPI_Win_allocate_shared", rank, -1);
        check_mpi(MPI_Win_set_errhandler(window_, MPI_ERRORS_RETURN), "MPI_Win_set_errhandler",
                  rank, -1);
        check_mpi(MPI_Win_lock_all(MPI_MODE_NOCHECK, window_), "MPI_Win_lock_all", rank, -1);
        int size = 0;
        check_mpi(MPI_Comm_size(node_comm, &size), "MPI_Comm_size", rank, -1);
        for (int i = 0; i < size; ++i) {
            MPI_Aint part_bytes = 0;
            int unit = 0;
            void* p = nullptr;
            check_mpi(MPI_Win_shared_query(window_, i, &part_bytes, &unit, &p),
                      "MPI_Win_shared_query", rank, -1);
            parts_.push_back(static_cast<std::byte*>(p));
            sizes_.push_back(static_cast<std::size_t>(part_bytes));
        }
        node_comm_ = node_comm;
        int me = 0;
        check_mpi(MPI_Comm_rank(node_comm, &me), "MPI_Comm_rank", rank, -1);
        // Its pages now: a node whose shared memory (/dev/shm) is too small fails here, where the
        // node can still fall back, instead of with SIGBUS on a first touch.
        errno = 0;
        ready_ = populate_pages(parts_[size_t(me)], sizes_[size_t(me)], MADV_POPULATE_WRITE) ||
                 errno == EINVAL;  // a kernel before 5.14: unknown, the pages fault in on use
    }
    // False if this rank's part could not be mapped.
    bool ready() const { return ready_; }
    ~MpiNodeMemory() override {
        if (std::uncaught_exceptions() > 0) return;  // no collective while failing: see NodeMemory
        // MPI_Win_free busy-polls in a barrier: ranks done early (rank 0 may still write its
        // last frame) wait for the node asleep first.
        try {
            barrier_without_spinning(node_comm_, rank_);
        } catch (const std::exception& e) {
            logger("composite")->error("{}", e.what());
        }
        report_mpi(MPI_Win_unlock_all(window_), "MPI_Win_unlock_all", rank_);
        report_mpi(MPI_Win_free(&window_), "MPI_Win_free", rank_);
    }
    std::byte* part(int index) const override { return parts_.at(static_cast<size_t>(index)); }
    void publish() override {
        check_mpi(MPI_Win_sync(window_), "MPI_Win_sync", rank_, -1);
        barrier_without_spinning(node_comm_, rank_);
        check_mpi(MPI_Win_sync(window_), "MPI_Win_sync", rank_, -1);
        int me = 0;
        check_mpi(MPI_Comm_rank(node_comm_, &me), "MPI_Comm_rank", rank_, -1);
        for (int i = 0; i < static_cast<int>(parts_.size()); ++i) {
            if (i != me) populate_pages(parts_[size_t(i)], sizes_[size_t(i)], MADV_POPULATE_READ);
        }
    }

  private:
    MPI_Win window_ = MPI_WIN_NULL;
    MPI_Comm node_comm_ = MPI_COMM_NULL;
    int rank_;
    std::vector<std::byte*> parts_;
    std::vector<std::size_t> sizes_;
    bool ready_ = false;
};

}  // namespace

struct MpiTransport::Impl {
    MPI_Comm comm = MPI_COMM_NULL;
    int rank = 0, size = 1;
    // The ranks of this rank's node (MPI_COMM_TYPE_SHARED), and their transport ranks.
    MPI_Comm node_comm = MPI_COMM_NULL;
    std::vector<int> node_ranks;
    // Frame reports: MPI_Iallgather on a communicator of their own (the agent's shutdown
    // barrier on `comm` cannot interleave with them), posted and taken by the rendering thread.
    MPI_Comm report_comm = MPI_COMM_NULL;
    struct Report {
        MPI_Request request = MPI_REQUEST_NULL;
        std::vector<double> mine, all;  // `all` is size x mine.size(), by rank
    };
    std::map<int, Report> reports;  // by frame; rendering thread only

    std::mutex mutex;
    std::condition_variable wake;
    bool stop = false;  // guarded by mutex
    bool abandon =
        false;  // unwinding after an error: leave without completing sends; guarded by mutex
    struct Outgoing {
        int dest;
        std::vector<std::byte> bytes;  // encoded message (two-sided)
        std::shared_ptr<Message> tile;  // a tile to put one-sided, or null
        std::int32_t frame = -1, tile_index = -1;  // for the trace
    };
    std::deque<Outgoing> outbox;  // guarded by mutex
    int active_frames = 0;  // render_frame calls in progress; guarded by mutex
    bool poked = false;  // a worker just went idle; guarded by mutex
    std::function<bool()> waiting;  // a worker sleeps for lack of work; guarded by mutex
    // Messages handed to send() whose MPI_Issend has not completed yet; guarded by mutex.
    // drain() waits on `drained` for it to reach 0.
    std::int64_t unfinished_sends = 0;
    std::condition_variable drained;
    detail::HandlerSlot handler;

    struct InFlight {
        MPI_Request request;
        std::vector<std::byte> bytes;
        int dest;
    };
    std::vector<InFlight> in_flight;  // progress thread only
    // Matched messages whose bytes are still arriving (MPI_Imrecv): large messages move in
    // rendezvous fragments that need both sides to call into MPI, so neither side may block in
    // a receive while the other sleeps (a blocking MPI_Mrecv busy-polls until the sender's agent
    // wakes). Progress thread only.
    struct Receiving {
        MPI_Request request;
        std::vector<std::byte> bytes;
        int source;
        std::int64_t start_ns;  // when it was matched; 0 when not tracing
        bool arrived = false;
    };
    std::vector<Receiving> receiving;

    std::atomic<std::int64_t> bytes_sent{0}, bytes_received{0}, messages_sent{0},
        messages_received{0};
    std::atomic<std::int64_t> idle_ns{0};
    std::atomic<std::int64_t> wakeups{0};
    std::thread progress;

    std::atomic<bool> tracing{false};
    std::mutex trace_mutex;
    std::vector<runtime::TraceEvent> trace;  // guarded by trace_mutex
    // Adds a Send or Receive event from `start` to now (progress thread).
    void record(runtime::TaskKind kind, std::int64_t start_ns, int frame, int tile, int peer,
                std::int64_t bytes);

    // Tile claims (Transport::claim): kClaimSlots int64 per rank and, after them, the frame the
    // rank has begun; locked for the window's lifetime (null with one rank).
    static constexpr int kClaimSlots = 32768;
    MPI_Win claim_window = MPI_WIN_NULL;

    // One-sided tile window (null when two-sided).
    MPI_Win window = MPI_WIN_NULL;
    int output_rank = 0;
    std::size_t window_floats = 0;
    float* window_base = nullptr;  // local memory of the window (output rank)
    // The output rank's epochs on its own window, one at a time (MPI allows one lock of a
    // target per process).
    std::mutex window_mutex;
    static constexpr std::size_t kHeaderBytes = 64;

    bool put_tile(const Message& m);
    void run();
    bool post_sends();
    bool receive_one();
    bool complete_receives();
    // True while a matched message is being received or a send too large to have left eagerly
    // is in flight: its fragments need this side's calls (progress thread only).
    bool moving_bytes() const;
    // True while a matched message of 4 MiB or more is being received (progress thread only).
    bool moving_large() const;
    bool complete_sends();
    void deliver(Message&& m);
};

// Puts `m`'s pixels into the output rank's window if it is open for m.frame. Returns false when
// it is not (the caller then sends the tile two-sided).
bool MpiTransport::Impl::put_tile(const Message& m) {
    check_mpi(MPI_Win_lock(MPI_LOCK_SHARED, output_rank, 0, window), "MPI_Win_lock", rank,
              output_rank);
    std::int64_t header[2] = {-1, 0};  // open frame, frame width
    check_mpi(MPI_Get(header, 2, MPI_INT64_T, output_rank, 0, 2, MPI_INT64_T, window), "MPI_Get",
              rank, output_rank);
    check_mpi(MPI_Win_flush(output_rank, window), "MPI_Win_flush", rank, output_rank);
    const render::Rect r = m.image.rect;
    const std::int64_t width = header[1];
    const bool open = header[0] == m.frame && width > 0 &&
                      static_cast<std::size_t>(std::int64_t(r.y1) * width * 4) <= window_floats;
    if (open) {
        for (int y = r.y0; y < r.y1; ++y) {
            const MPI_Aint disp = static_cast<MPI_Aint>(kHeaderBytes) +
                                  static_cast<MPI_Aint>((std::int64_t(y) * width + r.x0) * 4) *
                                      static_cast<MPI_Aint>(sizeof(float));
            check_mpi(MPI_Put(m.image.row(y), r.width() * 4, MPI_FLOAT, output_rank, disp,
                              r.width() * 4, MPI_FLOAT, window),
                      "MPI_Put", rank, output_rank);
        }
    }
    check_mpi(MPI_Win_unlock(output_rank, window), "MPI_Win_unlock", rank, output_rank);
    return open;
}

namespace {

// MPI_Testsome over the `request` members of `items`: the indices of those that completed (their
// requests become MPI_REQUEST_NULL, which later calls skip).
template <typename Item>
std::vector<size_t> test_some(std::vector<Item>& items, int rank) {
    std::vector<MPI_Request> requests;
    requests.reserve(items.size());
    for (const Item& item : items) requests.push_back(item.request);
    std::vector<int> done(items.size());
    int count = 0;
    check_mpi(MPI_Testsome(static_cast<int>(requests.size()), requests.data(), &count, done.data(),
                           MPI_STATUSES_IGNORE),
              "MPI_Testsome", rank, -1);
    std::vector<size_t> completed;
    if (count == MPI_UNDEFINED) return completed;
    for (int i = 0; i < count; ++i) {
        const auto index = static_cast<size_t>(done[static_cast<size_t>(i)]);
        items[index].request = MPI_REQUEST_NULL;
        completed.push_back(index);
    }
    return completed;
}

std::int64_t now_ns() {
    return std::chrono::duration_cast<std::chrono::nanoseconds>(
               std::chrono::steady_clock::now().time_since_epoch())
        .count();
}

}  // namespace

void MpiTransport::Impl::record(runtime::TaskKind kind, std::int64_t start_ns, int frame, int tile,
                                int peer, std::int64_t bytes) {
    runtime::TraceEvent e;
    e.start_ns = start_ns;
    e.end_ns = now_ns();
    e.info.kind = kind;
    e.info.frame = frame;
    e.info.tile = tile;
    e.peer = peer;
    e.bytes = bytes;
    std::lock_guard lock(trace_mutex);
    trace.push_back(e);
}

bool MpiTransport::Impl::post_sends() {
    std::deque<Outgoing> batch;
    {
        std::lock_guard lock(mutex);
        batch.swap(outbox);
    }
    const bool traced = tracing.load(std::memory_order_relaxed);
    for (Outgoing& out : batch) {
        const std::int64_t start = traced ? now_ns() : 0;
        int dest = out.dest;
        std::vector<std::byte> bytes = std::move(out.bytes);
        // The bytes this message moves: a tile put one-sided moves its pixels and then a
        // TilePlaced header, as many bytes as the Tile message would (what send() counted).
        const auto moved =
            static_cast<std::int64_t>(out.tile ? encoded_size(*out.tile) : bytes.size());
        if (out.tile) {
            Message& m = *out.tile;
            if (put_tile(m)) m.kind = MessageKind::TilePlaced;  // then encoded as a header only
            bytes = encode(m);
        }
        in_flight.push_back({MPI_REQUEST_NULL, std::move(bytes), dest});
        InFlight& f = in_flight.back();
        const ByteCount count(static_cast<std::int64_t>(f.bytes.size()), rank);
        check_mpi(MPI_Issend(f.bytes.data(), count.count(), count.type(), dest, kTagMessage, comm,
                             &f.request),
                  "MPI_Issend", rank, dest);
        if (traced) {
            record(runtime::TaskKind::Send, start, out.frame, out.tile_index, dest, moved);
        }
    }
    return !batch.empty();
}

bool MpiTransport::Impl::receive_one() {
    int flag = 0;
    MPI_Message handle;
    MPI_Status status;
    check_mpi(MPI_Improbe(MPI_ANY_SOURCE, kTagMessage, comm, &flag, &handle, &status),
              "MPI_Improbe", rank, -1);
    if (!flag) return false;
    const std::int64_t start = tracing.load(std::memory_order_relaxed) ? now_ns() : 0;
    // MPI_Get_elements_x: a message of more than INT_MAX bytes has no int count.
    MPI_Count count = 0;
    check_mpi(MPI_Get_elements_x(&status, MPI_BYTE, &count), "MPI_Get_elements_x", rank,
              status.MPI_SOURCE);
    TESSERA_CHECK_EQ(status.MPI_TAG, kTagMessage, "rank {}: the tag of a message from {}", rank,
                     status.MPI_SOURCE);
    // Counted when matched: the sender's synchronous send completes at the match, so once every
    // sender's sends completed (drain), every message is counted here.
    bytes_received += count;
    ++messages_received;
    receiving.push_back({MPI_REQUEST_NULL, std::vector<std::byte>(static_cast<size_t>(count)),
                         status.MPI_SOURCE, start});
    Receiving& r = receiving.back();
    const ByteCount elements(count, rank);
    check_mpi(MPI_Imrecv(r.bytes.data(), elements.count(), elements.type(), &handle, &r.request),
              "MPI_Imrecv", rank, r.source);
    return true;
}

bool MpiTransport::Impl::complete_receives() {
    if (receiving.empty()) return false;
    const std::vector<size_t> completed = test_some(receiving, rank);  // arrived ones are null
    if (completed.empty()) return false;
    for (size_t i : completed) receiving[i].arrived = true;
    // Hand messages over in the order they were matched (MPI's order between two ranks), so a
    // large message never lets a later small one overtake it.
    size_t delivered = 0;
    for (; delivered < receiving.size() && receiving[delivered].arrived; ++delivered) {
        Receiving& r = receiving[delivered];
        const std::int64_t start = r.start_ns != 0 ? now_ns() : 0;
        Message m = decode(r.bytes.data(), r.bytes.size(), r.source);
        TESSERA_CHECK_EQ(m.source_rank, r.source,
                         "rank {}: a message's claimed source against its MPI source", rank);
        if (m.kind == MessageKind::TilePlaced) {
            // The tile's pixels came by a one-sided put before this notice: they count as
            // received with it (the sender counted them as sent). The output rank's frame waits
            // for every notice, so these are counted before any drain() after the frame.
            bytes_received += static_cast<std::int64_t>(m.image.rect.area()) * 4 *
                              static_cast<std::int64_t>(sizeof(float));
        }
        const int frame = m.frame, tile = m.tile;
        deliver(std::move(m));
        if (start != 0) {
            record(runtime::TaskKind::Receive, start, frame, tile, r.source,
                   static_cast<std::int64_t>(r.bytes.size()));
        }
    }
    receiving.erase(receiving.begin(), receiving.begin() + static_cast<std::ptrdiff_t>(delivered));
    return true;
}

void MpiTransport::Impl::deliver(Message&& m) { handler.deliver(std::move(m)); }

bool MpiTransport::Impl::complete_sends() {
    if (in_flight.empty()) return false;
    const std::vector<size_t> completed = test_some(in_flight, rank);
    if (completed.empty()) return false;
    std::vector<bool> finished(in_flight.size(), false);
    for (size_t i : completed) finished[i] = true;
    std::vector<InFlight> still;
    for (size_t i = 0; i < in_flight.size(); ++i) {
        if (!finished[i]) still.push_back(std::move(in_flight[i]));
    }
    in_flight.swap(still);
    {
        std::lock_guard lock(mutex);
        unfinished_sends -= static_cast<std::int64_t>(completed.size());
        if (unfinished_sends == 0) drained.notify_all();
    }
    return true;
}

bool MpiTransport::Impl::moving_bytes() const {
    if (!receiving.empty()) return true;
    // A send well below every transport's eager limit (Open MPI's shared-memory BTL: 4 KiB;
    // TCP 64 KiB) left with its bytes when it was posted; only its synchronous completion is
    // pending, and nobody waits on that within a frame. A tile put one-sided leaves as such a
    // header: polling every 50 us for it (until the output rank's agent matched it) woke the
    // sender's agent ~2700 times a second at np 2 here, each time taking the worker's core. Below 1
    // KiB: the limits count the BTL's own header too, and a message past them moves in rendezvous
    // fragments that need the sender's calls.
    constexpr std::size_t kEager = 1024;
    for (const InFlight& s : in_flight) {
        if (s.bytes.size() >= kEager) return true;
    }
    return false;
}

bool MpiTransport::Impl::moving_large() const {
    // Receives only: a receive exists once its message was matched, so its bytes are moving
    // now. A large send may wait unmatched until the receiver begins that frame (it does not
    // probe between frames); spinning for it could hold a core that long.
    constexpr std::size_t kLarge = std::size_t(4) << 20;
    for (const Receiving& r : receiving) {
        if (!r.arrived && r.bytes.size() >= kLarge) return true;
    }
    return false;
}

void MpiTransport::Impl::run() {
    auto sleep_us = std::chrono::microseconds(200);
    // Shutdown (non-blocking consensus, "NBX"): once stopping with nothing left to send, join
    // an MPI_Ibarrier but keep receiving until it completes. Sends are synchronous (Issend), so
    // a completed send was received, and when the barrier completes no rank sends any more.
    MPI_Request barrier = MPI_REQUEST_NULL;
    for (;;) {
        {
            std::lock_guard lock(mutex);
            if (abandon) {
                // Unwinding after an error; an abort follows. MPI may still read the buffers of
                // posted sends, so they are left allocated on purpose.
                new std::vector<InFlight>(std::move(in_flight));
                new std::vector<Receiving>(std::move(receiving));
                return;
            }
        }
        bool busy = post_sends();
        while (receive_one()) busy = true;
        busy = complete_receives() || busy;
        busy = complete_sends() || busy;
        if (barrier != MPI_REQUEST_NULL && receiving.empty()) {
            // No rank sends any more once the barrier completes; what was matched has arrived.
            int done = 0;
            check_mpi(MPI_Test(&barrier, &done, MPI_STATUS_IGNORE), "MPI_Test", rank, -1);
            if (done) return;
        }
        if (busy) {
            sleep_us = std::chrono::microseconds(200);
            continue;
        }
        std::unique_lock lock(mutex);
        if (stop && outbox.empty() && in_flight.empty() && barrier == MPI_REQUEST_NULL) {
            lock.unlock();
            check_mpi(MPI_Ibarrier(comm, &barrier), "MPI_Ibarrier", rank, -1);
            continue;
        }
        if (!outbox.empty()) continue;
        const bool in_flight_any = !in_flight.empty() || !receiving.empty();
        const bool moving = moving_bytes();
        if (moving_large()) {
            // A message of megabytes arrives in thousands of fragments, each needing a call
            // here: with a sleep between calls a 2 GiB tile took minutes. Poll without sleeping
            // until it has arrived (what a rank does while bytes are in flight is its choice).
            lock.unlock();
            std::this_thread::yield();
            sleep_us = std::chrono::microseconds(200);
            continue;
        }
        const auto start = std::chrono::steady_clock::now();
        if (!in_flight_any && (active_frames == 0 || size == 1) && !stop &&
            barrier == MPI_REQUEST_NULL) {
            // Between frames (or alone) with nothing in flight: nothing can be on its way that
            // this rank needs now, so block until there is work: a send, a frame, the stop. A
            // peer's message for a later frame waits in MPI until this rank begins that frame.
            wake.wait(lock, [&] {
                return stop || abandon || !outbox.empty() || (active_frames > 0 && size > 1);
            });
            sleep_us = std::chrono::microseconds(200);
        } else {
            // While bytes are moving (a receive not yet complete, a send past the eager limit
            // not yet received) the peers' fragments need this side's calls: poll every 50 us.
            // Inside a frame while a worker sleeps for lack of work the rank waits for a message:
            // poll every 100 us (the idle core pays for it). Otherwise back off from 200 us to 2
            // ms.
            auto wait = sleep_us;
            if (active_frames > 0 && (poked || (waiting && waiting()))) {
                wait = std::min(wait, std::chrono::microseconds(100));
            }
            if (moving) wait = std::min(wait, std::chrono::microseconds(50));
            poked = false;
            wake.wait_for(lock, wait);
            sleep_us = std::min(sleep_us * 2, std::chrono::microseconds(2000));
        }
        ++wakeups;
        idle_ns += std::chrono::duration_cast<std::chrono::nanoseconds>(
                       std::chrono::steady_clock::now() - start)
                       .count();
    }
}

MpiTransport::MpiTransport(long long comm_handle, std::size_t window_floats, int output_rank)
    : impl_(std::make_unique<Impl>()) {
    MPI_Comm base =
        comm_handle == 0 ? MPI_COMM_WORLD : MPI_Comm_f2c(static_cast<MPI_Fint>(comm_handle));
    check_mpi(MPI_Comm_dup(base, &impl_->comm), "MPI_Comm_dup", -1, -1);
    check_mpi(MPI_Comm_set_errhandler(impl_->comm, MPI_ERRORS_RETURN), "MPI_Comm_set_errhandler",
              -1, -1);
    check_mpi(MPI_Comm_rank(impl_->comm, &impl_->rank), "MPI_Comm_rank", -1, -1);
    check_mpi(MPI_Comm_size(impl_->comm, &impl_->size), "MPI_Comm_size", impl_->rank, -1);
    check_mpi(MPI_Comm_dup(impl_->comm, &impl_->report_comm), "MPI_Comm_dup", impl_->rank, -1);
    check_mpi(MPI_Comm_set_errhandler(impl_->report_comm, MPI_ERRORS_RETURN),
              "MPI_Comm_set_errhandler", impl_->rank, -1);
    check_mpi(MPI_Comm_split_type(impl_->comm, MPI_COMM_TYPE_SHARED, impl_->rank, MPI_INFO_NULL,
                                  &impl_->node_comm),
              "MPI_Comm_split_type", impl_->rank, -1);
    int node_size = 1;
    check_mpi(MPI_Comm_size(impl_->node_comm, &node_size), "MPI_Comm_size", impl_->rank, -1);
    impl_->node_ranks.assign(static_cast<size_t>(node_size), -1);
    check_mpi(MPI_Allgather(&impl_->rank, 1, MPI_INT, impl_->node_ranks.data(), 1, MPI_INT,
                            impl_->node_comm),
              "MPI_Allgather", impl_->rank, -1);
    impl_->output_rank = output_rank;
    if (window_floats > 0 && impl_->size > 1) {
        impl_->window_floats = window_floats;
        const MPI_Aint bytes =
            impl_->rank == output_rank
                ? static_cast<MPI_Aint>(Impl::kHeaderBytes + window_floats * sizeof(float))
                : 0;
        void* base_ptr = nullptr;
        check_mpi(MPI_Win_allocate(bytes, 1, MPI_INFO_NULL, impl_->comm, &base_ptr, &impl_->window),
                  "MPI_Win_allocate", impl_->rank, output_rank);
        check_mpi(MPI_Win_set_errhandler(impl_->window, MPI_ERRORS_RETURN),
                  "MPI_Win_set_errhandler", impl_->rank, output_rank);
        if (impl_->rank == output_rank) {
            auto* header = static_cast<std::int64_t*>(base_ptr);
            header[0] = -1;  // no frame open
            header[1] = 0;
            impl_->window_base =
                reinterpret_cast<float*>(static_cast<std::byte*>(base_ptr) + Impl::kHeaderBytes);
            // Map every page now (set-up), not in the first frame: first-touch faults of the
            // shared-memory window cost ~0.15 s for a 1080p frame here. One madvise call maps
            // them in a fifth of the time the faults of a memset take; a kernel before 5.14
            // refuses it, and the memset faults them in then.
            if (!populate_pages(impl_->window_base, window_floats * sizeof(float),
                                MADV_POPULATE_WRITE)) {
                std::memset(impl_->window_base, 0, window_floats * sizeof(float));
            }
        }
    }
    if (impl_->size > 1) {
        void* base_ptr = nullptr;
        check_mpi(MPI_Win_allocate((Impl::kClaimSlots + 1) * MPI_Aint{sizeof(std::int64_t)},
                                   sizeof(std::int64_t), MPI_INFO_NULL, impl_->comm, &base_ptr,
                                   &impl_->claim_window),
                  "MPI_Win_allocate", impl_->rank, -1);
        check_mpi(MPI_Win_set_errhandler(impl_->claim_window, MPI_ERRORS_RETURN),
                  "MPI_Win_set_errhandler", impl_->rank, -1);
        std::fill_n(static_cast<std::int64_t*>(base_ptr), Impl::kClaimSlots + 1, std::int64_t{-1});
        // One passive epoch on every rank for the window's lifetime: a claim is an atomic
        // operation and a flush. The barrier: no peer claims before every slot is initialised.
        check_mpi(MPI_Win_lock_all(MPI_MODE_NOCHECK, impl_->claim_window), "MPI_Win_lock_all",
                  impl_->rank, -1);
        check_mpi(MPI_Win_sync(impl_->claim_window), "MPI_Win_sync", impl_->rank, -1);
        check_mpi(MPI_Barrier(impl_->comm), "MPI_Barrier", impl_->rank, -1);
    }
    impl_->progress = std::thread([impl = impl_.get()] {
        runtime::name_this_thread("tsr-mpi");
        try {
            impl->run();
        } catch (const std::exception& e) {
            logger("composite")
                ->critical("rank {}: MPI progress agent failed: {}", impl->rank, e.what());
            logger("composite")->flush();
            std::fprintf(stderr, "tessera: rank %d: MPI progress agent failed: %s\n", impl->rank,
                         e.what());
            MpiSession::abort(1);
        }
    });
}

MpiTransport::~MpiTransport() {
    // Destroyed while an exception unwinds (this rank failed): peers may be waiting for us, so no
    // collective teardown; the caller aborts the job.
    const bool failing = std::uncaught_exceptions() > 0;
    {
        std::lock_guard lock(impl_->mutex);
        impl_->stop = true;
        impl_->abandon = failing;
    }
    impl_->wake.notify_all();
    impl_->progress.join();  // after the agent's shutdown barrier (see Impl::run)
    if (failing) {
        // Gathers still pending may write into their buffers until the abort: left allocated on
        // purpose, as the agent leaves its sends'.
        new std::map<int, Impl::Report>(std::move(impl_->reports));
        return;
    }
    // Reports posted and never taken (the last frames'): every rank posted them, so they
    // complete; their buffers must outlive them.
    for (auto& [frame, report] : impl_->reports) {
        try {
            wait_without_spinning(report.request, "MPI_Iallgather", impl_->rank);
        } catch (const std::exception& e) {
            logger("composite")->error("{}", e.what());
        }
    }
    impl_->reports.clear();
    report_mpi(MPI_Comm_free(&impl_->report_comm), "MPI_Comm_free", impl_->rank);
    if (impl_->window != MPI_WIN_NULL) {
        report_mpi(MPI_Win_free(&impl_->window), "MPI_Win_free", impl_->rank);
    }
    if (impl_->claim_window != MPI_WIN_NULL) {
        report_mpi(MPI_Win_unlock_all(impl_->claim_window), "MPI_Win_unlock_all", impl_->rank);
        report_mpi(MPI_Win_free(&impl_->claim_window), "MPI_Win_free", impl_->rank);
    }
    report_mpi(MPI_Comm_free(&impl_->node_comm), "MPI_Comm_free", impl_->rank);
    report_mpi(MPI_Comm_free(&impl_->comm), "MPI_Comm_free", impl_->rank);
}

std::vector<int> MpiTransport::node_ranks() const { return impl_->node_ranks; }

std::unique_ptr<NodeMemory> MpiTransport::allocate_node_memory(std::size_t bytes) {
    if (impl_->node_ranks.size() < 2) return nullptr;
    auto all_ranks = [&](unsigned long long mine, MPI_Op op) {  // a sleeping node allreduce
        unsigned long long all = 0;
        MPI_Request request;
        check_mpi(
            MPI_Iallreduce(&mine, &all, 1, MPI_UNSIGNED_LONG_LONG, op, impl_->node_comm, &request),
            "MPI_Iallreduce", impl_->rank, -1);
        wait_without_spinning(request, "MPI_Iallreduce", impl_->rank);
        return all;
    };
    // Open MPI's node leader creates the whole window as one file in its backing directory, and
    // fails (ending the job) if it does not fit: check the room first, the node together.
    const unsigned long long node_total = all_ranks(bytes, MPI_SUM);
    const char* dir = std::getenv("OMPI_MCA_osc_sm_backing_directory");
    const std::string backing = dir && *dir ? dir : "/dev/shm";
    struct statvfs fs {};
    const bool room =
        ::statvfs(backing.c_str(), &fs) != 0 ||  // not there: MPI's own choice
        double(fs.f_bavail) * double(fs.f_frsize) >= double(node_total) * 1.05 + double(64 << 20);
    if (all_ranks(room ? 1 : 0, MPI_MIN) == 0) {
        logger("composite")
            ->warn(
                "rank {}: {} has no room for the {} MiB of its node's shared blocks; each rank "
                "of the node keeps its own copy",
                impl_->rank, backing, node_total >> 20);
        return nullptr;
    }
    auto memory = std::make_unique<MpiNodeMemory>(impl_->node_comm, bytes, impl_->rank);
    // All of the node's ranks share, or none does.
    const unsigned long long ready = memory->ready() ? 1 : 0;
    if (all_ranks(ready, MPI_MIN) == 0) {
        logger("composite")
            ->warn(
                "rank {}: {} MiB of shared memory for its node's blocks could not be mapped{}; "
                "each rank of the node keeps its own copy",
                impl_->rank, bytes >> 20, ready ? " on another rank" : "");
        return nullptr;  // freed together by the node's ranks
    }
    return memory;
}

void MpiTransport::clear_handler() { impl_->handler.clear(); }

int MpiTransport::rank() const { return impl_->rank; }
int MpiTransport::num_ranks() const { return impl_->size; }

void MpiTransport::set_handler(Handler handler) { impl_->handler.set(std::move(handler)); }

void MpiTransport::send(int dest, Message&& message) {
    TESSERA_CHECK(dest >= 0 && dest < impl_->size && dest != impl_->rank,
                  "rank {}: bad destination {}", impl_->rank, dest);
    message.source_rank = impl_->rank;
    Impl::Outgoing out{dest, {}, nullptr, message.frame, message.tile};
    // Counted here, when the caller hands the message over, not when the agent posts it: the
    // statistics are read right after the last frame, possibly before the agent has posted that
    // frame's last messages. A tile put one-sided moves its pixels plus a TilePlaced header,
    // which is exactly encoded_size() of the Tile message too (checked in post_sends).
    impl_->bytes_sent += static_cast<std::int64_t>(encoded_size(message));
    ++impl_->messages_sent;
    if (message.kind == MessageKind::Tile && impl_->window != MPI_WIN_NULL &&
        dest == impl_->output_rank) {
        out.tile = std::make_shared<Message>(std::move(message));  // put by the progress agent
    } else {
        out.bytes = encode(message);
    }
    {
        std::lock_guard lock(impl_->mutex);
        impl_->outbox.push_back(std::move(out));
        ++impl_->unfinished_sends;
    }
    impl_->wake.notify_one();
}

void MpiTransport::frame_begun() {
    {
        std::lock_guard lock(impl_->mutex);
        ++impl_->active_frames;
    }
    impl_->wake.notify_one();
}

void MpiTransport::frame_ended() {
    std::lock_guard lock(impl_->mutex);
    --impl_->active_frames;
}

void MpiTransport::set_waiting_probe(std::function<bool()> waiting) {
    std::lock_guard lock(impl_->mutex);
    impl_->waiting = std::move(waiting);
}

void MpiTransport::poke() {
    {
        std::lock_guard lock(impl_->mutex);
        if (impl_->active_frames == 0) return;
        impl_->poked = true;
    }
    impl_->wake.notify_one();
}

void MpiTransport::post_frame_report(int frame, std::vector<double> values) {
    if (impl_->size == 1) return;
    TESSERA_CHECK(impl_->reports.count(frame) == 0, "rank {}: frame {} reported twice", impl_->rank,
                  frame);
    Impl::Report& r = impl_->reports[frame];
    r.mine = std::move(values);
    r.all.assign(r.mine.size() * static_cast<size_t>(impl_->size), 0.0);
    const int count = static_cast<int>(r.mine.size());
    check_mpi(MPI_Iallgather(r.mine.data(), count, MPI_DOUBLE, r.all.data(), count, MPI_DOUBLE,
                             impl_->report_comm, &r.request),
              "MPI_Iallgather", impl_->rank, -1);
}

std::vector<std::vector<double>> MpiTransport::take_frame_reports(int frame) {
    auto it = impl_->reports.find(frame);
    if (it == impl_->reports.end()) return {};
    Impl::Report& r = it->second;
    // Normally complete already: the peers posted it when they finished that frame, and the
    // agent's calls into MPI progress the exchange meanwhile.
    wait_without_spinning(r.request, "MPI_Iallgather", impl_->rank);
    std::vector<std::vector<double>> out(static_cast<size_t>(impl_->size));
    for (size_t q = 0; q < out.size(); ++q) {
        out[q].assign(r.all.begin() + static_cast<std::ptrdiff_t>(q * r.mine.size()),
                      r.all.begin() + static_cast<std::ptrdiff_t>((q + 1) * r.mine.size()));
    }
    impl_->reports.erase(it);
    return out;
}

void MpiTransport::drain() {
    // The agent keeps receiving meanwhile, as inside a frame.
    frame_begun();
    struct End {
        MpiTransport& t;
        ~End() { t.frame_ended(); }
    } end{*this};
    {
        std::unique_lock lock(impl_->mutex);
        impl_->drained.wait(lock, [&] { return impl_->unfinished_sends == 0; });
    }
    barrier_without_spinning(impl_->comm, impl_->rank);
}

std::vector<std::vector<std::byte>> MpiTransport::all_gather(const std::vector<std::byte>& mine) {
    const int size = impl_->size, rank = impl_->rank;
    std::int64_t my_count = static_cast<std::int64_t>(mine.size());
    std::vector<std::int64_t> counts(static_cast<size_t>(size));
    MPI_Request request;
    check_mpi(MPI_Iallgather(&my_count, 1, MPI_INT64_T, counts.data(), 1, MPI_INT64_T, impl_->comm,
                             &request),
              "MPI_Iallgather", rank, -1);
    wait_without_spinning(request, "MPI_Iallgather", rank);
    std::int64_t total = 0;
    for (std::int64_t c : counts) total += c;
    std::vector<std::vector<std::byte>> out(counts.size());
    if (total > std::numeric_limits<int>::max()) {
        // MPI_Allgatherv's int counts and displacements cannot hold this (a long run's trace):
        // each rank's bytes are broadcast from it in pieces of at most 1 GiB instead.
        for (int root = 0; root < size; ++root) {
            std::vector<std::byte>& bytes = out[size_t(root)];
            if (root == rank) {
                bytes = mine;
            } else {
                bytes.resize(static_cast<size_t>(counts[size_t(root)]));
            }
            for (std::int64_t at = 0; at < counts[size_t(root)]; at += ByteCount::kLargeChunk) {
                const int piece = static_cast<int>(
                    std::min<std::int64_t>(ByteCount::kLargeChunk, counts[size_t(root)] - at));
                check_mpi(
                    MPI_Ibcast(bytes.data() + at, piece, MPI_BYTE, root, impl_->comm, &request),
                    "MPI_Ibcast", rank, root);
                wait_without_spinning(request, "MPI_Ibcast", rank);
            }
        }
        return out;
    }
    std::vector<int> small(counts.size()), offsets(counts.size(), 0);
    int at = 0;
    for (size_t i = 0; i < counts.size(); ++i) {
        small[i] = static_cast<int>(counts[i]);
        offsets[i] = at;
        at += small[i];
    }
    std::vector<std::byte> all(static_cast<size_t>(total));
    check_mpi(MPI_Iallgatherv(mine.data(), static_cast<int>(my_count), MPI_BYTE, all.data(),
                              small.data(), offsets.data(), MPI_BYTE, impl_->comm, &request),
              "MPI_Iallgatherv", rank, -1);
    wait_without_spinning(request, "MPI_Iallgatherv", rank);
    for (size_t i = 0; i < counts.size(); ++i) {
        out[i].assign(all.begin() + offsets[i], all.begin() + offsets[i] + small[i]);
    }
    return out;
}

void MpiTransport::abort_job(const std::string&, int exit_code) { MpiSession::abort(exit_code); }

TransportStats MpiTransport::stats() const {
    return {impl_->bytes_sent.load(), impl_->bytes_received.load(), impl_->messages_sent.load(),
            impl_->messages_received.load(), impl_->wakeups.load()};
}

float* MpiTransport::open_frame_buffer(int frame, int width, int height) {
    const std::size_t floats =
        static_cast<std::size_t>(width) * static_cast<std::size_t>(height) * 4;
    if (impl_->window_base == nullptr || floats > impl_->window_floats) return nullptr;
    // Exclusive: no peer's put can overlap the publication of the frame number. The pixels are
    // not zeroed (a pass over the whole frame that delayed every frame's start on this rank):
    // the output rank reads only the rectangles the frame's TilePlaced notices name.
    std::lock_guard lock(impl_->window_mutex);
    check_mpi(MPI_Win_lock(MPI_LOCK_EXCLUSIVE, impl_->rank, 0, impl_->window), "MPI_Win_lock",
              impl_->rank, impl_->rank);
    auto* header = reinterpret_cast<std::int64_t*>(
        reinterpret_cast<std::byte*>(impl_->window_base) - Impl::kHeaderBytes);
    header[0] = frame;
    header[1] = width;
    check_mpi(MPI_Win_unlock(impl_->rank, impl_->window), "MPI_Win_unlock", impl_->rank,
              impl_->rank);
    return impl_->window_base;
}

void MpiTransport::sync_frame_buffer(int frame) {
    if (impl_->window_base == nullptr) return;
    // Every peer unlocked (completing its puts) before its TilePlaced message was sent; this
    // epoch makes those writes visible to our loads. Shared: peers may be putting other tiles.
    std::lock_guard lock(impl_->window_mutex);
    check_mpi(MPI_Win_lock(MPI_LOCK_SHARED, impl_->rank, 0, impl_->window), "MPI_Win_lock",
              impl_->rank, impl_->rank);
    const auto* header = reinterpret_cast<const std::int64_t*>(
        reinterpret_cast<const std::byte*>(impl_->window_base) - Impl::kHeaderBytes);
    const std::int64_t open = header[0];
    check_mpi(MPI_Win_sync(impl_->window), "MPI_Win_sync", impl_->rank, impl_->rank);
    check_mpi(MPI_Win_unlock(impl_->rank, impl_->window), "MPI_Win_unlock", impl_->rank,
              impl_->rank);
    TESSERA_CHECK_EQ(open, frame, "the window's open frame against the frame synced");
}

void MpiTransport::close_frame_buffer(int frame) {
    if (impl_->window_base == nullptr) return;
    std::lock_guard lock(impl_->window_mutex);
    check_mpi(MPI_Win_lock(MPI_LOCK_EXCLUSIVE, impl_->rank, 0, impl_->window), "MPI_Win_lock",
              impl_->rank, impl_->rank);
    auto* header = reinterpret_cast<std::int64_t*>(
        reinterpret_cast<std::byte*>(impl_->window_base) - Impl::kHeaderBytes);
    const std::int64_t open = header[0];
    header[0] = -1;
    check_mpi(MPI_Win_unlock(impl_->rank, impl_->window), "MPI_Win_unlock", impl_->rank,
              impl_->rank);
    TESSERA_CHECK_EQ(open, frame, "the window's open frame against the frame closed");
}

int MpiTransport::claim_slots() const {
    return impl_->claim_window == MPI_WIN_NULL ? 0 : Impl::kClaimSlots;
}

void MpiTransport::begin_claims(int frame) {
    if (impl_->claim_window == MPI_WIN_NULL) return;
    const std::int64_t value = frame;
    std::int64_t before = 0;
    check_mpi(MPI_Fetch_and_op(&value, &before, MPI_INT64_T, impl_->rank, Impl::kClaimSlots,
                               MPI_REPLACE, impl_->claim_window),
              "MPI_Fetch_and_op", impl_->rank, impl_->rank);
    check_mpi(MPI_Win_flush(impl_->rank, impl_->claim_window), "MPI_Win_flush", impl_->rank,
              impl_->rank);
}

Transport::Claim MpiTransport::claim(int holder, int slot, int frame) {
    TESSERA_CHECK(holder >= 0 && holder < impl_->size && slot >= 0 && slot < claim_slots(),
                  "claim of slot {} of rank {}", slot, holder);
    if (holder != impl_->rank) {
        std::int64_t begun = 0;
        const std::int64_t unused = 0;
        check_mpi(MPI_Fetch_and_op(&unused, &begun, MPI_INT64_T, holder, Impl::kClaimSlots,
                                   MPI_NO_OP, impl_->claim_window),
                  "MPI_Fetch_and_op", impl_->rank, holder);
        check_mpi(MPI_Win_flush(holder, impl_->claim_window), "MPI_Win_flush", impl_->rank, holder);
        if (begun < frame) return Claim::NotYet;
    }
    const std::int64_t mine = claim_value(frame, holder == impl_->rank);
    std::int64_t before = 0;
    check_mpi(
        MPI_Fetch_and_op(&mine, &before, MPI_INT64_T, holder, slot, MPI_MAX, impl_->claim_window),
        "MPI_Fetch_and_op", impl_->rank, holder);
    check_mpi(MPI_Win_flush(holder, impl_->claim_window), "MPI_Win_flush", impl_->rank, holder);
    return claim_outcome(before, frame);
}

bool MpiTransport::taken(int slot, int frame) {
    TESSERA_CHECK(slot >= 0 && slot < claim_slots(), "read of claim slot {}", slot);
    std::int64_t value = 0;
    const std::int64_t unused = 0;
    check_mpi(MPI_Fetch_and_op(&unused, &value, MPI_INT64_T, impl_->rank, slot, MPI_NO_OP,
                               impl_->claim_window),
              "MPI_Fetch_and_op", impl_->rank, impl_->rank);
    check_mpi(MPI_Win_flush(impl_->rank, impl_->claim_window), "MPI_Win_flush", impl_->rank,
              impl_->rank);
    return value == claim_value(frame, false);
}

double MpiTransport::idle_seconds() const { return impl_->idle_ns.load() * 1e-9; }

std::int64_t MpiTransport::agent_wakeups() const { return impl_->wakeups.load(); }

void MpiTransport::enable_trace() { impl_->tracing.store(true, std::memory_order_relaxed); }

std::vector<runtime::TraceEvent> MpiTransport::take_trace() {
    std::lock_guard lock(impl_->trace_mutex);
    std::vector<runtime::TraceEvent> out;
    out.swap(impl_->trace);
    return out;
}

}  // namespace tessera::composite
