// bench_balance CONFIG [--frames N] [--ranks 4,8,16,64]: how evenly the cross-rank load
// balancing (composite/work_assignment.h) spreads a config's orbit over many ranks, without
// running them: every rank computes the same assignment from the blocks' summaries, so one
// process can compute it for any rank count. Prints per rank count the largest rank's estimated
// cost over the mean (median and worst frame of the orbit), for the balanced assignment (every
// block on every rank, as offline runs and in-situ runs with replication = ranks have it) and
// for the baseline, the static contiguous owners (replication 1).
//
// Time-free: the figures are estimated costs (cost_estimate.h, in samples), the same on every
// machine. docs/performance.md says how well they track measured busy times.

#include "../bench_util.h"
#include "cli/config.h"
#include "composite/block_ranges.h"
#include "composite/block_summary.h"
#include "composite/cost_estimate.h"
#include "composite/distribution.h"
#include "composite/frame_plan.h"
#include "composite/work_assignment.h"
#include "render/camera.h"

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <numeric>
#include <sstream>
#include <string>
#include <vector>

using namespace tessera;

namespace {

double max_over_mean(const std::vector<double>& v) {
    const double mean = std::accumulate(v.begin(), v.end(), 0.0) / double(v.size());
    return mean > 0 ? *std::max_element(v.begin(), v.end()) / mean : 1.0;
}

double median(std::vector<double> v) {
    std::sort(v.begin(), v.end());
    return v.empty() ? 0 : v[v.size() / 2];
}

// Every block's summary: from the file's stored ranges where it has them, else from the voxels.
std::vector<composite::BlockSummary> summaries(const render::VolumeSource& source,
                                               const render::BlockLayout& layout, int group) {
    std::vector<composite::BlockSummary> out;
    for (const render::BlockExtent& e : layout.extents()) {
        if (auto s = composite::stored_summary(source, e, group)) {
            out.push_back(std::move(*s));
        } else {
            out.push_back(composite::summarize(source.load_block(e), group));
        }
    }
    return out;
}

}  // namespace

int main(int argc, char** argv) {
    if (argc < 2) {
        std::fprintf(stderr, "usage: bench_balance CONFIG [--frames N] [--ranks 4,8,16,64]\n");
        return 2;
    }
    int frames = 12;
    std::string ranks_arg = "4,8,16,64";
    for (int i = 2; i + 1 < argc; i += 2) {
        const std::string flag = argv[i];
        if (flag == "--frames") frames = std::atoi(argv[i + 1]);
        if (flag == "--ranks") ranks_arg = argv[i + 1];
    }
    std::vector<int> rank_counts;
    std::stringstream list(ranks_arg);
    for (std::string r; std::getline(list, r, ',');) rank_counts.push_back(std::atoi(r.c_str()));

    const cli::Config config = cli::load_config(argv[1], {});
    auto source = cli::open_volume(config);
    const render::BlockLayout layout(source->desc(), config.block_size);
    const int group = composite::summary_group(layout);
    composite::CostModel costs(layout, summaries(*source, layout, group), group);
    const std::vector<render::ValueRange> ranges = composite::ranges_of(costs.summaries());
    composite::FrameSettings settings = cli::frame_settings(config);
    render::Orbit orbit = config.orbit.value_or(render::Orbit{});
    orbit.frames = frames;

    bench::print_header("bench_balance");
    std::printf(
        "# %s: %d blocks of %lldx%lldx%lld, %dx%d, tiles %dx%d, %d-frame orbit; baseline: "
        "static contiguous owners\n",
        argv[1], layout.num_blocks(), static_cast<long long>(config.block_size[0]),
        static_cast<long long>(config.block_size[1]), static_cast<long long>(config.block_size[2]),
        config.width, config.height, config.tile_width, config.tile_height, frames);
    std::printf("ranks,balanced_median,balanced_worst,static_median,static_worst\n");
    render::TransferLut lut(settings.transfer_function, settings.step_world);
    costs.set_table(lut);
    for (int ranks : rank_counts) {
        const composite::Holdings all = composite::Holdings::any_rank(layout, ranks);
        const composite::Holdings owners(
            composite::assign_blocks(layout, ranks, composite::Distribution::Contiguous));
        std::vector<double> balanced, fixed;
        for (int f = 0; f < frames; ++f) {
            settings.camera = render::orbit_camera(config.camera, orbit, f);
            // Balanced frames split their tiles when the ranks outnumber them (as the
            // renderers do); the static owners keep the config's.
            const composite::FrameSettings fine = composite::tiles_for_balance(settings, ranks);
            composite::FramePlan plan(layout, ranges, lut, fine);
            balanced.push_back(
                max_over_mean(composite::assign_frame(plan, all, ranks, costs, fine).cost));
            const composite::FramePlan coarse(layout, ranges, lut, settings);
            const composite::FrameCosts cc =
                costs.estimate(coarse, settings, composite::stop_alpha(settings));
            fixed.push_back(
                max_over_mean(composite::assign_work(coarse, owners, ranks, &cc, true).cost));
        }
        std::printf("%d,%.3f,%.3f,%.3f,%.3f\n", ranks, median(balanced),
                    *std::max_element(balanced.begin(), balanced.end()), median(fixed),
                    *std::max_element(fixed.begin(), fixed.end()));
    }
    return 0;
}
