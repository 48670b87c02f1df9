// runtime/check.h: a failed check names the condition and, for the comparison checks, prints
// both operands' values, then aborts. The failing checks run in a forked child whose stderr the
// test reads.

#include "runtime/check.h"

#include <sys/wait.h>
#include <unistd.h>
#include <catch2/catch.hpp>

#include <csignal>
#include <functional>
#include <string>

namespace {

// Runs `fail` in a child process; returns what it wrote to stderr and whether it died of SIGABRT.
std::pair<std::string, bool> run_failing(const std::function<void()>& fail) {
    int fds[2];
    REQUIRE(::pipe(fds) == 0);
    const pid_t child = ::fork();
    REQUIRE(child >= 0);
    if (child == 0) {
        std::signal(SIGABRT, SIG_DFL);  // not Catch's fatal-condition handler
        ::dup2(fds[1], STDERR_FILENO);
        ::close(fds[0]);
        fail();
        ::_exit(0);  // the check did not fire
    }
    ::close(fds[1]);
    std::string text;
    char buffer[512];
    for (ssize_t n; (n = ::read(fds[0], buffer, sizeof buffer)) > 0;)
        text.append(buffer, size_t(n));
    ::close(fds[0]);
    int status = 0;
    ::waitpid(child, &status, 0);
    return {text, WIFSIGNALED(status) && WTERMSIG(status) == SIGABRT};
}

}  // namespace

TEST_CASE("a comparison check prints both operands and its message, then aborts",
          "[runtime][check]") {
    const int three = 3;
    auto [text, aborted] = run_failing([&] { TESSERA_CHECK_EQ(three + 0, 4, "tile {}", 7); });
    CAPTURE(text);
    CHECK(aborted);
    CHECK(text.find("three + 0 == 4") != std::string::npos);
    CHECK(text.find("3 vs 4: tile 7") != std::string::npos);
    auto [bare, bare_aborted] = run_failing([&] { TESSERA_CHECK_LT(three, 2); });
    CAPTURE(bare);
    CHECK(bare_aborted);
    CHECK(bare.find("three < 2: 3 vs 2") != std::string::npos);
}

TEST_CASE("a comparison check that holds evaluates each operand once", "[runtime][check]") {
    int calls = 0;
    auto next = [&] { return ++calls; };
    TESSERA_CHECK_EQ(next(), 1);
    TESSERA_CHECK_LE(next(), 2, "never printed {}", calls);
    CHECK(calls == 2);
}
