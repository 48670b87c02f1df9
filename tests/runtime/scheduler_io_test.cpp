// Tests of the scheduler's I/O lane (runtime/scheduler.h, Config::num_io_workers): loads run only
// on I/O workers and in priority order there, other tasks never do, and a load that blocks does
// not hold up compute work.

#include "runtime/scheduler.h"

#include <pthread.h>

#include <algorithm>
#include <atomic>
#include <catch2/catch.hpp>
#include <mutex>
#include <set>
#include <string>
#include <vector>

#include "tests/runtime/scheduler_test_util.h"

namespace tessera::runtime {
namespace {

using test::Gate;

TEST_CASE("load tasks run only on I/O workers and other tasks only on compute workers",
          "[runtime][scheduler_io]") {
    const int num_workers = GENERATE(1, 2, 4);
    const int num_io = GENERATE(1, 2, 3);
    CAPTURE(num_workers, num_io);
    Scheduler sched({num_workers, true, num_io});
    REQUIRE(sched.num_workers() == num_workers);
    REQUIRE(sched.num_io_workers() == num_io);
    TaskGroup group;
    std::atomic<int> wrong{0}, loads{0}, renders{0};
    for (int i = 0; i < 2000; ++i) {
        const bool load = i % 3 == 0;
        TaskInfo info{load ? TaskKind::Load : TaskKind::Render, 0, -1, i, i % 17, i % 2 == 0};
        sched.spawn(group, info, [&, load] {
            const int w = sched.current_worker();
            const bool on_io = w >= num_workers && w < num_workers + num_io;
            if (on_io != load) ++wrong;
            ++(load ? loads : renders);
            if (load) {
                // A load's continuation is a compute task even though an I/O worker submits it.
                sched.spawn(group, {TaskKind::Composite}, [&] {
                    const int cw = sched.current_worker();
                    if (cw < 0 || cw >= num_workers) ++wrong;
                });
            }
        });
    }
    group.wait();
    CHECK(wrong == 0);
    CHECK(loads == 667);
    CHECK(renders == 1333);
    // The trace has the I/O workers' indices after the compute workers'.
    for (const TraceEvent& e : sched.take_trace()) {
        CAPTURE(e.worker, to_string(e.info.kind));
        if (e.info.kind == TaskKind::Load) {
            CHECK(e.worker >= num_workers);
        } else {
            CHECK(e.worker < num_workers);
        }
    }
}

TEST_CASE("the workers are named for the system's tools: tsr-worker N and tsr-io N",
          "[runtime][scheduler_io]") {
    Scheduler sched({2, false, 2});
    // Read in the tasks, checked here: Catch's assertions are not for other threads.
    auto name = [] {
        char buffer[16] = {};
        if (pthread_getname_np(pthread_self(), buffer, sizeof buffer) != 0) return std::string("?");
        return std::string(buffer);
    };
    std::mutex mutex;
    std::set<std::string> compute, io;
    TaskGroup group;
    for (int i = 0; i < 200; ++i) {
        const bool load = i % 2 == 0;
        sched.spawn(group, {load ? TaskKind::Load : TaskKind::Render}, [&, load] {
            const std::string n = name();
            std::lock_guard lock(mutex);
            (load ? io : compute).insert(n);
        });
    }
    group.wait();
    const std::set<std::string> workers{"tsr-worker 0", "tsr-worker 1"};
    const std::set<std::string> loaders{"tsr-io 0", "tsr-io 1"};
    CAPTURE(compute, io);
    CHECK(!compute.empty());
    CHECK(!io.empty());
    CHECK(std::includes(workers.begin(), workers.end(), compute.begin(), compute.end()));
    CHECK(std::includes(loaders.begin(), loaders.end(), io.begin(), io.end()));
}

TEST_CASE("one I/O worker runs queued loads lowest priority key first, FIFO among equal keys",
          "[runtime][scheduler_io]") {
    Scheduler sched({1, true, 1});
    TaskGroup group;
    Gate gate;
    sched.spawn(group, {TaskKind::Load}, [&] { gate.pass(); });  // holds the I/O worker
    gate.wait_until_entered();
    std::mutex mutex;
    std::vector<int> order;
    const int keys[] = {5, 1, 3, 1, 0, 5, 2};
    for (int i = 0; i < 7; ++i) {
        TaskInfo info{TaskKind::Load, 0, -1, i, keys[i], true};
        sched.spawn(group, info, [&, i] {
            std::lock_guard<std::mutex> lock(mutex);
            order.push_back(i);
        });
    }
    gate.open();
    group.wait();
    CHECK(order == std::vector<int>{4, 1, 3, 6, 2, 0, 5});
}

TEST_CASE("compute tasks keep running while every I/O worker is blocked in a load",
          "[runtime][scheduler_io]") {
    const int num_workers = GENERATE(1, 2);
    Scheduler sched({num_workers, true, 1});
    TaskGroup loads, compute;
    Gate gate;
    sched.spawn(loads, {TaskKind::Load}, [&] { gate.pass(); });
    gate.wait_until_entered();
    std::atomic<int> done{0};
    for (int i = 0; i < 100; ++i) sched.spawn(compute, {TaskKind::Render}, [&] { ++done; });
    compute.wait();  // would hang if compute tasks waited for the blocked I/O worker
    CHECK(done == 100);
    gate.open();
    loads.wait();
}

TEST_CASE("a render task that depends on a load starts after the load finished",
          "[runtime][scheduler_io]") {
    Scheduler sched({2, true, 1});
    TaskGroup group;
    for (int rep = 0; rep < 200; ++rep) {
        auto loaded = std::make_shared<std::atomic<bool>>(false);
        auto ok = std::make_shared<std::atomic<bool>>(false);
        TaskRef load = sched.create(group, {TaskKind::Load}, [loaded] { loaded->store(true); });
        TaskRef render =
            sched.create(group, {TaskKind::Render}, [loaded, ok] { ok->store(loaded->load()); });
        sched.precede(load, render);
        sched.submit(render);
        sched.submit(load);
        group.wait();
        REQUIRE(ok->load());
    }
}

TEST_CASE("a negative I/O worker count is rejected", "[runtime][scheduler_io]") {
    CHECK_THROWS_AS(Scheduler({1, true, -1}), std::invalid_argument);
}

}  // namespace
}  // namespace tessera::runtime
