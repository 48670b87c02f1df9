#pragma once
// What `--stats` writes, defined once: per-frame figures combined over the ranks as
// composite::FrameStats::fields says, one record per rank (RankStats::visit), the run, and the
// effective config. The ranks' records travel to rank 0 as bytes packed field by field from the
// same lists.

#include "composite/frame.h"

#include <cstdint>
#include <string>
#include <vector>

namespace tessera::cli {

// One rank's totals over the run.
struct RankStats {
    std::int64_t blocks = 0;  // blocks owned
    double load_seconds = 0;  // set-up: loading blocks and building the compositor
    std::int64_t bytes_sent = 0, bytes_received = 0;  // composite/transport.h's TransportStats
    std::int64_t packets_sent = 0, packets_received = 0;
    std::int64_t progress_wakeups = 0;  // the progress agent's wake-ups over the run
    double wait_seconds = 0;  // compute workers' time in the frames not spent in tasks
    double busy_seconds = 0;  // compute workers' time in the frames' tasks
    double busy_cpu_seconds = 0;  // the workers' CPU time in the frames (descheduled time out)
    std::int64_t peak_rss_bytes = 0;
    std::int64_t peak_block_bytes = 0;  // offline: resident blocks at their peak

    // Calls visit(key, get) for every field, in the order --stats lists them; get(stats)
    // returns a reference to the field (see composite::FrameStats::fields).
    template <typename Visit>
    static void fields(Visit&& visit);
};

// This rank's record for the gather: its totals, then its statistics of every frame.
std::vector<std::byte> pack_stats(const RankStats& totals,
                                  const std::vector<composite::FrameStats>& frames);
// The inverse; throws std::runtime_error if `bytes` does not hold `num_frames` frames.
void unpack_stats(const std::vector<std::byte>& bytes, int num_frames, RankStats& totals,
                  std::vector<composite::FrameStats>& frames);

struct RunSummary {
    int ranks = 1;
    int threads_per_rank = 1;
    double seconds = 0;  // the frames' wall time on rank 0
    std::int64_t blocks = 0, empty_blocks = 0;
    std::string config_json;  // cli::to_json of the effective config
    std::vector<int> timesteps;  // a time series: frame f's step (frames[f].timestep)
};

// Writes the statistics of every rank (`gathered[rank]`, from pack_stats) as JSON to `path`,
// under a temporary name first and then renamed. Throws std::runtime_error on a write failure.
void write_stats(const std::string& path, const std::vector<std::vector<std::byte>>& gathered,
                 int num_frames, const RunSummary& run);

template <typename Visit>
void RankStats::fields(Visit&& visit) {
    visit("blocks", TESSERA_STAT(blocks));
    visit("load_seconds", TESSERA_STAT(load_seconds));
    visit("bytes_sent", TESSERA_STAT(bytes_sent));
    visit("bytes_received", TESSERA_STAT(bytes_received));
    visit("packets_sent", TESSERA_STAT(packets_sent));
    visit("packets_received", TESSERA_STAT(packets_received));
    visit("progress_wakeups", TESSERA_STAT(progress_wakeups));
    visit("wait_seconds", TESSERA_STAT(wait_seconds));
    visit("busy_seconds", TESSERA_STAT(busy_seconds));
    visit("busy_cpu_seconds", TESSERA_STAT(busy_cpu_seconds));
    visit("peak_rss_bytes", TESSERA_STAT(peak_rss_bytes));
    visit("peak_block_bytes", TESSERA_STAT(peak_block_bytes));
}

}  // namespace tessera::cli
