// The task runtime against oneTBB (Debian's libtbb-dev, a benchmark-only dependency) on the same
// machine, threads and workloads, in one run:
//   fork-join:  a binary tree of tasks, each node spawning two children and joining them
//               (Tessera: continuation counters; TBB: tbb::task_group), 10^4 .. 10^6 tasks;
//   dependency graph: a W x H wavefront DAG, each task after its left and upper neighbours
//               (Tessera: precede(); TBB: tbb::flow::continue_node graph), 10^4 .. 10^6 tasks.
// Prints CSV rows: workload, tasks, threads, Tessera and TBB tasks/s, ns per task, and the
// ratio Tessera / TBB (> 1: Tessera faster).
//   bench_scheduler [threads]

#include "runtime/scheduler.h"
#include "tests/bench/bench_util.h"

#include <tbb/flow_graph.h>
#include <tbb/global_control.h>
#include <tbb/task_arena.h>
#include <tbb/task_group.h>
#include <tbb/version.h>

#include <atomic>
#include <cstdio>
#include <cstdlib>
#include <memory>
#include <vector>

using namespace tessera;

namespace {

std::atomic<std::int64_t> g_sink{0};

// Work per task: a few nanoseconds, so that the scheduler's overhead dominates.
inline void leaf_work(std::int64_t i) { g_sink.fetch_add(i & 1, std::memory_order_relaxed); }

// ---- fork-join ---------------------------------------------------------------------------------

// A node of `depth` spawns two children; the join is the group's completion (Tessera tasks do
// not block: waiting is for the whole graph), so the tree is spawned recursively from tasks.
void tessera_tree(runtime::Scheduler& s, runtime::TaskGroup& g, int depth, std::int64_t id) {
    leaf_work(id);
    if (depth == 0) return;
    s.spawn(g, {runtime::TaskKind::Generic},
            [&s, &g, depth, id] { tessera_tree(s, g, depth - 1, 2 * id); });
    s.spawn(g, {runtime::TaskKind::Generic},
            [&s, &g, depth, id] { tessera_tree(s, g, depth - 1, 2 * id + 1); });
}

void tbb_tree(tbb::task_group& g, int depth, std::int64_t id) {
    leaf_work(id);
    if (depth == 0) return;
    g.run([&g, depth, id] { tbb_tree(g, depth - 1, 2 * id); });
    g.run([&g, depth, id] { tbb_tree(g, depth - 1, 2 * id + 1); });
}

// ---- dependency graph
// ----------------------------------------------------------------------------

void tessera_wavefront(runtime::Scheduler& s, int w, int h) {
    runtime::TaskGroup g;
    std::vector<runtime::TaskRef> tasks(static_cast<size_t>(w) * h);
    for (int y = 0; y < h; ++y) {
        for (int x = 0; x < w; ++x) {
            const std::int64_t i = x + std::int64_t(w) * y;
            runtime::TaskRef t = s.create(g, {runtime::TaskKind::Generic}, [i] { leaf_work(i); });
            if (x > 0) s.precede(tasks[static_cast<size_t>(i - 1)], t);
            if (y > 0) s.precede(tasks[static_cast<size_t>(i - w)], t);
            tasks[static_cast<size_t>(i)] = t;
        }
    }
    for (const runtime::TaskRef& t : tasks) s.submit(t);
    g.wait();
}

void tbb_wavefront(int w, int h) {
    tbb::flow::graph g;
    using Node = tbb::flow::continue_node<tbb::flow::continue_msg>;
    std::vector<std::unique_ptr<Node>> nodes(static_cast<size_t>(w) * h);
    for (int y = 0; y < h; ++y) {
        for (int x = 0; x < w; ++x) {
            const std::int64_t i = x + std::int64_t(w) * y;
            nodes[static_cast<size_t>(i)] =
                std::make_unique<Node>(g, [i](const tbb::flow::continue_msg&) { leaf_work(i); });
            if (x > 0)
                tbb::flow::make_edge(*nodes[static_cast<size_t>(i - 1)],
                                     *nodes[static_cast<size_t>(i)]);
            if (y > 0)
                tbb::flow::make_edge(*nodes[static_cast<size_t>(i - w)],
                                     *nodes[static_cast<size_t>(i)]);
        }
    }
    nodes[0]->try_put(tbb::flow::continue_msg());
    g.wait_for_all();
}

void row(const char* workload, std::int64_t tasks, int threads, double t_tessera, double t_tbb) {
    std::printf("%s,%lld,%d,%.3e,%.3e,%.1f,%.1f,%.2f\n", workload, static_cast<long long>(tasks),
                threads, tasks / t_tessera, tasks / t_tbb, t_tessera / tasks * 1e9 * threads,
                t_tbb / tasks * 1e9 * threads, t_tbb / t_tessera);
}

}  // namespace

int main(int argc, char** argv) {
    const int threads = argc > 1 ? std::atoi(argv[1]) : 2;
    std::printf("# scheduler vs oneTBB %d.%d, commit %s, %u hardware threads, %d threads used\n",
                TBB_VERSION_MAJOR, TBB_VERSION_MINOR, TESSERA_COMMIT,
                std::thread::hardware_concurrency(), threads);
    std::printf(
        "workload,tasks,threads,tessera_tasks_per_s,tbb_tasks_per_s,tessera_ns_per_task_core,"
        "tbb_ns_per_task_core,ratio_tessera_over_tbb\n");
    runtime::Scheduler sched({threads, false});
    tbb::global_control limit(tbb::global_control::max_allowed_parallelism,
                              static_cast<size_t>(threads));
    for (int depth : {13, 16, 19}) {  // 2^(d+1) - 1 tasks: 16k, 131k, 1M
        const std::int64_t tasks = (std::int64_t(2) << depth) - 1;
        const double a = bench::median_seconds(5, [&] {
            runtime::TaskGroup g;
            sched.spawn(g, {runtime::TaskKind::Generic}, [&] { tessera_tree(sched, g, depth, 1); });
            g.wait();
        });
        const double b = bench::median_seconds(5, [&] {
            tbb::task_group g;
            g.run([&] { tbb_tree(g, depth, 1); });
            g.wait();
        });
        row("fork-join", tasks, threads, a, b);
    }
    for (int side : {100, 316, 1000}) {  // 10^4, 10^5, 10^6 tasks
        const std::int64_t tasks = std::int64_t(side) * side;
        const double a = bench::median_seconds(3, [&] { tessera_wavefront(sched, side, side); });
        const double b = bench::median_seconds(3, [&] { tbb_wavefront(side, side); });
        row("wavefront-dag", tasks, threads, a, b);
    }
    return g_sink.load() == -1;  // keep the work observable
}
