#include "composite/opacity_culling.h"

#include <algorithm>

namespace tessera::composite {

bool is_saturated(const render::PartialImage& image, render::Rect region, float threshold) {
    if (region.empty()) return true;
    if (!render::contains(image.rect, region)) return false;
    for (int y = region.y0; y < region.y1; ++y) {
        const float* row = image.row(y) + (region.x0 - image.rect.x0) * 4;
        for (int x = 0; x < region.width(); ++x) {
            if (!(row[4 * x + 3] >= threshold)) return false;
        }
    }
    return true;
}

render::Rect footprint_of_positions(const std::vector<std::int32_t>& order,
                                    const std::vector<render::Rect>& footprints, int first,
                                    int last, render::Rect tile) {
    render::Rect all;
    for (int p = first; p < last; ++p) {
        all = render::unite(all, footprints[static_cast<size_t>(order[static_cast<size_t>(p)])]);
    }
    return render::intersect(all, tile);
}

PositionSpan remaining_positions(int n, int position, int next_step, int num_receives) {
    if (next_step > num_receives) return {};
    const std::int64_t first = position + (std::int64_t(1) << (next_step - 1));
    const std::int64_t last =
        std::min<std::int64_t>(n, position + (std::int64_t(1) << num_receives));
    return {static_cast<int>(first), static_cast<int>(std::max(first, last))};
}

}  // namespace tessera::composite
