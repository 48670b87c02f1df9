#pragma once
// The bulk-synchronous baseline that the task scheme is measured against
// (composite.scheme = "bsp-direct-send"): the same visibility, order, plan, ray marcher and
// blend kernel as FrameRenderer, but in phases separated by waits, as classic sort-last
// compositors run:
//   1. render: every (tile, block) pair of this rank, all of them, then wait;
//   2. exchange: every partial image goes to its tile's compositor (tile t: rank t mod ranks),
//      and each compositor waits until it has all images of its tiles;
//   3. composite: each compositor evaluates the tile's binary plan (plan.h) over the images,
//      children before parents, steps in order, so every pixel sees the same blends in the same
//      order as in the task scheme (bit-identical frames with opacity culling off), and sends
//      the tile to the output rank, which waits for all tiles.
// No opacity culling, no cancellation, no overlap of rendering with compositing: that overlap is
// what the comparison measures. docs/compositing.md has the design.
//
// Threading: as FrameRenderer (one caller thread, frames in increasing order).

#include "composite/frame_renderer.h"

#include <condition_variable>
#include <map>
#include <memory>
#include <mutex>
#include <vector>

namespace tessera::composite {

class BspRenderer {
public:
    // In-situ blocks, as FrameRenderer's first constructor; collective (exchanges the ranges).
    BspRenderer(render::BlockLayout layout, std::vector<std::int32_t> owners,
                std::vector<render::BlockData> local_blocks, Transport& transport,
                runtime::Scheduler& scheduler, const render::EmbreeDevice& device, int output_rank = 0);
    ~BspRenderer();
    BspRenderer(const BspRenderer&) = delete;
    BspRenderer& operator=(const BspRenderer&) = delete;

    // Renders frame `frame` (strictly increasing, the same on all ranks). settings.opacity_culling
    // is ignored (the baseline has none). Throws the first task error, or std::runtime_error when
    // another rank failed the job.
    FrameResult render_frame(int frame, const FrameSettings& settings);
    int num_empty_blocks(const FrameSettings& settings) const;

private:
    struct Inbox;
    Inbox& inbox(int frame);  // caller holds mutex_
    void on_message(Message&& m);

    render::BlockLayout layout_;
    std::vector<std::int32_t> owners_;
    std::vector<render::ValueRange> ranges_;
    std::map<std::int32_t, render::BlockData> local_;
    std::map<std::int32_t, std::unique_ptr<render::BlockAccel>> accels_;
    Transport& transport_;
    runtime::Scheduler& scheduler_;
    const render::EmbreeDevice& device_;
    int output_rank_;
    render::TransferLut lut_;
    render::TransferFunction lut_tf_;
    double lut_step_ = -1;
    std::vector<float> frame_pixels_;

    std::mutex mutex_;
    std::condition_variable cv_;
    std::map<int, std::unique_ptr<Inbox>> inboxes_;  // guarded by mutex_; by frame
};

// Evaluates the binary plan over one tile's images (index = position in the visibility order):
// position p blends the result of p + 2^(s-1) under itself for s = 1 .. its receives, children
// first. Returns position 0's image. The images are consumed.
render::PartialImage composite_plan(std::vector<render::PartialImage>& images);

}  // namespace tessera::composite
