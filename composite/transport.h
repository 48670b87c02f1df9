#pragma once
// How ranks exchange messages. The frame pipeline only sees this interface (IceT's communicator
// rule): an in-process implementation runs N simulated ranks in one process for tests, and the
// MPI implementation (composite/mpi_transport.cpp, the only file that includes <mpi.h>) runs
// real jobs.
//
// Threading: send() may be called from any thread. The handler is called from a transport thread
// (MPI progress agent) or from the sending thread (in-process); it must be quick and must not call
// back into the transport while holding locks the sender might hold.

#include "composite/message.h"
#include "runtime/task.h"

#include <atomic>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

namespace tessera::composite {

struct TransportStats {
    std::int64_t bytes_sent = 0;
    std::int64_t bytes_received = 0;
    std::int64_t messages_sent = 0;
    std::int64_t messages_received = 0;
    // Times a progress agent woke from a sleep or wait (transports without one: 0).
    std::int64_t progress_wakeups = 0;
};

// A node's shared memory (Transport::allocate_node_memory): one part per rank of the node.
class NodeMemory {
  public:
    // Frees the memory. Collective over the node's ranks, except while an exception unwinds
    // (the job is then aborted): after it, no rank of the node may read any part.
    virtual ~NodeMemory() = default;
    // The part of node_ranks()[index]: its own bytes, at least 64-byte aligned (parts may
    // share a page at their ends). Any thread.
    virtual std::byte* part(int index) const = 0;
    // Collective over the node's ranks, without spinning: returns once every rank of the node
    // called it, with all writes made to any part before the call visible to the caller.
    virtual void publish() = 0;
};

class Transport {
  public:
    using Handler = std::function<void(Message&&)>;

    virtual ~Transport() = default;
    virtual int rank() const = 0;
    virtual int num_ranks() const = 0;

    // Installs the receiver of incoming messages. Call before the first message can arrive (before
    // any peer starts a frame); messages that arrive earlier are kept and delivered then.
    virtual void set_handler(Handler handler) = 0;

    // Detaches the handler: returns once no handler call is in progress; later messages are
    // kept for the next set_handler() (a new receiver on the same transport, e.g. the next time
    // step's FrameRenderer), or freed with the transport. The receiver calls it before it is
    // destroyed.
    virtual void clear_handler() = 0;

    // Sends `message` to rank `dest` (!= rank()). Non-blocking: returns once the transport owns it.
    virtual void send(int dest, Message&& message) = 0;

    // Collective over all ranks, outside the frame path (setup only): every rank passes its bytes
    // and receives everyone's, indexed by rank.
    virtual std::vector<std::vector<std::byte>> all_gather(const std::vector<std::byte>& mine) = 0;

    // Frame reports (the measured half of the load balancing, balance_feedback.h): small vectors
    // of doubles that every rank posts once per frame and gets back from every rank, without
    // a barrier. post_frame_report starts the exchange of `frame`'s values and returns at once;
    // take_frame_reports(frame) waits for its result (values by rank) and forgets it, or returns
    // an empty vector if `frame` was not posted. Collective in effect: every rank posts the same
    // frames, in the same order, with as many values, and takes them in the same order. A
    // transport without the exchange (in-process) posts nothing and takes nothing, so simulated
    // ranks balance on estimates alone. The thread that renders frames calls both.
    virtual void post_frame_report(int frame, std::vector<double> values) {}
    virtual std::vector<std::vector<double>> take_frame_reports(int frame) { return {}; }

    // Memory shared by the ranks of one node (at set-up, or in an offline renderer's first frame
    // before it reads anything: FrameRenderer::share_cache; never while frame tasks run on any
    // rank of the node). node_ranks(): the
    // transport ranks on this rank's node, ascending, this rank among them; a transport that
    // cannot share gives just this rank. allocate_node_memory(): collective over all ranks (each
    // node's ranks allocate together); `bytes` is this rank's own part, which it alone writes.
    // Returns nullptr where node_ranks() is this rank alone, and on every rank of a node where
    // any rank could not have its part (the system's shared memory is full or too small).
    virtual std::vector<int> node_ranks() const { return {rank()}; }
    virtual std::unique_ptr<NodeMemory> allocate_node_memory(std::size_t bytes) { return nullptr; }

    // Ends the job because of an error on this rank: `message` is logged by the caller already.
    // MPI: MPI_Abort. In-process: marks every simulated rank failed so their waits return.
    virtual void abort_job(const std::string& message, int exit_code) = 0;

    // True once any rank called abort_job (in-process), so waiting ranks stop waiting.
    virtual bool job_failed() const = 0;

