#include "composite/blend.h"

#include "runtime/check.h"

#include <algorithm>
#include <cmath>
#include <cstring>

namespace tessera::composite {

void blend_under_span_scalar(float* front, const float* back, std::int64_t count);

using render::PartialImage;
using render::Rect;

namespace detail {
void blend_under_span_avx2(float* front, const float* back, std::int64_t count);
bool has_avx2();
}  // namespace detail

namespace {
using SpanKernel = void (*)(float*, const float*, std::int64_t);
const SpanKernel g_span_kernel =
    detail::has_avx2() ? detail::blend_under_span_avx2 : blend_under_span_scalar;
}  // namespace

void blend_under_span(float* front, const float* back, std::int64_t count) {
    g_span_kernel(front, back, count);
}

void blend_under_span_scalar(float* front, const float* back, std::int64_t count) {
    for (std::int64_t i = 0; i < count; ++i) {
        const float t = 1.0f - front[4 * i + 3];
        front[4 * i + 0] += t * back[4 * i + 0];
        front[4 * i + 1] += t * back[4 * i + 1];
        front[4 * i + 2] += t * back[4 * i + 2];
        front[4 * i + 3] += t * back[4 * i + 3];
    }
}

std::int64_t blend_under(PartialImage& front, const PartialImage& back) {
    if (back.rect.empty()) return 0;
    const Rect u = render::unite(front.rect, back.rect);
    if (!(u == front.rect)) {
        PartialImage grown(u);
        if (!front.rect.empty()) {
            const size_t row_floats = static_cast<size_t>(front.rect.width()) * 4;
            for (int y = front.rect.y0; y < front.rect.y1; ++y) {
                std::memcpy(grown.row(y) + (front.rect.x0 - u.x0) * 4, front.row(y),
                            row_floats * sizeof(float));
            }
        }
        front = std::move(grown);
    }
    const Rect b = back.rect;
    for (int y = b.y0; y < b.y1; ++y) {
        blend_under_span(front.row(y) + (b.x0 - front.rect.x0) * 4, back.row(y), b.width());
    }
    return b.area();
}

PartialImage crop_to_content(PartialImage&& image) {
    const Rect r = image.rect;
    Rect c{r.x1, r.y1, r.x0, r.y0};  // grows to the content's bounds
    for (int y = r.y0; y < r.y1; ++y) {
        const float* row = image.row(y);
        int first = -1, last = -1;
        for (int x = 0; x < r.width(); ++x) {
            const float* p = row + 4 * x;
            if (p[0] != 0.0f || p[1] != 0.0f || p[2] != 0.0f || p[3] != 0.0f) {
                if (first < 0) first = x;
                last = x;
            }
        }
        if (first < 0) continue;
        c.x0 = std::min(c.x0, r.x0 + first);
        c.x1 = std::max(c.x1, r.x0 + last + 1);
        c.y0 = std::min(c.y0, y);
        c.y1 = y + 1;
    }
    if (c.x0 >= c.x1) return PartialImage(Rect{r.x0, r.y0, r.x0, r.y0});
    if (c == r) return std::move(image);
    PartialImage cropped(c);
    for (int y = c.y0; y < c.y1; ++y) {
        std::memcpy(cropped.row(y), image.row(y) + (c.x0 - r.x0) * 4,
                    static_cast<size_t>(c.width()) * 4 * sizeof(float));
    }
    return cropped;
}

PartialImage widen(PartialImage&& image, Rect rect) {
    if (image.rect == rect) return std::move(image);
    TESSERA_CHECK(image.rect.empty() || render::contains(rect, image.rect), "widening {} to {}",
                  image.rect, rect);
    PartialImage out(rect);
    const Rect& r = image.rect;
    for (int y = r.y0; y < r.y1; ++y) {
        std::memcpy(out.row(y) + (r.x0 - rect.x0) * 4, image.row(y),
                    static_cast<size_t>(r.width()) * 4 * sizeof(float));
    }
    return out;
}

void over_background_rgb8(const float* rgba, std::int64_t count, std::array<float, 3> background,
                          std::uint8_t* rgb) {
    for (std::int64_t i = 0; i < count; ++i) {
        const float t = 1.0f - rgba[4 * i + 3];
        for (int c = 0; c < 3; ++c) {
            float v = rgba[4 * i + c] + t * background[static_cast<size_t>(c)];
            v = std::clamp(v, 0.0f, 1.0f);
            rgb[3 * i + c] = static_cast<std::uint8_t>(std::lround(v * 255.0f));
        }
    }
}

}  // namespace tessera::composite
