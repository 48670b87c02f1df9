#include "render/detail/ray_kernel.h"

#include <algorithm>

namespace tessera::render::detail {
namespace {

// One function on purpose, longer than a screen: this is the loop every sample goes through, and
// its per-call constants and accumulators must stay in registers across the whole loop, which
// steps the compiler does not inline would spill and reload per chunk. The helpers it does call
// are small and inline. Its speed is measured by tests/bench/render (docs/performance.md).
template <typename T>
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
        const float transmit = 1.0f - alpha;
        r += transmit * entry[0];
        g += transmit * entry[1];
        b += transmit * entry[2];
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

RayKernel scalar_kernel(ScalarType type) {
    switch (type) {
        case ScalarType::UInt8:
            return march_ray<std::uint8_t>;
        case ScalarType::UInt16:
            return march_ray<std::uint16_t>;
        case ScalarType::Float32:
            return march_ray<float>;
    }
    return nullptr;
}

}  // namespace tessera::render::detail
