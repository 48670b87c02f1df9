#pragma once
// One rank's part of a frame in the task scheme: rays that continue across blocks and ranks, in
// a task graph over all tiles with no barrier anywhere. For each tile every rank derives, on its
// own, the visible non-empty blocks and their front-to-back order (frame_plan.h). A tile's rays
// then travel that order as one chain: the render task of a position continues every ray of
// the tile from where the blocks in front left it (render::continue_rays), so a ray stops at the
// same sample whatever the blocks, tiles, ranks and threads. When the next position's block is
// another rank's, the tile's rays go there in a Continue message (sender-initiated); after the
// last position they go to the output rank as the finished tile. With opacity culling, positions
// whose block the rays in front already saturate are skipped (their owners told with a Cancel),
// and a tile saturated over everything left behind is finished at once. Render tasks carry the
// tile's place in a schedule the same on every rank as priority, so a rank finishes tiles in
// the order its peers will continue them, and chains of many tiles pipeline across ranks.
//
// Tile stealing (settings.tile_stealing): a rank whose workers run out of work claims whole
// tiles that another rank was assigned and has not claimed (Transport::claim on that rank's
// slot, the last tiles of the schedule first) and renders their chains itself; the assigned
// rank claims each such tile before its first render at which every block left after it is on
// the node (so at the first render, unless offline under a memory bound the blocks behind are
// still to be read; at the latest before its last block's render or its delivery), and drops
// it if it finds it taken, with what it rendered of it. A tile is delivered whole by the one
// rank that claimed it, so the frame does not depend on who took it.
//
// Messages may arrive before this rank has started the frame: they are kept and replayed once
// the frame is planned. Every position of a tile is rendered or skipped exactly once, by the one
// rank its chain reaches (a begun tile that a thief took is rendered again whole there, and the
// holder's part dropped), so frames are bit-identical run to run whatever the arrival order.
//
// Offline, a rank's blocks are loaded on demand (composite/block_cache.h): when a position
// becomes ready and its block is not resident, a load task (I/O lane) precedes its render. At the
// start of a frame the frame's blocks, then the next frame's, are prefetched nearest first into
// the room the memory bound leaves, so reads overlap rendering; with tile stealing, then the
// blocks of the tiles this rank may steal next frame, read cold so that they take only room
// that no read of a block this rank uses needs (a thief takes only tiles whose blocks are
// resident on it).
//
// Threading: render_frame() is called by one application thread per rank (not a worker of the
// scheduler), once per frame, frames in increasing order. Incoming messages may be handled on any
// thread.

#include "composite/balance_feedback.h"
#include "composite/block_cache.h"
#include "composite/compositor.h"
#include "composite/cost_estimate.h"
#include "composite/frame_plan.h"
#include "composite/output_frame.h"
#include "composite/transport.h"
#include "composite/work_assignment.h"
#include "render/block.h"
#include "render/block_layout.h"
#include "render/embree_block_accel.h"
#include "runtime/scheduler.h"

#include <array>
#include <chrono>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <vector>

namespace tessera::composite {

class FrameRenderer : public Compositor {
  public:
    // `holdings` says which blocks each rank holds (work_assignment.h: an owner map, or blocks
    // replicated on several ranks); `local_blocks` are the blocks this rank holds (ghosts
    // included). Collective over the transport: exchanges every block's summary (value range
    // and coarse ranges) so each rank knows which blocks are empty under any transfer function
    // and can estimate every frame's costs. The transport, scheduler and device must outlive the
    // renderer.
    FrameRenderer(render::BlockLayout layout, Holdings holdings,
                  std::vector<render::BlockData> local_blocks, Transport& transport,
                  runtime::Scheduler& scheduler, const render::EmbreeDevice& device,
                  int output_rank = 0, int first_frame = 0);
    // `first_frame`: the first frame number this renderer will render. A renderer made on a
    // transport after another (one per time step) starts where the previous one stopped, so
    // that late packets of the earlier frames are recognised and dropped.
    //
    // Offline: the blocks this rank holds (with Holdings::any_rank, every block) are read from
    // `source` on demand, at most
    // `max_block_memory` bytes of them resident at a time (0: no bound). Throws InputError if
    // one block exceeds the bound. Without per-block ranges stored in the source, each block is
    // read once here to learn its value range (what fits stays resident). `source` must outlive
    // the renderer. Load tasks run on the scheduler's I/O workers if it has any; a bound needs at
    // least one (InputError otherwise: a load waiting for room must not hold a render worker).
    // With a bound and `node_shared`, the caches of the node's ranks share
    // (BlockCache::share_node) if the first frame's transfer function leaves more non-empty
    // blocks than the bound holds: a rank renders a block another rank of its node has resident
    // from that copy instead of reading its own; where the node has no shared memory to spare,
    // each rank keeps its own (Transport::allocate_node_memory).
    FrameRenderer(render::BlockLayout layout, Holdings holdings, const render::VolumeSource& source,
                  std::int64_t max_block_memory, Transport& transport,
                  runtime::Scheduler& scheduler, const render::EmbreeDevice& device,
                  int output_rank = 0, int first_frame = 0, bool node_shared = true);
    ~FrameRenderer();
    FrameRenderer(const FrameRenderer&) = delete;
    // Offline: whether this rank's cache shares with the node's (after the first frame).
    bool cache_shared() const;
    FrameRenderer& operator=(const FrameRenderer&) = delete;

