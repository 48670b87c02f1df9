#pragma once
// One rank's part of a frame: the task graph of render and composite tasks over all tiles, with
// no barrier anywhere. For each tile every rank derives, on its own, the visible non-empty blocks,
// their front-to-back order and the binary compositing plan (visibility.h, plan.h). For each of
// its blocks in each tile it runs a render task (priority: Manhattan distance to the camera), and
// a composite node that blends the steps it receives, in step order, under its own image, then
// sends the result on (sender-initiated): to the parent position's rank, or, at position 0, as a
// finished tile to the output rank, which assembles the frame.
//
// Messages may arrive before this rank has started the frame: they are kept by (frame, tile,
// position, step) and applied in step order, so results are bit-identical run to run whatever the
// arrival order (see docs/compositing.md for why steps are held, not folded out of order).
//
// Offline, a rank's blocks are loaded on demand (composite/block_cache.h): a block that is not
// resident gets a load task (I/O lane, same camera priority) that precedes its render tasks, so
// loads, renders and composites of all tiles interleave with no load phase. Once a frame's last
// load is done, the blocks the next frame will need are prefetched while the disk would idle.
//
// Threading: render_frame() is called by one application thread per rank (not a worker of the
// scheduler), once per frame, frames in increasing order. Incoming messages may be handled on any
// thread.

