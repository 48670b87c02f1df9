#pragma once
// The inner loop of the ray marcher, in three kernels: scalar (portable), AVX2 (8 samples per
// chunk) and AVX-512 (16), chosen at run time (block_renderer.cpp). All three classify every
// sample bit-identically (the same IEEE operations on the same half-precision table, no FMA
// contraction); the SIMD kernels accumulate a chunk's opacity with a prefix product of
// transmittances, so pixels agree to float rounding. docs/render.md describes them. Internal to
// render/.

#include "render/volume.h"

#include <cstdint>

namespace tessera::render::detail {

// One ray segment through one block: sample k (begin <= k < end) sits at voxel-index coordinates
// o + k*d relative to the block's first stored voxel.
struct RaySegment {
    const std::byte* data;
    std::int64_t stride_y, stride_z;  // in voxels
    int lo[3], hi[3];  // valid base indices of a trilinear stencil
    float o[3], d[3];
    std::int64_t begin, end;
    // Per macro-cell flags (BlockAccel::opaque_cells, readable 3 bytes past the last), or null:
    // a sample whose stencil base (i - lo) / kMacroCellSize lies in a 0 cell adds nothing, so
    // kernels may skip it (and do not count it as a sample).
    const std::uint8_t* opaque = nullptr;
    int macro_x = 0, macro_y = 0;  // macro grid cells along x and y
    // Index of the last stored voxel per axis: the gradient stencil's neighbours are clamped to
    // [0, last], which is the volume's edge (blocks carry kGhostVoxels elsewhere).
    int last[3] = {0, 0, 0};
};

// What the shaded kernels need (render/shading.h gives the model), in voxel-index space: a
// world vector w enters as w / spacing per axis, so that with g the central differences of a
// sample, g . light is |grad f| times the world-space n.l up to the factor the normalization
// removes.
struct ShadeView {
    float light[3];  // towards the light
    float halfway[3];  // the Blinn half vector
    float view[3];  // camera into the scene (the two-sided flip)
    float inv_spacing2[3];  // 1 / spacing^2 per axis: |g|^2 in world units
    // g is first multiplied by this (the table's entries per scalar unit), so that the squares
    // neither underflow nor overflow whatever the data's scale.
    float gradient_scale;
    float ambient, diffuse, specular;
    float min_gradient2;  // |g|^2 below which (or when not finite) a sample is not shaded
    const float* specular_table;  // kSpecularTableSize + 1 entries
};

struct LutView {
    const float* table;  // kLutSize entries of premultiplied RGBA
    const std::uint64_t* packed;  // the same entries as four halves (TransferLut::packed)
    float scale, offset, max_index;
    const ShadeView* shade = nullptr;  // non-null for the shaded kernels
};

// Samples a kernel call advances a ray by (the block renderer's turn length). The SIMD kernels
// prefetch the voxels of a ray's next turn, which comes after the other rays of its packet have
// had theirs: the loads are in flight meanwhile.
constexpr std::int64_t kTurnSamples = 64;

// The state of a ray between kernel calls. A kernel call advances the ray to at least sample
// `limit` (whole chunks: the SIMD kernels' chunks start at multiples of their width in absolute
// sample index) and may be called again to continue; rays of a pixel packet are advanced in
// turns so that neighbouring rays read the same cache lines at about the same time. No kernel's
// arithmetic depends on where calls end: chunks are aligned, the AVX2 kernel adds each chunk's
// sum in turn, the AVX-512 kernel keeps per-lane sums in the state, the scalar kernel goes
// sample by sample. So turns may start wherever a range begins.
struct alignas(64) RayState {
    // The AVX-512 kernel's colour sums per lane (lane j: samples k = j mod 16) while the ray is
    // in a segment, reduced into r, g, b when it leaves it; zero between segments.
    alignas(64) float lanes[3][16] = {};
    float r = 0, g = 0, b = 0;
    float alpha = 0;  // scalar kernel's accumulator; final alpha when done
    float transmittance = 1;  // AVX2 kernel's accumulator
    std::int64_t k = -1;  // next sample; -1 before the first call
    std::int64_t samples = 0;
    bool done = false;
};

using RayKernel = void (*)(const RaySegment&, const LutView&, float stop, std::int64_t limit,
                           RayState&);

// The scalar kernel for `type`; `shaded` kernels read LutView::shade (docs/render.md).
RayKernel scalar_kernel(ScalarType type, bool shaded = false);
// The AVX2 kernel for `type`, or nullptr when this CPU (or build) has no AVX2. Needs at least
// kSimdPaddingBytes readable bytes after the block's last voxel (allocate_block provides them).
RayKernel avx2_kernel(ScalarType type, bool shaded = false);
// The AVX-512 (F/BW/VL) kernel, 16 samples per chunk, or nullptr without AVX-512. Same padding.
RayKernel avx512_kernel(ScalarType type, bool shaded = false);

}  // namespace tessera::render::detail
