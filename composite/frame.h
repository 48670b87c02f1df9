#pragma once
// What a frame is asked for and what it returns, for every compositing scheme (compositor.h):
// the settings, the result and the statistics. The statistics are listed once, in
// FrameStats::visit, with the key --stats writes them under and how ranks combine them; the
// statistics gather and the JSON output both read that list.

#include "composite/block_cache.h"
#include "render/camera.h"
#include "render/shading.h"
#include "render/transfer_function.h"

#include <cstdint>
#include <string_view>
#include <vector>

namespace tessera::composite {

struct FrameSettings {
    render::Camera camera;
    int width = 1920;
    int height = 1080;
    int tile_width = 128;
    int tile_height = 128;
    render::TransferFunction transfer_function;
    double step_world = 1.0;
    float termination_alpha = 1.0f;
    // Gradient shading (render/shading.h); off by default.
    render::ShadingModel shading;
    // TF-aware empty-block skipping.
    bool skip_empty_blocks = true;
    // Embree hull and macro-cell skipping inside blocks.
    bool skip_empty_space = true;
    // SIMD ray kernels where the CPU has them (the same pixels to float rounding).
    bool simd = true;
    // Skip steps behind saturated pixels and cancel their renders.
    bool opacity_culling = true;
    // Render tasks nearest the camera first (else FIFO).
    bool priority = true;
    // Alpha at which a pixel counts as saturated.
    float opacity_threshold = 0.99f;
    // Cross-rank load balancing (work_assignment.h): render work moves between the ranks that
    // hold a block. Off: every block is rendered by its owner.
    bool balance = true;
    // With balance: the ranks' measured time per unit of the estimate (balance_feedback.h)
    // sets their shares of the next frames' estimated cost. Off: equal shares.
    bool balance_feedback = true;
    // Task scheme: a rank whose workers run out of work takes whole tiles that another rank was
    // assigned and has not claimed (frame_renderer.h). Off: every rank renders its assignment.
    bool tile_stealing = true;
    // With balance: the heavy tiles at the end of each rank's schedule (above 3 % of the mean
    // rank's estimated cost) are split (work_assignment.h, split_heavy_tiles), so that a thief
    // and the rank it takes from end closer. Off: the tiles as set (and as tiles_for_balance
    // splits them).
    bool split_heavy_tiles = true;
};

// The alpha at which a ray stops: early termination, and with opacity culling the saturation
// threshold if that is lower.
inline float stop_alpha(const FrameSettings& s) {
    return s.opacity_culling && s.opacity_threshold < s.termination_alpha ? s.opacity_threshold
                                                                          : s.termination_alpha;
}

// How the statistics of the ranks combine into a frame's figure.
enum class Reduction : std::uint8_t {
    Sum,  // added over ranks
    Max,  // the largest rank's
    Whole,  // a property of the whole frame, the same on every rank (rank 0's is taken)
    Rank,  // per rank only: not part of the per-frame figures
    PerRank,  // a list in the frame's figures, one value per rank
};

// One rank's statistics of one frame.
struct FrameStats {
    double seconds = 0;  // wall time of render_frame on this rank
    std::int64_t samples = 0;  // trilinear samples taken on this rank
    std::int64_t render_tasks = 0;  // render tasks run on this rank
    std::int64_t composite_steps = 0;  // blends of a received image on this rank
    std::int64_t render_tasks_cancelled = 0;  // render tasks cancelled by opacity culling
    std::int64_t steps_culled = 0;  // compositing steps skipped by opacity culling
    std::int64_t tiles = 0;  // tiles with at least one visible block
    std::int64_t visible_pairs = 0;  // (tile, block) pairs in all visibility orders
    // Block residency (offline mode; in-situ only hits): composite/block_cache.h.
    CacheStats cache;
    // Compute workers' time in this frame's tasks on this rank (set by the caller, which reads
    // the scheduler's trace; 0 if it does not).
    double busy_seconds = 0;
    // The compute workers' CPU time during the frame (Scheduler::compute_cpu_seconds; set by
    // the caller): busy_seconds less the time they were descheduled (by the rank's other
    // threads, other ranks' or the host), plus the scheduler's own work between tasks (and,
    // offline with no I/O threads, the reads ahead that run on the workers).
    double busy_cpu_seconds = 0;
    // The estimated cost (work_assignment.h, in samples) of what this rank rendered: its share
    // of the frame's, plus the tiles it took from other ranks, less those taken from it; 0 with
    // one rank.
    double estimated_cost = 0;
    // Tiles this rank rendered in place of the rank they were assigned to (tile stealing).
    std::int64_t tiles_stolen = 0;
    // Tiles the balancing split because their estimated cost was too large a part of a rank's
    // (work_assignment.h, split_heavy_tiles); 0 with one rank.
    std::int64_t tiles_split = 0;
    // A time series offline (set by the caller): blocks of this frame's step that were read
    // ahead while the previous step rendered, and taken from memory by this frame's loads.
    std::int64_t blocks_read_ahead = 0;

