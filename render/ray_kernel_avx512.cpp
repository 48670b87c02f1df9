// The AVX-512 ray kernel: the AVX2 kernel's scheme (ray_kernel_avx2.cpp) with 16 samples per
// chunk. Every sample is classified bit-identically to the scalar kernel; chunks start at
// multiples of 16 in absolute sample index so skipped empty space never regroups the others.
// Selected at run time when the CPU has AVX-512 F/BW/VL. Where the time goes (one core of the
// 2-core EPYC VM, tests/bench/render): gathers dominate, so the transfer function is fetched as
// packed halves (two 8-lane 64-bit gathers instead of four 16-lane ones), the next chunk's
// addresses never wait for this chunk's compositing, and the next turn's voxels are prefetched.

#include "render/detail/ray_kernel.h"

#include <immintrin.h>

#include <algorithm>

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
template <typename T>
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

RayKernel avx512_kernel(ScalarType type) {
    if (!__builtin_cpu_supports("avx512f") || !__builtin_cpu_supports("avx512bw") ||
        !__builtin_cpu_supports("avx512vl")) {
        return nullptr;
    }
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
