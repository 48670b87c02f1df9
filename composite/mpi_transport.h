#pragma once
// The MPI transport: the only place that includes <mpi.h> (in mpi_transport.cpp).
//
// MpiSession initializes MPI (MPI_THREAD_MULTIPLE, checked) or adopts an application's
// initialization (in-situ). MpiTransport moves Messages between the ranks of a communicator with
// non-blocking point-to-point messages on a private duplicate of it. One progress agent thread
// per rank posts sends (MPI_Issend: synchronous, which the shutdown relies on), matches incoming
// messages (MPI_Improbe) and receives them without blocking (MPI_Imrecv), checks each one's size
// and header before use, and completes sends and receives (MPI_Testsome). MPI offers no wait
// that does not spin, so when there is nothing to do the agent sleeps: between frames (and with
// nothing in flight) until there is work, so an idle renderer costs nothing; inside a frame for
// 100 us while a worker of this rank waits for work (the rank waits for a message then), at
// most 50 us while bytes are in flight, and otherwise with back-off from 200 us to 2 ms. A queued
// send, a frame's start and a worker going idle wake it at once.
//
// One-sided tiles: the output rank's frame buffer lives in an MPI window whose first 64 bytes
// hold the number of the frame it is open for. A peer with a finished tile locks the window
// (shared), reads that number, and only if it is the tile's frame puts the rows and unlocks
// (which completes them); then it sends a small TilePlaced message. Otherwise it sends the tile
// as a normal message. The output rank zeroes the buffer and publishes the frame number under an
// exclusive lock when it starts a frame, after the previous frame was copied out, so a put can
// never land in a frame that is still being read.
//
// Tile claims (Transport::claim): every rank exposes 32768 int64 slots and the frame it has begun
// in a window of their own, under one MPI_Win_lock_all for the transport's life; a claim is
// MPI_Fetch_and_op (MPI_NO_OP on the holder's frame, then MPI_MAX on the slot) and
// MPI_Win_flush, from whichever thread asks (MPI_THREAD_MULTIPLE).

#include "composite/transport.h"

#include <memory>
#include <string>

namespace tessera::composite {

class MpiSession {
  public:
    // Calls MPI_Init_thread unless MPI is already initialized (then it only checks the thread
    // level). Throws std::runtime_error if MPI_THREAD_MULTIPLE is not provided.
    MpiSession(int* argc, char*** argv);
    // Finalizes MPI if this session initialized it.
    ~MpiSession();
    MpiSession(const MpiSession&) = delete;
    MpiSession& operator=(const MpiSession&) = delete;

    int world_rank() const { return rank_; }
    int world_size() const { return size_; }
    // Ends the whole job: MPI_Abort(MPI_COMM_WORLD, exit_code). Never returns.
    [[noreturn]] static void abort(int exit_code);
    // True between a session's construction and MPI_Finalize.
    static bool is_active();
    // Barrier on MPI_COMM_WORLD (setup and teardown only, never in a frame), without spinning.
    void barrier();

  private:
    bool owns_ = false;
    int rank_ = 0, size_ = 1;
};

class MpiTransport : public Transport {
  public:
    // `comm_handle` is an MPI_Comm converted with MPI_Comm_c2f; 0 means MPI_COMM_WORLD.
    // Duplicates it; collective over it. With window_floats > 0, finished tiles go to
    // `output_rank` by one-sided puts (passive target) into a window of that many floats that
    // holds its frame buffer; otherwise (and whenever the output rank has not opened the frame's
    // buffer yet) as two-sided Tile messages.
    explicit MpiTransport(long long comm_handle = 0, std::size_t window_floats = 0,
                          int output_rank = 0);
    // Completes outstanding sends and stops the progress agent. Collective (ends with a barrier on
    // the private communicator so no rank leaves while a peer still sends to it), except while an
    // exception unwinds: then it only stops the agent, and the caller must abort the job.
    ~MpiTransport() override;

    int rank() const override;
    int num_ranks() const override;
    void set_handler(Handler handler) override;
    void clear_handler() override;
    void send(int dest, Message&& message) override;
    std::vector<std::vector<std::byte>> all_gather(const std::vector<std::byte>& mine) override;
    // The node's ranks share an MPI_Win_allocate_shared window (MPI_COMM_TYPE_SHARED).
    std::vector<int> node_ranks() const override;
    std::unique_ptr<NodeMemory> allocate_node_memory(std::size_t bytes) override;
    void abort_job(const std::string& message, int exit_code) override;
    bool job_failed() const override { return false; }  // MPI_Abort ends every rank
    TransportStats stats() const override;
    // Waits (sleeping) until this rank's synchronous sends have all completed, i.e. were matched
    // by their receivers, then joins a non-blocking barrier.
    void drain() override;
    // MPI_Iallgather on a duplicate of the private communicator; take waits with sleeping tests.
    void post_frame_report(int frame, std::vector<double> values) override;
    std::vector<std::vector<double>> take_frame_reports(int frame) override;
    // A window of 32768 slots per rank, under one MPI_Win_lock_all for the transport's life.
    int claim_slots() const override;
    void begin_claims(int frame) override;
    Claim claim(int holder, int slot, int frame) override;
    bool taken(int slot, int frame) override;
    // The window's own epochs (a lock of the output rank's own window) are serialised: the
    // frame's thread opens and closes it while workers sync it for the tiles they copy out.
    float* open_frame_buffer(int frame, int width, int height) override;
    void sync_frame_buffer(int frame) override;
    void close_frame_buffer(int frame) override;
    // Between frames with nothing in flight the progress agent blocks; inside a frame it
    // polls every 100 us while a worker of this rank sleeps for lack of work (and right after a
    // poke), every 50 us while bytes move, and otherwise backs off from 200 us to 2 ms.
    void frame_begun() override;
    void frame_ended() override;
    void set_waiting_probe(std::function<bool()> waiting) override;
    void poke() override;
    // Records one event per message the progress agent posts (Send: the one-sided put and the
    // MPI_Issend) and receives (Receive: decoding and handing over, once its bytes are in), so
    // the events of the agent's lane never overlap.
    void enable_trace() override;
    std::vector<runtime::TraceEvent> take_trace() override;
    // Seconds the progress agent slept waiting for work since construction.
    double idle_seconds() const;
    // How often the progress agent has woken from a wait so far (tests: between frames it must
    // not wake until there is work).
    std::int64_t agent_wakeups() const;

  private:
    struct Impl;
    std::unique_ptr<Impl> impl_;
};

}  // namespace tessera::composite
