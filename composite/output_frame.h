#pragma once
// The output rank's frame, one frame at a time, for every compositing scheme. The frame is cut
// into tiles (the plan's), and each tile's pixels are written into the frame exactly once: when
// its final image arrives (as a Tile message, copied; or as a TilePlaced notice, its pixels then
// read from the transport's one-sided window, where the peer put them), by the task that
// assembles it; zeroed if the tile has no image. Nothing is zeroed or copied as a whole at
// open() or close() of a frame written into a recycled or prepared buffer: those passes over a
// 1080p frame took 14 ms, in which this rank started its next frame late and the other ranks
// idled for it. Only a new buffer is zeroed when it is made (on huge pages).

#include "composite/transport.h"
#include "render/partial_image.h"

#include <atomic>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <vector>

namespace tessera::composite {

// A zeroed buffer of `floats` on huge pages where the system gives them on request (transparent
// huge pages in "madvise" mode, Debian's default): the reserve takes memory not yet touched (for
// a frame this large normally a fresh mapping; else heap memory, which the advice does not
// harm), the advice covers its whole 2 MiB chunks, and the zeroing then faults in 17 pages for a
// 1920x1080 frame instead of 8100. On this VM, whose page faults are slow, those 8100 took
// 150-250 ms: the output rank's frame thread spent them in the first two frames' open() (no
// buffer came back yet), planning nothing while the other ranks stole its tiles.
std::vector<float> frame_buffer(std::size_t floats);

class OutputFrame {
  public:
    // Opens frame `frame` of width x height pixels, cut into `tiles` (disjoint rectangles that
    // cover it). Call on the output rank, from the thread that renders frames, after the previous
    // frame was closed.
    void open(Transport& transport, int frame, int width, int height,
              const std::vector<render::Rect>& tiles);
    bool is_open() const { return frame_ >= 0; }
    // True if the transport has a window: tiles may then arrive as TilePlaced.
    bool is_window() const { return window_ != nullptr; }
    // Whole: tile `tile`'s final pixels are `image` (inside the tile); the rest of the tile is
    // zero. Piece: `image` is one of the tile's disjoint pieces, written over the tile after
    // clear(tile) (a scheme whose tiles arrive in pieces).
    enum class Part : std::uint8_t { Whole, Piece };
    void copy(int tile, const render::PartialImage& image, Part part = Part::Whole);
    // The same for pixels a peer put into the window at `rect` (a TilePlaced notice).
    void placed(int tile, const render::Rect& rect, Part part = Part::Whole);
    // Tile `tile` is zero (it has no image, or its pieces follow).
    void clear(int tile);
    // The calls above may run concurrently for different tiles, between open() and close(); a
    // tile is written whole (or cleared) once a frame (checked), and its pieces after that, one
    // at a time.
    //
    // Closes the frame and returns its premultiplied pixels; tiles not written are zero.
    std::vector<float> close();
    // Hands back a frame close() returned, once the caller is done with it: the next frame is
    // then written into the same pages instead of faulting in a fresh frame-sized buffer (on a
    // VM that costs 50-130 ms for a 1280x720 frame, which delayed the output rank's next frame
    // and so every rank's).
    void recycle(std::vector<float>&& rgba);
    // Makes the next open() of a width x height frame find a buffer, when none was handed back
    // yet: the first frames, whose buffers the caller still holds or writes (an API user that
    // keeps its frames, or an image writer whose ready-made buffers are late: frame 1's open
    // then took the output rank's frame thread 8-67 ms on this VM, 150-250 ms before huge pages,
    // while the other ranks took its tiles).
    // Call from the thread that renders frames while a frame's tasks run, so that the
    // allocation overlaps them. At most one buffer over this OutputFrame's life.
    void prepare_next(int width, int height);
    // The buffer kept for the next open() (handed back or prepared; it takes it if the size
    // matches), or null if none: for tests.
    const float* spare_data() const { return spare_.empty() ? nullptr : spare_.data(); }

  private:
    // Writes tile `tile`: rows of `source` (`stride` floats apart, the first at rect's top-left
    // pixel) over `rect`, and for Part::Whole zero over the rest of the tile, which it claims.
    void write(int tile, const render::Rect& rect, const float* source, std::size_t stride,
               Part part);

    Transport* transport_ = nullptr;
    int frame_ = -1, width_ = 0, height_ = 0;
    const float* window_ = nullptr;  // the transport's window while open, else null
    std::vector<render::Rect> tiles_;
    std::unique_ptr<std::atomic<bool>[]> written_;  // per tile, this frame
    size_t written_size_ = 0;
    std::vector<float> pixels_;  // the frame being written, sized at open()
    std::vector<float> spare_;  // a recycled buffer for the next open()
    bool recycled_ = false;  // a buffer was handed back
    bool prepared_ = false;  // prepare_next allocated one
};

}  // namespace tessera::composite