    // Renders frame number `frame` (strictly increasing from call to call; the same on all ranks)
    // and returns when this rank's part is done. Throws the first exception of this rank's tasks,
    // or std::runtime_error when another rank failed the job. Not reentrant. `next`, if given,
    // is the next frame's settings: offline, its blocks are prefetched into the room this
    // frame's blocks leave.
    FrameResult render_frame(int frame, const FrameSettings& settings,
                             const FrameSettings* next = nullptr) override;

    // Offline: blocks until the prefetch for the next frame (started by the previous
    // render_frame with `next`) has read what it will read. Optional: the next render_frame
    // takes over whatever is still queued as its own loads. Call from render_frame's thread.
    void wait_for_prefetch();

    const render::BlockLayout& layout() const { return layout_; }
    const std::vector<std::int32_t>& owners() const { return holdings_.owners(); }
    int num_empty_blocks(const FrameSettings& settings) const override;
    void recycle(std::vector<float>&& rgba) override { output_.recycle(std::move(rgba)); }

  private:
    struct FrameState;
    struct Chain;
    struct PendingRender;

    // What both public constructors share: members and the owners check.
    FrameRenderer(render::BlockLayout layout, Holdings holdings, Transport& transport,
                  runtime::Scheduler& scheduler, const render::EmbreeDevice& device,
                  int output_rank, int first_frame);

