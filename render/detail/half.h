#pragma once
// IEEE 754 binary16 conversions in portable C++ (no F16C needed), for the transfer-function
// table: entries are rounded to half precision once, so the scalar kernel (which reads them as
// floats) and the AVX-512 kernel (which gathers the packed halves and widens them with
// vcvtph2ps) classify every sample identically. Internal to render/.

#include <cstdint>
#include <cstring>

namespace tessera::render::detail {

// Rounds to nearest, ties to even; overflow gives infinity, NaN stays NaN (quiet).
inline std::uint16_t half_from_float(float value) {
    std::uint32_t f;
    std::memcpy(&f, &value, sizeof f);
    const std::uint32_t sign = (f >> 16) & 0x8000u;
    const std::uint32_t magnitude = f & 0x7fffffffu;
    if (magnitude >= 0x7f800000u) {  // inf or NaN
        return static_cast<std::uint16_t>(sign | 0x7c00u | (magnitude > 0x7f800000u ? 0x200u : 0u));
    }
    if (magnitude >= 0x477ff000u)
        return static_cast<std::uint16_t>(sign | 0x7c00u);  // rounds past 65504
    if (magnitude < 0x38800000u) {  // below 2^-14: a subnormal half (or zero)
        // value = m * 2^(e - 150) with the implicit bit in m, and a subnormal half is h * 2^-24,
        // so h = m >> (126 - e), rounded; below 2^-25 everything rounds to zero.
        if (magnitude <= 0x33000000u) return static_cast<std::uint16_t>(sign);
        const int shift = 126 - static_cast<int>(magnitude >> 23);  // 14..24
        const std::uint32_t m = (magnitude & 0x7fffffu) | 0x800000u;
        std::uint32_t h = m >> shift;
        const std::uint32_t rest = m & ((1u << shift) - 1), halfway = 1u << (shift - 1);
        if (rest > halfway || (rest == halfway && (h & 1u))) ++h;  // may become the least normal
        return static_cast<std::uint16_t>(sign | h);
    }
    // Normal: rebias the exponent (127 -> 15) and round the 23-bit mantissa to 10 bits.
    const std::uint32_t rebased = magnitude - (112u << 23);
    std::uint32_t h = rebased >> 13;
    const std::uint32_t rest = rebased & 0x1fffu;
    if (rest > 0x1000u || (rest == 0x1000u && (h & 1u))) ++h;  // may carry into the exponent
    return static_cast<std::uint16_t>(sign | h);
}

// Exact.
inline float float_from_half(std::uint16_t half) {
    const std::uint32_t sign = static_cast<std::uint32_t>(half & 0x8000u) << 16;
    const std::uint32_t exponent = (half >> 10) & 0x1fu;
    const std::uint32_t mantissa = half & 0x3ffu;
    std::uint32_t f;
    if (exponent == 0x1fu) {
        f = sign | 0x7f800000u | (mantissa << 13);
    } else if (exponent != 0) {
        f = sign | ((exponent + 112u) << 23) | (mantissa << 13);
    } else if (mantissa == 0) {
        f = sign;
    } else {  // subnormal: normalize
        int e = -1;
        std::uint32_t m = mantissa;
        do {
            ++e;
            m <<= 1;
        } while ((m & 0x400u) == 0);
        f = sign | ((112u - static_cast<std::uint32_t>(e)) << 23) | ((m & 0x3ffu) << 13);
    }
    float value;
    std::memcpy(&value, &f, sizeof value);
    return value;
}

}  // namespace tessera::render::detail
