// Tests of runtime/scheduler.h, continued: cancellation, exceptions thrown by tasks, failed
// groups skipping their remaining tasks, release of task functions, and TaskKind names.

#include <algorithm>
#include <atomic>
#include <catch2/catch.hpp>
#include <iterator>
#include <memory>
#include <stdexcept>
#include <thread>
#include <vector>

#include "runtime/scheduler.h"
#include "tests/runtime/scheduler_test_util.h"

namespace tessera::runtime {
namespace {

using test::Gate;

TaskInfo tile_info(int tile) {
    TaskInfo info;
    info.tile = tile;
    return info;
}

// The trace events of `trace` whose tile is `tile`.
std::vector<TraceEvent> events_of_tile(const std::vector<TraceEvent>& trace, int tile) {
    std::vector<TraceEvent> found;
    std::copy_if(trace.begin(), trace.end(), std::back_inserter(found),
                 [tile](const TraceEvent& e) { return e.info.tile == tile; });
    return found;
}

TEST_CASE("cancelling a task that has not started skips it and still runs its successors",
          "[runtime][scheduler]") {
    const int num_workers = GENERATE(1, 2, 3, 4, 8);
    CAPTURE(num_workers);
    Scheduler sched({num_workers});
    TaskGroup group;
    Gate gate;
    std::atomic<bool> cancelled_ran{false};
    std::atomic<bool> successor_ran{false};
    TaskRef blocker = sched.create(group, tile_info(0), [&] { gate.pass(); });
    TaskRef victim = sched.create(group, tile_info(1), [&] { cancelled_ran = true; });
    TaskRef successor = sched.create(group, tile_info(2), [&] { successor_ran = true; });
    sched.precede(blocker, victim);
    sched.precede(victim, successor);
    for (const TaskRef& task : {blocker, victim, successor}) sched.submit(task);
    gate.wait_until_entered();

    CHECK(sched.cancel(victim));
    CHECK(sched.cancel(victim));  // an earlier call cancelled it: still true
    CHECK(victim.was_cancelled());
    gate.open();
    group.wait();

    CHECK_FALSE(cancelled_ran.load());
    CHECK(successor_ran.load());
    CHECK(victim.is_done());
    CHECK_FALSE(successor.was_cancelled());
    const std::vector<TraceEvent> trace = sched.take_trace();
    const std::vector<TraceEvent> victim_events = events_of_tile(trace, 1);
    REQUIRE(victim_events.size() == 1);
    CHECK(victim_events[0].cancelled);
    REQUIRE(events_of_tile(trace, 2).size() == 1);
    CHECK_FALSE(events_of_tile(trace, 2)[0].cancelled);
}

TEST_CASE("a task cancelled before it is submitted never runs once submitted",
          "[runtime][scheduler]") {
    const int num_workers = GENERATE(1, 2, 3, 4, 8);
    CAPTURE(num_workers);
    Scheduler sched({num_workers});
    TaskGroup group;
    std::atomic<int> runs{0};
    TaskRef task = sched.create(group, {}, [&] { runs.fetch_add(1); });
    TaskRef successor = sched.create(group, {}, [&] { runs.fetch_add(10); });
    sched.precede(task, successor);
    CHECK(sched.cancel(task));
    sched.submit(task);
    sched.submit(successor);
    group.wait();
    CHECK(runs.load() == 10);
    CHECK(task.was_cancelled());
}

TEST_CASE("precede on a cancelled task adds no wait", "[runtime][scheduler]") {
    Scheduler sched({2});
    TaskGroup group;
    TaskRef cancelled = sched.create(group, {}, [] {});
    REQUIRE(sched.cancel(cancelled));
    std::atomic<bool> ran{false};
    // `cancelled` is never submitted yet, so only a no-op edge lets `after` run.
    TaskRef after = sched.create(group, {}, [&] { ran = true; });
    sched.precede(cancelled, after);
    sched.submit(after);
    while (!after.is_done()) std::this_thread::yield();
    CHECK(ran.load());
    sched.submit(cancelled);  // lets the group finish
    group.wait();
}

TEST_CASE("cancelling a running or finished task fails and does not stop it",
          "[runtime][scheduler]") {
    const int num_workers = GENERATE(1, 2, 3, 4, 8);
    CAPTURE(num_workers);
    Scheduler sched({num_workers});
    TaskGroup group;
    Gate gate;
    std::atomic<bool> finished{false};
    TaskRef running = sched.spawn(group, {}, [&] {
        gate.pass();
        finished = true;
    });
    gate.wait_until_entered();
    CHECK_FALSE(sched.cancel(running));
    gate.open();
    group.wait();
    CHECK(finished.load());
    CHECK_FALSE(sched.cancel(running));
    CHECK(running.is_done());
    CHECK_FALSE(running.was_cancelled());
}

TEST_CASE("an exception thrown by a task is rethrown by wait and the workers keep working",
          "[runtime][scheduler]") {
    const int num_workers = GENERATE(1, 2, 3, 4, 8);
    CAPTURE(num_workers);
    Scheduler sched({num_workers});
    {
        TaskGroup failing;
        sched.spawn(failing, {}, [] { throw std::runtime_error("boom"); });
        CHECK_THROWS_WITH(failing.wait(), "boom");
        CHECK(failing.has_failed());
        CHECK_THROWS_AS(failing.wait(), std::runtime_error);  // again, the same error
    }
    TaskGroup healthy;
    std::atomic<int> runs{0};
    for (int i = 0; i < 100; ++i) sched.spawn(healthy, {}, [&] { runs.fetch_add(1); });
    CHECK_NOTHROW(healthy.wait());
    CHECK_FALSE(healthy.has_failed());
    CHECK(runs.load() == 100);
}

TEST_CASE("a failed group skips the tasks that had not started and other groups run on",
          "[runtime][scheduler]") {
    const int num_workers = GENERATE(1, 2, 3, 4, 8);
    CAPTURE(num_workers);
    Scheduler sched({num_workers});
    TaskGroup failing;
    TaskGroup healthy;
    std::atomic<int> skipped_runs{0};
    std::atomic<int> healthy_runs{0};
    TaskRef thrower = sched.create(failing, tile_info(0), [] { throw std::logic_error("bad"); });
    std::vector<TaskRef> successors;
    for (int i = 1; i <= 10; ++i) {
        successors.push_back(
            sched.create(failing, tile_info(i), [&] { skipped_runs.fetch_add(1); }));
        sched.precede(thrower, successors.back());
        // A healthy task after the thrower is not affected by the other group's failure.
        TaskRef other = sched.create(healthy, {}, [&] { healthy_runs.fetch_add(1); });
        sched.precede(thrower, other);
        sched.submit(other);
    }
    for (const TaskRef& task : successors) sched.submit(task);
    sched.submit(thrower);
    CHECK_THROWS_AS(failing.wait(), std::logic_error);
    healthy.wait();
    CHECK(skipped_runs.load() == 0);
    CHECK(healthy_runs.load() == 10);
    for (const TaskRef& task : successors) CHECK(task.was_cancelled());

    // A task submitted to the group after it failed is skipped too.
    TaskRef late = sched.spawn(failing, tile_info(11), [&] { skipped_runs.fetch_add(1); });
    CHECK_THROWS_AS(failing.wait(), std::logic_error);
    CHECK(late.was_cancelled());
    CHECK(skipped_runs.load() == 0);
    const std::vector<TraceEvent> trace = sched.take_trace();
    for (int tile = 1; tile <= 11; ++tile) {
        CAPTURE(tile);
        const std::vector<TraceEvent> events = events_of_tile(trace, tile);
        REQUIRE(events.size() == 1);
        CHECK(events[0].cancelled);
    }
}

TEST_CASE("the first failure of a group is the one wait rethrows", "[runtime][scheduler]") {
    TaskGroup group;
    group.fail(std::make_exception_ptr(std::runtime_error("first")));
    group.fail(std::make_exception_ptr(std::runtime_error("second")));
    CHECK(group.has_failed());
    CHECK_THROWS_WITH(group.wait(), "first");
}

TEST_CASE("a task's function and its captures are released once it ran or was skipped",
          "[runtime][scheduler]") {
    const int num_workers = GENERATE(1, 2, 3, 4, 8);
    CAPTURE(num_workers);
    auto probe = std::make_shared<int>(0);
    Scheduler sched({num_workers});
    TaskGroup group;
    TaskRef ran = sched.spawn(group, {}, [probe] {});
    TaskRef skipped = sched.create(group, {}, [probe] {});
    // A task holding its own handle in its captures is a cycle unless the scheduler drops fn.
    auto self = std::make_shared<TaskRef>();
    *self = sched.create(group, {}, [probe, self] {});
    sched.cancel(skipped);
    sched.submit(skipped);
    sched.submit(*self);
    group.wait();
    CHECK(probe.use_count() == 1);
    CHECK(ran.is_done());
}

TEST_CASE("tasks whose handles were dropped still run", "[runtime][scheduler]") {
    const int num_workers = GENERATE(1, 2, 3, 4, 8);
    CAPTURE(num_workers);
    Scheduler sched({num_workers});
    TaskGroup group;
    std::atomic<int> runs{0};
    {
        TaskRef first = sched.create(group, {}, [&] { runs.fetch_add(1); });
        TaskRef second = sched.create(group, {}, [&] { runs.fetch_add(1); });
        sched.precede(first, second);
        sched.submit(second);
        sched.submit(first);
    }
    group.wait();
    CHECK(runs.load() == 2);
}

TEST_CASE("every task kind has a lowercase name", "[runtime][scheduler]") {
    CHECK(to_string(TaskKind::Generic) == "generic");
    CHECK(to_string(TaskKind::Render) == "render");
    CHECK(to_string(TaskKind::Composite) == "composite");
    CHECK(to_string(TaskKind::Load) == "load");
    CHECK(to_string(TaskKind::Assemble) == "assemble");
    CHECK(to_string(TaskKind::Send) == "send");
    CHECK(to_string(TaskKind::Receive) == "receive");
}

}  // namespace
}  // namespace tessera::runtime
