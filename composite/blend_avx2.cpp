// AVX2 blend-under of premultiplied float RGBA: two pixels per 256-bit register, the front's
// alpha broadcast within each pixel. Selected at run time (blend.cpp), same results as the
// scalar loop (one multiply and one add per channel, no FMA).

#include <immintrin.h>

#include <cstdint>

namespace tessera::composite::detail {

__attribute__((target("avx2"))) void blend_under_span_avx2(float* front, const float* back,
                                                           std::int64_t count) {
    const __m256 one = _mm256_set1_ps(1.0f);
    std::int64_t i = 0;
    for (; i + 2 <= count; i += 2) {
        const __m256 f = _mm256_loadu_ps(front + 4 * i);
        const __m256 b = _mm256_loadu_ps(back + 4 * i);
        const __m256 a = _mm256_permute_ps(f, 0xff);  // each pixel's alpha in all four lanes
        _mm256_storeu_ps(front + 4 * i, _mm256_add_ps(f, _mm256_mul_ps(_mm256_sub_ps(one, a), b)));
    }
    for (; i < count; ++i) {
        const float t = 1.0f - front[4 * i + 3];
        for (int c = 0; c < 4; ++c) front[4 * i + c] += t * back[4 * i + c];
    }
}

bool has_avx2() { return __builtin_cpu_supports("avx2"); }

}  // namespace tessera::composite::detail
