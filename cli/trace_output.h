#pragma once
// Chrome trace / Perfetto JSON of a run's tasks: one process per rank, one thread per worker,
// a complete ("X") event per task with its kind, frame, tile and block as args. Times are
// microseconds since the earliest event (steady_clock, comparable between ranks on one host).

#include "runtime/task.h"

#include <string>
#include <vector>

namespace tessera::cli {

// Serializes one rank's events for gathering (plain bytes, same machine layout on every rank).
std::vector<std::byte> pack_trace(const std::vector<runtime::TraceEvent>& events);
std::vector<runtime::TraceEvent> unpack_trace(const std::vector<std::byte>& bytes);

// Writes `per_rank` (index = rank) to `path` atomically (temporary name, then rename). Threads
// 0 .. threads_per_rank - 1 are named "worker k", the next io_threads_per_rank "I/O k", the one
// after them "progress" (the MPI progress agent's sends and receives). Throws std::runtime_error if
// the file cannot be written.
void write_chrome_trace(const std::string& path,
                        const std::vector<std::vector<runtime::TraceEvent>>& per_rank,
                        int threads_per_rank, int io_threads_per_rank = 0);

}  // namespace tessera::cli
