// Ray-marcher throughput on a 512^3 uint8 volume with no empty space (every voxel non-zero, a
// faint transfer function so rays cross the whole volume): Msamples/s on one core for the AVX2
// and AVX-512 kernels and their baseline, the scalar kernel, in the same run. Arguments: edge
// length (512), and anything as a second argument for the axis-aligned view.

#include "../bench_util.h"
#include "render/block_renderer.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <vector>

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
    CameraView view(axis
                        ? Camera{{c + 2.5 * n, c, c}, {c, c, c}, {0, 0, 1}, 22}
                        : Camera{{c + 2.2 * n, c + 0.9 * n, c + 0.8 * n}, {c, c, c}, {0, 0, 1}, 28},
                    256, 256);
    bench::print_header(
        axis ? "block_renderer: 512^3 uint8, step 0.5 voxel, 256x256 rays along -x, no skipping"
             : "block_renderer: 512^3 uint8, step 0.5 voxel, 256x256 rays, diagonal view, no "
               "skipping");
    // The kernels take turns, one run each per round, so a slow spell of this shared machine
    // slows them alike; the ratio compares medians of the same rounds.
    const int widths[] = {0, 8, 16};
    const char* names[] = {"scalar", "avx2", "widest (avx512 if available)"};
    constexpr int kRounds = 7;
    std::vector<double> times[3];
    std::int64_t samples[3] = {};
    for (int round = 0; round < kRounds; ++round) {
        for (int w = 0; w < 3; ++w) {
            MarchStats stats;
            const auto start = std::chrono::steady_clock::now();
            PartialImage image = march_block(block, nullptr, view, {0, 0, 256, 256}, lut,
                                             {0.5, 2.0f, widths[w] > 0, widths[w]}, stats);
            times[w].push_back(
                std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count());
            samples[w] = stats.samples;
        }
    }
    std::printf(
        "kernel,median_seconds,samples,msamples_per_s,best_msamples_per_s,ratio_to_scalar\n");
    double scalar_rate = 0;
    for (int w = 0; w < 3; ++w) {
        std::sort(times[w].begin(), times[w].end());
        const double median = times[w][kRounds / 2];
        const double rate = samples[w] / median / 1e6;
        if (w == 0) scalar_rate = rate;
        std::printf("%s,%.4f,%lld,%.1f,%.1f,%.2f\n", names[w], median,
                    static_cast<long long>(samples[w]), rate, samples[w] / times[w].front() / 1e6,
                    rate / scalar_rate);
    }
}
