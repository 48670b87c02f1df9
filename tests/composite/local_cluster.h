#pragma once
// Test utility: renders frames with N simulated ranks in one process (InProcessHub), each with its
// own Scheduler of `threads` workers and only its own blocks, and returns rank 0's frame.

#include "composite/distribution.h"
#include "composite/frame_renderer.h"
#include "composite/in_process_transport.h"
#include "render/volume_source.h"

#include <cstdint>
#include <vector>

namespace tessera::test {

struct ClusterRun {
    std::vector<float> rgba;  // rank 0's premultiplied frame
    std::vector<composite::FrameStats> stats;  // per rank
};

struct ClusterConfig {
    int num_ranks = 1;
    int threads = 1;
    render::Index3 block_size{1 << 20, 1 << 20, 1 << 20};
    composite::Distribution distribution = composite::Distribution::Contiguous;
};

// Renders `settings` once (frame 0) or `frames` times with the given cluster shape.
ClusterRun run_cluster(const render::VolumeSource& source, const ClusterConfig& cluster,
                       const composite::FrameSettings& settings, int frames = 1);

// 8-bit RGB of a premultiplied frame over a black background (what the PNG output holds).
std::vector<std::uint8_t> to_rgb8(const std::vector<float>& rgba);

// Largest per-channel difference between two RGB8 images of the same size.
int max_abs_diff(const std::vector<std::uint8_t>& a, const std::vector<std::uint8_t>& b);

}  // namespace tessera::test
