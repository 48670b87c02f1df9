#pragma once
// The ray marcher: renders one block into one rectangle of the image. Pure: explicit inputs, a
// result, no tasks, locks or messages, so tests call it directly.
//
// For each pixel of `rect` the ray through the pixel centre is sampled at the global lattice
// t_k = k * step_world, restricted to the samples owned by the block (sample_range.h), optionally
// narrowed by the block's Embree hull (embree_block_accel.h). Each sample is trilinearly
// interpolated from the block's voxels, classified through the TransferLut (premultiplied,
// opacity-corrected for the step), shaded from the field's gradient if params.shading is set,
// and accumulated front to back. The ray stops early inside the
// block once its accumulated alpha reaches termination_alpha.

#include "render/block.h"
#include "render/camera.h"
#include "render/embree_block_accel.h"
#include "render/partial_image.h"
#include "render/shading.h"
#include "render/transfer_function.h"

#include <cstdint>
#include <memory>

namespace tessera::render {

struct MarchParams {
    MarchParams() = default;
    MarchParams(double step, float stop, bool use_simd = true, int simd_width = 16)
        : step_world(step), termination_alpha(stop), simd(use_simd), max_simd_width(simd_width) {}

    double step_world = 1.0;  // distance between samples along a ray, world units (> 0)
    float termination_alpha = 1.0f;  // stop a ray once alpha >= this; values > 1 never stop
    bool simd = true;  // use a SIMD kernel where the CPU has one (same to rounding)
    int max_simd_width = 16;  // 16: AVX-512 if available, else AVX2; 8: AVX2 at most
    // Gradient shading of the samples (render/shading.h), or null: emission and absorption
    // only, exactly as without shading support.
    std::shared_ptr<const Shading> shading;
};

struct MarchStats {
    std::int64_t samples = 0;  // trilinear samples taken
    std::int64_t rays = 0;  // pixels whose ray owned at least one sample of the block
};

// Renders `block` for the pixels of `rect` (clipped to the image by the caller) from fresh rays.
// `accel` may be null (no skipping inside the block). Thread-safe for concurrent calls.
PartialImage march_block(const BlockData& block, const BlockAccel* accel, const CameraView& view,
                         Rect rect, const TransferLut& lut, const MarchParams& params,
                         MarchStats& stats);

// Continues the rays of `rect` through `block`: each pixel of `rays` (whose rect contains `rect`)
// holds its ray's premultiplied colour and alpha after the blocks in front of this one, and gets
// them after this block. A ray whose alpha already reaches params.termination_alpha is not
// marched. Marching the blocks a ray crosses front to back this way takes exactly the samples,
// and stops at the same sample, as marching one block that held them all would (the sums agree
// to float rounding). Thread-safe for calls on disjoint images.
void continue_rays(const BlockData& block, const BlockAccel* accel, const CameraView& view,
                   Rect rect, const TransferLut& lut, const MarchParams& params, PartialImage& rays,
                   MarchStats& stats);

// One block of a run: its voxels, its hull (or null) and the pixels it may cover.
struct RunBlock {
    const BlockData* block = nullptr;
    const BlockAccel* accel = nullptr;
    Rect rect;
};

// continue_rays through `num_blocks` blocks, given front to back (a valid order for every ray:
// a tile's visibility order, or a run of it): the same as calling it block by block, but each
// packet of rays goes through all of them at once, so that directions are computed once and
// ray states stay in registers from block to block. If `reached` is given, reached[b] tells
// whether any ray owned samples of block b while it still went on.
void continue_rays(const RunBlock* blocks, int num_blocks, const CameraView& view,
                   const TransferLut& lut, const MarchParams& params, PartialImage& rays,
                   MarchStats& stats, bool* reached = nullptr);

}  // namespace tessera::render
