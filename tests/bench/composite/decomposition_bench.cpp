// bench_decomposition CONFIG [--frames N] [--threads T] [--blocks one,128,64,...]: what cutting
// the volume into blocks costs on one rank, measured frame by frame. One process builds a
// compositor per block size over the same volume, transfer function and camera orbit, and
// renders frame f with each of them in turn before frame f + 1, so every pair of frames it
// compares ran within a fraction of a second of each other: the host's slow spells, which last
// seconds, hit both alike. Prints per block size the median frame time, the median of the
// per-frame ratios to the first block size, and the samples per frame.
//
// Baseline: the first entry of --blocks (default: one block, the whole volume).

#include "../bench_util.h"
#include "cli/config.h"
#include "composite/compositor.h"
#include "composite/distribution.h"
#include "composite/in_process_transport.h"

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <memory>
#include <sstream>
#include <string>
#include <vector>

using namespace tessera;

namespace {

double median(std::vector<double> v) {
    std::sort(v.begin(), v.end());
    return v.empty() ? 0 : v[v.size() / 2];
}

}  // namespace

int main(int argc, char** argv) {
    if (argc < 2) {
        std::fprintf(
            stderr,
            "usage: bench_decomposition CONFIG [--frames N] [--threads T] [--blocks one,128,64]\n");
        return 2;
    }
    int frames = 12, threads = 2;
    std::string blocks_arg = "one,shipped";
    for (int i = 2; i + 1 < argc; i += 2) {
        const std::string flag = argv[i];
        if (flag == "--frames") frames = std::atoi(argv[i + 1]);
        if (flag == "--threads") threads = std::atoi(argv[i + 1]);
        if (flag == "--blocks") blocks_arg = argv[i + 1];
    }
    const cli::Config config = cli::load_config(argv[1], {});
    auto source = cli::open_volume(config);
    std::vector<std::string> names;
    std::vector<render::Index3> sizes;
    std::stringstream list(blocks_arg);
    for (std::string b; std::getline(list, b, ',');) {
        names.push_back(b);
        if (b == "one") {
            sizes.push_back({1 << 30, 1 << 30, 1 << 30});
        } else if (b == "shipped") {
            sizes.push_back(config.block_size);
        } else {
            const std::int64_t n = std::atoll(b.c_str());
            sizes.push_back({n, n, n});
        }
    }
    bench::print_header("bench_decomposition");
    std::printf("# %s, %dx%d, %d frames of an orbit, 1 rank x %d threads; baseline: %s\n", argv[1],
                config.width, config.height, frames, threads, names[0].c_str());
    render::EmbreeDevice device;
    runtime::Scheduler scheduler({threads, true, 0});
    std::vector<std::unique_ptr<composite::InProcessHub>> hubs;
    std::vector<std::unique_ptr<composite::Compositor>> compositors;
    for (const render::Index3& size : sizes) {
        render::BlockLayout layout(source->desc(), size);
        std::vector<render::BlockData> blocks;
        for (const render::BlockExtent& e : layout.extents())
            blocks.push_back(source->load_block(e));
        hubs.push_back(std::make_unique<composite::InProcessHub>(1));
        std::vector<std::int32_t> owners(static_cast<size_t>(layout.num_blocks()), 0);
        compositors.push_back(composite::make_compositor(
            config.scheme, {layout, owners, hubs.back()->endpoint(0), scheduler, device, 0},
            std::move(blocks)));
    }
    composite::FrameSettings settings = cli::frame_settings(config);
    const render::Orbit orbit =
        config.orbit ? *config.orbit : render::Orbit{frames, std::nullopt, config.camera.up};
    render::Orbit o = orbit;
    o.frames = frames;
    std::vector<std::vector<double>> seconds(sizes.size()), ratios(sizes.size());
    std::vector<double> samples(sizes.size(), 0);
    for (int f = 0; f < frames; ++f) {
        settings.camera = render::orbit_camera(config.camera, o, f);
        std::vector<double> t(sizes.size());
        for (size_t b = 0; b < sizes.size(); ++b) {
            const auto start = std::chrono::steady_clock::now();
            composite::FrameResult r = compositors[b]->render_frame(f, settings);
            t[b] = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
            samples[b] += double(r.stats.samples) / frames;
        }
        if (f == 0) continue;  // the first frame builds the hulls
        for (size_t b = 0; b < sizes.size(); ++b) {
            seconds[b].push_back(t[b]);
            ratios[b].push_back(t[b] / t[0]);
        }
    }
    std::printf(
        "blocks,median_frame_s,ratio_median,ratio_min,ratio_max,samples_per_frame_M,samples_"
        "ratio\n");
    for (size_t b = 0; b < sizes.size(); ++b) {
        std::printf("%s,%.4f,%.3f,%.3f,%.3f,%.2f,%.3f\n", names[b].c_str(), median(seconds[b]),
                    median(ratios[b]), *std::min_element(ratios[b].begin(), ratios[b].end()),
                    *std::max_element(ratios[b].begin(), ratios[b].end()), samples[b] / 1e6,
                    samples[b] / samples[0]);
    }
    return 0;
}
