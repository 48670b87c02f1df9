#pragma once
// The ray marcher: renders one block into one rectangle of the image. Pure: explicit inputs, a
// result, no tasks, locks or messages, so tests call it directly.
//
// For each pixel of `rect` the ray through the pixel centre is sampled at the global lattice
// t_k = k * step_world, restricted to the samples owned by the block (sample_range.h), optionally
// narrowed by the block's Embree hull (embree_block_accel.h). Each sample is trilinearly
// interpolated from the block's voxels, classified through the TransferLut (premultiplied,
// opacity-corrected for the step), and accumulated front to back. The ray stops early inside the
// block once its accumulated alpha reaches termination_alpha.

#include "render/block.h"
#include "render/camera.h"
#include "render/embree_block_accel.h"
#include "render/partial_image.h"
#include "render/transfer_function.h"

#include <cstdint>

namespace tessera::render {

struct MarchParams {
    double step_world = 1.0;  // distance between samples along a ray, world units (> 0)
    float termination_alpha = 1.0f;  // stop a ray once alpha >= this; values > 1 never stop
    bool simd = true;  // use a SIMD kernel where the CPU has one (same to rounding)
    int max_simd_width = 16;  // 16: AVX-512 if available, else AVX2; 8: AVX2 at most
};

struct MarchStats {
    std::int64_t samples = 0;  // trilinear samples taken
    std::int64_t rays = 0;  // pixels whose ray owned at least one sample of the block
};

// Renders `block` for the pixels of `rect` (clipped to the image by the caller). `accel` may be
// null (no skipping inside the block). Thread-safe for concurrent calls.
PartialImage march_block(const BlockData& block, const BlockAccel* accel, const CameraView& view,
                         Rect rect, const TransferLut& lut, const MarchParams& params,
                         MarchStats& stats);

}  // namespace tessera::render
