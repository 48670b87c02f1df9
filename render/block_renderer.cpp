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
    Vec3 spacing;
    for (int a = 0; a < 3; ++a) {
        seg.lo[a] = static_cast<int>(e.cell_lo[a] - e.voxel_lo[a]);
        seg.hi[a] = static_cast<int>(e.cell_hi[a] - 1 - e.voxel_lo[a]);
        spacing[a] = (e.world.hi[a] - e.world.lo[a]) / double(e.cell_hi[a] - e.cell_lo[a]);
    }
    const detail::LutView lut_view{lut.data(), lut.scale(), lut.offset(),
                                   float(TransferLut::kLutSize - 1)};
    // The AVX2 kernel indexes voxels with 32-bit offsets and reads past the last voxel.
    const std::int64_t bytes = vd[0] * vd[1] * vd[2] * static_cast<std::int64_t>(scalar_size(block.type));
    detail::RayKernel kernel = nullptr;
    if (params.simd && block.padded && bytes < (std::int64_t(1) << 30)) kernel = detail::avx2_kernel(block.type);
    if (!kernel) kernel = detail::scalar_kernel(block.type);

    const Vec3 eye = view.eye();
    const double dt = params.step_world;
    // Voxel-index coordinates of sample k = 0 (the eye) relative to the block's first stored
    // voxel: positions are o + k*d whatever a range begins at, so skipping samples never moves
    // the others (bit-identical images with and without skipping).
    float o[3];
    for (int a = 0; a < 3; ++a) o[a] = static_cast<float>(eye[a] / spacing[a] - double(e.voxel_lo[a]));
    std::int64_t samples = 0, rays = 0;
    for (int py = rect.y0; py < rect.y1; ++py) {
        float* out = image.row(py);
        for (int px = rect.x0; px < rect.x1; ++px, out += 4) {
            const Vec3 dir = view.ray_direction(px, py);
            SampleRange range = sample_range(eye, dir, e.world, dt);
            if (range.empty()) continue;
            if (accel) accel->clip(eye, dir, dt, range);
            if (range.empty()) continue;
            ++rays;
            for (int a = 0; a < 3; ++a) {
                seg.o[a] = o[a];
                seg.d[a] = static_cast<float>(dt * dir[a] / spacing[a]);
            }
            seg.begin = range.begin;
            seg.end = range.end;
            detail::RayResult result;
            kernel(seg, lut_view, params.termination_alpha, result);
            samples += result.samples;
            out[0] = result.rgba[0], out[1] = result.rgba[1], out[2] = result.rgba[2];
            out[3] = result.rgba[3];
        }
    }
    stats.samples += samples;
    stats.rays += rays;
    return image;
}

}  // namespace tessera::render
