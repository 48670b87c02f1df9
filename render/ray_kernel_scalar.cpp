#include "render/detail/ray_kernel.h"
#include "render/shading.h"

#include <algorithm>
#include <cmath>
#include <limits>

namespace tessera::render::detail {
namespace {

inline float lerp(float a, float b, float t) { return a + t * (b - a); }

// Trilinear interpolation of eight corner values, in the order every kernel uses.
inline float trilerp(float d000, float d100, float d010, float d110, float d001, float d101,
                     float d011, float d111, float fx, float fy, float fz) {
    const float c0 = lerp(lerp(d000, d100, fx), lerp(d010, d110, fx), fy);
    const float c1 = lerp(lerp(d001, d101, fx), lerp(d011, d111, fx), fy);
    return lerp(c0, c1, fz);
}

// The gradient of a sample: central differences at the stencil's eight voxels (neighbours
// clamped to the stored voxels, which ends only at the volume's edge), interpolated with the
// sample's weights. `p` is the stencil's base voxel at index (ix, iy, iz); g is twice the
// derivative per voxel.
template <typename T>
void gradient(const RaySegment& s, const T* p, int ix, int iy, int iz, float fx, float fy, float fz,
              float g[3]) {
    const std::int64_t sy = s.stride_y, sz = s.stride_z;
    const std::int64_t xm = std::max(ix - 1, 0) - ix, xp = std::min(ix + 2, s.last[0]) - ix;
    const std::int64_t ym = (std::max(iy - 1, 0) - iy) * sy,
                       yp = (std::min(iy + 2, s.last[1]) - iy) * sy;
    const std::int64_t zm = (std::max(iz - 1, 0) - iz) * sz,
                       zp = (std::min(iz + 2, s.last[2]) - iz) * sz;
    auto v = [p](std::int64_t i) { return float(p[i]); };
    g[0] = trilerp(v(1) - v(xm), v(xp) - v(0), v(sy + 1) - v(sy + xm), v(sy + xp) - v(sy),
                   v(sz + 1) - v(sz + xm), v(sz + xp) - v(sz), v(sy + sz + 1) - v(sy + sz + xm),
                   v(sy + sz + xp) - v(sy + sz), fx, fy, fz);
    g[1] = trilerp(v(sy) - v(ym), v(sy + 1) - v(ym + 1), v(yp) - v(0), v(yp + 1) - v(1),
                   v(sz + sy) - v(sz + ym), v(sz + sy + 1) - v(sz + ym + 1), v(sz + yp) - v(sz),
                   v(sz + yp + 1) - v(sz + 1), fx, fy, fz);
    g[2] = trilerp(v(sz) - v(zm), v(sz + 1) - v(zm + 1), v(sz + sy) - v(zm + sy),
                   v(sz + sy + 1) - v(zm + sy + 1), v(zp) - v(0), v(zp + 1) - v(1),
                   v(zp + sy) - v(sy), v(zp + sy + 1) - v(sy + 1), fx, fy, fz);
}

// Shades one sample's premultiplied colour c (opacity a) with gradient g (render/shading.h),
// with the same operations in the same order as the SIMD kernels' shade().
inline void shade(const ShadeView& sv, const float gradient[3], float a, float c[3]) {
    const float g[3] = {gradient[0] * sv.gradient_scale, gradient[1] * sv.gradient_scale,
                        gradient[2] * sv.gradient_scale};
    const float gw2 = g[0] * g[0] * sv.inv_spacing2[0] + g[1] * g[1] * sv.inv_spacing2[1] +
                      g[2] * g[2] * sv.inv_spacing2[2];
    // No gradient, or one that is NaN or beyond float: unshaded.
    if (!(gw2 >= sv.min_gradient2 && gw2 <= std::numeric_limits<float>::max())) return;
    const float inv = 1.0f / std::sqrt(gw2);
    const float dl = g[0] * sv.light[0] + g[1] * sv.light[1] + g[2] * sv.light[2];
    const float dh = g[0] * sv.halfway[0] + g[1] * sv.halfway[1] + g[2] * sv.halfway[2];
    const float dv = g[0] * sv.view[0] + g[1] * sv.view[1] + g[2] * sv.view[2];
    // n = -g / |g|, flipped to face the viewer (n.v <= 0): that is -g where g.v >= 0, else g.
    const bool flip = dv < 0;
    const float ndl = (flip ? dl : -dl) * inv;
    const float ndh = (flip ? dh : -dh) * inv;
    const float diffuse = std::max(ndl, 0.0f);
    float spec = 0;
    if (ndl > 0 && ndh > 0.001f) {
        const float f = std::min(ndh, 1.0f) * float(kSpecularTableSize) + 0.5f;
        spec = sv.specular_table[static_cast<int>(f)];
    }
    const float fd = sv.ambient + sv.diffuse * diffuse;
    const float fs = a * (sv.specular * spec);
    for (int i = 0; i < 3; ++i) c[i] = std::min(a, c[i] * fd + fs);
}

// One function on purpose, longer than a screen: this is the loop every sample goes through, and
// its per-call constants and accumulators must stay in registers across the whole loop, which
// steps the compiler does not inline would spill and reload per chunk. The helpers it does call
// are small and inline. Its speed is measured by tests/bench/render (docs/performance.md).
template <typename T, bool kShaded>
void march_ray(const RaySegment& s, const LutView& lut, float stop, std::int64_t limit,
               RayState& st) {
    const T* data = reinterpret_cast<const T*>(s.data);
    float r = st.r, g = st.g, b = st.b, alpha = st.alpha;
    std::int64_t k = st.k < 0 ? s.begin : st.k;
    const std::int64_t end = std::min(limit, s.end);
    bool stopped = false;
    std::int64_t skipped = 0;  // samples in transparent macro-cells: not classified, not counted
    for (; k < end; ++k) {
        const float fk = float(k);
        const float x = s.o[0] + fk * s.d[0], y = s.o[1] + fk * s.d[1], z = s.o[2] + fk * s.d[2];
        const int ix = std::clamp(static_cast<int>(x), s.lo[0], s.hi[0]);
        const int iy = std::clamp(static_cast<int>(y), s.lo[1], s.hi[1]);
        const int iz = std::clamp(static_cast<int>(z), s.lo[2], s.hi[2]);
        if (s.opaque &&
            s.opaque[((ix - s.lo[0]) >> 3) +
                     s.macro_x * (((iy - s.lo[1]) >> 3) + s.macro_y * ((iz - s.lo[2]) >> 3))] ==
                0) {
            ++skipped;  // adds exactly nothing
            continue;
        }
        const float fx = std::min(std::max(x - float(ix), 0.f), 1.f);
        const float fy = std::min(std::max(y - float(iy), 0.f), 1.f);
        const float fz = std::min(std::max(z - float(iz), 0.f), 1.f);
        const T* p = data + ix + s.stride_y * iy + s.stride_z * iz;
        const std::int64_t sy = s.stride_y, sz = s.stride_z;
        const float v000 = float(p[0]), v100 = float(p[1]);
        const float v010 = float(p[sy]), v110 = float(p[sy + 1]);
        const float v001 = float(p[sz]), v101 = float(p[sz + 1]);
        const float v011 = float(p[sy + sz]), v111 = float(p[sy + sz + 1]);
        const float c00 = v000 + fx * (v100 - v000);
        const float c10 = v010 + fx * (v110 - v010);
        const float c01 = v001 + fx * (v101 - v001);
        const float c11 = v011 + fx * (v111 - v011);
        const float c0 = c00 + fy * (c10 - c00);
        const float c1 = c01 + fy * (c11 - c01);
        const float v = c0 + fz * (c1 - c0);
        // A NaN sample (a NaN voxel among the eight) is transparent, in every kernel.
        if (v != v) continue;
        const float f = std::min(std::max((v - lut.offset) * lut.scale + 0.5f, 0.f), lut.max_index);
        const float* entry = lut.table + 4 * static_cast<int>(f);
        float c[3] = {entry[0], entry[1], entry[2]};
        if constexpr (kShaded) {
            if (entry[3] > 0) {
                float grad[3];
                gradient(s, p, ix, iy, iz, fx, fy, fz, grad);
                shade(*lut.shade, grad, entry[3], c);
            }
        }
        const float transmit = 1.0f - alpha;
        r += transmit * c[0];
        g += transmit * c[1];
        b += transmit * c[2];
        alpha += transmit * entry[3];
        if (alpha >= stop) {
            ++k;
            stopped = true;
            break;
        }
    }
    st.samples += k - (st.k < 0 ? s.begin : st.k) - skipped;
    st.r = r, st.g = g, st.b = b, st.alpha = alpha;
    st.k = k;
    st.done = stopped || k >= s.end;
}

}  // namespace

RayKernel scalar_kernel(ScalarType type, bool shaded) {
    switch (type) {
        case ScalarType::UInt8:
            return shaded ? march_ray<std::uint8_t, true> : march_ray<std::uint8_t, false>;
        case ScalarType::UInt16:
            return shaded ? march_ray<std::uint16_t, true> : march_ray<std::uint16_t, false>;
        case ScalarType::Float32:
            return shaded ? march_ray<float, true> : march_ray<float, false>;
    }
    return nullptr;
}

}  // namespace tessera::render::detail