    // Calls visit(key, get, reduction) for every statistic, in the order --stats lists them:
    // get(stats) returns a reference to the field (a double or std::int64_t) of any FrameStats,
    // const or not. The one list of the statistics; the gather and the JSON output read it.
    template <typename Visit>
    static void fields(Visit&& visit);
};

struct FrameResult {
    // On the output rank: the premultiplied RGBA frame (width*height*4, row-major, top row first),
    // without background. Empty on other ranks.
    std::vector<float> rgba;
    FrameStats stats;
};

// A field accessor for FrameStats::fields: works on const and non-const statistics.
#define TESSERA_STAT(member) \
    [](auto& s) -> auto& { return s.member; }

template <typename Visit>
void FrameStats::fields(Visit&& visit) {
    visit("seconds", TESSERA_STAT(seconds), Reduction::Max);
    visit("samples", TESSERA_STAT(samples), Reduction::Sum);
    visit("render_tasks", TESSERA_STAT(render_tasks), Reduction::Sum);
    visit("composite_steps", TESSERA_STAT(composite_steps), Reduction::Sum);
    visit("render_tasks_cancelled", TESSERA_STAT(render_tasks_cancelled), Reduction::Sum);
    visit("steps_culled", TESSERA_STAT(steps_culled), Reduction::Sum);
    visit("tiles", TESSERA_STAT(tiles), Reduction::Whole);
    visit("visible_pairs", TESSERA_STAT(visible_pairs), Reduction::Whole);
    visit("cache_hits", TESSERA_STAT(cache.hits), Reduction::Sum);
    visit("cache_misses", TESSERA_STAT(cache.misses), Reduction::Sum);
    visit("blocks_loaded", TESSERA_STAT(cache.loads), Reduction::Sum);
    visit("blocks_prefetched", TESSERA_STAT(cache.prefetches), Reduction::Sum);
    visit("evictions", TESSERA_STAT(cache.evictions), Reduction::Sum);
    visit("bytes_read", TESSERA_STAT(cache.bytes_read), Reduction::Sum);
    visit("blocks_borrowed", TESSERA_STAT(cache.borrows), Reduction::Sum);
    visit("blocks_read_ahead", TESSERA_STAT(blocks_read_ahead), Reduction::Sum);
    visit("tiles_stolen", TESSERA_STAT(tiles_stolen), Reduction::Sum);
    visit("tiles_split", TESSERA_STAT(tiles_split), Reduction::Whole);
    visit("busy_seconds", TESSERA_STAT(busy_seconds), Reduction::PerRank);
    visit("busy_cpu_seconds", TESSERA_STAT(busy_cpu_seconds), Reduction::PerRank);
    visit("estimated_cost", TESSERA_STAT(estimated_cost), Reduction::PerRank);
    visit("rank_samples", TESSERA_STAT(samples), Reduction::PerRank);  // samples, per rank
    visit("resident_bytes", TESSERA_STAT(cache.resident_bytes), Reduction::Rank);
    visit("peak_resident_bytes", TESSERA_STAT(cache.peak_resident_bytes), Reduction::Rank);
}

}  // namespace tessera::composite
