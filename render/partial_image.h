#pragma once
// A premultiplied RGBA float image covering a pixel rectangle of the frame: what a render task
// produces for one block in one tile, and what a compositing step sends and blends.

#include "render/math.h"

#include <cstddef>
#include <vector>

namespace tessera::render {

struct PartialImage {
    Rect rect;  // in frame pixel coordinates; may be empty
    std::vector<float> rgba;  // rect.width() * rect.height() * 4, row-major, premultiplied

    PartialImage() = default;
    explicit PartialImage(Rect r) : rect(r), rgba(static_cast<std::size_t>(r.area()) * 4, 0.0f) {}

    float* row(int y) {
        return rgba.data() + static_cast<std::size_t>(y - rect.y0) * rect.width() * 4;
    }
    const float* row(int y) const {
        return rgba.data() + static_cast<std::size_t>(y - rect.y0) * rect.width() * 4;
    }
};

}  // namespace tessera::render
