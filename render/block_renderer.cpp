#include "render/block_renderer.h"

#include "render/sample_range.h"

#include <algorithm>
#include <cmath>

namespace tessera::render {
namespace {

struct Strides {
    std::int64_t y, z;
};

template <typename T>
inline float trilinear(const T* data, Strides st, float x, float y, float z, const int lo[3],
                       const int hi[3]) {
    int ix = std::clamp(static_cast<int>(x), lo[0], hi[0]);
    int iy = std::clamp(static_cast<int>(y), lo[1], hi[1]);
    int iz = std::clamp(static_cast<int>(z), lo[2], hi[2]);
    float fx = std::clamp(x - float(ix), 0.f, 1.f);
    float fy = std::clamp(y - float(iy), 0.f, 1.f);
    float fz = std::clamp(z - float(iz), 0.f, 1.f);
    const T* p = data + ix + st.y * iy + st.z * iz;
    float v000 = float(p[0]), v100 = float(p[1]);
    float v010 = float(p[st.y]), v110 = float(p[st.y + 1]);
    float v001 = float(p[st.z]), v101 = float(p[st.z + 1]);
    float v011 = float(p[st.y + st.z]), v111 = float(p[st.y + st.z + 1]);
    float c00 = v000 + fx * (v100 - v000);
    float c10 = v010 + fx * (v110 - v010);
    float c01 = v001 + fx * (v101 - v001);
    float c11 = v011 + fx * (v111 - v011);
    float c0 = c00 + fy * (c10 - c00);
    float c1 = c01 + fy * (c11 - c01);
    return c0 + fz * (c1 - c0);
}

template <typename T>
PartialImage march(const BlockData& block, const BlockAccel* accel, const CameraView& view,
                   Rect rect, const TransferLut& lut, const MarchParams& params, MarchStats& stats) {
    PartialImage image(rect);
    const BlockExtent& e = block.extent;
    const Index3 vd = e.voxel_dims();
    const Strides st{vd[0], vd[0] * vd[1]};
    const T* data = reinterpret_cast<const T*>(block.data);
    // Valid base-voxel indices of a trilinear stencil inside the block's own cells.
    int lo[3], hi[3];
    Vec3 spacing;
    for (int a = 0; a < 3; ++a) {
        lo[a] = static_cast<int>(e.cell_lo[a] - e.voxel_lo[a]);
        hi[a] = static_cast<int>(e.cell_hi[a] - 1 - e.voxel_lo[a]);
        spacing[a] = (e.world.hi[a] - e.world.lo[a]) / double(e.cell_hi[a] - e.cell_lo[a]);
    }
    const Vec3 eye = view.eye();
    const double dt = params.step_world;
    const float* table = lut.data();
    const float lut_scale = lut.scale(), lut_offset = lut.offset();
    const float lut_max = float(TransferLut::kLutSize - 1);
    const float stop = params.termination_alpha;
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
            // Voxel-index coordinates (relative to the block's first stored voxel) of sample
            // k = 0 (the eye) and the per-step increment. Positions are o + k*d whatever range
            // begins at, so skipping samples never moves the others (bit-identical images).
            float o[3], d[3];
            for (int a = 0; a < 3; ++a) {
                o[a] = static_cast<float>(eye[a] / spacing[a] - double(e.voxel_lo[a]));
                d[a] = static_cast<float>(dt * dir[a] / spacing[a]);
            }
            float r = 0, g = 0, b = 0, alpha = 0;
            std::int64_t k = range.begin;
            for (; k < range.end; ++k) {
                const float fk = float(k);
                const float v = trilinear(data, st, o[0] + fk * d[0], o[1] + fk * d[1],
                                          o[2] + fk * d[2], lo, hi);
                float f = std::clamp((v - lut_offset) * lut_scale + 0.5f, 0.f, lut_max);
                const float* entry = table + 4 * static_cast<int>(f);
                const float transmit = 1.0f - alpha;
                r += transmit * entry[0];
                g += transmit * entry[1];
                b += transmit * entry[2];
                alpha += transmit * entry[3];
                if (alpha >= stop) {
                    ++k;
                    break;
                }
            }
            const std::int64_t i = k - range.begin;
            samples += i;
            out[0] = r, out[1] = g, out[2] = b, out[3] = alpha;
        }
    }
    stats.samples += samples;
    stats.rays += rays;
    return image;
}

}  // namespace

PartialImage march_block(const BlockData& block, const BlockAccel* accel, const CameraView& view,
                         Rect rect, const TransferLut& lut, const MarchParams& params,
                         MarchStats& stats) {
    switch (block.type) {
        case ScalarType::UInt8: return march<std::uint8_t>(block, accel, view, rect, lut, params, stats);
        case ScalarType::UInt16:
            return march<std::uint16_t>(block, accel, view, rect, lut, params, stats);
        case ScalarType::Float32: return march<float>(block, accel, view, rect, lut, params, stats);
    }
    return PartialImage(rect);
}

}  // namespace tessera::render
