#pragma once
// `tessera render CONFIG.toml [-o OUT] [--set k=v]... [--stats S.json] [--orbit N]
// [--timesteps A:B[:S]]`: loads this rank's blocks, renders the frame(s) with the task-based
// pipeline over MPI, and writes the image and statistics on rank 0. With --timesteps, one frame
// per step of a time series (volume.path with a printf step field; cli/time_series.h).

#include "composite/mpi_transport.h"

#include <string>
#include <vector>

namespace tessera::cli {

struct RenderOptions {
    std::string config;
    std::string output;  // empty: no image
    std::vector<std::string> sets;  // --set overrides
    std::string stats;  // empty: no stats file
    std::string trace;  // empty: no Chrome trace
    int orbit_frames = 0;  // --orbit N (0: as the config says)
    std::string timesteps;  // --timesteps A:B[:S] (empty: no time series)
};

// Runs the command on every rank. Throws InputError for bad input, anything else for failures.
void run_render(const RenderOptions& options, composite::MpiSession& session);

}  // namespace tessera::cli
