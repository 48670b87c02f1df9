#pragma once
// Empty-space skipping inside a block with Embree. For a given transfer function the block's
// macro-cells (kMacroCellSize^3 cells) are classified transparent or not; the faces between a
// non-transparent macro-cell and a transparent neighbour form a closed-enough hull that Embree's
// BVH intersects. A ray segment through the block then starts at its first hull crossing, so
// leading empty space costs one BVH query instead of hundreds of samples; the ray kernels skip
// chunks of samples in transparent macro-cells further on (opaque_cells()), which is cheaper
// than a second, backward query for the trailing space of rays that mostly end opaque before
// it. Skipped samples all lie in transparent macro-cells, whose contribution is exactly zero, so
// images are bit-identical with and without skipping.
//
// Embree calls live in render/embree_*.cpp only.

#include "render/block.h"
#include "render/sample_range.h"
#include "render/transfer_function.h"

#include <memory>
#include <vector>

namespace tessera::render {

// One Embree device per process. Thread-safe after construction. Throws std::runtime_error with
// Embree's message if the device cannot be created.
class EmbreeDevice {
  public:
    EmbreeDevice();
    ~EmbreeDevice();
    EmbreeDevice(const EmbreeDevice&) = delete;
    EmbreeDevice& operator=(const EmbreeDevice&) = delete;
    void* handle() const { return device_; }

  private:
    void* device_ = nullptr;
};

class BlockAccel {
  public:
    // Classifies the macro-cells of `block` with `lut` and builds the hull's BVH. The block and
    // the device must outlive the accel. Any thread may build; queries are thread-safe.
    BlockAccel(const EmbreeDevice& device, const BlockData& block, const TransferLut& lut);
    ~BlockAccel();
    BlockAccel(const BlockAccel&) = delete;
    BlockAccel& operator=(const BlockAccel&) = delete;

    // True if every macro-cell is transparent (the block contributes nothing).
    bool is_transparent() const { return num_opaque_ == 0; }
    std::int64_t num_opaque_macro_cells() const { return num_opaque_; }
    // 1 per non-transparent macro-cell, 0 per transparent one (the block's macro grid, x
    // fastest), followed by 3 readable zero bytes for 32-bit gathers; null when no cell is
    // transparent or all are (nothing to skip inside the block, or nothing to march).
    const std::uint8_t* opaque_cells() const {
        return num_opaque_ == 0 || num_opaque_ == num_cells_ ? nullptr : opaque_.data();
    }

    // A box within the block's that holds every non-transparent macro-cell (one cell wider each
    // way): a ray segment outside it adds exactly nothing. The block's box when no cell is
    // transparent.
    const Box3& content_box() const { return content_box_; }

    // Narrows `range` (samples of the ray eye + t*dir, t = k*dt, inside this block) so that every
    // sample removed lies in a transparent macro-cell: its start moves to the first hull
    // crossing, and it becomes empty when the ray meets no non-transparent macro-cell.
    void clip(Vec3 eye, Vec3 dir, double dt, SampleRange& range) const;
    // clip() for up to 16 rays from one eye at once (one Embree packet query, what the block
    // renderer uses for its 4x4 pixel packets); empty ranges are left alone.
    void clip(Vec3 eye, const Vec3* dirs, double dt, SampleRange* ranges, int count) const;

  private:
    bool macro_is_opaque_at(Vec3 p) const;
    void compute_content_box();

    const BlockData& block_;
    std::vector<std::uint8_t> opaque_;  // per macro-cell
    std::int64_t num_opaque_ = 0;
    std::int64_t num_cells_ = 0;
    double macro_per_world_[3] = {};  // macro-cells per world unit along each axis
    Box3 content_box_;
    void* scene_ = nullptr;  // RTCScene; null when all macro-cells are opaque (nothing to skip)
};

}  // namespace tessera::render
