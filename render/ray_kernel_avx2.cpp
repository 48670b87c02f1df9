// The AVX2 ray kernel: SIMD across 8 consecutive samples of one ray. Positions, stencil indices,
// the 8 voxel gathers, trilinear weights and the transfer-function lookup run 8 samples at a
// time, with the same IEEE operations in the same order as the scalar kernel (no FMA
// contraction), so every sample's classified colour is bit-identical. The front-to-back
// accumulation of a chunk uses a prefix product of transmittances instead of the scalar
// recurrence (which costs a multiply-add latency per sample): that regroups the sums, so pixels
// agree with the scalar kernel to float rounding (about 1e-6), and early termination happens at
// the same sample except where the threshold falls within that rounding.
// Selected at run time (__builtin_cpu_supports), so the binary runs on CPUs without AVX2.

#include "render/detail/ray_kernel.h"
#include "render/shading.h"

#include <immintrin.h>

#include <algorithm>
#include <cfloat>

namespace tessera::render::detail {
namespace {

template <typename T>
__attribute__((target("avx2"))) inline __m256 gather_voxels(const std::byte* data, __m256i index) {
    if constexpr (sizeof(T) == 1) {
        __m256i w = _mm256_i32gather_epi32(reinterpret_cast<const int*>(data), index, 1);
        return _mm256_cvtepi32_ps(_mm256_and_si256(w, _mm256_set1_epi32(0xff)));
    } else if constexpr (sizeof(T) == 2) {
        __m256i w = _mm256_i32gather_epi32(reinterpret_cast<const int*>(data),
                                           _mm256_add_epi32(index, index), 1);
        return _mm256_cvtepi32_ps(_mm256_and_si256(w, _mm256_set1_epi32(0xffff)));
    } else {
        return _mm256_i32gather_ps(reinterpret_cast<const float*>(data), index, 4);
    }
}

// For 8- and 16-bit voxels: the voxel at `index` and the one after it, from one 32-bit gather.
template <typename T>
__attribute__((target("avx2"))) inline void gather_pair(const std::byte* data, __m256i index,
                                                        __m256& first, __m256& second) {
    constexpr int bits = 8 * sizeof(T);
    const __m256i mask = _mm256_set1_epi32((1 << bits) - 1);
    const __m256i offset = sizeof(T) == 1 ? index : _mm256_add_epi32(index, index);
    const __m256i w = _mm256_i32gather_epi32(reinterpret_cast<const int*>(data), offset, 1);
    first = _mm256_cvtepi32_ps(_mm256_and_si256(w, mask));
    second = _mm256_cvtepi32_ps(_mm256_and_si256(_mm256_srli_epi32(w, bits), mask));
}

__attribute__((target("avx2"))) inline __m256 lerp(__m256 a, __m256 b, __m256 t) {
    return _mm256_add_ps(a, _mm256_mul_ps(t, _mm256_sub_ps(b, a)));
}

__attribute__((target("avx2"))) inline float hsum(__m256 v) {
    __m128 x = _mm_add_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps(v, 1));
    x = _mm_add_ps(x, _mm_movehl_ps(x, x));
    x = _mm_add_ss(x, _mm_shuffle_ps(x, x, 0x55));
    return _mm_cvtss_f32(x);
}

__attribute__((target("avx2"))) inline __m256 trilerp(__m256 d000, __m256 d100, __m256 d010,
                                                      __m256 d110, __m256 d001, __m256 d101,
                                                      __m256 d011, __m256 d111, __m256 fx,
                                                      __m256 fy, __m256 fz) {
    const __m256 c0 = lerp(lerp(d000, d100, fx), lerp(d010, d110, fx), fy);
    const __m256 c1 = lerp(lerp(d001, d101, fx), lerp(d011, d111, fx), fy);
    return lerp(c0, c1, fz);
}

// The voxels at `index` and index + 1, for any voxel type.
template <typename T>
__attribute__((target("avx2"))) inline void gather_two(const std::byte* data, __m256i index,
                                                       __m256& first, __m256& second) {
    if constexpr (sizeof(T) <= 2) {
        gather_pair<T>(data, index, first, second);
    } else {
        first = gather_voxels<T>(data, index);
        second = gather_voxels<T>(data, _mm256_add_epi32(index, _mm256_set1_epi32(1)));
    }
}

// Offsets to the gradient stencil's neighbours: max(i - 1, 0) - i and min(i + 2, last) - i.
__attribute__((target("avx2"))) inline __m256i below(__m256i i) {
    return _mm256_sub_epi32(
        _mm256_max_epi32(_mm256_sub_epi32(i, _mm256_set1_epi32(1)), _mm256_setzero_si256()), i);
}
__attribute__((target("avx2"))) inline __m256i above(__m256i i, int last) {
    return _mm256_sub_epi32(
        _mm256_min_epi32(_mm256_add_epi32(i, _mm256_set1_epi32(2)), _mm256_set1_epi32(last)), i);
}

// The gradient of 8 samples as the scalar kernel's gradient() computes it (the same differences
// and interpolation order): v holds the stencil's voxels v000, v100, v010, v110, v001, v101,
// v011, v111; the neighbours are gathered here, clamped to the stored voxels.
template <typename T>
__attribute__((target("avx2"))) inline void gradient(const RaySegment& s, __m256i base, __m256i ix,
                                                     __m256i iy, __m256i iz, const __m256 v[8],
                                                     __m256 fx, __m256 fy, __m256 fz, __m256 g[3]) {
    const __m256i sy = _mm256_set1_epi32(static_cast<int>(s.stride_y));
    const __m256i sz = _mm256_set1_epi32(static_cast<int>(s.stride_z));
    const __m256i xm = below(ix), xp = above(ix, s.last[0]);
    const __m256i ym = _mm256_mullo_epi32(below(iy), sy);
    const __m256i yp = _mm256_mullo_epi32(above(iy, s.last[1]), sy);
    const __m256i zm = _mm256_mullo_epi32(below(iz), sz);
    const __m256i zp = _mm256_mullo_epi32(above(iz, s.last[2]), sz);
    const __m256i b010 = _mm256_add_epi32(base, sy), b001 = _mm256_add_epi32(base, sz);
    const __m256i b011 = _mm256_add_epi32(b010, sz);
    // x: the -1 and +2 neighbours of each of the four rows.
    const __m256i rows[4] = {base, b010, b001, b011};
    __m256 dx[8];
    for (int r = 0; r < 4; ++r) {
        __m256 minus, plus;
        if constexpr (sizeof(T) == 1) {
            // One 32-bit gather at the -1 neighbour holds the +2 one too: it is byte xp - xm.
            const __m256i w = _mm256_i32gather_epi32(reinterpret_cast<const int*>(s.data),
                                                     _mm256_add_epi32(rows[r], xm), 1);
            const __m256i byte = _mm256_set1_epi32(0xff);
            minus = _mm256_cvtepi32_ps(_mm256_and_si256(w, byte));
            plus = _mm256_cvtepi32_ps(_mm256_and_si256(
                _mm256_srlv_epi32(w, _mm256_slli_epi32(_mm256_sub_epi32(xp, xm), 3)), byte));
        } else {
            minus = gather_voxels<T>(s.data, _mm256_add_epi32(rows[r], xm));
            plus = gather_voxels<T>(s.data, _mm256_add_epi32(rows[r], xp));
        }
        dx[2 * r] = _mm256_sub_ps(v[2 * r + 1], minus);
        dx[2 * r + 1] = _mm256_sub_ps(plus, v[2 * r]);
    }
    g[0] = trilerp(dx[0], dx[1], dx[2], dx[3], dx[4], dx[5], dx[6], dx[7], fx, fy, fz);
    // y: the rows before and after the stencil, at z and z + 1.
    __m256 m0, m1, p0, p1;
    __m256 dy[8];
    for (int zz = 0; zz < 2; ++zz) {
        const __m256i row = zz == 0 ? base : b001;
        gather_two<T>(s.data, _mm256_add_epi32(row, ym), m0, m1);
        gather_two<T>(s.data, _mm256_add_epi32(row, yp), p0, p1);
        const __m256* c = v + 4 * zz;  // v0 0 z, v1 0 z, v0 1 z, v1 1 z
        dy[4 * zz + 0] = _mm256_sub_ps(c[2], m0);
        dy[4 * zz + 1] = _mm256_sub_ps(c[3], m1);
        dy[4 * zz + 2] = _mm256_sub_ps(p0, c[0]);
        dy[4 * zz + 3] = _mm256_sub_ps(p1, c[1]);
    }
    g[1] = trilerp(dy[0], dy[1], dy[2], dy[3], dy[4], dy[5], dy[6], dy[7], fx, fy, fz);
    // z: the slices before and after the stencil, at y and y + 1.
    __m256 dz[8];
    for (int yy = 0; yy < 2; ++yy) {
        const __m256i row = yy == 0 ? base : b010;
        gather_two<T>(s.data, _mm256_add_epi32(row, zm), m0, m1);
        gather_two<T>(s.data, _mm256_add_epi32(row, zp), p0, p1);
        dz[2 * yy + 0] = _mm256_sub_ps(v[4 + 2 * yy], m0);
        dz[2 * yy + 1] = _mm256_sub_ps(v[5 + 2 * yy], m1);
        dz[4 + 2 * yy + 0] = _mm256_sub_ps(p0, v[2 * yy]);
        dz[4 + 2 * yy + 1] = _mm256_sub_ps(p1, v[2 * yy + 1]);
    }
    g[2] = trilerp(dz[0], dz[1], dz[2], dz[3], dz[4], dz[5], dz[6], dz[7], fx, fy, fz);
}

__attribute__((target("avx2"))) inline __m256 dot3(const __m256 g[3], const float w[3]) {
    return _mm256_add_ps(_mm256_add_ps(_mm256_mul_ps(g[0], _mm256_set1_ps(w[0])),
                                       _mm256_mul_ps(g[1], _mm256_set1_ps(w[1]))),
                         _mm256_mul_ps(g[2], _mm256_set1_ps(w[2])));
}

// Shades 8 samples' premultiplied colours (opacity a) as the scalar kernel's shade() does.
__attribute__((target("avx2"))) inline void shade(const ShadeView& sv, const __m256 gradient[3],
                                                  __m256 a, __m256& r, __m256& gr, __m256& b) {
    const __m256 zero = _mm256_setzero_ps(), unit = _mm256_set1_ps(1.0f);
    const __m256 scale = _mm256_set1_ps(sv.gradient_scale);
    const __m256 g[3] = {_mm256_mul_ps(gradient[0], scale), _mm256_mul_ps(gradient[1], scale),
                         _mm256_mul_ps(gradient[2], scale)};
    const __m256 gw2 = _mm256_add_ps(
        _mm256_add_ps(_mm256_mul_ps(_mm256_mul_ps(g[0], g[0]), _mm256_set1_ps(sv.inv_spacing2[0])),
                      _mm256_mul_ps(_mm256_mul_ps(g[1], g[1]), _mm256_set1_ps(sv.inv_spacing2[1]))),
        _mm256_mul_ps(_mm256_mul_ps(g[2], g[2]), _mm256_set1_ps(sv.inv_spacing2[2])));
    // No gradient, or one that is NaN or beyond float: unshaded.
    const __m256 lit =
        _mm256_and_ps(_mm256_cmp_ps(gw2, _mm256_set1_ps(sv.min_gradient2), _CMP_GE_OQ),
                      _mm256_cmp_ps(gw2, _mm256_set1_ps(FLT_MAX), _CMP_LE_OQ));
    if (_mm256_movemask_ps(lit) == 0) return;
    const __m256 inv = _mm256_div_ps(unit, _mm256_sqrt_ps(gw2));
    const __m256 dl = dot3(g, sv.light), dh = dot3(g, sv.halfway), dv = dot3(g, sv.view);
    const __m256 flip = _mm256_cmp_ps(dv, zero, _CMP_LT_OQ);
    const __m256 sign = _mm256_set1_ps(-0.0f);
    const __m256 ndl = _mm256_mul_ps(_mm256_blendv_ps(_mm256_xor_ps(dl, sign), dl, flip), inv);
    const __m256 ndh = _mm256_mul_ps(_mm256_blendv_ps(_mm256_xor_ps(dh, sign), dh, flip), inv);
    const __m256 diffuse = _mm256_max_ps(ndl, zero);
    const __m256 specular_lanes =
        _mm256_and_ps(_mm256_cmp_ps(ndl, zero, _CMP_GT_OQ),
                      _mm256_cmp_ps(ndh, _mm256_set1_ps(0.001f), _CMP_GT_OQ));
    const __m256 f = _mm256_add_ps(
        _mm256_mul_ps(_mm256_min_ps(ndh, unit), _mm256_set1_ps(float(kSpecularTableSize))),
        _mm256_set1_ps(0.5f));
    const __m256i entry =
        _mm256_and_si256(_mm256_cvttps_epi32(f), _mm256_castps_si256(specular_lanes));
    const __m256 spec =
        _mm256_and_ps(_mm256_i32gather_ps(sv.specular_table, entry, 4), specular_lanes);
    const __m256 fd = _mm256_add_ps(_mm256_set1_ps(sv.ambient),
                                    _mm256_mul_ps(_mm256_set1_ps(sv.diffuse), diffuse));
    const __m256 fs = _mm256_mul_ps(a, _mm256_mul_ps(_mm256_set1_ps(sv.specular), spec));
    r = _mm256_blendv_ps(r, _mm256_min_ps(a, _mm256_add_ps(_mm256_mul_ps(r, fd), fs)), lit);
    gr = _mm256_blendv_ps(gr, _mm256_min_ps(a, _mm256_add_ps(_mm256_mul_ps(gr, fd), fs)), lit);
    b = _mm256_blendv_ps(b, _mm256_min_ps(a, _mm256_add_ps(_mm256_mul_ps(b, fd), fs)), lit);
}

// Prefetches the stencil rows of samples [from, from + kTurnSamples) at 16 evenly spaced samples,
// as the AVX-512 kernel does (ray_kernel_avx512.cpp says why that spacing suffices).
template <typename T>
__attribute__((target("avx2"))) void prefetch_turn(const RaySegment& s, std::int64_t from) {
    constexpr float kSpacing = float(kTurnSamples / 16);
    const __m256 lane = _mm256_setr_ps(0, 1, 2, 3, 4, 5, 6, 7);
    const std::int64_t row = s.stride_y * std::int64_t(sizeof(T)),
                       slice = s.stride_z * std::int64_t(sizeof(T));
    for (int half = 0; half < 2; ++half) {
        const __m256 fk = _mm256_add_ps(_mm256_set1_ps(float(from) + 8 * half * kSpacing),
                                        _mm256_mul_ps(lane, _mm256_set1_ps(kSpacing)));
        __m256i index[3];
        for (int a = 0; a < 3; ++a) {
            const __m256 x =
                _mm256_add_ps(_mm256_set1_ps(s.o[a]), _mm256_mul_ps(fk, _mm256_set1_ps(s.d[a])));
            index[a] = _mm256_min_epi32(
                _mm256_max_epi32(_mm256_cvttps_epi32(x), _mm256_set1_epi32(s.lo[a])),
                _mm256_set1_epi32(s.hi[a]));
        }
        const __m256i base = _mm256_add_epi32(
            index[0],
            _mm256_add_epi32(_mm256_mullo_epi32(index[1], _mm256_set1_epi32(int(s.stride_y))),
                             _mm256_mullo_epi32(index[2], _mm256_set1_epi32(int(s.stride_z)))));
        alignas(32) std::int32_t at[8];
        _mm256_store_si256(reinterpret_cast<__m256i*>(at), base);
        for (int j = 0; j < 8; ++j) {
            const char* p = reinterpret_cast<const char*>(s.data) +
                            std::int64_t(at[j]) * std::int64_t(sizeof(T));
            __builtin_prefetch(p);
            __builtin_prefetch(p + row);
            __builtin_prefetch(p + slice);
            __builtin_prefetch(p + row + slice);
        }
    }
}

// One function on purpose, longer than a screen: this is the loop every sample goes through, and
// its per-call constants and accumulators must stay in registers across the whole loop, which
// steps the compiler does not inline would spill and reload per chunk. The helpers it does call
// are small and inline. Its speed is measured by tests/bench/render (docs/performance.md).
template <typename T, bool kShaded>
__attribute__((target("avx2"))) void march_ray(const RaySegment& s, const LutView& lut, float stop,
                                               std::int64_t limit, RayState& st) {
    const __m256 lane = _mm256_setr_ps(0, 1, 2, 3, 4, 5, 6, 7);
    const __m256 ox = _mm256_set1_ps(s.o[0]), oy = _mm256_set1_ps(s.o[1]),
                 oz = _mm256_set1_ps(s.o[2]);
    const __m256 dx = _mm256_set1_ps(s.d[0]), dy = _mm256_set1_ps(s.d[1]),
                 dz = _mm256_set1_ps(s.d[2]);
    const __m256i lo_x = _mm256_set1_epi32(s.lo[0]), hi_x = _mm256_set1_epi32(s.hi[0]);
    const __m256i lo_y = _mm256_set1_epi32(s.lo[1]), hi_y = _mm256_set1_epi32(s.hi[1]);
    const __m256i lo_z = _mm256_set1_epi32(s.lo[2]), hi_z = _mm256_set1_epi32(s.hi[2]);
    const __m256i sy = _mm256_set1_epi32(static_cast<int>(s.stride_y));
    const __m256i sz = _mm256_set1_epi32(static_cast<int>(s.stride_z));
    const __m256i one = _mm256_set1_epi32(1);
    const __m256 zero = _mm256_setzero_ps(), unit = _mm256_set1_ps(1.0f);
    const __m256 lut_offset = _mm256_set1_ps(lut.offset), lut_scale = _mm256_set1_ps(lut.scale);
    const __m256 half = _mm256_set1_ps(0.5f), lut_max = _mm256_set1_ps(lut.max_index);
    const float* table = lut.table;

    // Front-to-back accumulation of a chunk of 8 samples without a serial dependency from
    // sample to sample: with t_j = 1 - a_j, the inclusive prefix products P_j = t_0...t_j give
    // each sample's weight (the exclusive product, times the transmittance T before the chunk),
    // and the first lane where T * P_j <= 1 - stop is where the scalar loop would stop.
    const __m256i shift1 = _mm256_setr_epi32(0, 0, 1, 2, 3, 4, 5, 6);
    const __m256i shift2 = _mm256_setr_epi32(0, 0, 0, 1, 2, 3, 4, 5);
    const __m256i shift4 = _mm256_setr_epi32(0, 0, 0, 0, 0, 1, 2, 3);
    const __m256i lane_index = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
    float transmittance = st.transmittance, r = st.r, g = st.g, b = st.b;
    const float floor_t = 1.0f - stop;  // stop when the transmittance drops to this or below
    // Chunks start at multiples of 8 in absolute sample index, so a range that begins later
    // (skipped empty space, whose samples add exactly nothing) groups the same samples together
    // and gives bit-identical pixels. Lanes before `begin` are masked out.
    const std::int64_t first = s.begin;
    std::int64_t k = st.k < 0 ? (first & ~std::int64_t(7)) : st.k;
    const std::int64_t k_start = std::max(k, first);
    // A call runs whole chunks whatever the limit, so chunks stay aligned across calls.
    const std::int64_t end = std::min(limit, s.end);
    bool stopped = false;
    std::int64_t skipped = 0;  // samples of skipped chunks: not classified, not counted
    std::int64_t next_test = k;  // first chunk whose macro-cells are looked up
    const __m256i mgx = _mm256_set1_epi32(s.macro_x), mgy = _mm256_set1_epi32(s.macro_y);
    const __m256i byte_mask = _mm256_set1_epi32(0xff);
    if (end < s.end) prefetch_turn<T>(s, end);
    while (k < end) {
        // Lane j holds sample k + j; float(k + j) is exact for k < 2^24, as in the scalar kernel.
        const __m256 fk = _mm256_add_ps(_mm256_set1_ps(float(k)), lane);
        const __m256 x = _mm256_add_ps(ox, _mm256_mul_ps(fk, dx));
        const __m256 y = _mm256_add_ps(oy, _mm256_mul_ps(fk, dy));
        const __m256 z = _mm256_add_ps(oz, _mm256_mul_ps(fk, dz));
        const __m256i ix = _mm256_min_epi32(_mm256_max_epi32(_mm256_cvttps_epi32(x), lo_x), hi_x);
        const __m256i iy = _mm256_min_epi32(_mm256_max_epi32(_mm256_cvttps_epi32(y), lo_y), hi_y);
        const __m256i iz = _mm256_min_epi32(_mm256_max_epi32(_mm256_cvttps_epi32(z), lo_z), hi_z);
        const int count = static_cast<int>(std::min<std::int64_t>(8, s.end - k));
        const int skip = static_cast<int>(std::max<std::int64_t>(0, first - k));
        const __m256 valid = _mm256_castsi256_ps(
            _mm256_and_si256(_mm256_cmpgt_epi32(_mm256_set1_epi32(count), lane_index),
                             _mm256_cmpgt_epi32(lane_index, _mm256_set1_epi32(skip - 1))));
        if (s.opaque && k >= next_test) {
            // As in the AVX-512 kernel: a chunk whose stencils all lie in transparent
            // macro-cells adds exactly nothing, so its gathers are skipped.
            const __m256i cell = _mm256_add_epi32(
                _mm256_srli_epi32(_mm256_sub_epi32(ix, lo_x), 3),
                _mm256_mullo_epi32(
                    mgx,
                    _mm256_add_epi32(_mm256_srli_epi32(_mm256_sub_epi32(iy, lo_y), 3),
                                     _mm256_mullo_epi32(
                                         mgy, _mm256_srli_epi32(_mm256_sub_epi32(iz, lo_z), 3)))));
            const __m256i flags =
                _mm256_and_si256(_mm256_mask_i32gather_epi32(_mm256_setzero_si256(),
                                                             reinterpret_cast<const int*>(s.opaque),
                                                             cell, _mm256_castps_si256(valid), 1),
                                 byte_mask);
            const int occupied = _mm256_movemask_ps(_mm256_castsi256_ps(_mm256_andnot_si256(
                _mm256_cmpeq_epi32(flags, _mm256_setzero_si256()), _mm256_castps_si256(valid))));
            const int valid_bits = _mm256_movemask_ps(valid);
            if (occupied == 0) {
                skipped += __builtin_popcount(static_cast<unsigned>(valid_bits));
                k += 8;
                next_test = k;
                continue;
            }
            next_test = occupied == valid_bits ? k + 32 : k + 8;
        }
        const __m256 fx =
            _mm256_min_ps(_mm256_max_ps(_mm256_sub_ps(x, _mm256_cvtepi32_ps(ix)), zero), unit);
        const __m256 fy =
            _mm256_min_ps(_mm256_max_ps(_mm256_sub_ps(y, _mm256_cvtepi32_ps(iy)), zero), unit);
        const __m256 fz =
            _mm256_min_ps(_mm256_max_ps(_mm256_sub_ps(z, _mm256_cvtepi32_ps(iz)), zero), unit);
        const __m256i base = _mm256_add_epi32(
            ix, _mm256_add_epi32(_mm256_mullo_epi32(iy, sy), _mm256_mullo_epi32(iz, sz)));
        const __m256i b010 = _mm256_add_epi32(base, sy), b001 = _mm256_add_epi32(base, sz);
        const __m256i b011 = _mm256_add_epi32(b010, sz);
        __m256 v000, v100, v010, v110, v001, v101, v011, v111;
        if constexpr (sizeof(T) <= 2) {
            // One 32-bit gather fetches a voxel and its +x neighbour (adjacent in memory).
            gather_pair<T>(s.data, base, v000, v100);
            gather_pair<T>(s.data, b010, v010, v110);
            gather_pair<T>(s.data, b001, v001, v101);
            gather_pair<T>(s.data, b011, v011, v111);
        } else {
            v000 = gather_voxels<T>(s.data, base);
            v100 = gather_voxels<T>(s.data, _mm256_add_epi32(base, one));
            v010 = gather_voxels<T>(s.data, b010);
            v110 = gather_voxels<T>(s.data, _mm256_add_epi32(b010, one));
            v001 = gather_voxels<T>(s.data, b001);
            v101 = gather_voxels<T>(s.data, _mm256_add_epi32(b001, one));
            v011 = gather_voxels<T>(s.data, b011);
            v111 = gather_voxels<T>(s.data, _mm256_add_epi32(b011, one));
        }
        const __m256 c0 = lerp(lerp(v000, v100, fx), lerp(v010, v110, fx), fy);
        const __m256 c1 = lerp(lerp(v001, v101, fx), lerp(v011, v111, fx), fy);
        const __m256 v = lerp(c0, c1, fz);
        // A NaN sample (a NaN voxel among the eight) is transparent, in every kernel.
        const __m256 live = _mm256_and_ps(valid, _mm256_cmp_ps(v, v, _CMP_ORD_Q));
        const __m256 f = _mm256_min_ps(
            _mm256_max_ps(
                _mm256_add_ps(_mm256_mul_ps(_mm256_sub_ps(v, lut_offset), lut_scale), half), zero),
            lut_max);
        const __m256i entry = _mm256_slli_epi32(_mm256_cvttps_epi32(f), 2);
        __m256 cr = _mm256_i32gather_ps(table, entry, 4);
        __m256 cg = _mm256_i32gather_ps(table + 1, entry, 4);
        __m256 cb = _mm256_i32gather_ps(table + 2, entry, 4);
        const __m256 ca = _mm256_i32gather_ps(table + 3, entry, 4);
        if constexpr (kShaded) {
            // Only lanes that take light need a gradient (the others' colour is zero).
            if (_mm256_movemask_ps(_mm256_and_ps(live, _mm256_cmp_ps(ca, zero, _CMP_GT_OQ)))) {
                const __m256 corners[8] = {v000, v100, v010, v110, v001, v101, v011, v111};
                __m256 grad[3];
                gradient<T>(s, base, ix, iy, iz, corners, fx, fy, fz, grad);
                shade(*lut.shade, grad, ca, cr, cg, cb);
            }
        }
        // Invalid and NaN lanes are fully transparent so they change nothing.
        const __m256 t = _mm256_blendv_ps(unit, _mm256_sub_ps(unit, ca), live);
        __m256 p = t;
        p = _mm256_mul_ps(p, _mm256_blend_ps(_mm256_permutevar8x32_ps(p, shift1), unit, 0x01));
        p = _mm256_mul_ps(p, _mm256_blend_ps(_mm256_permutevar8x32_ps(p, shift2), unit, 0x03));
        p = _mm256_mul_ps(p, _mm256_blend_ps(_mm256_permutevar8x32_ps(p, shift4), unit, 0x0f));
        const __m256 before_chunk = _mm256_set1_ps(transmittance);
        const __m256 after = _mm256_mul_ps(before_chunk, p);  // transmittance after each sample
        const int stop_mask = _mm256_movemask_ps(
            _mm256_and_ps(_mm256_cmp_ps(after, _mm256_set1_ps(floor_t), _CMP_LE_OQ), live));
        int used = count;
        if (stop_mask) used = __builtin_ctz(static_cast<unsigned>(stop_mask)) + 1;
        const __m256 keep =
            _mm256_castsi256_ps(_mm256_cmpgt_epi32(_mm256_set1_epi32(used), lane_index));
        // Weight of sample j: the transmittance before it.
        const __m256 before =
            _mm256_blend_ps(_mm256_permutevar8x32_ps(after, shift1), before_chunk, 0x01);
        const __m256 w = _mm256_and_ps(before, _mm256_and_ps(keep, live));
        r += hsum(_mm256_mul_ps(w, cr));
        g += hsum(_mm256_mul_ps(w, cg));
        b += hsum(_mm256_mul_ps(w, cb));
        alignas(32) float after_lanes[8];
        _mm256_store_ps(after_lanes, after);
        // Without a stop take the last lane even past the range's end (those lanes are t = 1):
        // the scan's grouping then never depends on where a range ends, so trailing skipped
        // space changes no bit.
        transmittance = after_lanes[stop_mask ? used - 1 : 7];
        k += used;
        if (stop_mask) {
            stopped = true;
            break;
        }
    }
    k = std::max(k, first);
    k = std::min(k, s.end);
    st.samples += std::max<std::int64_t>(0, k - k_start) - skipped;
    st.r = r, st.g = g, st.b = b, st.transmittance = transmittance;
    st.k = k;
    st.done = stopped || k >= s.end;
    if (st.done) st.alpha = 1.0f - transmittance;
}

}  // namespace

RayKernel avx2_kernel(ScalarType type, bool shaded) {
    if (!__builtin_cpu_supports("avx2")) return nullptr;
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
