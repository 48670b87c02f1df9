#include "composite/frame_plan.h"

#include "composite/visibility.h"

namespace tessera::composite {

bool TransferTable::update(const render::TransferFunction& tf, double step_world) {
    if (matches(tf, step_world)) return false;
    lut_ = render::TransferLut(tf, step_world);
    tf_ = tf;
    step_ = step_world;
    return true;
}

bool TransferTable::matches(const render::TransferFunction& tf, double step_world) const {
    return step_ == step_world && render::same_transfer_function(tf_, tf);
}

bool is_candidate(const render::ValueRange& range, const render::TransferLut& lut,
                  bool skip_empty_blocks) {
    return !skip_empty_blocks || !lut.is_transparent(range.min, range.max);
}

FramePlan::FramePlan(const render::BlockLayout& layout,
                     const std::vector<render::ValueRange>& ranges, const render::TransferLut& lut,
                     const FrameSettings& s)
    : view(s.camera, s.width, s.height),
      tiles(make_tiles(s.width, s.height, s.tile_width, s.tile_height)),
      footprints(static_cast<size_t>(layout.num_blocks())) {
    std::vector<std::int32_t> candidates;
    for (std::int32_t id = 0; id < layout.num_blocks(); ++id) {
        if (!is_candidate(ranges[static_cast<size_t>(id)], lut, s.skip_empty_blocks)) continue;
        footprints[static_cast<size_t>(id)] = view.footprint(layout.extent(id).world);
        candidates.push_back(id);
    }
    orders = visibility_orders(layout, footprints, candidates, tiles, s.tile_width, s.tile_height,
                               s.camera.position);
}

render::Rect FramePlan::rect(int tile, std::int32_t id) const {
    return render::intersect(footprints[static_cast<size_t>(id)], tiles[static_cast<size_t>(tile)]);
}

void FramePlan::count(FrameStats& stats) const {
    stats.tiles = 0;
    stats.visible_pairs = 0;
    for (const auto& order : orders) {
        stats.tiles += !order.empty();
        stats.visible_pairs += static_cast<std::int64_t>(order.size());
    }
}

}  // namespace tessera::composite
