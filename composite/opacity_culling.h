#pragma once
// Tile-level opacity culling (Biedert et al. 2017, Section 3.4), as pure functions. A node whose
// accumulated image is saturated (alpha >= threshold) over the footprint of everything still
// behind it in its subtree can skip its remaining steps: what those would add is at most
// (1 - threshold) of the light at each of those pixels.

#include "composite/message.h"
#include "render/math.h"
#include "render/partial_image.h"

#include <cstdint>
#include <vector>

namespace tessera::composite {

// True if every pixel of `region` lies in `image` with alpha >= threshold. An empty region is
// trivially saturated.
bool is_saturated(const render::PartialImage& image, render::Rect region, float threshold);

// Bounding rectangle, within `tile`, of the footprints of the blocks at positions [first, last)
// of `order` (footprints indexed by block id).
render::Rect footprint_of_positions(const std::vector<std::int32_t>& order,
                                    const std::vector<render::Rect>& footprints, int first,
                                    int last, render::Rect tile);

// Positions a node at `position` still expects after its steps < next_step, i.e. the depth
// range its steps next_step..num_receives cover: [position + 2^(next_step-1), min(n, position +
// 2^num_receives)). Empty (first >= last) when nothing remains.
PositionSpan remaining_positions(int n, int position, int next_step, int num_receives);

}  // namespace tessera::composite
