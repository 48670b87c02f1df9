#include "composite/output_frame.h"

#include "runtime/check.h"

#include <cstring>

namespace tessera::composite {

void OutputFrame::open(Transport& transport, int frame, int width, int height) {
    TESSERA_CHECK(!is_open(), "frame {} opened while frame {} is open", frame, frame_);
    transport_ = &transport;
    frame_ = frame;
    width_ = width;
    height_ = height;
    // The result buffer is sized (and its pages faulted in) now, before the frame's tiles
    // arrive, unless a recycled one of this size is there.
    const size_t floats = static_cast<size_t>(width) * static_cast<size_t>(height) * 4;
    if (result_.size() != floats) result_.assign(floats, 0.0f);
    pixels_ = transport.open_frame_buffer(frame, width, height);
    window_ = pixels_ != nullptr;
    if (!window_) {
        own_.assign(static_cast<size_t>(width) * static_cast<size_t>(height) * 4, 0.0f);
        pixels_ = own_.data();
    }
}

void OutputFrame::copy(const render::PartialImage& image) {
    const render::Rect& r = image.rect;
    TESSERA_CHECK(r.x0 >= 0 && r.y0 >= 0 && r.x1 <= width_ && r.y1 <= height_,
                  "image {} outside the {}x{} frame", r, width_, height_);
    for (int y = r.y0; y < r.y1; ++y) {
        std::memcpy(pixels_ + (static_cast<size_t>(y) * static_cast<size_t>(width_) + r.x0) * 4,
                    image.row(y), static_cast<size_t>(r.width()) * 4 * sizeof(float));
    }
}

std::vector<float> OutputFrame::close() {
    TESSERA_CHECK(is_open(), "close() of a frame that is not open");
    if (window_) transport_->close_frame_buffer(frame_);
    // A copy: the window, or own_, keeps its pages for the next frame.
    std::vector<float> rgba;
    rgba.swap(result_);
    std::memcpy(rgba.data(), pixels_, rgba.size() * sizeof(float));
    pixels_ = nullptr;
    window_ = false;
    return rgba;
}

void OutputFrame::recycle(std::vector<float>&& rgba) {
    if (result_.empty()) result_ = std::move(rgba);
}

}  // namespace tessera::composite
