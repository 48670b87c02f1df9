#pragma once
// The in-situ API: a simulation that holds its blocks in memory renders frames of them, on a
// communicator it owns, without writing data to disk. docs/api.md walks through the calls in the
// order an application makes them, with the threading rules.
//
//   MPI_Init_thread(..., MPI_THREAD_MULTIPLE, ...);                // the application's
//   tessera::composite::InSituRenderer renderer(MPI_Comm_c2f(comm), volume, block_size);
//   renderer.set_blocks({{id, data, array_lo, array_dims}, ...});  // this rank's blocks
//   FrameSettings s = renderer.default_settings();                  // camera, TF, image, ...
//   FrameResult frame = renderer.render(s);                        // collective
//   if (renderer.is_output_rank()) write(frame.rgba)               // premultiplied RGBA
//
// Blocks: the volume is decomposed as render::BlockLayout(volume, block_size) decomposes it:
// blocks of block_size cells, the last one per axis smaller (uneven edges). Each block of the
// layout belongs to exactly one rank, any number per rank, any assignment; the application
// hands over the memory of its own. A block's memory is an x-fastest array of the volume's
// scalar type covering a box of global voxel indices that contains the block's voxels ghosts
// included (BlockExtent::voxel_lo .. voxel_hi: its cells, +1 face, one more ghost layer per side
// where the volume goes on). An array that is exactly that box is used in place (zero-copy);
// a larger one (a wider ghost layer, padding) is copied per frame into Tessera's own block.
//
// Threading: one application thread calls every member, in the same order on every rank
// (render and render_async are collective over the communicator). Tessera's threads (workers
// and the MPI progress agent) sleep while no frame renders: they do not compete with the
// simulation's threads between frames.

#include "composite/frame_renderer.h"

#include <cstdint>
#include <future>
#include <memory>
#include <mutex>
#include <vector>

namespace tessera::composite {

struct InSituOptions {
    int threads = 0;  // render workers per rank; 0: the cores of the rank's affinity mask
    int output_rank = 0;  // the rank that assembles (and returns) the frame
    bool one_sided_tiles = true;  // finished tiles put into an MPI window on the output rank
};

// A block the application owns, viewed in place.
struct AppBlock {
    std::int32_t id = -1;  // block id in layout() (BlockLayout::id_of(coord))
    const void* data = nullptr;  // the array's first voxel, global index array_lo
    render::Index3 array_lo{0, 0, 0};  // global voxel index of data[0]
    render::Index3 array_dims{0, 0, 0};  // the array's extent, x fastest, contiguous
    // True if at least render::kSimdPaddingBytes readable bytes follow the array's last voxel:
    // then a zero-copy block is marched with the SIMD kernels (their gathers may read a few
    // bytes past the end); otherwise with the scalar kernel. Copied blocks are always padded.
    bool padded = false;
};

class InSituRenderer {
  public:
    // Collective over the communicator (a Fortran handle: MPI_Comm_c2f(comm); 0 = MPI_COMM_WORLD),
    // which Tessera duplicates. MPI must be initialized with MPI_THREAD_MULTIPLE by the
    // application (sub-communicators are fine). Throws InputError for a bad volume or block size.
    InSituRenderer(long long comm_f, const render::VolumeDesc& volume, render::Index3 block_size,
                   InSituOptions options = {});
    // Collective (it ends with the transport's barrier). Waits for a frame still in flight.
    ~InSituRenderer();
    InSituRenderer(const InSituRenderer&) = delete;
    InSituRenderer& operator=(const InSituRenderer&) = delete;

    const render::BlockLayout& layout() const { return layout_; }
    int rank() const;
    int num_ranks() const;
    bool is_output_rank() const { return rank() == options_.output_rank; }

    // Local: this rank's blocks from now on. The memory must stay valid and unchanged while
    // render() runs; call again whenever the arrays move. Throws InputError for an id outside
    // the layout, a block given twice, a null pointer or an array that does not contain the
    // block's voxel box.
    void set_blocks(std::vector<AppBlock> blocks);

    // Settings with everything but the scene filled in: the camera framing the whole volume
    // from azimuth 0, elevation 20 degrees (as the CLI's default), 1920x1080, 128^2 tiles, step
    // 0.5 voxel, every optimization on. Set `transfer_function` before rendering.
    FrameSettings default_settings() const;

    // Collective: renders one frame of the blocks' current values (their value ranges and
    // hulls are recomputed, since the data changed since the last frame). Every block of the
    // layout must have been handed over by exactly one rank (checked: InputError on every rank,
    // naming the block). Returns the frame on the output rank (FrameResult::rgba, premultiplied,
    // no background; empty elsewhere) and this rank's statistics.
    FrameResult render(const FrameSettings& settings);

    // Like render(), but returns as soon as the blocks are copied (a snapshot): the simulation
    // may overwrite its arrays and go on with its next step while the frame renders and
    // composites in the background. At most one frame is in flight: a second call waits for the
    // first. get() rethrows the frame's error.
    std::future<FrameResult> render_async(const FrameSettings& settings);

    // Optional: hands back a frame that render() or render_async() returned, once the
    // application is done with it (on the output rank; elsewhere a no-op). The next frame
    // started after the call, if of that size, is then written into its pages (one buffer is
    // kept) instead of a new buffer, whose first touch took the output rank 30-100 ms at
    // 1920x1080 on a VM at the start of the frame, while the other ranks began without it.
    // Any thread.
    void recycle(std::vector<float>&& rgba);

  private:
    struct Frame;
    std::vector<render::BlockData> snapshot(bool copy) const;
    FrameResult render_blocks(std::vector<render::BlockData> blocks, const FrameSettings& settings);

    InSituOptions options_;
    render::BlockLayout layout_;
    std::vector<AppBlock> blocks_;
    std::unique_ptr<runtime::Scheduler> scheduler_;
    std::unique_ptr<Transport> transport_;
    std::unique_ptr<render::EmbreeDevice> device_;
    int next_frame_ = 0;
    std::future<FrameResult> in_flight_;
    std::mutex spare_mutex_;
    std::vector<float> spare_;  // guarded by spare_mutex_: a frame handed back by recycle()
};

// 8-bit RGB of a premultiplied RGBA frame over `background` (what a PNG shows), rounded to
// nearest: width*height*3 bytes.
std::vector<std::uint8_t> to_rgb8(const std::vector<float>& rgba,
                                  std::array<float, 3> background = {0, 0, 0});

}  // namespace tessera::composite
