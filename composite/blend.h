#pragma once
// Blend kernels for premultiplied RGBA partial images. "Under": the accumulated (front) image
// keeps its colour and the back image shows through its remaining transparency,
//   front = front + (1 - front.alpha) * back,
// which is the over operator with the arguments in depth order. Pure functions.

#include "render/partial_image.h"

#include <array>
#include <cstdint>

namespace tessera::composite {

// Blends `back` under `front`. front's rect grows to the union of both rects (pixels covered by
// neither are transparent). Returns the number of pixels blended.
std::int64_t blend_under(render::PartialImage& front, const render::PartialImage& back);

// `image` restricted to the bounding rectangle of its pixels with any non-zero channel (an empty
// rect if there are none). Blending the result under or over anything gives bit-identical
// pixels to blending `image` (the dropped pixels are exact zeros, and blend_under treats pixels
// outside a rect as such), so it can stand in for it wherever a rect may shrink: what a
// compositing message carries between ranks.
render::PartialImage crop_to_content(render::PartialImage&& image);

// `image` on the larger rectangle `rect` (which contains image.rect, or image.rect is empty),
// the new pixels transparent zero: the inverse of crop_to_content.
render::PartialImage widen(render::PartialImage&& image, render::Rect rect);

// front[i] = front[i] + (1 - front[i].a) * back[i] over `count` RGBA pixels, with the AVX2
// kernel where the CPU has it (chosen once at start-up), else the scalar one.
void blend_under_span(float* front, const float* back, std::int64_t count);
// The portable scalar kernel (the baseline of tests/bench/composite/blend_bench.cpp).
void blend_under_span_scalar(float* front, const float* back, std::int64_t count);

// Composites the premultiplied frame over an opaque background colour and quantizes to 8-bit
// RGB (round to nearest): out = round(255 * clamp(c + (1 - a) * background)).
void over_background_rgb8(const float* rgba, std::int64_t count, std::array<float, 3> background,
                          std::uint8_t* rgb);

}  // namespace tessera::composite
