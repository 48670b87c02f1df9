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
#include "composite/transport.h"
#include "render/block.h"
#include "render/block_layout.h"
#include "render/camera.h"
#include "render/embree_block_accel.h"
#include "render/transfer_function.h"
#include "runtime/scheduler.h"

#include <array>
#include <cstdint>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <vector>

namespace tessera::composite {

struct FrameSettings {
    render::Camera camera;
    int width = 1920;
    int height = 1080;
    int tile_width = 128;
    int tile_height = 128;
    render::TransferFunction transfer_function;
    double step_world = 1.0;
    float termination_alpha = 1.0f;
    bool skip_empty_blocks = true;  // TF-aware empty-block skipping
    bool skip_empty_space = true;  // Embree hull skipping inside blocks
    bool simd = true;  // AVX2 ray kernel where available (same to float rounding)
    bool opacity_culling = true;  // skip steps behind saturated pixels, cancel their renders
    bool priority = true;  // render tasks nearest the camera first (else FIFO)
    float opacity_threshold = 0.99f;  // alpha at which a pixel counts as saturated
};

struct FrameStats {
    double seconds = 0;  // wall time of render_frame on this rank
    std::int64_t samples = 0;  // trilinear samples taken on this rank
    std::int64_t render_tasks = 0;  // render tasks run on this rank
    std::int64_t composite_steps = 0;  // blends of a received image performed on this rank
    std::int64_t render_cancelled = 0;  // render tasks cancelled by opacity culling (this rank)
    std::int64_t steps_culled = 0;  // compositing steps skipped by opacity culling (this rank)
    std::int64_t tiles = 0;  // tiles with at least one visible block (whole frame)
    std::int64_t visible_pairs = 0;  // (tile, block) pairs in all visibility orders
    // Block residency (this rank; offline mode, else hits only): composite/block_cache.h.
    std::int64_t cache_hits = 0;
    std::int64_t cache_misses = 0;
    std::int64_t blocks_loaded = 0;  // reads by this frame's load tasks
    std::int64_t blocks_prefetched = 0;  // reads by prefetch since the previous frame
    std::int64_t evictions = 0;
    std::int64_t bytes_read = 0;
    std::int64_t resident_bytes = 0;  // after the frame
    std::int64_t peak_resident_bytes = 0;  // since the renderer was made
};

struct FrameResult {
    // On the output rank: the premultiplied RGBA frame (width*height*4, row-major, top row first),
    // without background. Empty on other ranks.
    std::vector<float> rgba;
    FrameStats stats;
};

class FrameRenderer {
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
                             const FrameSettings* next = nullptr);

    // Offline: blocks until the prefetch for the next frame (started by the previous
    // render_frame with `next`) has read what it will read. Optional: the next render_frame
    // takes over whatever is still queued as its own loads. Call from render_frame's thread.
    void wait_for_prefetch();

    const render::BlockLayout& layout() const { return layout_; }
    const std::vector<std::int32_t>& owners() const { return owners_; }
    int num_empty_blocks(const FrameSettings& settings) const;

  private:
    struct FrameState;
    struct Node;

    // What both public constructors share: members and the owners check.
    FrameRenderer(render::BlockLayout layout, std::vector<std::int32_t> owners,
                  Transport& transport, runtime::Scheduler& scheduler,
                  const render::EmbreeDevice& device, int output_rank, int first_frame);

    std::shared_ptr<FrameState> frame_state(int frame);
    void on_message(Message&& message);
    void plan_frame(FrameState& state);
    // These take the state by reference: it lives until its task group is drained, which
    // render_frame() waits for, and message handlers hold a shared_ptr while they run.
    void spawn_render(FrameState& state, int tile, int position, std::int32_t block,
                      const runtime::TaskRef* load);
    void start_prefetch();
    void stop_prefetch();
    void exchange_ranges();
    void add_own_image(FrameState& state, int tile, int position, render::PartialImage&& image);
    void add_step(FrameState& state, Message&& message);
    void add_tile(FrameState& state, Message&& message);
    // Spawns the node's composite task if it can make progress. Caller holds state.mutex.
    void maybe_schedule(FrameState& state, std::int64_t key, Node& node);
    void run_composite(FrameState& state, std::int64_t key);
    void finish_node(FrameState& state, int tile, int position, render::PartialImage&& image);
    // Opacity culling: cancels the nodes of `tile` at positions [first, last) here and on their
    // owner ranks. cancel_local: caller holds state.mutex.
    void cull_positions(FrameState& state, int tile, int first, int last);
    void cancel_local(FrameState& state, int tile, int first, int last);
    void prepare_blocks(const FrameSettings& settings);

    render::BlockLayout layout_;
    std::vector<std::int32_t> owners_;
    std::vector<render::ValueRange> ranges_;  // every block's, from all ranks
    std::unique_ptr<BlockCache> cache_;  // this rank's blocks
    Transport& transport_;
    runtime::Scheduler& scheduler_;
    const render::EmbreeDevice& device_;
    int output_rank_;

    // The output rank's frame buffer when the transport has no window, reused from frame to
    // frame so its pages are faulted in once.
    std::vector<float> frame_pixels_;

    render::TransferLut lut_;
    render::TransferFunction lut_tf_;
    double lut_step_ = -1;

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
