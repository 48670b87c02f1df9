#include "runtime/interrupt.h"

#include <signal.h>
#include <unistd.h>

#include <atomic>
#include <cstring>

namespace tessera::runtime {
namespace {

constexpr int kSlots = 64;
constexpr size_t kPathBytes = 4096;

struct Slot {
    // 0 free, 1 being written, 2 holds a path (the handler reads only state 2).
    std::atomic<int> state{0};
    char path[kPathBytes];
};

Slot g_slots[kSlots];
std::atomic<bool> g_installed{false};

void on_interrupt(int sig) {
    for (Slot& s : g_slots) {
        // Acquire: the path was written before the state became 2.
        if (s.state.load(std::memory_order_acquire) == 2) ::unlink(s.path);
    }
    const char* what = sig == SIGINT ? "tessera: interrupted (SIGINT); temporary files removed\n"
                                     : "tessera: terminated (SIGTERM); temporary files removed\n";
    const ssize_t ignored = ::write(STDERR_FILENO, what, std::strlen(what));
    (void)ignored;
    ::_exit(128 + sig);
}

}  // namespace

void install_interrupt_handlers() {
    if (g_installed.exchange(true)) return;
    struct sigaction action {};
    action.sa_handler = on_interrupt;
    sigemptyset(&action.sa_mask);
    sigaddset(&action.sa_mask, SIGINT);
    sigaddset(&action.sa_mask, SIGTERM);
    ::sigaction(SIGINT, &action, nullptr);
    ::sigaction(SIGTERM, &action, nullptr);
}

void register_temp_file(const std::string& path) {
    if (path.size() >= kPathBytes) return;
    for (Slot& s : g_slots) {
        int free = 0;
        if (!s.state.compare_exchange_strong(free, 1, std::memory_order_acquire)) continue;
        std::memcpy(s.path, path.c_str(), path.size() + 1);
        s.state.store(2, std::memory_order_release);  // the path is complete before it counts
        return;
    }
}

void unregister_temp_file(const std::string& path) {
    for (Slot& s : g_slots) {
        if (s.state.load(std::memory_order_acquire) != 2 || path != s.path) continue;
        int held = 2;
        if (s.state.compare_exchange_strong(held, 1, std::memory_order_acquire)) {
            s.state.store(0, std::memory_order_release);
            return;
        }
    }
}

}  // namespace tessera::runtime
