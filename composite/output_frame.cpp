#include "composite/output_frame.h"

#include "runtime/check.h"

#include <sys/mman.h>

#include <algorithm>
#include <cstdint>
#include <cstring>

namespace tessera::composite {
std::vector<float> frame_buffer(std::size_t floats) {
    constexpr std::uintptr_t kHuge = std::uintptr_t(2) << 20;
    std::vector<float> v;
    v.reserve(floats);
    const auto begin = (reinterpret_cast<std::uintptr_t>(v.data()) + kHuge - 1) & ~(kHuge - 1);
    const auto end = reinterpret_cast<std::uintptr_t>(v.data() + floats) & ~(kHuge - 1);
    if (end > begin) ::madvise(reinterpret_cast<void*>(begin), end - begin, MADV_HUGEPAGE);
    v.resize(floats);
    return v;
}

void OutputFrame::open(Transport& transport, int frame, int width, int height,
                       const std::vector<render::Rect>& tiles) {
    TESSERA_CHECK(!is_open(), "frame {} opened while frame {} is open", frame, frame_);
    TESSERA_CHECK(frame >= 0, "frame {} opened", frame);
    transport_ = &transport;
    width_ = width;
    height_ = height;
    std::int64_t area = 0;
    for (const render::Rect& t : tiles) {
        TESSERA_CHECK(t.x0 >= 0 && t.y0 >= 0 && t.x1 <= width && t.y1 <= height && !t.empty(),
                      "tile {} outside the {}x{} frame", t, width, height);
        area += t.area();
    }
    // Disjoint tiles inside the frame cover it exactly when their areas add up to it (the plan
    // cuts the frame into them; an overlap would need a gap elsewhere to add up).
    TESSERA_CHECK_EQ(area, std::int64_t(width) * height, "the tiles' area against the frame's");
    tiles_ = tiles;
    if (written_size_ < tiles.size()) {
        written_ = std::make_unique<std::atomic<bool>[]>(tiles.size());
        written_size_ = tiles.size();
    }
    for (size_t t = 0; t < tiles.size(); ++t) written_[t].store(false, std::memory_order_relaxed);
    // The pixels (and their pages) before the frame's tiles arrive: a recycled buffer of this
    // size if there is one. Whatever it holds is overwritten tile by tile.
    const size_t floats = static_cast<size_t>(width) * static_cast<size_t>(height) * 4;
    if (spare_.size() == floats) pixels_.swap(spare_);
    if (pixels_.size() != floats) pixels_ = frame_buffer(floats);
    std::vector<float>().swap(spare_);  // one of another size is not kept either
    window_ = transport.open_frame_buffer(frame, width, height);
    frame_ = frame;
}

void OutputFrame::write(int tile, const render::Rect& rect, const float* source, std::size_t stride,
                        Part part) {
    TESSERA_CHECK(is_open(), "tile {} written with no frame open", tile);
    TESSERA_CHECK(tile >= 0 && static_cast<size_t>(tile) < tiles_.size(), "frame {}: tile {} of {}",
                  frame_, tile, tiles_.size());
    const render::Rect& t = tiles_[static_cast<size_t>(tile)];
    TESSERA_CHECK(rect.empty() || render::contains(t, rect),
                  "frame {}: tile {} image {} outside {}", frame_, tile, rect, t);
    const size_t row_floats = static_cast<size_t>(width_) * 4;
    if (part == Part::Piece) {
        TESSERA_CHECK(written_[static_cast<size_t>(tile)].load(std::memory_order_relaxed),
                      "frame {}: a piece of tile {} before the tile was cleared", frame_, tile);
        for (int y = rect.y0; y < rect.y1; ++y) {
            std::memcpy(pixels_.data() + static_cast<size_t>(y) * row_floats + size_t(rect.x0) * 4,
                        source + size_t(y - rect.y0) * stride,
                        static_cast<size_t>(rect.width()) * 4 * sizeof(float));
        }
        return;
    }
    TESSERA_CHECK(!written_[static_cast<size_t>(tile)].exchange(true, std::memory_order_relaxed),
                  "frame {}: tile {} written twice", frame_, tile);
    for (int y = t.y0; y < t.y1; ++y) {
        float* row = pixels_.data() + static_cast<size_t>(y) * row_floats;
        if (rect.empty() || y < rect.y0 || y >= rect.y1) {
            std::fill(row + size_t(t.x0) * 4, row + size_t(t.x1) * 4, 0.0f);
            continue;
        }
        std::fill(row + size_t(t.x0) * 4, row + size_t(rect.x0) * 4, 0.0f);
        std::memcpy(row + size_t(rect.x0) * 4, source + size_t(y - rect.y0) * stride,
                    static_cast<size_t>(rect.width()) * 4 * sizeof(float));
        std::fill(row + size_t(rect.x1) * 4, row + size_t(t.x1) * 4, 0.0f);
    }
}

void OutputFrame::copy(int tile, const render::PartialImage& image, Part part) {
    const render::Rect& r = image.rect;
    TESSERA_CHECK_EQ(image.rgba.size(), static_cast<size_t>(r.area()) * 4,
                     "frame {}: tile {} image {}: its pixels against its rectangle", frame_, tile,
                     r);
    write(tile, r, r.empty() ? nullptr : image.row(r.y0), static_cast<size_t>(r.width()) * 4, part);
}

void OutputFrame::placed(int tile, const render::Rect& rect, Part part) {
    TESSERA_CHECK(is_window(), "frame {}: tile {} placed without a window", frame_, tile);
    if (!rect.empty()) transport_->sync_frame_buffer(frame_);
    const size_t row_floats = static_cast<size_t>(width_) * 4;
    write(tile, rect,
          rect.empty() ? nullptr
                       : window_ + static_cast<size_t>(rect.y0) * row_floats +
                             static_cast<size_t>(rect.x0) * 4,
          row_floats, part);
}

void OutputFrame::clear(int tile) { write(tile, render::Rect{}, nullptr, 0, Part::Whole); }

std::vector<float> OutputFrame::close() {
    TESSERA_CHECK(is_open(), "close() of a frame that is not open");
    // Tiles with no image that nobody cleared (a scheme may leave them to this).
    for (size_t t = 0; t < tiles_.size(); ++t) {
        if (!written_[t].load(std::memory_order_relaxed)) clear(static_cast<int>(t));
    }
    const int frame = frame_;
    frame_ = -1;
    if (window_ != nullptr) transport_->close_frame_buffer(frame);
    window_ = nullptr;
    std::vector<float> rgba;
    rgba.swap(pixels_);
    return rgba;
}

void OutputFrame::recycle(std::vector<float>&& rgba) {
    recycled_ = true;
    if (spare_.empty()) spare_ = std::move(rgba);
}

void OutputFrame::prepare_next(int width, int height) {
    if (recycled_ || prepared_ || !spare_.empty()) return;
    prepared_ = true;
    spare_ = frame_buffer(static_cast<size_t>(width) * static_cast<size_t>(height) * 4);
}

}  // namespace tessera::composite