#include "composite/block_cache.h"
#include "composite/compositor.h"
#include "composite/frame_plan.h"
#include "composite/output_frame.h"
#include "composite/transport.h"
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
    // `owners[id]` is the rank of block `id`; `local_blocks` are this rank's blocks (ghosts
    // included). Collective over the transport: exchanges every block's value range so each rank
    // knows which blocks are empty under any transfer function. The transport, scheduler and
    // device must outlive the renderer.
    FrameRenderer(render::BlockLayout layout, std::vector<std::int32_t> owners,
                  std::vector<render::BlockData> local_blocks, Transport& transport,
                  runtime::Scheduler& scheduler, const render::EmbreeDevice& device,
                  int output_rank = 0, int first_frame = 0);
    // `first_frame`: the first frame number this renderer will render. A renderer made on a
    // transport after another (one per time step) starts where the previous one stopped, so
    // that late packets of the earlier frames are recognised and dropped.
    //
    // Offline: this rank's blocks (owners[id] == rank) are read from `source` on demand, at most
    // `max_block_memory` bytes of them resident at a time (0: no bound). Throws InputError if
    // one block exceeds the bound. Without per-block ranges stored in the source, each block is
    // read once here to learn its value range (what fits stays resident). `source` must outlive
    // the renderer. Load tasks run on the scheduler's I/O workers if it has any; a bound needs at
    // least one (InputError otherwise: a load waiting for room must not hold a render worker).
    FrameRenderer(render::BlockLayout layout, std::vector<std::int32_t> owners,
                  const render::VolumeSource& source, std::int64_t max_block_memory,
                  Transport& transport, runtime::Scheduler& scheduler,
                  const render::EmbreeDevice& device, int output_rank = 0, int first_frame = 0);
    ~FrameRenderer();
    FrameRenderer(const FrameRenderer&) = delete;
    FrameRenderer& operator=(const FrameRenderer&) = delete;

    // Renders frame number `frame` (strictly increasing from call to call; the same on all ranks)
    // and returns when this rank's part is done. Throws the first exception of this rank's tasks,
    // or std::runtime_error when another rank failed the job. Not reentrant. `next`, if given,
    // is the next frame's settings: offline, its blocks are prefetched once this frame's loads
    // are done.
    FrameResult render_frame(int frame, const FrameSettings& settings,
                             const FrameSettings* next = nullptr) override;

    // Offline: blocks until the prefetch for the next frame (started by the previous
    // render_frame with `next`) has read what it will read. Optional: the next render_frame
    // takes over whatever is still queued as its own loads. Call from render_frame's thread.
    void wait_for_prefetch();

    const render::BlockLayout& layout() const { return layout_; }
    const std::vector<std::int32_t>& owners() const { return owners_; }
    int num_empty_blocks(const FrameSettings& settings) const override;

  private:
    struct FrameState;
    struct Node;
    // A node: the (tile, position) of one of this rank's blocks in a tile's order.
    struct NodeKey {
        int tile = 0;
        int position = 0;
        bool operator==(const NodeKey& o) const { return tile == o.tile && position == o.position; }
    };
    struct NodeKeyHash {
        size_t operator()(const NodeKey& k) const {
            return std::hash<std::uint64_t>()((std::uint64_t(std::uint32_t(k.tile)) << 32) |
                                              std::uint32_t(k.position));
        }
    };
    // A render task to spawn: the node and its block.
    struct RenderWork {
        NodeKey node;
        std::int32_t block = -1;
    };

    // What both public constructors share: members and the owners check.
    FrameRenderer(render::BlockLayout layout, std::vector<std::int32_t> owners,
                  Transport& transport, runtime::Scheduler& scheduler,
                  const render::EmbreeDevice& device, int output_rank, int first_frame);

    std::shared_ptr<FrameState> frame_state(int frame);
    void on_message(Message&& message);
    // Under the state's mutex: the frame's plan, this rank's nodes, the early cancels, the
    // output frame. Returns the render tasks to spawn (nodes not cancelled), nearest first with
    // settings.priority.
    std::vector<RenderWork> plan_frame(FrameState& state);
    void plan_nodes(FrameState& state);
    // Spawns the load tasks of blocks that are not resident and the render tasks, and replays
    // the tiles that arrived before the plan.
    void spawn_frame(FrameState& state, const std::vector<RenderWork>& renders,
                     std::vector<Message>& early_tiles);
    // Blocks until this rank's nodes and (output rank) tiles are done, the group failed or the
    // job failed elsewhere.
    void wait_for_frame(FrameState& state);
    // Closes the frame, drains its group (rethrowing its error), and returns the frame's pixels
    // (output rank) and statistics.
    FrameResult finish_frame(FrameState& state, std::chrono::steady_clock::time_point start);
    // These take the state by reference: it lives until its task group is drained, which
    // render_frame() waits for, and message handlers hold a shared_ptr while they run.
    void spawn_render(FrameState& state, NodeKey key, std::int32_t block,
                      const runtime::TaskRef* load);
    void render_node(FrameState& state, NodeKey key, std::int32_t block);
    void start_prefetch();
    void stop_prefetch();
    void exchange_ranges();
    void add_own_image(FrameState& state, NodeKey key, render::PartialImage&& image);
    void add_step(FrameState& state, Message&& message);
    void add_tile(FrameState& state, Message&& message);
    // Spawns the node's composite task if it can make progress. Caller holds state.mutex.
    void maybe_schedule(FrameState& state, NodeKey key, Node& node);
    void run_composite(FrameState& state, NodeKey key);
    // Opacity culling in run_composite: true if the node's image is saturated over everything
    // its remaining steps would bring; then those steps are skipped and their nodes cancelled.
    // Called with `lock` held (released while the image is read).
    bool cull_remaining(FrameState& state, NodeKey key, Node& node,
                        std::unique_lock<std::mutex>& lock);
    void finish_node(FrameState& state, NodeKey key, render::PartialImage&& image);
    // Opacity culling: cancels the nodes of `tile` at positions [first, last) here and on their
    // owner ranks. cancel_local: caller holds state.mutex.
    void cull_positions(FrameState& state, int tile, PositionSpan span);
    void cancel_local(FrameState& state, int tile, PositionSpan span);
    void prepare_blocks(const FrameSettings& settings);

    render::BlockLayout layout_;
    std::vector<std::int32_t> owners_;
    std::vector<render::ValueRange> ranges_;  // every block's, from all ranks
    std::unique_ptr<BlockCache> cache_;  // this rank's blocks
    Transport& transport_;
    runtime::Scheduler& scheduler_;
    const render::EmbreeDevice& device_;
    int output_rank_;

    // The output rank's frame buffer (reused from frame to frame).
    OutputFrame output_;
    TransferTable table_;

    // Prefetch for the next frame (offline): started by the last load task of a frame, stopped
    // at the start of the next render_frame.
    std::optional<FrameSettings> next_settings_;
    runtime::TaskGroup prefetch_group_;
    std::mutex prefetch_mutex_;
    std::vector<runtime::TaskRef> prefetch_tasks_;  // guarded by prefetch_mutex_
    std::atomic<bool> prefetch_stop_{false};

    std::mutex frames_mutex_;
    std::map<int, std::shared_ptr<FrameState>> frames_;  // guarded by frames_mutex_
    int finished_below_ = 0;  // frames < this are done; guarded by frames_mutex_
};

}  // namespace tessera::composite
