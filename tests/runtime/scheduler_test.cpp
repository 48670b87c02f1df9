// Tests of runtime/scheduler.h: every task runs once, dependencies, tasks that spawn tasks, the
// priority lane, the trace, current_worker() and idle workers. Cancellation and failures are in
// scheduler_cancel_test.cpp.

#include "runtime/scheduler.h"

#include <sys/resource.h>
#include <time.h>

#include <algorithm>
#include <atomic>
#include <catch2/catch.hpp>
#include <chrono>
#include <functional>
#include <memory>
#include <random>
#include <stdexcept>
#include <thread>
#include <utility>
#include <vector>

#include "tests/runtime/scheduler_test_util.h"

namespace tessera::runtime {
namespace {

using test::Gate;
using test::Ticker;

// Start/end ticks of each task of a graph, written by the task itself (one writer per element)
// and read after TaskGroup::wait().
struct Stamps {
    explicit Stamps(int count) : start(static_cast<std::size_t>(count), -1), end(start) {}
    std::function<void()> task(int index) {
        return [this, index] {
            start[static_cast<std::size_t>(index)] = ticker.tick();
            end[static_cast<std::size_t>(index)] = ticker.tick();
        };
    }
    bool ran_before(int a, int b) const {
        return end[static_cast<std::size_t>(a)] >= 0 &&
               end[static_cast<std::size_t>(a)] < start[static_cast<std::size_t>(b)];
    }
    Ticker ticker;
    std::vector<std::int64_t> start;
    std::vector<std::int64_t> end;
};

TEST_CASE("every one of ten thousand tasks runs exactly once", "[runtime][scheduler]") {
    const int num_workers = GENERATE(1, 2, 3, 4, 8);
    const bool from_worker = GENERATE(false, true);
    CAPTURE(num_workers, from_worker);
    constexpr int kCount = 10000;
    std::vector<std::atomic<int>> runs(kCount);
    Scheduler sched({num_workers});
    TaskGroup group;
    auto spawn_all = [&] {
        for (int i = 0; i < kCount; ++i) {
            sched.spawn(group, {}, [&runs, i] { runs[static_cast<std::size_t>(i)].fetch_add(1); });
        }
    };
    if (from_worker) {
        sched.spawn(group, {}, spawn_all);  // pushes into a worker's own deque: others steal
    } else {
        spawn_all();  // pushes into the injection queue
    }
    group.wait();
    std::vector<int> not_once;
    for (int i = 0; i < kCount; ++i) {
        if (runs[static_cast<std::size_t>(i)].load() != 1) not_once.push_back(i);
    }
    CHECK(not_once == std::vector<int>{});
    CHECK(group.outstanding() == 0);
}

TEST_CASE("a diamond runs each task after its predecessors", "[runtime][scheduler]") {
    const int num_workers = GENERATE(1, 2, 3, 4, 8);
    CAPTURE(num_workers);
    Scheduler sched({num_workers});
    for (int round = 0; round < 50; ++round) {
        CAPTURE(round);
        Stamps stamps(4);
        TaskGroup group;
        TaskRef a = sched.create(group, {}, stamps.task(0));
        TaskRef b = sched.create(group, {}, stamps.task(1));
        TaskRef c = sched.create(group, {}, stamps.task(2));
        TaskRef d = sched.create(group, {}, stamps.task(3));
        sched.precede(a, b);
        sched.precede(a, c);
        sched.precede(b, d);
        sched.precede(c, d);
        for (const TaskRef& task : {d, c, b, a}) sched.submit(task);
        group.wait();
        CHECK(stamps.ran_before(0, 1));
        CHECK(stamps.ran_before(0, 2));
        CHECK(stamps.ran_before(1, 3));
        CHECK(stamps.ran_before(2, 3));
        CHECK(d.is_done());
    }
}

TEST_CASE("a chain runs its tasks one after another in order", "[runtime][scheduler]") {
    const int num_workers = GENERATE(1, 2, 3, 4, 8);
    CAPTURE(num_workers);
    constexpr int kLength = 300;
    Scheduler sched({num_workers});
    Stamps stamps(kLength);
    TaskGroup group;
    std::vector<TaskRef> chain;
    for (int i = 0; i < kLength; ++i) {
        chain.push_back(sched.create(group, {}, stamps.task(i)));
        if (i > 0) sched.precede(chain[static_cast<std::size_t>(i) - 1], chain.back());
    }
    // Submit the head last, so that the rest waits on dependencies, not on submission.
    for (int i = kLength - 1; i >= 0; --i) sched.submit(chain[static_cast<std::size_t>(i)]);
    group.wait();
    for (int i = 1; i < kLength; ++i) {
        CAPTURE(i);
        CHECK(stamps.ran_before(i - 1, i));
    }
}

TEST_CASE("a random DAG runs every task after all of its predecessors", "[runtime][scheduler]") {
    const int num_workers = GENERATE(1, 2, 3, 4, 8);
    CAPTURE(num_workers);
    constexpr int kNodes = 400;
    std::mt19937 rng(1234);
    std::vector<std::pair<int, int>> edges;
    for (int v = 1; v < kNodes; ++v) {
        const int num_preds = std::uniform_int_distribution<int>(0, std::min(v, 4))(rng);
        for (int k = 0; k < num_preds; ++k) {
            edges.emplace_back(std::uniform_int_distribution<int>(0, v - 1)(rng), v);
        }
    }
    Scheduler sched({num_workers});
    Stamps stamps(kNodes);
    TaskGroup group;
    std::vector<TaskRef> tasks;
    for (int i = 0; i < kNodes; ++i) tasks.push_back(sched.create(group, {}, stamps.task(i)));
    for (auto [u, v] : edges) sched.precede(tasks[u], tasks[v]);  // duplicates are allowed
    std::vector<TaskRef> order = tasks;
    std::shuffle(order.begin(), order.end(), rng);
    for (const TaskRef& task : order) sched.submit(task);
    group.wait();
    for (auto [u, v] : edges) {
        CAPTURE(u, v);
        CHECK(stamps.ran_before(u, v));
    }
}

TEST_CASE("precede on a finished task is a no-op and on a running one is honoured",
          "[runtime][scheduler]") {
    const int num_workers = GENERATE(1, 2, 3, 4, 8);
    CAPTURE(num_workers);
    Scheduler sched({num_workers});
    Stamps stamps(3);
    Gate gate;
    TaskGroup group;
    TaskRef finished = sched.spawn(group, {}, stamps.task(0));
    group.wait();
    REQUIRE(finished.is_done());
    TaskRef running = sched.spawn(group, {}, [&] {
        gate.pass();
        stamps.task(1)();
    });
    gate.wait_until_entered();
    TaskRef after = sched.create(group, {}, stamps.task(2));
    sched.precede(finished, after);
    sched.precede(running, after);
    sched.submit(after);
    gate.open();
    group.wait();
    CHECK(stamps.ran_before(0, 2));
    CHECK(stamps.ran_before(1, 2));
}

// Spawns a binary tree of `depth` levels below itself into `group`.
void spawn_tree(Scheduler& sched, TaskGroup& group, int depth, std::atomic<int>& count) {
    count.fetch_add(1);
    if (depth == 0) return;
    for (int child = 0; child < 2; ++child) {
        sched.spawn(group, {}, [&sched, &group, depth, &count] {
            spawn_tree(sched, group, depth - 1, count);
        });
    }
}

TEST_CASE("tasks that spawn tasks are all waited for by their group", "[runtime][scheduler]") {
    const int num_workers = GENERATE(1, 2, 3, 4, 8);
    CAPTURE(num_workers);
    constexpr int kDepth = 10;
    Scheduler sched({num_workers});
    TaskGroup group;
    TaskGroup other;
    std::atomic<int> count{0};
    std::atomic<int> other_count{0};
    sched.spawn(group, {}, [&] {
        spawn_tree(sched, group, kDepth, count);
        // Into another group, from inside a task.
        sched.spawn(other, {}, [&] { other_count.fetch_add(1); });
    });
    group.wait();
    other.wait();
    CHECK(count.load() == (1 << (kDepth + 1)) - 1);
    CHECK(other_count.load() == 1);
}

TEST_CASE("the priority lane runs lower keys first and equal keys in submission order",
          "[runtime][scheduler]") {
    Scheduler sched({1});
    TaskGroup group;
    Gate gate;
    sched.spawn(group, {}, [&] { gate.pass(); });
    gate.wait_until_entered();  // the only worker is now busy: nothing below can start
    constexpr int kCount = 200;
    std::mt19937 rng(99);
    std::vector<std::pair<std::int64_t, int>> ran;  // (key, submission index); one writer
    for (int i = 0; i < kCount; ++i) {
        TaskInfo info;
        info.kind = TaskKind::Render;
        info.priority = std::uniform_int_distribution<std::int64_t>(-5, 20)(rng);
        info.has_priority = true;
        sched.spawn(group, info, [&ran, key = info.priority, i] { ran.emplace_back(key, i); });
    }
    gate.open();
    group.wait();
    REQUIRE(ran.size() == kCount);
    for (std::size_t k = 1; k < ran.size(); ++k) {
        CAPTURE(k, ran[k - 1].first, ran[k - 1].second, ran[k].first, ran[k].second);
        const bool in_order = ran[k - 1] < ran[k];  // ascending key, ties by submission index
        CHECK(in_order);
    }
}

TEST_CASE("the trace records one event per task with its kind, tile and block",
          "[runtime][scheduler]") {
    const int num_workers = GENERATE(1, 2, 3, 4, 8);
    CAPTURE(num_workers);
    constexpr int kCount = 500;
    constexpr TaskKind kKinds[] = {TaskKind::Render, TaskKind::Composite, TaskKind::Send};
    Scheduler sched({num_workers});
    CHECK(sched.take_trace().empty());  // safe before anything ran
    TaskGroup group;
    for (int i = 0; i < kCount; ++i) {
        TaskInfo info;
        info.kind = kKinds[i % 3];
        info.frame = 7;
        info.tile = i;
        info.block = 2 * i;
        sched.spawn(group, info, [] {});
    }
    group.wait();
    std::vector<TraceEvent> trace = sched.take_trace();
    REQUIRE(trace.size() == kCount);
    std::vector<int> seen(kCount, 0);
    for (std::size_t k = 0; k < trace.size(); ++k) {
        const TraceEvent& event = trace[k];
        CAPTURE(k, event.info.tile, event.worker);
        CHECK(event.start_ns <= event.end_ns);
        if (k > 0) CHECK(trace[k - 1].start_ns <= event.start_ns);
        CHECK(event.worker >= 0);
        CHECK(event.worker < num_workers);
        CHECK_FALSE(event.cancelled);
        REQUIRE(event.info.tile >= 0);
        REQUIRE(event.info.tile < kCount);
        CHECK(event.info.kind == kKinds[event.info.tile % 3]);
        CHECK(event.info.block == 2 * event.info.tile);
        CHECK(event.info.frame == 7);
        ++seen[static_cast<std::size_t>(event.info.tile)];
    }
    CHECK(std::count(seen.begin(), seen.end(), 1) == kCount);
    CHECK(sched.take_trace().empty());  // moved out
}

TEST_CASE("the workers' CPU time counts their computing and not their sleeping",
          "[runtime][scheduler]") {
    // Bounds, not timings: a worker cannot use CPU while its task sleeps or while it waits for
    // work, and one whose task computes until its thread's CPU clock has advanced 20 ms has
    // used at least that.
    using namespace std::chrono_literals;
    auto thread_cpu = [] {
        timespec t{};
        ::clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
        return double(t.tv_sec) + double(t.tv_nsec) * 1e-9;
    };
    Scheduler sched({2});
    const double at_start = sched.compute_cpu_seconds();
    CHECK(at_start >= 0);
    {
        TaskGroup group;
        sched.spawn(group, {}, [] { std::this_thread::sleep_for(100ms); });
        group.wait();
    }
    std::this_thread::sleep_for(50ms);  // idle workers sleep
    const double slept = sched.compute_cpu_seconds() - at_start;
    CHECK(slept >= 0);
    CHECK(slept < 0.075);
    {
        TaskGroup group;
        sched.spawn(group, {}, [&] {
            const double start = thread_cpu();
            volatile double x = 1;
            while (thread_cpu() - start < 0.02) x = x * 1.0000001 + 1e-9;
        });
        group.wait();
    }
    CHECK(sched.compute_cpu_seconds() - at_start - slept >= 0.02);
}

TEST_CASE("with the trace off a scheduler records nothing, however many tasks run",
          "[runtime][scheduler]") {
    const int num_workers = GENERATE(1, 2, 4);
    CAPTURE(num_workers);
    Scheduler sched({num_workers, false});
    for (int round = 0; round < 20; ++round) {
        TaskGroup group;
        for (int i = 0; i < 200; ++i) sched.spawn(group, TaskInfo{}, [] {});
        group.wait();
    }
    CHECK(sched.take_trace().empty());
}

TEST_CASE("take_trace may run while tasks run and loses no finished task", "[runtime][scheduler]") {
    const int num_workers = GENERATE(1, 2, 3, 4, 8);
    CAPTURE(num_workers);
    constexpr int kCount = 3000;
    Scheduler sched({num_workers});
    TaskGroup group;
    for (int i = 0; i < kCount; ++i) sched.spawn(group, {}, [] {});
    std::size_t events = 0;
    while (group.outstanding() > 0) events += sched.take_trace().size();
    group.wait();
    events += sched.take_trace().size();
    CHECK(events == kCount);
}

TEST_CASE("with tracing off nothing is recorded", "[runtime][scheduler]") {
    Scheduler sched({2, /*trace=*/false});
    TaskGroup group;
    for (int i = 0; i < 10; ++i) sched.spawn(group, {}, [] {});
    group.wait();
    CHECK(sched.take_trace().empty());
}

TEST_CASE("current_worker is -1 outside the workers and a valid index inside",
          "[runtime][scheduler]") {
    const int num_workers = GENERATE(1, 2, 3, 4, 8);
    CAPTURE(num_workers);
    Scheduler sched({num_workers});
    Scheduler other({1});
    CHECK(sched.current_worker() == -1);
    constexpr int kCount = 200;
    std::vector<int> inside(kCount, -2);
    std::vector<int> seen_by_other(kCount, -2);
    TaskGroup group;
    for (int i = 0; i < kCount; ++i) {
        sched.spawn(group, {}, [&, i] {
            inside[static_cast<std::size_t>(i)] = sched.current_worker();
            seen_by_other[static_cast<std::size_t>(i)] = other.current_worker();
        });
    }
    group.wait();
    for (int i = 0; i < kCount; ++i) {
        CAPTURE(i);
        CHECK(inside[static_cast<std::size_t>(i)] >= 0);
        CHECK(inside[static_cast<std::size_t>(i)] < num_workers);
        CHECK(seen_by_other[static_cast<std::size_t>(i)] == -1);
    }
}

TEST_CASE("the worker count is the configured one, or the hardware's for 0",
          "[runtime][scheduler]") {
    CHECK(Scheduler({3}).num_workers() == 3);
    const int hardware = static_cast<int>(std::thread::hardware_concurrency());
    CHECK(Scheduler({0}).num_workers() == std::max(1, hardware));
    CHECK_THROWS_AS(Scheduler({-1}), std::invalid_argument);
}

double process_cpu_seconds() {
    rusage usage{};
    getrusage(RUSAGE_SELF, &usage);
    auto seconds = [](const timeval& t) {
        return static_cast<double>(t.tv_sec) + t.tv_usec * 1e-6;
    };
    return seconds(usage.ru_utime) + seconds(usage.ru_stime);
}

TEST_CASE("idle workers sleep instead of burning CPU", "[runtime][scheduler]") {
    Scheduler sched({4});
    TaskGroup group;
    for (int i = 0; i < 1000; ++i) sched.spawn(group, {}, [] {});
    group.wait();  // the workers have been busy and now have nothing to do
    const double cpu_before = process_cpu_seconds();
    const auto wall_before = std::chrono::steady_clock::now();
    std::this_thread::sleep_for(std::chrono::milliseconds(300));
    const double cpu = process_cpu_seconds() - cpu_before;
    const double wall =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - wall_before).count();
    CAPTURE(cpu, wall);
    CHECK(cpu < 0.1 * wall);
}

// The MPI progress agent learns from this hook that the rank waits for messages (issue 15).
TEST_CASE("a worker that runs out of work calls the idle hook and counts as sleeping",
          "[runtime][scheduler]") {
    Scheduler scheduler({2});
    std::atomic<int> calls{0};
    scheduler.set_idle_hook([&] { calls.fetch_add(1); });
    TaskGroup group;
    std::atomic<int> ran{0};
    for (int i = 0; i < 100; ++i) scheduler.spawn(group, {}, [&] { ran.fetch_add(1); });
    group.wait();
    REQUIRE(ran.load() == 100);
    // Idle workers go to sleep (no deadline: they must, eventually); one that ran tasks calls
    // the hook before it counts as sleeping.
    while (scheduler.sleeping_workers() < 2) std::this_thread::yield();
    CHECK(calls.load() >= 1);
    scheduler.set_idle_hook({});
    const int before = calls.load();
    TaskGroup again;
    scheduler.spawn(again, {}, [] {});
    again.wait();
    while (scheduler.sleeping_workers() < 2) std::this_thread::yield();
    CHECK(calls.load() == before);  // removed: no more calls
}

}  // namespace
}  // namespace tessera::runtime
