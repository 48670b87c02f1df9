#pragma once
// Always-on invariant checks (bugs, not input errors). On failure the message, the operands and
// the source location are logged through the "runtime" logger and written to stderr, then the
// registered abort hook runs (cli/ installs one that calls MPI_Abort when MPI is up), then
// std::abort(). Use TESSERA_CHECK for cheap checks that stay in release builds and
// TESSERA_DCHECK for expensive ones (debug builds only).

#include <fmt/format.h>

#include <string>

namespace tessera {

// Called once by TESSERA_CHECK on failure, after logging. Never returns.
[[noreturn]] void check_failed(const char* file, int line, const char* expr,
                               const std::string& msg);

// Installs a function that check_failed calls before std::abort() (e.g. MPI_Abort). Thread-safe;
// nullptr restores the default.
void set_abort_hook(void (*hook)());

}  // namespace tessera

#define TESSERA_CHECK(cond, ...)                                                            \
    do {                                                                                    \
        if (!(cond)) {                                                                      \
            ::tessera::check_failed(__FILE__, __LINE__, #cond, ::fmt::format(__VA_ARGS__)); \
        }                                                                                   \
    } while (false)

#ifdef NDEBUG
#define TESSERA_DCHECK(cond, ...) \
    do {                          \
    } while (false)
#else
#define TESSERA_DCHECK(cond, ...) TESSERA_CHECK(cond, __VA_ARGS__)
#endif
