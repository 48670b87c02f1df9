#pragma once
// Names the calling thread for the system's tools (top -H, ps -L, gdb, perf sched): Tessera's
// threads are "tsr-worker N", "tsr-io N", "tsr-mpi" and "tsr-writer"; the thread that calls
// the library keeps its own name. Linux takes at most 15 bytes; a longer name is cut there.
// Best effort: where the system refuses, the thread keeps the name it had.

#include <string>

namespace tessera::runtime {

void name_this_thread(const std::string& name);

}  // namespace tessera::runtime
