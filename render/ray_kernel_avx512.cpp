// The AVX-512 ray kernel: the AVX2 kernel's scheme (ray_kernel_avx2.cpp) with 16 samples per
// chunk. Every sample is classified bit-identically to the scalar kernel; chunks start at
// multiples of 16 in absolute sample index so skipped empty space never regroups the others.
// Selected at run time when the CPU has AVX-512 F/BW/VL. Where the time goes (one core of the
// 2-core EPYC VM, tests/bench/render): gathers dominate, so the transfer function is fetched as
// packed halves (two 8-lane 64-bit gathers instead of four 16-lane ones), the next chunk's
// addresses never wait for this chunk's compositing, and the next turn's voxels are prefetched.

#include "render/detail/ray_kernel.h"
#include "render/shading.h"

#include <immintrin.h>

#include <algorithm>
#include <cfloat>

#define TESSERA_AVX512 __attribute__((target("avx512f,avx512bw,avx512vl")))

// GCC 12's AVX-512 intrinsics fill their unused merge operand with a self-initialized
// _mm512_undefined_ps(), which -Wuninitialized reports once inlined here (GCC bug 105593).
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic ignored "-Wuninitialized"
#endif

namespace tessera::render::detail {
namespace {

template <typename T>
TESSERA_AVX512 inline void gather_pair(const std::byte* data, __m512i index, __m512& first,
                                       __m512& second) {
    constexpr int bits = 8 * sizeof(T);
    const __m512i mask = _mm512_set1_epi32((1 << bits) - 1);
    const __m512i offset = sizeof(T) == 1 ? index : _mm512_add_epi32(index, index);
    const __m512i w = _mm512_i32gather_epi32(offset, reinterpret_cast<const int*>(data), 1);
    first = _mm512_cvtepi32_ps(_mm512_and_si512(w, mask));
    second = _mm512_cvtepi32_ps(_mm512_and_si512(_mm512_srli_epi32(w, bits), mask));
}

TESSERA_AVX512 inline __m512 lerp(__m512 a, __m512 b, __m512 t) {
    return _mm512_add_ps(a, _mm512_mul_ps(t, _mm512_sub_ps(b, a)));
}

// The sum of the 16 lanes, in a fixed order.
TESSERA_AVX512 inline float sum_lanes(__m512 v) {
    v = _mm512_add_ps(v, _mm512_shuffle_f32x4(v, v, _MM_SHUFFLE(1, 0, 3, 2)));
    v = _mm512_add_ps(v, _mm512_shuffle_f32x4(v, v, _MM_SHUFFLE(2, 3, 0, 1)));
    v = _mm512_add_ps(v, _mm512_permute_ps(v, _MM_SHUFFLE(1, 0, 3, 2)));
    v = _mm512_add_ps(v, _mm512_permute_ps(v, _MM_SHUFFLE(2, 3, 0, 1)));
    return _mm512_cvtss_f32(v);
}

// Lanes j >= n take v[j - n], lanes below take `fill`.
TESSERA_AVX512 inline __m512 shift_up(__m512 v, int n, __m512 fill) {
    const __m512i index =
        _mm512_sub_epi32(_mm512_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15),
                         _mm512_set1_epi32(n));
    const __mmask16 keep = static_cast<__mmask16>(0xffffu << n);
    return _mm512_mask_permutexvar_ps(fill, keep, _mm512_max_epi32(index, _mm512_setzero_si512()),
                                      v);
}

TESSERA_AVX512 inline __m512 trilerp(__m512 d000, __m512 d100, __m512 d010, __m512 d110,
                                     __m512 d001, __m512 d101, __m512 d011, __m512 d111, __m512 fx,
                                     __m512 fy, __m512 fz) {
    const __m512 c0 = lerp(lerp(d000, d100, fx), lerp(d010, d110, fx), fy);
    const __m512 c1 = lerp(lerp(d001, d101, fx), lerp(d011, d111, fx), fy);
    return lerp(c0, c1, fz);
}

// The voxel at `index`, for any voxel type.
template <typename T>
TESSERA_AVX512 inline __m512 gather_one(const std::byte* data, __m512i index) {
    if constexpr (sizeof(T) == 4) {
        return _mm512_i32gather_ps(index, reinterpret_cast<const float*>(data), 4);
    } else {
        __m512 first, second;
        gather_pair<T>(data, index, first, second);
        return first;
    }
}

// The voxels at `index` and index + 1, for any voxel type.
template <typename T>
TESSERA_AVX512 inline void gather_two(const std::byte* data, __m512i index, __m512& first,
                                      __m512& second) {
    if constexpr (sizeof(T) <= 2) {
        gather_pair<T>(data, index, first, second);
    } else {
        first = gather_one<T>(data, index);
        second = gather_one<T>(data, _mm512_add_epi32(index, _mm512_set1_epi32(1)));
    }
}

// Offsets to the gradient stencil's neighbours: max(i - 1, 0) - i and min(i + 2, last) - i.
TESSERA_AVX512 inline __m512i below(__m512i i, __m512i one, __m512i zero) {
    return _mm512_sub_epi32(_mm512_max_epi32(_mm512_sub_epi32(i, one), zero), i);
}
TESSERA_AVX512 inline __m512i above(__m512i i, __m512i two, int last) {
    return _mm512_sub_epi32(_mm512_min_epi32(_mm512_add_epi32(i, two), _mm512_set1_epi32(last)), i);
}

// The gradient of 16 samples, as the scalar kernel's gradient() computes it (see the AVX2
// kernel's gradient() for the layout of v).
template <typename T>
TESSERA_AVX512 inline void gradient(const RaySegment& s, __m512i base, __m512i ix, __m512i iy,
                                    __m512i iz, const __m512 v[8], __m512 fx, __m512 fy, __m512 fz,
                                    __m512 g[3]) {
    const __m512i one = _mm512_set1_epi32(1), two = _mm512_set1_epi32(2);
    const __m512i zero = _mm512_setzero_si512();
    const __m512i sy = _mm512_set1_epi32(static_cast<int>(s.stride_y));
    const __m512i sz = _mm512_set1_epi32(static_cast<int>(s.stride_z));
    const __m512i xm = below(ix, one, zero), xp = above(ix, two, s.last[0]);
    const __m512i ym = _mm512_mullo_epi32(below(iy, one, zero), sy);
    const __m512i yp = _mm512_mullo_epi32(above(iy, two, s.last[1]), sy);
    const __m512i zm = _mm512_mullo_epi32(below(iz, one, zero), sz);
    const __m512i zp = _mm512_mullo_epi32(above(iz, two, s.last[2]), sz);
    const __m512i b010 = _mm512_add_epi32(base, sy), b001 = _mm512_add_epi32(base, sz);
    const __m512i b011 = _mm512_add_epi32(b010, sz);
    const __m512i rows[4] = {base, b010, b001, b011};
    __m512 dx[8];
    for (int r = 0; r < 4; ++r) {
        __m512 minus, plus;
        if constexpr (sizeof(T) == 1) {
            // One 32-bit gather at the -1 neighbour holds the +2 one too: it is byte xp - xm.
            const __m512i w = _mm512_i32gather_epi32(_mm512_add_epi32(rows[r], xm),
                                                     reinterpret_cast<const int*>(s.data), 1);
            const __m512i byte = _mm512_set1_epi32(0xff);
            minus = _mm512_cvtepi32_ps(_mm512_and_si512(w, byte));
            plus = _mm512_cvtepi32_ps(_mm512_and_si512(
                _mm512_srlv_epi32(w, _mm512_slli_epi32(_mm512_sub_epi32(xp, xm), 3)), byte));
        } else {
            minus = gather_one<T>(s.data, _mm512_add_epi32(rows[r], xm));
            plus = gather_one<T>(s.data, _mm512_add_epi32(rows[r], xp));
        }
        dx[2 * r] = _mm512_sub_ps(v[2 * r + 1], minus);
        dx[2 * r + 1] = _mm512_sub_ps(plus, v[2 * r]);
    }
    g[0] = trilerp(dx[0], dx[1], dx[2], dx[3], dx[4], dx[5], dx[6], dx[7], fx, fy, fz);
    __m512 m0, m1, p0, p1;
    __m512 dy[8];
    for (int zz = 0; zz < 2; ++zz) {
        const __m512i row = zz == 0 ? base : b001;
        gather_two<T>(s.data, _mm512_add_epi32(row, ym), m0, m1);
        gather_two<T>(s.data, _mm512_add_epi32(row, yp), p0, p1);
        const __m512* c = v + 4 * zz;
        dy[4 * zz + 0] = _mm512_sub_ps(c[2], m0);
        dy[4 * zz + 1] = _mm512_sub_ps(c[3], m1);
        dy[4 * zz + 2] = _mm512_sub_ps(p0, c[0]);
        dy[4 * zz + 3] = _mm512_sub_ps(p1, c[1]);
    }
    g[1] = trilerp(dy[0], dy[1], dy[2], dy[3], dy[4], dy[5], dy[6], dy[7], fx, fy, fz);
    __m512 dz[8];
    for (int yy = 0; yy < 2; ++yy) {
        const __m512i row = yy == 0 ? base : b010;
        gather_two<T>(s.data, _mm512_add_epi32(row, zm), m0, m1);
        gather_two<T>(s.data, _mm512_add_epi32(row, zp), p0, p1);
        dz[2 * yy + 0] = _mm512_sub_ps(v[4 + 2 * yy], m0);
        dz[2 * yy + 1] = _mm512_sub_ps(v[5 + 2 * yy], m1);
        dz[4 + 2 * yy + 0] = _mm512_sub_ps(p0, v[2 * yy]);
        dz[4 + 2 * yy + 1] = _mm512_sub_ps(p1, v[2 * yy + 1]);
    }
    g[2] = trilerp(dz[0], dz[1], dz[2], dz[3], dz[4], dz[5], dz[6], dz[7], fx, fy, fz);
}

TESSERA_AVX512 inline __m512 dot3(const __m512 g[3], const float w[3]) {
    return _mm512_add_ps(_mm512_add_ps(_mm512_mul_ps(g[0], _mm512_set1_ps(w[0])),
                                       _mm512_mul_ps(g[1], _mm512_set1_ps(w[1]))),
                         _mm512_mul_ps(g[2], _mm512_set1_ps(w[2])));
}

// Shades 16 samples' premultiplied colours (opacity a) as the scalar kernel's shade() does.
TESSERA_AVX512 inline void shade(const ShadeView& sv, const __m512 gradient[3], __m512 a, __m512& r,
                                 __m512& gr, __m512& b) {
    const __m512 zero = _mm512_setzero_ps(), unit = _mm512_set1_ps(1.0f);
    const __m512 scale = _mm512_set1_ps(sv.gradient_scale);
    const __m512 g[3] = {_mm512_mul_ps(gradient[0], scale), _mm512_mul_ps(gradient[1], scale),
                         _mm512_mul_ps(gradient[2], scale)};
    const __m512 gw2 = _mm512_add_ps(
        _mm512_add_ps(_mm512_mul_ps(_mm512_mul_ps(g[0], g[0]), _mm512_set1_ps(sv.inv_spacing2[0])),
                      _mm512_mul_ps(_mm512_mul_ps(g[1], g[1]), _mm512_set1_ps(sv.inv_spacing2[1]))),
        _mm512_mul_ps(_mm512_mul_ps(g[2], g[2]), _mm512_set1_ps(sv.inv_spacing2[2])));
    // No gradient, or one that is NaN or beyond float: unshaded.
    const __mmask16 lit = _mm512_cmp_ps_mask(gw2, _mm512_set1_ps(sv.min_gradient2), _CMP_GE_OQ) &
                          _mm512_cmp_ps_mask(gw2, _mm512_set1_ps(FLT_MAX), _CMP_LE_OQ);
    if (lit == 0) return;
    const __m512 inv = _mm512_div_ps(unit, _mm512_sqrt_ps(gw2));
    const __m512 dl = dot3(g, sv.light), dh = dot3(g, sv.halfway), dv = dot3(g, sv.view);
    const __mmask16 flip = _mm512_cmp_ps_mask(dv, zero, _CMP_LT_OQ);
    const __m512 ndl = _mm512_mul_ps(_mm512_mask_blend_ps(flip, _mm512_sub_ps(zero, dl), dl), inv);
    const __m512 ndh = _mm512_mul_ps(_mm512_mask_blend_ps(flip, _mm512_sub_ps(zero, dh), dh), inv);
    const __m512 diffuse = _mm512_max_ps(ndl, zero);
    const __mmask16 specular_lanes = _mm512_cmp_ps_mask(ndl, zero, _CMP_GT_OQ) &
                                     _mm512_cmp_ps_mask(ndh, _mm512_set1_ps(0.001f), _CMP_GT_OQ);
    const __m512 f = _mm512_add_ps(
        _mm512_mul_ps(_mm512_min_ps(ndh, unit), _mm512_set1_ps(float(kSpecularTableSize))),
        _mm512_set1_ps(0.5f));
    const __m512 spec = _mm512_mask_i32gather_ps(zero, specular_lanes, _mm512_cvttps_epi32(f),
                                                 sv.specular_table, 4);
    const __m512 fd = _mm512_add_ps(_mm512_set1_ps(sv.ambient),
                                    _mm512_mul_ps(_mm512_set1_ps(sv.diffuse), diffuse));
    const __m512 fs = _mm512_mul_ps(a, _mm512_mul_ps(_mm512_set1_ps(sv.specular), spec));
    r = _mm512_mask_min_ps(r, lit, a, _mm512_add_ps(_mm512_mul_ps(r, fd), fs));
    gr = _mm512_mask_min_ps(gr, lit, a, _mm512_add_ps(_mm512_mul_ps(gr, fd), fs));
    b = _mm512_mask_min_ps(b, lit, a, _mm512_add_ps(_mm512_mul_ps(b, fd), fs));
}

// Prefetches the stencil rows of samples [from, from + kTurnSamples), at 16 evenly spaced samples
// (every fourth: two voxels of travel or less at the default half-voxel step, so each row a
// stencil touches in between is one of the four fetched at a neighbouring point).
template <typename T>
TESSERA_AVX512 void prefetch_turn(const RaySegment& s, std::int64_t from) {
    constexpr float kSpacing = float(kTurnSamples / 16);
    const __m512 lane = _mm512_setr_ps(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
    const __m512 fk =
        _mm512_add_ps(_mm512_set1_ps(float(from)), _mm512_mul_ps(lane, _mm512_set1_ps(kSpacing)));
    __m512i index[3];
    for (int a = 0; a < 3; ++a) {
        const __m512 x =
            _mm512_add_ps(_mm512_set1_ps(s.o[a]), _mm512_mul_ps(fk, _mm512_set1_ps(s.d[a])));
        index[a] =
            _mm512_min_epi32(_mm512_max_epi32(_mm512_cvttps_epi32(x), _mm512_set1_epi32(s.lo[a])),
                             _mm512_set1_epi32(s.hi[a]));
    }
    const __m512i base = _mm512_add_epi32(
        index[0],
        _mm512_add_epi32(_mm512_mullo_epi32(index[1], _mm512_set1_epi32(int(s.stride_y))),
                         _mm512_mullo_epi32(index[2], _mm512_set1_epi32(int(s.stride_z)))));
    alignas(64) std::int32_t at[16];
    _mm512_store_si512(at, base);
    const std::int64_t row = s.stride_y * std::int64_t(sizeof(T)),
                       slice = s.stride_z * std::int64_t(sizeof(T));
    for (int j = 0; j < 16; ++j) {
        const char* p =
            reinterpret_cast<const char*>(s.data) + std::int64_t(at[j]) * std::int64_t(sizeof(T));
        __builtin_prefetch(p);
        __builtin_prefetch(p + row);
        __builtin_prefetch(p + slice);
        __builtin_prefetch(p + row + slice);
    }
}

// The premultiplied RGBA of 16 table entries: two 64-bit gathers of packed halves, transposed
// into channels with two word permutes, widened exactly to floats.
TESSERA_AVX512 inline void lookup(const std::uint64_t* packed, __m512i entry, __m512& r, __m512& g,
                                  __m512& b, __m512& a) {
    // Halves 0..31 come from lanes 0..7, 32..63 from lanes 8..15; lane j's channel c sits at
    // 4j + c (j < 8) or 32 + 4(j - 8) + c.
    alignas(64) static constexpr std::int16_t kRg[32] = {0,  4,  8,  12, 16, 20, 24, 28, 32, 36, 40,
                                                         44, 48, 52, 56, 60, 1,  5,  9,  13, 17, 21,
                                                         25, 29, 33, 37, 41, 45, 49, 53, 57, 61};
    alignas(64) static constexpr std::int16_t kBa[32] = {2,  6,  10, 14, 18, 22, 26, 30, 34, 38, 42,
                                                         46, 50, 54, 58, 62, 3,  7,  11, 15, 19, 23,
                                                         27, 31, 35, 39, 43, 47, 51, 55, 59, 63};
    const auto* base = reinterpret_cast<const long long*>(packed);
    const __m512i low = _mm512_i32gather_epi64(_mm512_castsi512_si256(entry), base, 8);
    const __m512i high = _mm512_i32gather_epi64(_mm512_extracti64x4_epi64(entry, 1), base, 8);
    const __m512i rg = _mm512_permutex2var_epi16(low, _mm512_load_si512(kRg), high);
    const __m512i ba = _mm512_permutex2var_epi16(low, _mm512_load_si512(kBa), high);
    r = _mm512_cvtph_ps(_mm512_castsi512_si256(rg));
    g = _mm512_cvtph_ps(_mm512_extracti64x4_epi64(rg, 1));
    b = _mm512_cvtph_ps(_mm512_castsi512_si256(ba));
    a = _mm512_cvtph_ps(_mm512_extracti64x4_epi64(ba, 1));
}

// One function on purpose, longer than a screen: this is the loop every sample goes through, and
// its per-call constants and accumulators must stay in registers across the whole loop, which
// steps the compiler does not inline would spill and reload per chunk. The helpers it does call
// are small and inline. Its speed is measured by tests/bench/render (docs/performance.md).
template <typename T, bool kShaded>
TESSERA_AVX512 void march_ray(const RaySegment& s, const LutView& lut, float stop,
                              std::int64_t limit, RayState& st) {
    const __m512 lane = _mm512_setr_ps(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
    const __m512 ox = _mm512_set1_ps(s.o[0]), oy = _mm512_set1_ps(s.o[1]),
                 oz = _mm512_set1_ps(s.o[2]);
    const __m512 dx = _mm512_set1_ps(s.d[0]), dy = _mm512_set1_ps(s.d[1]),
                 dz = _mm512_set1_ps(s.d[2]);
    const __m512i lo_x = _mm512_set1_epi32(s.lo[0]), hi_x = _mm512_set1_epi32(s.hi[0]);
    const __m512i lo_y = _mm512_set1_epi32(s.lo[1]), hi_y = _mm512_set1_epi32(s.hi[1]);
    const __m512i lo_z = _mm512_set1_epi32(s.lo[2]), hi_z = _mm512_set1_epi32(s.hi[2]);
    const __m512i sy = _mm512_set1_epi32(static_cast<int>(s.stride_y));
    const __m512i sz = _mm512_set1_epi32(static_cast<int>(s.stride_z));
    const __m512i one = _mm512_set1_epi32(1);
    const __m512 zero = _mm512_setzero_ps(), unit = _mm512_set1_ps(1.0f);
    const __m512 lut_offset = _mm512_set1_ps(lut.offset), lut_scale = _mm512_set1_ps(lut.scale);
    const __m512 half = _mm512_set1_ps(0.5f), lut_max = _mm512_set1_ps(lut.max_index);
    const T* typed = reinterpret_cast<const T*>(s.data);

    // The transmittance before the chunk, in every lane; colour sums stay per lane (lane j sums
    // the samples k = j mod 16) from call to call (RayState::lanes) and are reduced once, in a
    // fixed order, when the ray leaves the segment: where calls end changes no bit.
    __m512 before_chunk = _mm512_set1_ps(st.transmittance);
    __m512 sum_r = _mm512_load_ps(st.lanes[0]), sum_g = _mm512_load_ps(st.lanes[1]),
           sum_b = _mm512_load_ps(st.lanes[2]);
    const __m512 floor_t = _mm512_set1_ps(1.0f - stop);
    const __m512i last_lane = _mm512_set1_epi32(15);
    const std::int64_t first = s.begin;
    std::int64_t k = st.k < 0 ? (first & ~std::int64_t(15)) : st.k;
    const std::int64_t k_start = std::max(k, first);
    const std::int64_t end = std::min(limit, s.end);
    bool stopped = false;
    std::int64_t skipped = 0;  // samples of skipped chunks: not classified, not counted
    std::int64_t next_test = k;  // first chunk whose macro-cells are looked up
    const __m512i mgx = _mm512_set1_epi32(s.macro_x), mgy = _mm512_set1_epi32(s.macro_y);
    const __m512i byte_mask = _mm512_set1_epi32(0xff);
    if (end < s.end) prefetch_turn<T>(s, end);
    while (k < end) {
        const __m512 fk = _mm512_add_ps(_mm512_set1_ps(float(k)), lane);
        const __m512 x = _mm512_add_ps(ox, _mm512_mul_ps(fk, dx));
        const __m512 y = _mm512_add_ps(oy, _mm512_mul_ps(fk, dy));
        const __m512 z = _mm512_add_ps(oz, _mm512_mul_ps(fk, dz));
        const __m512i ix = _mm512_min_epi32(_mm512_max_epi32(_mm512_cvttps_epi32(x), lo_x), hi_x);
        const __m512i iy = _mm512_min_epi32(_mm512_max_epi32(_mm512_cvttps_epi32(y), lo_y), hi_y);
        const __m512i iz = _mm512_min_epi32(_mm512_max_epi32(_mm512_cvttps_epi32(z), lo_z), hi_z);
        const int count = static_cast<int>(std::min<std::int64_t>(16, s.end - k));
        const int skip = static_cast<int>(std::max<std::int64_t>(0, first - k));
        const __mmask16 valid = static_cast<__mmask16>(((1u << count) - 1) & (0xffffu << skip));
        if (s.opaque && k >= next_test) {
            // A chunk whose every stencil lies in transparent macro-cells adds exactly nothing
            // (zero opacity, zero premultiplied colour): skip its voxel and table gathers.
            const __m512i cell = _mm512_add_epi32(
                _mm512_srli_epi32(_mm512_sub_epi32(ix, lo_x), 3),
                _mm512_mullo_epi32(
                    mgx,
                    _mm512_add_epi32(_mm512_srli_epi32(_mm512_sub_epi32(iy, lo_y), 3),
                                     _mm512_mullo_epi32(
                                         mgy, _mm512_srli_epi32(_mm512_sub_epi32(iz, lo_z), 3)))));
            const __m512i flags = _mm512_mask_i32gather_epi32(
                _mm512_setzero_si512(), valid, cell, reinterpret_cast<const int*>(s.opaque), 1);
            const __mmask16 occupied = _mm512_mask_test_epi32_mask(valid, flags, byte_mask);
            if (occupied == 0) {
                skipped += __builtin_popcount(valid);
                k += 16;
                next_test = k;
                continue;
            }
            // Inside non-empty cells, test again only every fourth chunk (the test costs about
            // a tenth of a chunk; testing less only ever marches more, so no bit changes).
            next_test = occupied == valid ? k + 64 : k + 16;
        }
        const __m512 fx =
            _mm512_min_ps(_mm512_max_ps(_mm512_sub_ps(x, _mm512_cvtepi32_ps(ix)), zero), unit);
        const __m512 fy =
            _mm512_min_ps(_mm512_max_ps(_mm512_sub_ps(y, _mm512_cvtepi32_ps(iy)), zero), unit);
        const __m512 fz =
            _mm512_min_ps(_mm512_max_ps(_mm512_sub_ps(z, _mm512_cvtepi32_ps(iz)), zero), unit);
        const __m512i base = _mm512_add_epi32(
            ix, _mm512_add_epi32(_mm512_mullo_epi32(iy, sy), _mm512_mullo_epi32(iz, sz)));
        const __m512i b010 = _mm512_add_epi32(base, sy), b001 = _mm512_add_epi32(base, sz);
        const __m512i b011 = _mm512_add_epi32(b010, sz);
        __m512 v000, v100, v010, v110, v001, v101, v011, v111;
        if constexpr (sizeof(T) <= 2) {
            gather_pair<T>(s.data, base, v000, v100);
            gather_pair<T>(s.data, b010, v010, v110);
            gather_pair<T>(s.data, b001, v001, v101);
            gather_pair<T>(s.data, b011, v011, v111);
        } else {
            const float* f = reinterpret_cast<const float*>(typed);
            v000 = _mm512_i32gather_ps(base, f, 4);
            v100 = _mm512_i32gather_ps(_mm512_add_epi32(base, one), f, 4);
            v010 = _mm512_i32gather_ps(b010, f, 4);
            v110 = _mm512_i32gather_ps(_mm512_add_epi32(b010, one), f, 4);
            v001 = _mm512_i32gather_ps(b001, f, 4);
            v101 = _mm512_i32gather_ps(_mm512_add_epi32(b001, one), f, 4);
            v011 = _mm512_i32gather_ps(b011, f, 4);
            v111 = _mm512_i32gather_ps(_mm512_add_epi32(b011, one), f, 4);
        }
        const __m512 c0 = lerp(lerp(v000, v100, fx), lerp(v010, v110, fx), fy);
        const __m512 c1 = lerp(lerp(v001, v101, fx), lerp(v011, v111, fx), fy);
        const __m512 v = lerp(c0, c1, fz);
        // A NaN sample (a NaN voxel among the eight) is transparent, in every kernel.
        const __mmask16 live = _mm512_mask_cmp_ps_mask(valid, v, v, _CMP_ORD_Q);
        const __m512 fi = _mm512_min_ps(
            _mm512_max_ps(
                _mm512_add_ps(_mm512_mul_ps(_mm512_sub_ps(v, lut_offset), lut_scale), half), zero),
            lut_max);
        __m512 cr, cg, cb, ca;
        lookup(lut.packed, _mm512_cvttps_epi32(fi), cr, cg, cb, ca);
        if constexpr (kShaded) {
            // Only lanes that take light need a gradient (the others' colour is zero).
            if (_mm512_mask_cmp_ps_mask(live, ca, zero, _CMP_GT_OQ)) {
                const __m512 corners[8] = {v000, v100, v010, v110, v001, v101, v011, v111};
                __m512 grad[3];
                gradient<T>(s, base, ix, iy, iz, corners, fx, fy, fz, grad);
                shade(*lut.shade, grad, ca, cr, cg, cb);
            }
        }
        const __m512 t = _mm512_mask_sub_ps(unit, live, unit, ca);
        __m512 p = t;
        p = _mm512_mul_ps(p, shift_up(p, 1, unit));
        p = _mm512_mul_ps(p, shift_up(p, 2, unit));
        p = _mm512_mul_ps(p, shift_up(p, 4, unit));
        p = _mm512_mul_ps(p, shift_up(p, 8, unit));
        const __m512 after = _mm512_mul_ps(before_chunk, p);
        const __m512 before = shift_up(after, 1, before_chunk);
        const unsigned stop_mask = _mm512_mask_cmp_ps_mask(live, after, floor_t, _CMP_LE_OQ);
        // The next chunk's addresses must not wait for this chunk's compositing: only a stop
        // (rare, predicted not taken) looks at where in the chunk the ray ends.
        if (__builtin_expect(stop_mask != 0, 0)) {
            const int used = __builtin_ctz(stop_mask) + 1;
            const __mmask16 keep = static_cast<__mmask16>(live & ((1u << used) - 1));
            sum_r = _mm512_mask_add_ps(sum_r, keep, sum_r, _mm512_mul_ps(before, cr));
            sum_g = _mm512_mask_add_ps(sum_g, keep, sum_g, _mm512_mul_ps(before, cg));
            sum_b = _mm512_mask_add_ps(sum_b, keep, sum_b, _mm512_mul_ps(before, cb));
            before_chunk = _mm512_permutexvar_ps(_mm512_set1_epi32(used - 1), after);
            k += used;
            stopped = true;
            break;
        }
        sum_r = _mm512_mask_add_ps(sum_r, live, sum_r, _mm512_mul_ps(before, cr));
        sum_g = _mm512_mask_add_ps(sum_g, live, sum_g, _mm512_mul_ps(before, cg));
        sum_b = _mm512_mask_add_ps(sum_b, live, sum_b, _mm512_mul_ps(before, cb));
        // Without a stop take the last lane even past the range's end (those lanes are t = 1):
        // the scan's grouping then never depends on where a range ends, so trailing skipped
        // space changes no bit.
        before_chunk = _mm512_permutexvar_ps(last_lane, after);
        k += 16;
    }
    const float transmittance = _mm512_cvtss_f32(before_chunk);
    k = std::min(std::max(k, first), s.end);
    st.samples += std::max<std::int64_t>(0, k - k_start) - skipped;
    st.transmittance = transmittance;
    st.k = k;
    st.done = stopped || k >= s.end;
    if (st.done) {
        st.r += sum_lanes(sum_r);
        st.g += sum_lanes(sum_g);
        st.b += sum_lanes(sum_b);
        sum_r = sum_g = sum_b = zero;
        st.alpha = 1.0f - transmittance;
    }
    _mm512_store_ps(st.lanes[0], sum_r);
    _mm512_store_ps(st.lanes[1], sum_g);
    _mm512_store_ps(st.lanes[2], sum_b);
}

}  // namespace

RayKernel avx512_kernel(ScalarType type, bool shaded) {
    if (!__builtin_cpu_supports("avx512f") || !__builtin_cpu_supports("avx512bw") ||
        !__builtin_cpu_supports("avx512vl")) {
        return nullptr;
    }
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
