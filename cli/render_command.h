#pragma once
// `tessera render CONFIG.toml [-o OUT] [--set k=v]... [--stats S.json] [--orbit N]`: loads this
// rank's blocks, renders the frame(s) with the task-based pipeline over MPI, and writes the image
// and statistics on rank 0.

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
};

// Runs the command on every rank. Throws InputError for bad input, anything else for failures.
void run_render(const RenderOptions& options, composite::MpiSession& session);

}  // namespace tessera::cli
