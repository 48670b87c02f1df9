// Tests of runtime/detail/epoch_notifier.h, the scheduler's sleep/wake primitive. A lost
// wake-up shows up as a hang, which the ctest TIMEOUT turns into a failure.

#include "runtime/detail/epoch_notifier.h"

#include <atomic>
#include <catch2/catch.hpp>
#include <cstdint>
#include <thread>
#include <vector>

namespace tessera::runtime {
namespace {

TEST_CASE("wait returns at once if a notify came after prepare_wait", "[runtime][epoch_notifier]") {
    EpochNotifier notifier;
    const std::uint64_t seen = notifier.prepare_wait();
    notifier.notify();
    notifier.wait(seen);  // would block forever if the notify were lost
    CHECK(notifier.prepare_wait() != seen);
}

TEST_CASE("stop wakes every blocked waiter and later waits return at once",
          "[runtime][epoch_notifier]") {
    const int num_waiters = GENERATE(1, 2, 3, 4, 8);
    CAPTURE(num_waiters);
    EpochNotifier notifier;
    std::atomic<int> woken{0};
    std::vector<std::thread> waiters;
    for (int i = 0; i < num_waiters; ++i) {
        waiters.emplace_back([&] {
            while (!notifier.is_stopped()) notifier.wait(notifier.prepare_wait());
            woken.fetch_add(1);
        });
    }
    notifier.stop();
    for (std::thread& waiter : waiters) waiter.join();
    CHECK(woken.load() == num_waiters);
    notifier.wait(notifier.prepare_wait());  // stopped: returns
    CHECK(notifier.is_stopped());
}

// Consumers take "work" from a shared counter and sleep on the notifier when there is none,
// exactly as workers do; producers add work and notify. Every unit must be consumed.
TEST_CASE("no wake-up is lost between producers and sleeping consumers",
          "[runtime][epoch_notifier]") {
    const int num_consumers = GENERATE(1, 2, 3, 4, 8);
    CAPTURE(num_consumers);
    constexpr std::int64_t kUnits = 4000;
    EpochNotifier notifier;
    std::atomic<std::int64_t> available{0};
    std::atomic<std::int64_t> consumed{0};
    auto try_take = [&] {
        std::int64_t n = available.load();
        while (n > 0) {
            if (available.compare_exchange_weak(n, n - 1)) return true;
        }
        return false;
    };
    std::vector<std::thread> consumers;
    for (int i = 0; i < num_consumers; ++i) {
        consumers.emplace_back([&] {
            while (!notifier.is_stopped()) {
                if (try_take()) {
                    consumed.fetch_add(1);
                    continue;
                }
                const std::uint64_t seen = notifier.prepare_wait();
                if (try_take()) {
                    consumed.fetch_add(1);
                    continue;
                }
                notifier.wait(seen);
            }
        });
    }
    for (std::int64_t unit = 0; unit < kUnits; ++unit) {
        available.fetch_add(1);
        notifier.notify();
        // Now and then let the consumers drain and fall asleep, so that notify() meets
        // blocked waiters and not only busy ones.
        if (unit % 64 == 0) {
            while (consumed.load() <= unit) std::this_thread::yield();
        }
    }
    while (consumed.load() < kUnits) std::this_thread::yield();  // hangs if a wake-up was lost
    notifier.stop();
    for (std::thread& consumer : consumers) consumer.join();
    CHECK(consumed.load() == kUnits);
    CHECK(available.load() == 0);
}

}  // namespace
}  // namespace tessera::runtime
