#pragma once
// One interface for every compositing scheme (IceT's select.c rule: one entry point, the
// strategy chosen once). The task scheme (frame_renderer.h) and the bulk-synchronous baselines
// (bsp_renderer.h) implement it; the caller picks the scheme once, from composite.scheme, and
// then only renders frames.
//
//   std::unique_ptr<Compositor> c = make_compositor(Scheme::Task, parts, std::move(blocks));
//   for (int f = 0; f < frames; ++f) FrameResult r = c->render_frame(f, settings[f], next);

#include "composite/frame.h"
#include "composite/transport.h"
#include "composite/work_assignment.h"
#include "render/block.h"
#include "render/block_layout.h"
#include "render/embree_block_accel.h"
#include "render/volume_source.h"
#include "runtime/scheduler.h"

#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string_view>
#include <vector>

namespace tessera::composite {

enum class Scheme : std::uint8_t {
    Task,  // "task": the task-based pipeline, no barrier (frame_renderer.h)
    BspDirectSend,  // "bsp-direct-send": render all, then direct send to tile compositors
    BspBinarySwap,  // "bsp-binary-swap": render all, then binary swap per tile
};

// "task", "bsp-direct-send", "bsp-binary-swap"; nullopt for anything else.
std::optional<Scheme> parse_scheme(std::string_view name);
std::string_view to_string(Scheme scheme);

// One rank's part of the frames of a job. Threading: render_frame is called by one application
// thread per rank (not a worker of the scheduler), frames in increasing order, the same frames
// on every rank.
class Compositor {
  public:
    virtual ~Compositor() = default;

    // Renders frame number `frame` (strictly increasing from call to call) and returns when this
    // rank's part is done: on the output rank with the frame's pixels. Throws the first
    // exception of this rank's tasks, or std::runtime_error when another rank failed the job.
    // `next`, if given, is the next frame's settings (offline: its blocks are prefetched).
    virtual FrameResult render_frame(int frame, const FrameSettings& settings,
                                     const FrameSettings* next = nullptr) = 0;

    // Hands back the pixels of a FrameResult once the caller is done with them, so that the next
    // frame is copied into the same memory (optional: without it every frame gets a fresh
    // buffer, whose first touch is slow).
    virtual void recycle(std::vector<float>&& rgba) = 0;

    // Blocks of the layout (every rank's) that `settings`' transfer function makes empty.
    virtual int num_empty_blocks(const FrameSettings& settings) const = 0;
};

// While it lives: the transport learns when this rank's workers wait for work (its progress
// agent then polls for messages instead of backing off), and each render_frame is bracketed by
// frame_begun()/frame_ended() (FrameScope). One per compositor; the transport and scheduler must
// outlive it. `on_idle`, if given, is also called each time a worker is about to sleep for lack
// of work (on that worker's thread; it must not block).
class WaitWiring {
  public:
    WaitWiring(Transport& transport, runtime::Scheduler& scheduler,
               std::function<void()> on_idle = {});
    ~WaitWiring();
    WaitWiring(const WaitWiring&) = delete;
    WaitWiring& operator=(const WaitWiring&) = delete;

  private:
    Transport& transport_;
    runtime::Scheduler& scheduler_;
};

// Marks a render_frame call on the transport (Transport::frame_begun / frame_ended).
class FrameScope {
  public:
    explicit FrameScope(Transport& transport) : transport_(transport) { transport_.frame_begun(); }
    ~FrameScope() { transport_.frame_ended(); }
    FrameScope(const FrameScope&) = delete;
    FrameScope& operator=(const FrameScope&) = delete;

  private:
    Transport& transport_;
};

// What every compositor is built on. The references must outlive the compositor.
struct CompositorParts {
    render::BlockLayout layout;
    // Which ranks hold which block: an owner map (owners[id]: the rank of block id) or
    // replicated blocks (work_assignment.h).
    Holdings holdings;
    Transport& transport;
    runtime::Scheduler& scheduler;
    const render::EmbreeDevice& device;
    int output_rank = 0;
    // The first frame number the compositor renders: a compositor made on a transport after
    // another (a time series' next step) starts where that one stopped.
    int first_frame = 0;
};

// The compositor of `scheme` over this rank's in-memory blocks (ghosts included). Collective
// over the transport: the ranks exchange their blocks' value ranges.
std::unique_ptr<Compositor> make_compositor(Scheme scheme, CompositorParts parts,
                                            std::vector<render::BlockData> local_blocks);

// The task scheme over blocks read on demand from `source` (offline mode, composite/block_cache.h),
// at most `max_block_memory` bytes of them resident per rank (0: no bound). The baselines render
// in-memory blocks only. Collective; throws InputError as FrameRenderer's offline constructor.
// `node_shared`: the caches of a node's ranks share under a bound (FrameRenderer).
std::unique_ptr<Compositor> make_offline_compositor(CompositorParts parts,
                                                    const render::VolumeSource& source,
                                                    std::int64_t max_block_memory,
                                                    bool node_shared = true);

}  // namespace tessera::composite
