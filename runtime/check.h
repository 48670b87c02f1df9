#pragma once
// Always-on invariant checks (bugs, not input errors), after pbrt-v4's util/check.h. On failure
// the condition, the message and the source location (and for the comparison checks both
// operands' values) are logged through the "runtime" logger and written to stderr, then the
// registered abort hook runs (cli/ installs one that calls MPI_Abort when MPI is up), then
// std::abort(). Use TESSERA_CHECK for cheap checks that stay in release builds and
// TESSERA_DCHECK for expensive ones (debug builds only).
//
//   TESSERA_CHECK(cond, "fmt", args...)        message formatted with fmt
//   TESSERA_CHECK_EQ(a, b [, "fmt", args...])  also _NE, _LT, _LE, _GT, _GE: each operand is
//                                              evaluated once and printed ("a == b: 3 vs 4")

#include <fmt/format.h>

#include <string>
#include <utility>

namespace tessera {

// Called once by TESSERA_CHECK on failure, after logging. Never returns.
[[noreturn]] void check_failed(const char* file, int line, const char* expr,
                               const std::string& msg);

namespace detail {
// "3 vs 4", then ": message" if there is one.
template <typename A, typename B>
std::string check_operands(const A& a, const B& b, const std::string& message) {
    return fmt::format("{} vs {}{}{}", a, b, message.empty() ? "" : ": ", message);
}
}  // namespace detail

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

// The comparison checks append "" to the arguments, so that a call without a message still
// passes the variadic part something (C++17) and fmt::format("") gives an empty message; a
// message's format ignores the extra argument.
#define TESSERA_CHECK_OP_(op, a, b, ...)                                            \
    do {                                                                            \
        auto&& tessera_check_a = (a);                                               \
        auto&& tessera_check_b = (b);                                               \
        if (!(tessera_check_a op tessera_check_b)) {                                \
            ::tessera::check_failed(                                                \
                __FILE__, __LINE__, #a " " #op " " #b,                              \
                ::tessera::detail::check_operands(tessera_check_a, tessera_check_b, \
                                                  ::fmt::format(__VA_ARGS__)));     \
        }                                                                           \
    } while (false)
#define TESSERA_CHECK_EQ(...) TESSERA_CHECK_OP_(==, __VA_ARGS__, "")
#define TESSERA_CHECK_NE(...) TESSERA_CHECK_OP_(!=, __VA_ARGS__, "")
#define TESSERA_CHECK_LT(...) TESSERA_CHECK_OP_(<, __VA_ARGS__, "")
#define TESSERA_CHECK_LE(...) TESSERA_CHECK_OP_(<=, __VA_ARGS__, "")
#define TESSERA_CHECK_GT(...) TESSERA_CHECK_OP_(>, __VA_ARGS__, "")
#define TESSERA_CHECK_GE(...) TESSERA_CHECK_OP_(>=, __VA_ARGS__, "")

#ifdef NDEBUG
#define TESSERA_DCHECK(cond, ...) \
    do {                          \
    } while (false)
#else
#define TESSERA_DCHECK(cond, ...) TESSERA_CHECK(cond, __VA_ARGS__)
#endif
