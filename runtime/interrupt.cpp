#include "runtime/interrupt.h"

#include <signal.h>
#include <time.h>
#include <unistd.h>

#include <atomic>
#include <cstring>

namespace tessera::runtime {
namespace {

constexpr int kSlots = 64;
constexpr size_t kPathBytes = 4096;

struct Slot {
    // 0 free, 1 being written, 3 holds a path whose file is being created, 2 holds a path whose
    // creation is over (the handler reads states 2 and 3 only).
    std::atomic<int> state{0};
    char path[kPathBytes];
};

Slot g_slots[kSlots];
std::atomic<bool> g_installed{false};
// A handler is ending the process. Sequentially consistent, with the slots' state stores and
// loads: a file registered after the handler's scan of its slot sees the flag before it is
// created (register_temp_file), and one registered before is seen by the scan.
std::atomic<bool> g_ending{false};

void on_interrupt(int sig) {
    g_ending.store(true);
    for (Slot& s : g_slots) {
        // Another thread may be creating this file right now: the handler runs on any thread,
        // and the others go on meanwhile. Wait for the creation (at most ~100 ms: the creator
        // may be this very thread, interrupted), then remove what is there.
        for (int i = 0; i < 100 && s.state.load() == 3; ++i) {
            const timespec pause{0, 1000000};
            ::nanosleep(&pause, nullptr);
        }
        const int state = s.state.load();
        if (state == 2 || state == 3) ::unlink(s.path);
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
    ::signal(SIGXFSZ, SIG_IGN);
}

void register_temp_file(const std::string& path) {
    if (path.size() >= kPathBytes) return;
    for (Slot& s : g_slots) {
        int free = 0;
        if (!s.state.compare_exchange_strong(free, 1, std::memory_order_acquire)) continue;
        std::memcpy(s.path, path.c_str(), path.size() + 1);
        s.state.store(3);  // the path is complete before it counts
        if (g_ending.load()) {
            // A handler is ending the process and may have scanned this slot before the store:
            // creating the file now would leave it behind. Nothing will be created, so the
            // handler need not wait for this slot; wait for the end.
            s.state.store(1);
            for (;;) ::pause();
        }
        return;
    }
}

void temp_file_created(const std::string& path) {
    for (Slot& s : g_slots) {
        if (s.state.load() != 3 || path != s.path) continue;
        s.state.store(2);
        if (g_ending.load()) {
            // The handler may have given up waiting for this slot (it waits ~100 ms) and
            // removed the path before the file was made: remove it here, then wait for the end.
            ::unlink(s.path);
            for (;;) ::pause();
        }
        return;
    }
}

void unregister_temp_file(const std::string& path) {
    for (Slot& s : g_slots) {
        int held = s.state.load();
        if ((held != 2 && held != 3) || path != s.path) continue;
        if (s.state.compare_exchange_strong(held, 1)) {
            s.state.store(0, std::memory_order_release);
            return;
        }
    }
}

}  // namespace tessera::runtime
