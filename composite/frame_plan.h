#pragma once
// What every rank derives on its own for a frame, the same for every compositing scheme: the
// transfer function's table (rebuilt only when it changes), the tiles, the footprints of the
// blocks that are not empty under the table, and each tile's front-to-back visibility order
// (visibility.h). Pure: no tasks, locks or messages.

#include "composite/frame.h"
#include "render/block.h"
#include "render/block_layout.h"
#include "render/camera.h"
#include "render/math.h"
#include "render/transfer_function.h"

#include <cstdint>
#include <vector>

namespace tessera::composite {

// The lookup table of the frames' transfer function at their step, rebuilt only when either
// changes. Not thread-safe: one owner updates it between frames.
class TransferTable {
  public:
    // Makes the table the one for (tf, step_world). Returns true if it had to be rebuilt:
    // whatever was derived from the old table (block hulls) must then be dropped.
    bool update(const render::TransferFunction& tf, double step_world);
    // True if the table is the one for (tf, step_world).
    bool matches(const render::TransferFunction& tf, double step_world) const;
    const render::TransferLut& lut() const { return lut_; }

  private:
    render::TransferLut lut_;
    render::TransferFunction tf_;
    double step_ = -1;
};

// True if block `range` takes part in frames under `lut`: always without empty-block skipping,
// else when some value in the range has a non-zero opacity.
bool is_candidate(const render::ValueRange& range, const render::TransferLut& lut,
                  bool skip_empty_blocks);

struct FramePlan {
    // `ranges` are every block's value ranges (index = block id); `lut` the table of
    // settings.transfer_function at settings.step_world.
    FramePlan(const render::BlockLayout& layout, const std::vector<render::ValueRange>& ranges,
              const render::TransferLut& lut, const FrameSettings& settings);

    render::CameraView view;
    std::vector<render::Rect> tiles;
    // By block id: the pixel footprint of every candidate block, empty for the others.
    std::vector<render::Rect> footprints;
    // Per tile: the candidate blocks whose footprint meets it, front to back.
    std::vector<std::vector<std::int32_t>> orders;

    // The pixels block `id` renders in tile `tile`: its footprint within the tile.
    render::Rect rect(int tile, std::int32_t id) const;
    // Sets the whole-frame statistics: tiles with a visible block, visible (tile, block) pairs.
    void count(FrameStats& stats) const;
};

}  // namespace tessera::composite
