#pragma once
// The scheduler's sleep/wake primitive: an epoch counter plus a condition variable, so that idle
// workers block instead of spinning and a push is never missed (a "two-phase" wait, like
// taskflow's nonblocking_notifier.hpp prewait/commit, reduced to what the scheduler needs).
//
// Protocol, for one task pushed while a worker goes idle:
//   Pusher: makes the task visible in a queue, then notify(): E1 epoch.fetch_add, E2 load
//   num_waiting; if that is non-zero, lock and unlock mutex_, then notify_one.
//   Sleeper: S1 seen = prepare_wait(), S2 searches every queue, then wait(seen): under mutex_
//   S3 num_waiting.fetch_add, then S4 block while epoch == seen (re-checked on every wake-up).
// No lost wake-up: E1, E2, S1, S3 and S4 are seq_cst, so they lie in one total order.
//   - E1 before S1: S1 reads the bump (or a later one) and synchronizes with it, so the push
//     happens before S2 and the search finds the task (or another worker took it).
//   - S1 before E1, E1 before S4: S4 sees a changed epoch and the sleeper does not block.
//   - S4 before E1: then S3 (sequenced before S4) precedes E2, so E2 reads num_waiting > 0 and
//     the pusher takes mutex_. It can only get it after the sleeper released it, which the
//     sleeper does atomically with blocking (it held mutex_ from S3 through S4), so notify_one
//     reaches a blocked sleeper. Whichever sleeper wakes re-checks S4, sees the new epoch and
//     searches again, and the push happened before that search (through mutex_).
// So a queued task is never left while every worker sleeps. The fast path (E2 reads 0) keeps
// the mutex off the push path while every worker is busy, which is when pushes are most common.
// Thread safety: every member may be called from any thread.

#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <mutex>

#include "runtime/work_stealing_deque.h"  // kCacheLineBytes

namespace tessera::runtime {

class EpochNotifier {
  public:
    // S1: the epoch to pass to wait(). Call before the last search for work.
    std::uint64_t prepare_wait() const { return epoch_.load(std::memory_order_seq_cst); }

    // S3, S4: blocks until the epoch differs from `seen` (something was pushed since
    // prepare_wait()) or stop() was called. Returns at once if either already happened.
    void wait(std::uint64_t seen);

    // E1, E2: call after a push has made work visible; wakes one waiter if any is blocked.
    void notify();

    // Wakes every waiter, and makes every later wait() return at once.
    void stop();

    // True once stop() was called; a worker that sees it exits its loop.
    bool is_stopped() const {
        // Acquire: pairs with stop()'s release store (whoever stops first finishes its writes).
        return stopped_.load(std::memory_order_acquire);
    }

  private:
    // Apart, because epoch_ is bumped on every push and num_waiting_ only read there.
    alignas(kCacheLineBytes) std::atomic<std::uint64_t> epoch_{0};
    alignas(kCacheLineBytes) std::atomic<int> num_waiting_{0};
    std::atomic<bool> stopped_{false};  // written under mutex_
    std::mutex mutex_;
    std::condition_variable cv_;
};

// ---- implementation -------------------------------------------------------------------------

inline void EpochNotifier::wait(std::uint64_t seen) {
    std::unique_lock<std::mutex> lock(mutex_);
    num_waiting_.fetch_add(1, std::memory_order_seq_cst);  // S3
    cv_.wait(lock, [&] {
        return is_stopped() || epoch_.load(std::memory_order_seq_cst) != seen;  // S4
    });
    // Relaxed: leaving needs no ordering; a pusher that still counts us makes a spurious notify.
    num_waiting_.fetch_sub(1, std::memory_order_relaxed);
}

inline void EpochNotifier::notify() {
    epoch_.fetch_add(1, std::memory_order_seq_cst);  // E1
    if (num_waiting_.load(std::memory_order_seq_cst) == 0) return;  // E2
    { std::lock_guard<std::mutex> lock(mutex_); }  // the sleeper is blocked once we get it
    cv_.notify_one();
}

inline void EpochNotifier::stop() {
    {
        std::lock_guard<std::mutex> lock(mutex_);
        // Release: see is_stopped(). Under mutex_, so a waiter cannot check S4 and block between
        // this store and the notify_all below.
        stopped_.store(true, std::memory_order_release);
    }
    cv_.notify_all();
}

}  // namespace tessera::runtime
