#include "local_cluster.h"

#include "composite/blend.h"
#include "composite/frame_renderer.h"
#include "composite/node_blocks.h"
#include "render/embree_block_accel.h"
#include "runtime/check.h"
#include "runtime/scheduler.h"

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <exception>
#include <memory>
#include <mutex>
#include <thread>

namespace tessera::test {

ClusterRun run_cluster(const render::VolumeSource& source, const ClusterConfig& cluster,
                       const composite::FrameSettings& settings, int frames) {
    return run_cluster(
        source, cluster,
        std::vector<composite::FrameSettings>(static_cast<size_t>(frames), settings));
}

ClusterRun run_cluster(const render::VolumeSource& source, const ClusterConfig& cluster,
                       const std::vector<composite::FrameSettings>& frames) {
    static render::EmbreeDevice device;
    render::BlockLayout layout(source.desc(), cluster.block_size);
    const composite::Holdings holdings =
        cluster.replication > 1
            ? composite::Holdings::replicated(layout, cluster.num_ranks, cluster.replication)
            : composite::Holdings(
                  composite::assign_blocks(layout, cluster.num_ranks, cluster.distribution));
    composite::InProcessHub hub(cluster.num_ranks);
    ClusterRun run;
    run.stats.resize(static_cast<size_t>(cluster.num_ranks));
    run.frames.resize(frames.size());
    run.frame_stats.assign(
        frames.size(), std::vector<composite::FrameStats>(static_cast<size_t>(cluster.num_ranks)));
    run.cache_shared.assign(static_cast<size_t>(cluster.num_ranks), false);
    std::mutex shared_mutex;  // guards run.cache_shared (a vector<bool>: its bits share words)
    std::vector<std::exception_ptr> errors(static_cast<size_t>(cluster.num_ranks));
    std::vector<std::thread> ranks;
    for (int r = 0; r < cluster.num_ranks; ++r) {
        ranks.emplace_back([&, r] {
            std::unique_ptr<composite::Transport> wrapped;
            if (cluster.transport) wrapped = cluster.transport(r, hub.endpoint(r));
            composite::Transport& transport = wrapped ? *wrapped : hub.endpoint(r);
            try {
                runtime::Scheduler scheduler({cluster.threads, true, cluster.io_threads});
                composite::CompositorParts parts{layout, holdings, transport, scheduler, device, 0};
                std::unique_ptr<composite::NodeMemory> node_memory;  // outlives the compositor
                std::unique_ptr<composite::Compositor> compositor;
                if (cluster.offline) {
                    TESSERA_CHECK(cluster.rank_sources.empty() ||
                                      cluster.rank_sources.size() == size_t(cluster.num_ranks),
                                  "{} rank sources for {} ranks", cluster.rank_sources.size(),
                                  cluster.num_ranks);
                    const render::VolumeSource& own =
                        cluster.rank_sources.empty() ? source : *cluster.rank_sources[size_t(r)];
                    compositor = composite::make_offline_compositor(std::move(parts), own,
                                                                    cluster.max_block_memory,
                                                                    cluster.node_shared_blocks);
                } else {
                    // As the CLI loads them: replicas once per node (one process is one node).
                    composite::NodeBlocks loaded =
                        composite::load_node_blocks(transport, source, layout, holdings, scheduler);
                    node_memory = std::move(loaded.memory);
                    compositor = composite::make_compositor(cluster.scheme, std::move(parts),
                                                            std::move(loaded.blocks));
                }
                for (size_t f = 0; f < frames.size(); ++f) {
                    const composite::FrameSettings* next =
                        f + 1 < frames.size() ? &frames[f + 1] : nullptr;
                    composite::FrameResult result =
                        compositor->render_frame(static_cast<int>(f), frames[f], next);
                    if (r == 0) run.frames[f] = result.rgba;
                    if (r == 0) run.rgba = std::move(result.rgba);
                    run.stats[static_cast<size_t>(r)] = result.stats;
                    run.frame_stats[f][static_cast<size_t>(r)] = result.stats;
                    if (cluster.drain_prefetch && cluster.offline) {
                        auto* renderer = dynamic_cast<composite::FrameRenderer*>(compositor.get());
                        TESSERA_CHECK(renderer != nullptr, "drain_prefetch needs the task scheme");
                        renderer->wait_for_prefetch();
                    }
                }
                if (auto* renderer = dynamic_cast<composite::FrameRenderer*>(compositor.get())) {
                    std::lock_guard lock(shared_mutex);
                    run.cache_shared[static_cast<size_t>(r)] = renderer->cache_shared();
                }
            } catch (...) {
                errors[static_cast<size_t>(r)] = std::current_exception();
                hub.endpoint(r).abort_job("test rank failed", 1);
            }
        });
    }
    for (std::thread& t : ranks) t.join();
    for (const std::exception_ptr& e : errors) {
        if (e) std::rethrow_exception(e);
    }
    return run;
}

render::TransferFunction jet_tf() {
    render::TransferFunction tf;
    tf.color = {
        {0, 0.1, 0.2, 0.9}, {60, 0.2, 0.7, 0.9}, {140, 1.0, 0.8, 0.2}, {255, 1.0, 0.2, 0.1}};
    tf.opacity = {{0, 0}, {12, 0}, {60, 0.05}, {140, 0.3}, {255, 0.9}};
    return tf;
}

composite::FrameSettings orbit_frame(const render::VolumeDesc& desc, double angle, int width,
                                     int height, int tile, render::TransferFunction tf) {
    using render::Vec3;
    composite::FrameSettings s;
    const Vec3 centre = desc.world_extent() * 0.5;
    const double radius = render::length(desc.world_extent()) * 0.5;
    const Vec3 dir{std::cos(angle), std::sin(angle), 0.4};
    s.camera = {centre + render::normalize(dir) * (radius * 2.6), centre, {0, 0, 1}, 30};
    s.width = width;
    s.height = height;
    s.tile_width = tile;
    s.tile_height = tile;
    s.transfer_function = std::move(tf);
    s.step_world = 0.5 * std::min({desc.spacing.x, desc.spacing.y, desc.spacing.z});
    s.termination_alpha = 0.99f;
    return s;
}

std::vector<std::uint8_t> to_rgb8(const std::vector<float>& rgba) {
    std::vector<std::uint8_t> rgb(rgba.size() / 4 * 3);
    composite::over_background_rgb8(rgba.data(), static_cast<std::int64_t>(rgba.size() / 4),
                                    {0, 0, 0}, rgb.data());
    return rgb;
}

int max_abs_diff(const std::vector<std::uint8_t>& a, const std::vector<std::uint8_t>& b) {
    if (a.size() != b.size()) return 256;
    int worst = 0;
    for (size_t i = 0; i < a.size(); ++i) worst = std::max(worst, std::abs(int(a[i]) - int(b[i])));
    return worst;
}

}  // namespace tessera::test
