#include "render/detail/half.h"

#include <immintrin.h>
#include <catch2/catch.hpp>

#include <cmath>
#include <cstring>
#include <limits>

using namespace tessera::render::detail;

namespace {

float from_bits(std::uint32_t bits) {
    float f;
    std::memcpy(&f, &bits, sizeof f);
    return f;
}

// The hardware's conversions (F16C), round to nearest even.
__attribute__((target("f16c"))) std::uint16_t f16c_from_float(float f) {
    return static_cast<std::uint16_t>(
        _mm_extract_epi16(_mm_cvtps_ph(_mm_set_ss(f), _MM_FROUND_TO_NEAREST_INT), 0));
}
__attribute__((target("f16c"))) float f16c_to_float(std::uint16_t h) {
    return _mm_cvtss_f32(_mm_cvtph_ps(_mm_cvtsi32_si128(h)));
}

bool same(float a, float b) {
    return std::memcmp(&a, &b, sizeof a) == 0 || (std::isnan(a) && std::isnan(b));
}

}  // namespace

TEST_CASE("half conversions round to nearest even and widen exactly", "[render][half]") {
    CHECK(half_from_float(0.0f) == 0x0000);
    CHECK(half_from_float(-0.0f) == 0x8000);
    CHECK(half_from_float(1.0f) == 0x3c00);
    CHECK(half_from_float(65504.0f) == 0x7bff);
    CHECK(half_from_float(65520.0f) == 0x7c00);  // the tie above the largest half rounds to inf
    CHECK(half_from_float(std::ldexp(1.0f, -24)) == 0x0001);
    CHECK(half_from_float(std::ldexp(1.0f, -25)) == 0x0000);  // tie with 0: even
    CHECK(half_from_float(std::ldexp(1.5f, -25)) == 0x0001);
    CHECK(half_from_float(std::numeric_limits<float>::infinity()) == 0x7c00);
    CHECK((half_from_float(std::numeric_limits<float>::quiet_NaN()) & 0x7fff) > 0x7c00);
    for (std::uint32_t h = 0; h < 0x7c00; ++h) {  // every finite half survives a round trip
        const auto half = static_cast<std::uint16_t>(h);
        REQUIRE(half_from_float(float_from_half(half)) == half);
        REQUIRE(half_from_float(-float_from_half(half)) == (half | 0x8000));
    }
}

TEST_CASE("half conversions agree with F16C on every half and on a sweep of floats",
          "[render][half]") {
    if (!__builtin_cpu_supports("f16c")) {
        WARN("this CPU has no F16C: nothing to compare with");
        return;
    }
    for (std::uint32_t h = 0; h <= 0xffff; ++h) {
        const auto half = static_cast<std::uint16_t>(h);
        REQUIRE(same(float_from_half(half), f16c_to_float(half)));
    }
    // Every float bit pattern with a stride coprime to 2 (and some fine steps near the
    // subnormal and rounding edges through the odd stride's residues).
    for (std::uint64_t bits = 0; bits <= 0xffffffffu; bits += 4099) {
        const float f = from_bits(static_cast<std::uint32_t>(bits));
        if (std::isnan(f)) continue;
        REQUIRE(half_from_float(f) == f16c_from_float(f));
    }
    for (std::uint32_t bits = 0x33000000u - 4096; bits < 0x38800000u + 4096; bits += 7) {
        REQUIRE(half_from_float(from_bits(bits)) == f16c_from_float(from_bits(bits)));
    }
}
