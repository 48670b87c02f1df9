// Blend-under throughput of a 3840x2160 float RGBA layer on one core: the AVX2 kernel, its
// scalar baseline, and a plain memcpy of the same bytes (read front + back, write front: 48 bytes
// per pixel; memcpy moves the front layer from the back one: 32 bytes of traffic per pixel plus
// the write-allocate read) in the same run.

#include "../bench_util.h"
#include "composite/blend.h"

#include <cmath>
#include <cstdio>
#include <cstring>
#include <vector>

using namespace tessera;

namespace {

// Rounds to the nearest representable half float (11-bit significand), for the format study.
float to_half_precision(float v) {
    if (v == 0.0f) return 0.0f;
    int exponent;
    const float m = std::frexp(v, &exponent);  // v = m * 2^exponent, 0.5 <= |m| < 1
    if (exponent < -13) return std::ldexp(std::round(std::ldexp(v, 24)), -24);  // subnormal
    return std::ldexp(std::round(std::ldexp(m, 11)), exponent - 11);
}

// Accuracy of partial-image formats over many blends: 256 random faint layers (premultiplied,
// alpha up to 0.05) blended under one by one, each intermediate stored in the format; worst
// final error against a double-precision reference, in 8-bit levels.
void accuracy() {
    std::printf("format,blends,max_error_levels,mean_error_levels\n");
    const int pixels = 4096, layers = 256;
    std::vector<double> reference(pixels * 4, 0.0);
    std::vector<float> f32(pixels * 4, 0.0f), f16(pixels * 4, 0.0f), u8(pixels * 4, 0.0f);
    std::uint32_t seed = 12345;
    auto next = [&] {
        seed = seed * 1664525u + 1013904223u;
        return (seed >> 8) * (1.0 / 16777216.0);
    };
    for (int l = 0; l < layers; ++l) {
        for (int p = 0; p < pixels; ++p) {
            const double a = 0.05 * next();
            const double c[4] = {a * next(), a * next(), a * next(), a};
            const double t = 1.0 - reference[4 * p + 3];
            const float tf = 1.0f - f32[4 * p + 3], th = 1.0f - f16[4 * p + 3],
                        tu = 1.0f - u8[4 * p + 3];
            for (int k = 0; k < 4; ++k) {
                reference[4 * p + k] += t * c[k];
                f32[4 * p + k] += tf * float(c[k]);
                f16[4 * p + k] =
                    to_half_precision(f16[4 * p + k] + th * to_half_precision(float(c[k])));
                const float q = std::round(float(c[k]) * 255.0f) / 255.0f;
                u8[4 * p + k] = std::round((u8[4 * p + k] + tu * q) * 255.0f) / 255.0f;
            }
        }
    }
    auto report = [&](const char* name, const std::vector<float>& v) {
        double worst = 0, sum = 0;
        for (size_t i = 0; i < v.size(); ++i) {
            const double e = std::abs(double(v[i]) - reference[i]) * 255.0;
            worst = std::max(worst, e);
            sum += e;
        }
        std::printf("%s,%d,%.4f,%.4f\n", name, layers, worst, sum / double(v.size()));
    };
    report("float32", f32);
    report("half", f16);
    report("rgba8", u8);
}

}  // namespace

int main() {
    const std::int64_t pixels = 3840LL * 2160;
    std::vector<float> front(static_cast<size_t>(pixels) * 4, 0.25f), back(front.size(), 0.5f),
        copy(front.size());
    bench::print_header("blend: 3840x2160 RGBA float32 layer");
    std::printf("kernel,seconds,gpixel_per_s,gbyte_per_s,ratio_to_scalar,ratio_to_memcpy\n");
    const double t_copy = bench::median_seconds(
        15, [&] { std::memcpy(copy.data(), back.data(), back.size() * sizeof(float)); });
    const double t_scalar = bench::median_seconds(
        15, [&] { composite::blend_under_span_scalar(front.data(), back.data(), pixels); });
    const double t_simd = bench::median_seconds(
        15, [&] { composite::blend_under_span(front.data(), back.data(), pixels); });
    auto row = [&](const char* name, double t, double bytes_per_pixel) {
        std::printf("%s,%.5f,%.3f,%.2f,%.2f,%.2f\n", name, t, pixels / t / 1e9,
                    pixels * bytes_per_pixel / t / 1e9, t_scalar / t, t_copy / t);
    };
    row("memcpy", t_copy, 32);
    row("scalar", t_scalar, 48);
    row("avx2", t_simd, 48);
    std::printf(
        "# gbyte_per_s counts bytes read + written; the blend reads 2 layers and writes 1\n");
    accuracy();
}
