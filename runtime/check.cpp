#include "runtime/check.h"

#include <spdlog/spdlog.h>

#include <atomic>
#include <cstdio>
#include <cstdlib>

namespace tessera {
namespace {
std::atomic<void (*)()> g_abort_hook{nullptr};
}

void set_abort_hook(void (*hook)()) { g_abort_hook.store(hook); }

void check_failed(const char* file, int line, const char* expr, const std::string& msg) {
    std::string text = fmt::format("{}:{}: check failed: {}: {}", file, line, expr, msg);
    if (auto logger = spdlog::get("runtime")) {
        logger->critical("{}", text);
        logger->flush();
    }
    std::fprintf(stderr, "tessera: %s\n", text.c_str());
    std::fflush(stderr);
    if (auto hook = g_abort_hook.load()) hook();
    std::abort();
}

}  // namespace tessera