    // Counts since construction. bytes_sent and messages_sent count a message when send()
    // returns; bytes_received and messages_received when this rank's transport has taken it in
    // (before its handler runs). After drain(), the sums over all ranks of sent and received agree.
    virtual TransportStats stats() const = 0;

    // Collective, outside frames (before reading stats): returns once every message that any rank
    // sent before calling it has been taken in by its destination. A drain after the last frame
    // makes the ranks' statistics add up. Messages may still be handled afterwards (the handler
    // of a finished frame drops them).
    virtual void drain() = 0;

    // How long the rank may wait for incoming messages (transports with a progress agent; the
    // others ignore these). Between frame_begun() and frame_ended() (they nest: one pair per
    // render_frame) a message may be on its way; outside them, and with nothing in flight, an
    // agent blocks until there is work. While `waiting()` is true (a worker of this rank sleeps
    // for lack of work) an agent inside a frame polls often; poke() says a worker has just gone
    // idle: poll now. The probe must be cheap and not block; set before frames, cleared (empty
    // function) before what it reads goes away. Any thread.
    virtual void frame_begun() {}
    virtual void frame_ended() {}
    virtual void set_waiting_probe(std::function<bool()> waiting) {}
    virtual void poke() {}

    // Tracing of the transport's own work (a progress agent's sends and receives), off until
    // enabled; take_trace moves out what was recorded since the last call (Send and Receive
    // events, worker -1). Transports without an agent of their own record nothing. Any thread.
    virtual void enable_trace() {}
    virtual std::vector<runtime::TraceEvent> take_trace() { return {}; }

    // Tile claims (optional; the task scheme's tile stealing, frame_renderer.h). Every rank has
    // claim_slots() slots, one per tile of a frame (tiles past them cannot be claimed). claim()
    // marks slot `slot` of rank `holder` claimed for `frame`: Won if no claim of that frame came
    // before it; otherwise ByHolder if the holder itself has claimed it in the frame (first or
    // not: its work has come this far), else ByOther. A claim by another rank of a frame the
    // holder has not begun (begin_claims) changes nothing and returns NotYet: a slot keeps only
    // its latest frame's claim, so a rank a frame ahead must not take the holder's tiles of that
    // frame before the holder's claims of the frame before are all made (a rank begins a frame
    // only after its previous one is done, and with it all its claims). Atomic operations only
    // (MPI: MPI_Fetch_and_op on the holder's window, MPI_MAX for the slot), never a message to
    // wait for. Any thread. A transport without slots (claim_slots() == 0) is never asked.
    // begin_claims(frame): this rank has begun `frame` (frames increase); call before its own
    // first claim of the frame. taken(slot, frame): whether another rank has claimed this rank's
    // slot `slot` for `frame` (a read of its own slot, which changes nothing; false where the
    // transport cannot tell cheaply).
    enum class Claim : std::uint8_t { Won, ByHolder, ByOther, NotYet };
    virtual int claim_slots() const { return 0; }
    virtual void begin_claims(int frame) {}
    virtual Claim claim(int holder, int slot, int frame) { return Claim::Won; }
    virtual bool taken(int slot, int frame) { return false; }

    // What a slot holds: the last claim's frame and whether its holder made it, ordered so that
    // MPI_MAX keeps the frame's first claim's outcome readable by the claims after it.
    static constexpr std::int64_t claim_value(int frame, bool by_holder) {
        return 2 * std::int64_t{frame} + (by_holder ? 1 : 0);
    }
    // A claim of `frame` that found `before` in the slot.
    static constexpr Claim claim_outcome(std::int64_t before, int frame) {
        if (before < claim_value(frame, false)) return Claim::Won;
        return before == claim_value(frame, true) ? Claim::ByHolder : Claim::ByOther;
    }

    // One-sided tile transfer (optional). On the output rank: a width x height RGBA float frame
    // buffer that peers write finished tiles of `frame` into directly, or nullptr if this
    // transport has none (then tiles come as Tile messages). Not zeroed: outside the rectangles
    // this frame's TilePlaced notices name, it holds whatever earlier frames left. Peers deliver
    // a TilePlaced message after their write completed. Valid until close_frame_buffer(frame).
    virtual float* open_frame_buffer(int frame, int width, int height) { return nullptr; }
    // On the output rank, while `frame` is open, from any thread: makes the peers' writes whose
    // TilePlaced notices have arrived visible to the calling thread.
    virtual void sync_frame_buffer(int frame) {}
    // On the output rank, after the last tile of `frame` arrived.
    virtual void close_frame_buffer(int frame) {}
};

}  // namespace tessera::composite