    std::shared_ptr<FrameState> frame_state(int frame);
    void on_message(Message&& message);
    // Under the state's mutex: the plan, this rank's chains, the output frame, and the
    // messages that arrived before it.
    void plan_frame(FrameState& state);
    // Starts the chains whose first position is this rank's and replays the early messages.
    void start_chains(FrameState& state, std::vector<Message>& early);
    // What a read of a block calls once it is resident (BlockCache::load/prefetch `prepare`):
    // with skip_empty_space, builds its hull under the current lookup table, on the I/O thread
    // and before the renders waiting for it run, instead of in the first of them; else nothing.
    std::function<void(std::int32_t)> hull_builder(const FrameSettings& settings);
    // Queues prefetches of this frame's blocks, then the next frame's, then those of the tiles
    // it may steal in the next frame (offline).
    void prefetch_frame(const FramePlan& plan, const Assignment& assignment,
                        const FrameSettings& settings);
    // Whether a frame with `settings` under `assignment` steals tiles (the same on every rank).
    bool steals(const FrameSettings& settings, const Assignment& assignment) const;
    // Offline, with tile stealing: the blocks of the tiles this rank may steal in a frame of
    // `plan` under `assignment`, in the order it would take them, each holder's tiles until a
    // kStealReadAhead share of its estimated cost is reached, the tile that crosses it included
    // (in order, repeats included).
    std::vector<std::int32_t> steal_read_ahead(const FramePlan& plan,
                                               const Assignment& assignment) const;
    // Blocks until this rank's positions and (output rank) tiles are done, the group failed or
    // the job failed elsewhere.
    void wait_for_frame(FrameState& state);
    // Closes the frame, drains its group (rethrowing its error), and returns the frame's pixels
    // (output rank) and statistics.
    FrameResult finish_frame(FrameState& state, std::chrono::steady_clock::time_point start);
    // The tile's rays are here, at `position` (this rank's or past the end): skip what opacity
    // culling allows, then render the next position here, send the rays to its rank, or finish
    // the tile. Any thread; takes the state's mutex for its bookkeeping.
    void advance(FrameState& state, int tile, int position, render::PartialImage&& rays);
    // Spawns the render task of this rank's positions `run` of `tile` (after the loads of the
    // blocks that are not resident).
    void spawn_render(FrameState& state, int tile, PositionSpan run, render::PartialImage&& rays);
    // The render task: continues the rays through the run's blocks, then advances.
    void render(FrameState& state, int tile, PositionSpan run, render::PartialImage& rays);
    // Marks this rank's positions of `tile` in `span` as skipped. Caller holds state.mutex.
    void skip_local(FrameState& state, int tile, PositionSpan span);
    // Skips positions [first, last) of `tile`: here, and by a Cancel to every other rank that
    // owns one of them.
    void skip_positions(FrameState& state, int tile, PositionSpan span);
    void deliver_tile(FrameState& state, int tile, render::PartialImage&& rays);
    // Tile stealing. try_steal: claims the next candidate tile of another rank (until one is won
    // or none is left) and starts its chain here; false if it started none. Any thread, no lock
    // held. claim_due: whether the render of `run` of one of this rank's own tiles that another
    // rank may take, not claimed yet, must claim the tile first (every block after `run` is on
    // the node). keep_chain: such a tile, claimed (`claim`) or else only checked not taken by
    // a thief (Transport::taken); if lost, drops its positions (drop_chain) and returns false.
    // end_uses: ends the uses of `run`'s blocks.
    // on_idle: the scheduler's idle hook (a worker is about to sleep): wakes render_frame's
    // thread if there is a tile to take.
    bool try_steal(FrameState& state);
    // The first frame offline: shares the node's caches if `settings` needs it (share_pending_).
    void share_cache(const FrameSettings& settings);
    bool claim_due(FrameState& state, int tile, PositionSpan run);
    bool keep_chain(FrameState& state, int tile, bool claim);
    void drop_chain(FrameState& state, int tile);
    void end_uses(FrameState& state, int tile, PositionSpan run);
    void on_idle();
    // A Continue message: its (cropped) rays widened to the chain's rectangle, then advance.
    void continue_chain(FrameState& state, Message&& message);
    void add_tile(FrameState& state, Message&& message);
    void stop_prefetch();
    // Collective: every block's summary from the rank that owns it; sets ranges_ and costs_.
    void exchange_summaries();
    void prepare_blocks(const FrameSettings& settings);
    int owner(const FrameState& state, int tile, int position) const;
    // The shares of frame `frame`'s cut, after folding in the reports of frame - 2 (empty:
    // equal shares).
    std::vector<double> take_shares(int frame, const FrameSettings& settings);

    render::BlockLayout layout_;
    Holdings holdings_;
    std::vector<render::ValueRange> ranges_;  // every block's, from all ranks
    std::optional<CostModel> costs_;  // every block's summary, from all ranks
    std::unique_ptr<BlockCache> cache_;  // this rank's blocks
    Transport& transport_;
    runtime::Scheduler& scheduler_;
    const render::EmbreeDevice& device_;
    int output_rank_;

    // The output rank's frame buffer (reused from frame to frame).
    OutputFrame output_;
    TransferTable table_;
    RendererFeedback feedback_;  // the rendering thread's
    // Offline: whether the first frame decides to share the node's caches (share_cache).
    bool share_pending_ = false;

    // Prefetch of a frame's and the next frame's blocks (offline): queued at the start of a
    // frame, stopped at the start of the next render_frame.
    std::optional<FrameSettings> next_settings_;
    runtime::TaskGroup prefetch_group_;
    std::mutex prefetch_mutex_;
    std::vector<runtime::TaskRef> prefetch_tasks_;  // guarded by prefetch_mutex_
    std::atomic<bool> prefetch_stop_{false};

    std::mutex frames_mutex_;
    std::map<int, std::shared_ptr<FrameState>> frames_;  // guarded by frames_mutex_
    int finished_below_ = 0;  // frames < this are done; guarded by frames_mutex_
    // A frame failed here: messages for it that still arrive are dropped.
    std::atomic<bool> failed_{false};
    // The frame render_frame is waiting for (for on_idle), or null.
    std::mutex active_mutex_;
    FrameState* active_ = nullptr;  // guarded by active_mutex_
    WaitWiring wiring_{transport_, scheduler_, [this] { on_idle(); }};  // last: gone first
};

}  // namespace tessera::composite
