#pragma once
// Sets up the module loggers ("runtime", "render", "composite", "cli") on one stderr sink with
// the pattern "[time] [rank R] [module] [level] message". Info goes to the log on rank 0 only;
// other ranks log warnings and errors.

#include <string>

namespace tessera::cli {

// level: "trace", "debug", "info", "warn", "error". Throws InputError for anything else.
void setup_logging(int rank, const std::string& level);

}  // namespace tessera::cli
