#pragma once
// A work-stealing task scheduler: one Chase-Lev deque per worker (work_stealing_deque.h), a
// scheduler-wide priority lane (lowest key first, FIFO among equal keys), tasks with dependency
// counts, cancellation of tasks that have not started, first-exception capture per TaskGroup,
// workers that sleep on a condition variable when there is no work (no spinning), and a per-task
// trace record that is cheap enough to keep on.
//
// Order in which an idle worker looks for work:
//   1. its own deque (LIFO: continuations and composite steps run hot and are never starved),
//   2. the injection queue (tasks submitted from threads that are not workers of this scheduler),
//   3. the priority lane (render tasks, nearest the camera first),
//   4. stealing from the other workers' deques (FIFO end), random victim order,
//   5. sleep until something is submitted or the scheduler shuts down.
//
// Optional I/O workers (Config::num_io_workers) run only Load and Prefetch tasks, from an I/O lane
// of their own (lowest priority key first, FIFO among equal keys), and sleep on their own
// notifier: a blocking read then never occupies a compute worker, and compute workers never pick
// up a load. Without I/O workers, loads are ordinary tasks.
//
// Example:
//   Scheduler sched({.num_workers = 2});
//   TaskGroup group;
//   TaskRef a = sched.create(group, {TaskKind::Render}, [] { ... });
//   TaskRef b = sched.create(group, {TaskKind::Composite}, [] { ... });
//   sched.precede(a, b);    // b runs after a finished (or was cancelled)
//   sched.submit(a);
//   sched.submit(b);        // b becomes runnable once a is done
//   group.wait();           // rethrows the first exception thrown by a task of the group

#include "runtime/task.h"

#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <exception>
#include <functional>
#include <memory>
#include <mutex>
#include <vector>

namespace tessera::runtime {

class Scheduler;
struct TaskState;

// Cores this process may run on (its CPU affinity mask; under mpirun with binding, the rank's
// cores), at least 1: what num_workers = 0 means for callers that size a scheduler per rank.
int available_cores();  // defined in runtime/detail/task_state.h

// A handle to a task. Cheap to copy; keeps the task's bookkeeping alive (not its result: tasks
// return nothing). Default-constructed handles are empty.
class TaskRef {
  public:
    TaskRef() = default;
    bool empty() const { return state_ == nullptr; }
    // True once the task has run to completion or was cancelled. Thread-safe.
    bool is_done() const;
    // True if the task was cancelled (or its group failed) before it started. Thread-safe.
    bool was_cancelled() const;

  private:
    friend class Scheduler;
    explicit TaskRef(std::shared_ptr<TaskState> state) : state_(std::move(state)) {}
    std::shared_ptr<TaskState> state_;
};

// A set of tasks that can be waited for together. Tasks may add further tasks to their own group
// while running. The first exception thrown by any task of the group is kept, every task of the
// group that has not started is then skipped (as if cancelled), and wait() rethrows it.
// A TaskGroup must outlive its tasks: destroying it with tasks outstanding is a bug (checked).
class TaskGroup {
  public:
    TaskGroup() = default;
    TaskGroup(const TaskGroup&) = delete;
    TaskGroup& operator=(const TaskGroup&) = delete;
    ~TaskGroup();

    // Blocks the calling thread until every task created in the group is done (run, cancelled or
    // skipped), then rethrows the first exception, if any. Must not be called from a worker of the
    // scheduler that runs the group's tasks (it would block that worker). May be called again.
    void wait();

    // True once a task of the group threw. Thread-safe.
    bool has_failed() const { return failed_.load(std::memory_order_acquire); }

    // Records `error` as the group's failure if it is the first one (used by the scheduler, and by
    // code that fails on behalf of the group, e.g. a transport thread). Thread-safe.
    void fail(std::exception_ptr error);

    // Number of tasks created and not yet done. Thread-safe (a snapshot).
    std::int64_t outstanding() const { return outstanding_.load(std::memory_order_acquire); }

  private:
    friend class Scheduler;
    void add_outstanding();
    void finish_one();

    std::atomic<std::int64_t> outstanding_{0};
    std::atomic<bool> failed_{false};
    mutable std::mutex mutex_;
    std::condition_variable done_cv_;
    std::exception_ptr error_;  // guarded by mutex_
};

class Scheduler {
  public:
    struct Config {
        // Number of worker threads; 0 means std::thread::hardware_concurrency().
        int num_workers = 0;
        // Record a TraceEvent per task (two clock reads and a push into a per-worker vector).
        bool trace = true;
        // Threads that run only Load and Prefetch tasks (blocking reads); 0: they run on the
        // compute workers. In traces they are workers num_workers .. num_workers + this - 1.
        int num_io_workers = 0;
    };

    // Starts the workers. Throws std::invalid_argument for num_workers < 0.
    explicit Scheduler(Config config);
    // Waits for the workers to finish the task they are running, then joins them. Tasks still
    // queued are dropped (their groups' wait() would never return, so finish or cancel first).
    ~Scheduler();
    Scheduler(const Scheduler&) = delete;
    Scheduler& operator=(const Scheduler&) = delete;

    // Compute workers (I/O workers not included).
    int num_workers() const;
    int num_io_workers() const;

    // Creates a task of `group` that runs `fn` once submitted and all its predecessors are done.
    // The task is not runnable until submit(). Any thread may call this.
    TaskRef create(TaskGroup& group, TaskInfo info, std::function<void()> fn);

    // Makes `after` wait for `before`. Both must be created and `after` not yet submitted;
    // `before` may already be submitted, running or done (then this is a no-op). A cancelled
    // predecessor counts as done. Any thread may call this.
    void precede(const TaskRef& before, const TaskRef& after);

    // Makes a created task runnable (once its predecessors are done). Load/Prefetch go to the I/O
    // lane when there are I/O workers; other tasks with info.has_priority go to the priority
    // lane, the rest to the calling compute worker's deque or, from any other thread, the
    // injection queue. Submitting twice is a bug (checked).
    void submit(const TaskRef& task);

    // create() + submit().
    TaskRef spawn(TaskGroup& group, TaskInfo info, std::function<void()> fn);

    // Cancels a task that has not started: it will not run, counts as done for its successors
    // and its group, and is traced with cancelled = true. Returns true if this call (or an earlier
    // one) cancelled it, false if it already started or finished. Any thread may call this.
    bool cancel(const TaskRef& task);

    // Index of the calling worker of this scheduler in [0, num_workers()) for compute workers,
    // [num_workers(), num_workers() + num_io_workers()) for I/O workers, or -1.
    int current_worker() const;

    // The compute workers' CPU time so far, summed (their threads' CPU clocks): the time they
    // ran tasks, less what they spent descheduled, plus the scheduler's own work between tasks
    // (a worker asleep for lack of work uses none). Any thread; one clock read per worker.
    double compute_cpu_seconds() const;

    // Compute workers asleep for lack of work right now (a snapshot).
    int sleeping_workers() const;

    // Calls `hook` (on the worker's thread) each time a compute worker is about to sleep for
    // lack of work: the MPI progress agent uses it to poll at once while the rank waits for
    // messages. An empty function removes it. Any thread; the hook must not block.
    void set_idle_hook(std::function<void()> hook);

    // Moves out the trace events recorded so far (all workers), sorted by start time. Call while
    // no tasks run (e.g. after TaskGroup::wait()), or accept that running tasks are missing.
    std::vector<TraceEvent> take_trace();

  private:
    struct Impl;
    std::unique_ptr<Impl> impl_;
};

}  // namespace tessera::runtime
