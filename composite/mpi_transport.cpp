#include "composite/mpi_transport.h"

#include "runtime/check.h"
#include "runtime/log.h"

#include <mpi.h>

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <deque>
#include <exception>
#include <mutex>
#include <stdexcept>
#include <thread>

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

std::atomic<bool> g_session_active{false};

}  // namespace

MpiSession::MpiSession(int* argc, char*** argv) {
    int initialized = 0;
    MPI_Initialized(&initialized);
    int provided = 0;
    if (!initialized) {
        MPI_Init_thread(argc, argv, MPI_THREAD_MULTIPLE, &provided);
        owns_ = true;
    } else {
        MPI_Query_thread(&provided);
    }
    MPI_Comm_rank(MPI_COMM_WORLD, &rank_);
    MPI_Comm_size(MPI_COMM_WORLD, &size_);
    // Errors come back as codes and become exceptions (check_mpi), never silent aborts.
    MPI_Comm_set_errhandler(MPI_COMM_WORLD, MPI_ERRORS_RETURN);
    g_session_active = true;
    if (provided < MPI_THREAD_MULTIPLE) {
        throw std::runtime_error(fmt::format(
            "MPI provides thread level {}; Tessera needs MPI_THREAD_MULTIPLE ({}) because its "
            "progress agent and workers call MPI concurrently",
            provided, MPI_THREAD_MULTIPLE));
    }
}

MpiSession::~MpiSession() {
    if (owns_) {
        g_session_active = false;
        MPI_Finalize();
    }
}

void MpiSession::abort(int exit_code) { MPI_Abort(MPI_COMM_WORLD, exit_code); std::abort(); }
bool MpiSession::is_active() { return g_session_active.load(); }
void MpiSession::barrier() { MPI_Barrier(MPI_COMM_WORLD); }

double MpiSession::all_sum(double value) {
    double out = 0;
    MPI_Allreduce(&value, &out, 1, MPI_DOUBLE, MPI_SUM, MPI_COMM_WORLD);
    return out;
}

double MpiSession::all_max(double value) {
    double out = 0;
    MPI_Allreduce(&value, &out, 1, MPI_DOUBLE, MPI_MAX, MPI_COMM_WORLD);
    return out;
}

struct MpiTransport::Impl {
    MPI_Comm comm = MPI_COMM_NULL;
    int rank = 0, size = 1;

    std::mutex mutex;
    std::condition_variable wake;
    bool stop = false;                                           // guarded by mutex
    bool abandon = false;  // unwinding after an error: leave without completing sends; guarded by mutex
    std::deque<std::pair<int, std::vector<std::byte>>> outbox;   // guarded by mutex
    Handler handler;                                             // guarded by mutex until set
    std::vector<Message> early;                                  // guarded by mutex

    struct InFlight {
        MPI_Request request;
        std::vector<std::byte> bytes;
        int dest;
    };
    std::vector<InFlight> in_flight;  // progress thread only

    std::atomic<std::int64_t> bytes_sent{0}, bytes_received{0}, messages_sent{0},
        messages_received{0};
    std::atomic<std::int64_t> idle_ns{0};
    std::thread progress;

    void run();
    bool post_sends();
    bool receive_one();
    bool complete_sends();
    void deliver(Message&& m);
};

bool MpiTransport::Impl::post_sends() {
    std::deque<std::pair<int, std::vector<std::byte>>> batch;
    {
        std::lock_guard lock(mutex);
        batch.swap(outbox);
    }
    for (auto& [dest, bytes] : batch) {
        in_flight.push_back({MPI_REQUEST_NULL, std::move(bytes), dest});
        InFlight& f = in_flight.back();
        check_mpi(MPI_Isend(f.bytes.data(), static_cast<int>(f.bytes.size()), MPI_BYTE, dest,
                            kTagMessage, comm, &f.request),
                  "MPI_Isend", rank, dest);
    }
    return !batch.empty();
}

bool MpiTransport::Impl::receive_one() {
    int flag = 0;
    MPI_Message handle;
    MPI_Status status;
    check_mpi(MPI_Improbe(MPI_ANY_SOURCE, kTagMessage, comm, &flag, &handle, &status), "MPI_Improbe",
              rank, -1);
    if (!flag) return false;
    int count = 0;
    check_mpi(MPI_Get_count(&status, MPI_BYTE, &count), "MPI_Get_count", rank, status.MPI_SOURCE);
    TESSERA_CHECK(status.MPI_TAG == kTagMessage, "rank {}: message from {} with tag {}", rank,
                  status.MPI_SOURCE, status.MPI_TAG);
    std::vector<std::byte> bytes(static_cast<size_t>(count));
    check_mpi(MPI_Mrecv(bytes.data(), count, MPI_BYTE, &handle, &status), "MPI_Mrecv", rank,
              status.MPI_SOURCE);
    bytes_received += count;
    ++messages_received;
    Message m = decode(bytes.data(), bytes.size(), status.MPI_SOURCE);
    TESSERA_CHECK(m.source_rank == status.MPI_SOURCE, "rank {}: message claims source {} but came from {}",
                  rank, m.source_rank, status.MPI_SOURCE);
    deliver(std::move(m));
    return true;
}

void MpiTransport::Impl::deliver(Message&& m) {
    {
        std::lock_guard lock(mutex);
        if (!handler) {
            early.push_back(std::move(m));
            return;
        }
    }
    handler(std::move(m));
}

