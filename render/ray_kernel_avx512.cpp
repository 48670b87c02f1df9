// The AVX-512 ray kernel: the AVX2 kernel's scheme (ray_kernel_avx2.cpp) with 16 samples per
// chunk. Every sample is classified bit-identically to the scalar kernel; chunks start at
// multiples of 16 in absolute sample index so skipped empty space never regroups the others.
// Selected at run time when the CPU has AVX-512 F/BW/VL.

#include "render/detail/ray_kernel.h"

#include <immintrin.h>

#include <algorithm>

#define TESSERA_AVX512 __attribute__((target("avx512f,avx512bw,avx512vl")))

namespace tessera::render::detail {
namespace {

template <typename T>
TESSERA_AVX512 inline void gather_pair(const std::byte* data, __m512i index, __m512& first, __m512& second) {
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

// Lanes j >= n take v[j - n], lanes below take `fill`.
TESSERA_AVX512 inline __m512 shift_up(__m512 v, int n, __m512 fill) {
    const __m512i index = _mm512_sub_epi32(
        _mm512_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15), _mm512_set1_epi32(n));
    const __mmask16 keep = static_cast<__mmask16>(0xffffu << n);
    return _mm512_mask_permutexvar_ps(fill, keep, _mm512_max_epi32(index, _mm512_setzero_si512()), v);
}

template <typename T>
TESSERA_AVX512 void march_ray(const RaySegment& s, const LutView& lut, float stop, std::int64_t limit,
                              RayState& st) {
    const __m512 lane = _mm512_setr_ps(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
    const __m512 ox = _mm512_set1_ps(s.o[0]), oy = _mm512_set1_ps(s.o[1]), oz = _mm512_set1_ps(s.o[2]);
    const __m512 dx = _mm512_set1_ps(s.d[0]), dy = _mm512_set1_ps(s.d[1]), dz = _mm512_set1_ps(s.d[2]);
    const __m512i lo_x = _mm512_set1_epi32(s.lo[0]), hi_x = _mm512_set1_epi32(s.hi[0]);
    const __m512i lo_y = _mm512_set1_epi32(s.lo[1]), hi_y = _mm512_set1_epi32(s.hi[1]);
    const __m512i lo_z = _mm512_set1_epi32(s.lo[2]), hi_z = _mm512_set1_epi32(s.hi[2]);
    const __m512i sy = _mm512_set1_epi32(static_cast<int>(s.stride_y));
    const __m512i sz = _mm512_set1_epi32(static_cast<int>(s.stride_z));
    const __m512i one = _mm512_set1_epi32(1);
    const __m512 zero = _mm512_setzero_ps(), unit = _mm512_set1_ps(1.0f);
    const __m512 lut_offset = _mm512_set1_ps(lut.offset), lut_scale = _mm512_set1_ps(lut.scale);
    const __m512 half = _mm512_set1_ps(0.5f), lut_max = _mm512_set1_ps(lut.max_index);
    const float* table = lut.table;
    const T* typed = reinterpret_cast<const T*>(s.data);

    float transmittance = st.transmittance, r = st.r, g = st.g, b = st.b;
    const float floor_t = 1.0f - stop;
    const std::int64_t first = s.begin;
    std::int64_t k = st.k < 0 ? (first & ~std::int64_t(15)) : st.k;
    const std::int64_t k_start = std::max(k, first);
    const std::int64_t end = std::min(limit, s.end);
    bool stopped = false;
    while (k < end) {
        const __m512 fk = _mm512_add_ps(_mm512_set1_ps(float(k)), lane);
        const __m512 x = _mm512_add_ps(ox, _mm512_mul_ps(fk, dx));
        const __m512 y = _mm512_add_ps(oy, _mm512_mul_ps(fk, dy));
        const __m512 z = _mm512_add_ps(oz, _mm512_mul_ps(fk, dz));
        const __m512i ix = _mm512_min_epi32(_mm512_max_epi32(_mm512_cvttps_epi32(x), lo_x), hi_x);
        const __m512i iy = _mm512_min_epi32(_mm512_max_epi32(_mm512_cvttps_epi32(y), lo_y), hi_y);
        const __m512i iz = _mm512_min_epi32(_mm512_max_epi32(_mm512_cvttps_epi32(z), lo_z), hi_z);
        const __m512 fx = _mm512_min_ps(_mm512_max_ps(_mm512_sub_ps(x, _mm512_cvtepi32_ps(ix)), zero), unit);
        const __m512 fy = _mm512_min_ps(_mm512_max_ps(_mm512_sub_ps(y, _mm512_cvtepi32_ps(iy)), zero), unit);
        const __m512 fz = _mm512_min_ps(_mm512_max_ps(_mm512_sub_ps(z, _mm512_cvtepi32_ps(iz)), zero), unit);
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
        const __m512 fi = _mm512_min_ps(
            _mm512_max_ps(_mm512_add_ps(_mm512_mul_ps(_mm512_sub_ps(v, lut_offset), lut_scale), half), zero),
            lut_max);
        const __m512i entry = _mm512_slli_epi32(_mm512_cvttps_epi32(fi), 2);
        const __m512 cr = _mm512_i32gather_ps(entry, table, 4);
        const __m512 cg = _mm512_i32gather_ps(entry, table + 1, 4);
        const __m512 cb = _mm512_i32gather_ps(entry, table + 2, 4);
        const __m512 ca = _mm512_i32gather_ps(entry, table + 3, 4);
        const int count = static_cast<int>(std::min<std::int64_t>(16, s.end - k));
        const int skip = static_cast<int>(std::max<std::int64_t>(0, first - k));
        const __mmask16 valid = static_cast<__mmask16>(((1u << count) - 1) & (0xffffu << skip));
        const __m512 t = _mm512_mask_sub_ps(unit, valid, unit, ca);
        __m512 p = t;
        p = _mm512_mul_ps(p, shift_up(p, 1, unit));
        p = _mm512_mul_ps(p, shift_up(p, 2, unit));
        p = _mm512_mul_ps(p, shift_up(p, 4, unit));
        p = _mm512_mul_ps(p, shift_up(p, 8, unit));
        const __m512 before_chunk = _mm512_set1_ps(transmittance);
        const __m512 after = _mm512_mul_ps(before_chunk, p);
        const unsigned stop_mask =
            _mm512_mask_cmp_ps_mask(valid, after, _mm512_set1_ps(floor_t), _CMP_LE_OQ);
        int used = count;
        if (stop_mask) used = __builtin_ctz(stop_mask) + 1;
        const __mmask16 keep = static_cast<__mmask16>(valid & ((used >= 16) ? 0xffffu : ((1u << used) - 1)));
        const __m512 before = shift_up(after, 1, before_chunk);
        const __m512 w = _mm512_maskz_mov_ps(keep, before);
        r += _mm512_reduce_add_ps(_mm512_mul_ps(w, cr));
        g += _mm512_reduce_add_ps(_mm512_mul_ps(w, cg));
        b += _mm512_reduce_add_ps(_mm512_mul_ps(w, cb));
        alignas(64) float after_lanes[16];
        _mm512_store_ps(after_lanes, after);
        // Without a stop take the last lane even past the range's end (those lanes are t = 1):
        // the scan's grouping then never depends on where a range ends, so trailing skipped
        // space changes no bit.
        transmittance = after_lanes[stop_mask ? used - 1 : 15];
        k += used;
        if (stop_mask) {
            stopped = true;
            break;
        }
    }
    k = std::min(std::max(k, first), s.end);
    st.samples += std::max<std::int64_t>(0, k - k_start);
    st.r = r, st.g = g, st.b = b, st.transmittance = transmittance;
    st.k = k;
    st.done = stopped || k >= s.end;
    if (st.done) st.alpha = 1.0f - transmittance;
}

}  // namespace

RayKernel avx512_kernel(ScalarType type) {
    if (!__builtin_cpu_supports("avx512f") || !__builtin_cpu_supports("avx512bw") ||
        !__builtin_cpu_supports("avx512vl")) {
        return nullptr;
    }
    switch (type) {
        case ScalarType::UInt8: return march_ray<std::uint8_t>;
        case ScalarType::UInt16: return march_ray<std::uint16_t>;
        case ScalarType::Float32: return march_ray<float>;
    }
    return nullptr;
}

}  // namespace tessera::render::detail
