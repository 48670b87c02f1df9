#pragma once
// The bulk-synchronous baselines that the task scheme is measured against (composite.scheme):
// the same visibility, order, plan, ray marcher and blend kernel as FrameRenderer, but in
// phases separated by waits, as classic sort-last compositors run. Both start by rendering every
// (tile, block) pair of this rank, then wait.
//   bsp-direct-send: every partial image goes to its tile's compositor (tile t: rank t mod
//      ranks); each compositor waits for all images of its tiles, evaluates the tile's binary
//      plan (plan.h) over them, children before parents, steps in order, and sends the tile to
//      the output rank, which waits for all tiles.
//   bsp-binary-swap: binary swap (Ma et al. 1994) over the same binary plan, per tile, in global
//      rounds: in round k the two sibling subtrees of size 2^(k-1) that the plan merges at level
//      k pair their participants (positions), each pair splits its region in halves and swaps
//      them, and each side composites its half (front = the earlier subtree). A subtree that is
//      not a full power of two (n not a power of two) has no equal partner: its participants
//      send the pixels of each partner region to the partner that holds it, who composites
//      them (the non-power-of-two remedy: a direct send at that level), and retire. At the end
//      the participants' disjoint regions go to the output rank.
// Both keep every pixel's blends in the plan's order, so frames are bit-identical to the task
// scheme's with opacity culling off (blend_under of a pixel only one side covers copies it).
// No opacity culling, no cancellation, no overlap of rendering with compositing: that overlap is
// what the comparison measures. docs/compositing.md has the design.
//
// Threading: as FrameRenderer (one caller thread, frames in increasing order).

#include "composite/balance_feedback.h"
#include "composite/compositor.h"
#include "composite/cost_estimate.h"
#include "composite/frame_plan.h"
#include "composite/output_frame.h"
#include "composite/work_assignment.h"

#include <condition_variable>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <tuple>
#include <vector>

namespace tessera::composite {

// Binary swap's schedule for one tile of n positions (participants) and region `tile`:
// per round, the transfers (from, to, region) and what each participant then does; and the
// participants left at the end with their disjoint regions. Pure; tested on its own.
struct SwapSchedule {
    enum class Role { Front, Back, Merge, Retire };
    struct Transfer {
        int from = 0, to = 0;
        render::Rect region;
    };
    struct Step {
        int participant = 0;
        Role role = Role::Merge;
        render::Rect keep;  // Front/Back: the half kept
    };
    int rounds = 0;
    std::vector<std::vector<Transfer>> transfers;  // [round - 1]
    std::vector<std::vector<Step>> steps;  // [round - 1]
    std::vector<std::pair<int, render::Rect>> final_regions;
};
SwapSchedule swap_schedule(int n, render::Rect tile);

class BspRenderer : public Compositor {
  public:
    // In-situ blocks, as FrameRenderer's first constructor; collective (exchanges the ranges).
    // `scheme` is Scheme::BspDirectSend or Scheme::BspBinarySwap.
    BspRenderer(render::BlockLayout layout, Holdings holdings,
                std::vector<render::BlockData> local_blocks, Transport& transport,
                runtime::Scheduler& scheduler, const render::EmbreeDevice& device, Scheme scheme,
                int output_rank = 0);
    ~BspRenderer();
    BspRenderer(const BspRenderer&) = delete;
    BspRenderer& operator=(const BspRenderer&) = delete;

    // Renders frame `frame` (strictly increasing, the same on all ranks). settings.opacity_culling
    // is ignored (the baseline has none), and so is `next` (in-situ blocks only). Throws the
    // first task error, or std::runtime_error when another rank failed the job.
    FrameResult render_frame(int frame, const FrameSettings& settings,
                             const FrameSettings* next = nullptr) override;
    int num_empty_blocks(const FrameSettings& settings) const override;
    void recycle(std::vector<float>&& rgba) override { output_.recycle(std::move(rgba)); }

  private:
    struct Inbox;
    // This rank's partial images of a frame: (tile, position) -> image.
    using Images = std::map<std::pair<int, int>, render::PartialImage>;
    // Binary-swap pieces received for a round: (tile, participant, round) -> pieces.
    using Pieces = std::map<std::tuple<int, int, int>, std::vector<render::PartialImage>>;
    struct Counters;

    Inbox& inbox(int frame);  // caller holds mutex_
    void on_message(Message&& m);
    // Hands `m` to on_message when `dest` is this rank, else sends it there.
    void deliver(Message&& m, int dest);

    // Blocks until `done(inbox of frame)` holds (checked under mutex_ at every message), or
    // throws when another rank failed the job.
    void wait_for(int frame, const std::function<bool(Inbox&)>& done);
    // Phase 1: renders every (tile, block) pair of this rank; waits for all of them.
    Images render_all(int frame, const FramePlan& plan, const FrameSettings& fs, Counters& counts);
    // bsp-direct-send: every image to its tile's compositor (tile t: rank t mod ranks), which
    // evaluates the tile's plan and sends the tile to the output rank. Returns the number of
    // pieces the output rank receives for the frame.
    std::int64_t direct_send(int frame, const FramePlan& plan, Images& rendered, Counters& counts);
    // bsp-binary-swap: the rounds, then the final regions to the output rank. Returns the number
    // of final pieces the output rank receives for the frame.
    std::int64_t binary_swap(int frame, const FramePlan& plan, Images& held, Counters& counts);
    // One round k of binary swap: sends this round's pieces, waits for the ones this rank
    // receives, and composites each of its participants' step (tiles in parallel).
    void swap_round(int frame, int k, const FramePlan& plan, const std::vector<SwapSchedule>& plans,
                    Images& held, Counters& counts);
    // The output rank: waits for `pieces` tile pieces of the frame and copies them in.
    void assemble(int frame, const FramePlan& plan, std::int64_t pieces);
    // Who renders `position` of `tile` in the current frame (the frame's assignment, the same
    // as the task scheme's for the same frame).
    int owner(const FramePlan& plan, size_t tile, int position) const;

    Scheme scheme_;
    render::BlockLayout layout_;
    Holdings holdings_;
    std::vector<render::ValueRange> ranges_;
    std::optional<CostModel> costs_;
    Assignment assignment_;  // the current frame's (set before its tasks, read by them)
    RendererFeedback feedback_;  // the task scheme's measured shares, alike
    std::map<std::int32_t, render::BlockData> local_;
    std::map<std::int32_t, std::unique_ptr<render::BlockAccel>> accels_;
    Transport& transport_;
    runtime::Scheduler& scheduler_;
    const render::EmbreeDevice& device_;
    int output_rank_;
    TransferTable table_;
    OutputFrame output_;

    std::mutex mutex_;
    std::condition_variable cv_;
    std::map<int, std::unique_ptr<Inbox>> inboxes_;  // guarded by mutex_; by frame
    WaitWiring wiring_{transport_, scheduler_};  // last: gone first
};

// Evaluates the binary plan over one tile's images (index = position in the visibility order):
// position p blends the result of p + 2^(s-1) under itself for s = 1 .. its receives, children
// first. Returns position 0's image. The images are consumed.
render::PartialImage composite_plan(std::vector<render::PartialImage>& images);

}  // namespace tessera::composite