bool MpiTransport::Impl::complete_sends() {
    if (in_flight.empty()) return false;
    std::vector<MPI_Request> requests;
    requests.reserve(in_flight.size());
    for (const InFlight& f : in_flight) requests.push_back(f.request);
    std::vector<int> done(in_flight.size());
    int count = 0;
    check_mpi(MPI_Testsome(static_cast<int>(requests.size()), requests.data(), &count, done.data(),
                           MPI_STATUSES_IGNORE),
              "MPI_Testsome", rank, -1);
    if (count <= 0) return false;
    std::vector<bool> finished(in_flight.size(), false);
    for (int i = 0; i < count; ++i) finished[static_cast<size_t>(done[static_cast<size_t>(i)])] = true;
    std::vector<InFlight> still;
    for (size_t i = 0; i < in_flight.size(); ++i) {
        if (!finished[i]) still.push_back(std::move(in_flight[i]));
    }
    in_flight.swap(still);
    return true;
}

void MpiTransport::Impl::run() {
    auto sleep_us = std::chrono::microseconds(20);
    for (;;) {
        bool busy = post_sends();
        while (receive_one()) busy = true;
        busy = complete_sends() || busy;
        if (busy) {
            sleep_us = std::chrono::microseconds(20);
            continue;
        }
        std::unique_lock lock(mutex);
        if (abandon || (stop && outbox.empty() && in_flight.empty())) return;
        if (!outbox.empty()) continue;
        const auto start = std::chrono::steady_clock::now();
        wake.wait_for(lock, sleep_us);
        idle_ns += std::chrono::duration_cast<std::chrono::nanoseconds>(
                       std::chrono::steady_clock::now() - start).count();
        sleep_us = std::min(sleep_us * 2, std::chrono::microseconds(250));
    }
}

MpiTransport::MpiTransport(long long comm_handle) : impl_(std::make_unique<Impl>()) {
    MPI_Comm base = comm_handle == 0 ? MPI_COMM_WORLD : MPI_Comm_f2c(static_cast<MPI_Fint>(comm_handle));
    check_mpi(MPI_Comm_dup(base, &impl_->comm), "MPI_Comm_dup", -1, -1);
    MPI_Comm_set_errhandler(impl_->comm, MPI_ERRORS_RETURN);
    MPI_Comm_rank(impl_->comm, &impl_->rank);
    MPI_Comm_size(impl_->comm, &impl_->size);
    impl_->progress = std::thread([impl = impl_.get()] {
        try {
            impl->run();
        } catch (const std::exception& e) {
            logger("composite")->critical("rank {}: MPI progress agent failed: {}", impl->rank, e.what());
            logger("composite")->flush();
            std::fprintf(stderr, "tessera: rank %d: MPI progress agent failed: %s\n", impl->rank, e.what());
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
    impl_->progress.join();
    if (failing) return;
    MPI_Barrier(impl_->comm);
    MPI_Comm_free(&impl_->comm);
}

int MpiTransport::rank() const { return impl_->rank; }
int MpiTransport::num_ranks() const { return impl_->size; }

void MpiTransport::set_handler(Handler handler) {
    std::vector<Message> early;
    {
        std::lock_guard lock(impl_->mutex);
        impl_->handler = std::move(handler);
        early.swap(impl_->early);
    }
    for (Message& m : early) impl_->handler(std::move(m));
}

void MpiTransport::send(int dest, Message&& message) {
    TESSERA_CHECK(dest >= 0 && dest < impl_->size && dest != impl_->rank, "rank {}: bad destination {}",
                  impl_->rank, dest);
    message.source_rank = impl_->rank;
    std::vector<std::byte> bytes = encode(message);
    impl_->bytes_sent += static_cast<std::int64_t>(bytes.size());
    ++impl_->messages_sent;
    {
        std::lock_guard lock(impl_->mutex);
        impl_->outbox.emplace_back(dest, std::move(bytes));
    }
    impl_->wake.notify_one();
}

std::vector<std::vector<std::byte>> MpiTransport::all_gather(const std::vector<std::byte>& mine) {
    int my_count = static_cast<int>(mine.size());
    std::vector<int> counts(static_cast<size_t>(impl_->size));
    check_mpi(MPI_Allgather(&my_count, 1, MPI_INT, counts.data(), 1, MPI_INT, impl_->comm),
              "MPI_Allgather", impl_->rank, -1);
    std::vector<int> offsets(counts.size(), 0);
    int total = 0;
    for (size_t i = 0; i < counts.size(); ++i) {
        offsets[i] = total;
        total += counts[i];
    }
    std::vector<std::byte> all(static_cast<size_t>(total));
    check_mpi(MPI_Allgatherv(mine.data(), my_count, MPI_BYTE, all.data(), counts.data(),
                             offsets.data(), MPI_BYTE, impl_->comm),
              "MPI_Allgatherv", impl_->rank, -1);
    std::vector<std::vector<std::byte>> out(counts.size());
    for (size_t i = 0; i < counts.size(); ++i) {
        out[i].assign(all.begin() + offsets[i], all.begin() + offsets[i] + counts[i]);
    }
    return out;
}

void MpiTransport::abort_job(const std::string&, int exit_code) { MpiSession::abort(exit_code); }

TransportStats MpiTransport::stats() const {
    return {impl_->bytes_sent.load(), impl_->bytes_received.load(), impl_->messages_sent.load(),
            impl_->messages_received.load()};
}

double MpiTransport::idle_seconds() const { return impl_->idle_ns.load() * 1e-9; }

}  // namespace tessera::composite
