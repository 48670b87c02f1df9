#pragma once
// Test utility: renders frames with N simulated ranks in one process (InProcessHub), each with its
// own Scheduler of `threads` workers and only the blocks it holds, and returns rank 0's frame.

#include "composite/compositor.h"
#include "composite/distribution.h"
#include "composite/in_process_transport.h"
#include "render/volume_source.h"

#include <cstdint>
#include <functional>
#include <memory>
#include <vector>

namespace tessera::test {

struct ClusterRun {
    std::vector<float> rgba;  // rank 0's premultiplied frame (the last one)
    std::vector<composite::FrameStats> stats;  // per rank (the last frame)
    std::vector<std::vector<float>> frames;  // rank 0's frames, in order
    std::vector<std::vector<composite::FrameStats>> frame_stats;  // [frame][rank]
    // Offline, per rank: whether its cache shared the node's (FrameRenderer::cache_shared).
    std::vector<bool> cache_shared;
};

struct ClusterConfig {
    int num_ranks = 1;
    int threads = 1;
    render::Index3 block_size{1 << 20, 1 << 20, 1 << 20};
    composite::Distribution distribution = composite::Distribution::Contiguous;
    // Offline: blocks loaded on demand from the source (composite/block_cache.h).
    bool offline = false;
    std::int64_t max_block_memory = 0;
    int io_threads = 0;
    // The compositing scheme: the task scheme or a bulk-synchronous baseline (in-situ only).
    composite::Scheme scheme = composite::Scheme::Task;
    // Ranks that hold each block (composite/work_assignment.h; contiguous distribution only):
    // 1 is the owner map, num_ranks every block everywhere (what offline runs of the CLI use).
    int replication = 1;
    // If set: the transport rank r uses, made from its in-process endpoint (a test's wrapper;
    // it must outlive nothing but the rank's run).
    std::function<std::unique_ptr<composite::Transport>(int rank, composite::Transport& endpoint)>
        transport = nullptr;
    // Offline, if set: rank r reads from rank_sources[r] instead (the same volume; e.g. to count
    // each rank's reads).
    std::vector<const render::VolumeSource*> rank_sources = {};
    // Offline: each rank waits for its prefetch (FrameRenderer::wait_for_prefetch) before the
    // next frame, so that what a frame reads ahead does not depend on timing.
    bool drain_prefetch = false;
    // Offline under a bound: the ranks' caches share, one process being one node
    // (BlockCache::share_node).
    bool node_shared_blocks = true;
};

// Renders `settings` once (frame 0) or `frames` times with the given cluster shape.
ClusterRun run_cluster(const render::VolumeSource& source, const ClusterConfig& cluster,
                       const composite::FrameSettings& settings, int frames = 1);

// Renders one frame per element of `frames` (each rank is told the next frame's settings, so the
// offline renderer prefetches).
ClusterRun run_cluster(const render::VolumeSource& source, const ClusterConfig& cluster,
                       const std::vector<composite::FrameSettings>& frames);

// The procedural jet's transfer function the tests share (uint8 values, unit distance 1).
render::TransferFunction jet_tf();
// A frame of an orbit around the volume: the camera at `angle` (radians) about the vertical
// axis, a little above, 2.6 half-diagonals from the centre; steps of half the finest spacing.
composite::FrameSettings orbit_frame(const render::VolumeDesc& desc, double angle, int width,
                                     int height, int tile, render::TransferFunction tf);

// 8-bit RGB of a premultiplied frame over a black background (what the PNG output holds).
std::vector<std::uint8_t> to_rgb8(const std::vector<float>& rgba);

// Largest per-channel difference between two RGB8 images of the same size.
int max_abs_diff(const std::vector<std::uint8_t>& a, const std::vector<std::uint8_t>& b);

}  // namespace tessera::test
