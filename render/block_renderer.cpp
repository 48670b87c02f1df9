#include "render/block_renderer.h"

#include "render/detail/ray_kernel.h"
#include "render/sample_range.h"

#include <algorithm>
#include <cmath>

namespace tessera::render {

PartialImage march_block(const BlockData& block, const BlockAccel* accel, const CameraView& view,
                         Rect rect, const TransferLut& lut, const MarchParams& params,
                         MarchStats& stats) {
    PartialImage image(rect);
    const BlockExtent& e = block.extent;
    const Index3 vd = e.voxel_dims();
    detail::RaySegment seg{};
    seg.data = block.data;
    seg.stride_y = vd[0];
    seg.stride_z = vd[0] * vd[1];
    if (accel) {
        static_assert(kMacroCellSize == 8, "the kernels find a sample's macro-cell with >> 3");
        seg.opaque = accel->opaque_cells();
        seg.macro_x = static_cast<int>(block.macro_grid[0]);
        seg.macro_y = static_cast<int>(block.macro_grid[1]);
    }
    Vec3 spacing;
    for (int a = 0; a < 3; ++a) {
        seg.lo[a] = static_cast<int>(e.cell_lo[a] - e.voxel_lo[a]);
        seg.hi[a] = static_cast<int>(e.cell_hi[a] - 1 - e.voxel_lo[a]);
        spacing[a] = (e.world.hi[a] - e.world.lo[a]) / double(e.cell_hi[a] - e.cell_lo[a]);
    }
    const detail::LutView lut_view{lut.data(), lut.packed(), lut.scale(), lut.offset(),
                                   float(TransferLut::kLutSize - 1)};
    // The AVX2 kernel indexes voxels with 32-bit offsets and reads past the last voxel.
    const std::int64_t bytes =
        vd[0] * vd[1] * vd[2] * static_cast<std::int64_t>(scalar_size(block.type));
    detail::RayKernel kernel = nullptr;
    // Widest first: AVX-512, then AVX2, then the portable scalar kernel.
    if (params.simd && block.padded && bytes < (std::int64_t(1) << 30)) {
        if (params.max_simd_width >= 16) kernel = detail::avx512_kernel(block.type);
        if (!kernel) kernel = detail::avx2_kernel(block.type);
    }
    if (!kernel) kernel = detail::scalar_kernel(block.type);

    const Vec3 eye = view.eye();
    const double dt = params.step_world;
    // Voxel-index coordinates of sample k = 0 (the eye) relative to the block's first stored
    // voxel: positions are o + k*d whatever a range begins at, so skipping samples never moves
    // the others (bit-identical images with and without skipping).
    float o[3];
    for (int a = 0; a < 3; ++a)
        o[a] = static_cast<float>(eye[a] / spacing[a] - double(e.voxel_lo[a]));
    std::int64_t samples = 0, rays = 0;
    // Rays are marched in packets of kPacket x kPacket pixels, kStride samples per turn, so
    // neighbouring rays reuse each other's cache lines (a ray alone streams through the block),
    // and each ray's next turn is prefetched by the SIMD kernels while the others march.
    constexpr int kPacket = 4;
    constexpr std::int64_t kStride = detail::kTurnSamples;
    detail::RaySegment segs[kPacket * kPacket];
    detail::RayState states[kPacket * kPacket];
    float* outs[kPacket * kPacket];
    for (int py0 = rect.y0; py0 < rect.y1; py0 += kPacket) {
        for (int px0 = rect.x0; px0 < rect.x1; px0 += kPacket) {
            // The packet's rays and their sample ranges, then one hull query for all of them.
            Vec3 dirs[kPacket * kPacket];
            SampleRange ranges[kPacket * kPacket];
            float* pixels[kPacket * kPacket];
            int count = 0;
            for (int py = py0; py < std::min(py0 + kPacket, rect.y1); ++py) {
                for (int px = px0; px < std::min(px0 + kPacket, rect.x1); ++px) {
                    dirs[count] = view.ray_direction(px, py);
                    ranges[count] = sample_range(eye, dirs[count], e.world, dt);
                    pixels[count] = image.row(py) + (px - rect.x0) * 4;
                    ++count;
                }
            }
            if (accel) accel->clip(eye, dirs, dt, ranges, count);
            int active = 0;
            for (int i = 0; i < count; ++i) {
                if (ranges[i].empty()) continue;
                detail::RaySegment& s = segs[active];
                s = seg;
                for (int a = 0; a < 3; ++a) {
                    s.o[a] = o[a];
                    s.d[a] = static_cast<float>(dt * dirs[i][a] / spacing[a]);
                }
                s.begin = ranges[i].begin;
                s.end = ranges[i].end;
                states[active] = detail::RayState{};
                outs[active] = pixels[i];
                ++active;
            }
            rays += active;
            int live = active;
            while (live > 0) {
                live = 0;
                for (int i = 0; i < active; ++i) {
                    detail::RayState& st = states[i];
                    if (st.done) continue;
                    const std::int64_t k = st.k < 0 ? segs[i].begin : st.k;
                    kernel(segs[i], lut_view, params.termination_alpha, (k / kStride + 1) * kStride,
                           st);
                    live += !st.done;
                }
            }
            for (int i = 0; i < active; ++i) {
                samples += states[i].samples;
                float* out = outs[i];
                out[0] = states[i].r, out[1] = states[i].g, out[2] = states[i].b;
                out[3] = states[i].alpha;
            }
        }
    }
    stats.samples += samples;
    stats.rays += rays;
    return image;
}

}  // namespace tessera::render
