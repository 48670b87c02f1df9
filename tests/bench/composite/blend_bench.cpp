// Blend-under throughput of a 3840x2160 float RGBA layer on one core: the AVX2 kernel, its
// scalar baseline, and a plain memcpy of the same bytes (read front + back, write front: 48 bytes
// per pixel; memcpy moves the front layer from the back one: 32 bytes of traffic per pixel plus
// the write-allocate read) in the same run.

#include "../bench_util.h"
#include "composite/blend.h"

#include <cstdio>
#include <cstring>
#include <vector>

using namespace tessera;

int main() {
    const std::int64_t pixels = 3840LL * 2160;
    std::vector<float> front(static_cast<size_t>(pixels) * 4, 0.25f), back(front.size(), 0.5f),
        copy(front.size());
    bench::print_header("blend: 3840x2160 RGBA float32 layer");
    std::printf("kernel,seconds,gpixel_per_s,gbyte_per_s,ratio_to_scalar,ratio_to_memcpy\n");
    const double t_copy = bench::median_seconds(15, [&] {
        std::memcpy(copy.data(), back.data(), back.size() * sizeof(float));
    });
    const double t_scalar = bench::median_seconds(15, [&] {
        composite::blend_under_span_scalar(front.data(), back.data(), pixels);
    });
    const double t_simd = bench::median_seconds(15, [&] {
        composite::blend_under_span(front.data(), back.data(), pixels);
    });
    auto row = [&](const char* name, double t, double bytes_per_pixel) {
        std::printf("%s,%.5f,%.3f,%.2f,%.2f,%.2f\n", name, t, pixels / t / 1e9,
                    pixels * bytes_per_pixel / t / 1e9, t_scalar / t, t_copy / t);
    };
    row("memcpy", t_copy, 32);
    row("scalar", t_scalar, 48);
    row("avx2", t_simd, 48);
    std::printf("# gbyte_per_s counts bytes read + written; the blend reads 2 layers and writes 1\n");
}
