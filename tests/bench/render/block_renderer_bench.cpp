// Ray-marcher throughput on a 512^3 uint8 volume with no empty space (every voxel non-zero, a
// faint transfer function so rays cross the whole volume): Msamples/s on one core for the AVX2
// kernel and its baseline, the scalar kernel, in the same run.

#include "../bench_util.h"
#include "render/block_renderer.h"

#include <cmath>
#include <cstdio>
#include <cstring>

using namespace tessera;
using namespace tessera::render;

int main(int argc, char** argv) {
    const std::int64_t n = argc > 1 ? std::atoll(argv[1]) : 512;
    VolumeDesc desc{{n, n, n}, {1, 1, 1}, ScalarType::UInt8};
    BlockLayout layout(desc, {n, n, n});
    BlockData block = allocate_block(layout.extent(0), desc.type);
    auto* v = reinterpret_cast<std::uint8_t*>(block.storage->data());
    for (std::int64_t k = 0; k < n; ++k)
        for (std::int64_t j = 0; j < n; ++j)
            for (std::int64_t i = 0; i < n; ++i) {
                double s = std::sin(0.05 * i) * std::cos(0.07 * j) + std::sin(0.03 * k);
                v[i + n * (j + n * k)] = static_cast<std::uint8_t>(128 + 60 * s);
            }
    compute_value_ranges(block);
    TransferFunction tf;
    tf.color = {{0, 0.2, 0.4, 0.9}, {255, 1.0, 0.6, 0.2}};
    tf.opacity = {{0, 0.0005}, {255, 0.002}};
    TransferLut lut(tf, 0.5);
    const double c = (n - 1) / 2.0;
    const bool axis = argc > 2;  // second argument: look along -x (cache-friendly rows)
    CameraView view(axis ? Camera{{c + 2.5 * n, c, c}, {c, c, c}, {0, 0, 1}, 22}
                         : Camera{{c + 2.2 * n, c + 0.9 * n, c + 0.8 * n}, {c, c, c}, {0, 0, 1}, 28},
                    256, 256);
    bench::print_header("block_renderer: 512^3 uint8, step 0.5 voxel, 256x256 rays, no skipping");
    std::printf("kernel,seconds,samples,msamples_per_s,ratio_to_scalar\n");
    double scalar_rate = 0;
    for (int width : {0, 8, 16}) {
        const bool simd = width > 0;
        MarchStats stats;
        PartialImage image;
        double t = bench::median_seconds(5, [&] {
            stats = MarchStats{};
            image = march_block(block, nullptr, view, {0, 0, 256, 256}, lut, {0.5, 2.0f, simd, width}, stats);
        });
        double rate = stats.samples / t / 1e6;
        if (!simd) scalar_rate = rate;
        std::printf("%s,%.4f,%lld,%.1f,%.2f\n", width == 0 ? "scalar" : (width == 8 ? "avx2" : "widest (avx512 if available)"), t,
                    static_cast<long long>(stats.samples), rate, rate / scalar_rate);
    }
}
