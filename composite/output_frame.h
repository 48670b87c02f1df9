#pragma once
// The output rank's frame buffer, one frame at a time, for every compositing scheme: the
// transport's one-sided window when it has one (peers put finished tiles straight into it and
// send TilePlaced notices), otherwise a buffer of its own that is reused from frame to frame, so
// that its pages are faulted in once.

#include "composite/transport.h"
#include "render/partial_image.h"

#include <vector>

namespace tessera::composite {

class OutputFrame {
  public:
    // Opens frame `frame` of width x height pixels, zeroed. Call on the output rank, from the
    // thread that renders frames, after the previous frame was closed.
    void open(Transport& transport, int frame, int width, int height);
    bool is_open() const { return pixels_ != nullptr; }
    // True if the pixels are the transport's window: tiles may then arrive as TilePlaced.
    bool is_window() const { return window_; }
    // Copies `image` (inside the frame) into the frame. Calls for disjoint rectangles may run
    // concurrently, between open() and close().
    void copy(const render::PartialImage& image);
    // Closes the frame (making the peers' puts visible) and returns its premultiplied pixels.
    std::vector<float> close();
    // Hands back a frame close() returned, once the caller is done with it: the next close()
    // then copies into the same pages instead of faulting in a fresh frame-sized buffer (on a VM
    // that costs 50-130 ms for a 1280x720 frame, which delayed the output rank's next frame and
    // so every rank's).
    void recycle(std::vector<float>&& rgba);

  private:
    Transport* transport_ = nullptr;
    int frame_ = -1, width_ = 0, height_ = 0;
    float* pixels_ = nullptr;  // the window or own_.data() while open
    bool window_ = false;
    std::vector<float> own_;
    std::vector<float> result_;  // the buffer the next close() returns, sized at open()
};

}  // namespace tessera::composite
