// The work-stealing scheduler declared in runtime/scheduler.h. docs/runtime.md explains the
// design: the queues and the order in which workers search them, the priority lane, how
// dependencies and cancellation are counted, and the sleep/wake protocol (argued in
// runtime/detail/epoch_notifier.h).

#include "runtime/scheduler.h"

#include <pthread.h>
#include <sched.h>
#include <time.h>

#include <algorithm>
#include <chrono>
#include <deque>
#include <random>
#include <stdexcept>
#include <string>
#include <thread>
#include <tuple>

#include "runtime/check.h"
#include "runtime/detail/epoch_notifier.h"
#include "runtime/detail/task_state.h"
#include "runtime/log.h"
#include "runtime/thread_name.h"
#include "runtime/work_stealing_deque.h"

namespace tessera::runtime {
namespace {

// Rounds of "yield, search again" before an idle worker goes to sleep. Short, so that an idle
// scheduler costs no CPU, but it saves a futex sleep/wake when a sibling is about to push.
constexpr int kSpinRounds = 32;

std::int64_t now_ns() {
    return std::chrono::duration_cast<std::chrono::nanoseconds>(
               std::chrono::steady_clock::now().time_since_epoch())
        .count();
}

struct Worker {
    explicit Worker(int index_in) : index(index_in), rng(static_cast<unsigned>(index_in) + 1) {}
    const int index;
    WorkStealingDeque<TaskState*> deque;  // pushed and popped by this worker only
    std::minstd_rand rng;  // this worker only: victim order
    std::mutex trace_mutex;  // uncontended except while take_trace() runs
    std::vector<TraceEvent> trace;  // guarded by trace_mutex
    std::thread thread;
};

// An entry of the priority lane's binary heap.
struct LaneEntry {
    std::int64_t priority;
    std::uint64_t sequence;
    TaskState* task;
};

// std::push_heap keeps the largest element on top; "runs later" is "larger", so the top is the
// lowest key, and among equal keys the earliest submission.
struct RunsLater {
    bool operator()(const LaneEntry& a, const LaneEntry& b) const {
        return std::tie(a.priority, a.sequence) > std::tie(b.priority, b.sequence);
    }
};

// The worker the calling thread is, if any. `impl` tells schedulers apart.
struct CurrentWorker {
    const void* impl = nullptr;
    Worker* worker = nullptr;
    bool io = false;  // an I/O worker: its deque is never used
};
thread_local CurrentWorker t_current;

}  // namespace

struct Scheduler::Impl {
    explicit Impl(Config config_in);
    ~Impl();

    void run_worker(Worker& self);
    void run_io_worker(Worker& self);
    TaskState* pop_io();
    TaskState* find_work(Worker& self);
    TaskState* pop_injection();
    TaskState* pop_lane();
    TaskState* steal(Worker& self);
    void wait_for_work(Worker& self);
    void make_ready(std::shared_ptr<TaskState> task);
    void execute(Worker& self, TaskState* task);
    void release_successors(TaskState& task);
    void stop_and_join();
    void drop_queued();

    const Config config;
    std::vector<std::unique_ptr<Worker>> workers;  // fixed while the workers run

    std::mutex injection_mutex;
    std::deque<TaskState*> injection;  // guarded by injection_mutex
    std::atomic<std::size_t> injection_size{0};  // hint, written under injection_mutex

    std::mutex lane_mutex;
    std::vector<LaneEntry> lane;  // guarded by lane_mutex; a RunsLater heap
    std::atomic<std::size_t> lane_size{0};  // hint, written under lane_mutex
    std::atomic<std::uint64_t> next_sequence{0};

    EpochNotifier notifier;  // idle workers sleep on it; every push notifies it
    std::atomic<int> sleeping{0};  // compute workers in notifier.wait
    std::mutex idle_hook_mutex;
    std::function<void()> idle_hook;  // guarded by idle_hook_mutex

    // The I/O lane, served only by io_workers, who sleep on io_notifier (a compute worker
    // woken by a load's notify could not take it, and the wake-up would be lost).
    std::vector<std::unique_ptr<Worker>> io_workers;
    std::mutex io_mutex;
    std::vector<LaneEntry> io_lane;  // guarded by io_mutex; a RunsLater heap
    EpochNotifier io_notifier;
};

Scheduler::Impl::Impl(Config config_in) : config(config_in) {
    int n = config.num_workers;
    if (n < 0) {
        throw std::invalid_argument("Scheduler::Config::num_workers = " + std::to_string(n) +
                                    "; expected 0 (one per hardware thread) or more");
    }
    if (n == 0) n = std::max(1, static_cast<int>(std::thread::hardware_concurrency()));
    if (config.num_io_workers < 0) {
        throw std::invalid_argument("Scheduler::Config::num_io_workers = " +
                                    std::to_string(config.num_io_workers) + "; expected 0 or more");
    }
    for (int i = 0; i < n; ++i) workers.push_back(std::make_unique<Worker>(i));
    for (int i = 0; i < config.num_io_workers; ++i)
        io_workers.push_back(std::make_unique<Worker>(n + i));
    try {
        for (auto& worker : workers) {
            Worker* w = worker.get();
            w->thread = std::thread([this, w] { run_worker(*w); });
        }
        for (auto& worker : io_workers) {
            Worker* w = worker.get();
            w->thread = std::thread([this, w] { run_io_worker(*w); });
        }
    } catch (...) {
        stop_and_join();  // the threads that did start
        throw;
    }
    logger("runtime")->debug("scheduler started with {} workers, {} I/O workers (trace {})", n,
                             config.num_io_workers, config.trace ? "on" : "off");
}

Scheduler::Impl::~Impl() {
    stop_and_join();
    drop_queued();
}

void Scheduler::Impl::stop_and_join() {
    notifier.stop();
    io_notifier.stop();
    for (auto& worker : workers) {
        if (worker->thread.joinable()) worker->thread.join();
    }
    for (auto& worker : io_workers) {
        if (worker->thread.joinable()) worker->thread.join();
    }
}

void Scheduler::Impl::drop_queued() {
    std::int64_t dropped = 0;
    auto drop = [&dropped](TaskState* task) {
        task->queued_self.reset();
        ++dropped;
    };
    for (auto& worker : workers) {
        while (TaskState* task = worker->deque.pop()) drop(task);
    }
    for (TaskState* task : injection) drop(task);
    for (const LaneEntry& entry : lane) drop(entry.task);
    for (const LaneEntry& entry : io_lane) drop(entry.task);
    if (dropped > 0) {
        logger("runtime")->warn("scheduler destroyed with {} queued task(s); they were dropped",
                                dropped);
    }
}

void Scheduler::Impl::run_worker(Worker& self) {
    name_this_thread("tsr-worker " + std::to_string(self.index));
    t_current = CurrentWorker{this, &self};
    while (!notifier.is_stopped()) {
        if (TaskState* task = find_work(self)) {
            execute(self, task);
        } else {
            wait_for_work(self);
        }
    }
    t_current = CurrentWorker{};
}

void Scheduler::Impl::run_io_worker(Worker& self) {
    name_this_thread("tsr-io " + std::to_string(self.index - static_cast<int>(workers.size())));
    t_current = CurrentWorker{this, &self, true};
    while (!io_notifier.is_stopped()) {
        if (TaskState* task = pop_io()) {
            execute(self, task);
            continue;
        }
        // The epoch protocol, as in wait_for_work(); no spinning: loads are not latency-bound.
        const std::uint64_t seen = io_notifier.prepare_wait();
        if (TaskState* task = pop_io()) {
            execute(self, task);
            continue;
        }
        io_notifier.wait(seen);
    }
    t_current = CurrentWorker{};
}

TaskState* Scheduler::Impl::pop_io() {
    std::lock_guard<std::mutex> lock(io_mutex);
    if (io_lane.empty()) return nullptr;
    std::pop_heap(io_lane.begin(), io_lane.end(), RunsLater{});
    TaskState* task = io_lane.back().task;
    io_lane.pop_back();
    return task;
}

TaskState* Scheduler::Impl::find_work(Worker& self) {
    if (TaskState* task = self.deque.pop()) return task;
    if (TaskState* task = pop_injection()) return task;
    if (TaskState* task = pop_lane()) return task;
    return steal(self);
}

TaskState* Scheduler::Impl::pop_injection() {
    // Relaxed: only a hint to skip the lock. A push that wait_for_work must not miss happened
    // before the epoch bump its prepare_wait() read, so the hint read afterwards is not stale.
    if (injection_size.load(std::memory_order_relaxed) == 0) return nullptr;
    std::lock_guard<std::mutex> lock(injection_mutex);
    if (injection.empty()) return nullptr;
    TaskState* task = injection.front();
    injection.pop_front();
    injection_size.store(injection.size(), std::memory_order_relaxed);  // hint (see above)
    return task;
}

TaskState* Scheduler::Impl::pop_lane() {
    // Relaxed: a hint, as in pop_injection().
    if (lane_size.load(std::memory_order_relaxed) == 0) return nullptr;
    std::lock_guard<std::mutex> lock(lane_mutex);
    if (lane.empty()) return nullptr;
    std::pop_heap(lane.begin(), lane.end(), RunsLater{});
    TaskState* task = lane.back().task;
    lane.pop_back();
    lane_size.store(lane.size(), std::memory_order_relaxed);  // hint (see above)
    return task;
}

TaskState* Scheduler::Impl::steal(Worker& self) {
    const std::size_t n = workers.size();
    if (n < 2) return nullptr;
    const std::size_t start = self.rng() % n;
    for (std::size_t i = 0; i < n; ++i) {
        Worker& victim = *workers[(start + i) % n];
        if (&victim == &self) continue;
        if (TaskState* task = victim.deque.steal()) return task;
    }
    return nullptr;
}

void Scheduler::Impl::wait_for_work(Worker& self) {
    for (int round = 0; round < kSpinRounds; ++round) {
        std::this_thread::yield();
        if (TaskState* task = find_work(self)) return execute(self, task);
    }
    // The epoch protocol of detail/epoch_notifier.h: read the epoch, search everything once
    // more, and sleep only if nothing was pushed in between.
    const std::uint64_t seen = notifier.prepare_wait();
    if (TaskState* task = find_work(self)) return execute(self, task);
    {
        std::lock_guard lock(idle_hook_mutex);
        if (idle_hook) idle_hook();
    }
    // After the hook: a worker counted as sleeping has called it.
    sleeping.fetch_add(1, std::memory_order_relaxed);
    notifier.wait(seen);
    sleeping.fetch_sub(1, std::memory_order_relaxed);
}

void Scheduler::Impl::make_ready(std::shared_ptr<TaskState> task) {
    TaskStatus expected = TaskStatus::Created;
    // Relaxed: Created -> Queued publishes nothing (the queue push does). If cancel() won, the
    // task stays Cancelled and is still queued, so that a worker finishes it.
    task->status.compare_exchange_strong(expected, TaskStatus::Queued, std::memory_order_relaxed);
    const bool has_priority = task->info.has_priority;
    const bool to_io = is_io_kind(task->info.kind) && !io_workers.empty();
    const LaneEntry entry{has_priority ? task->info.priority : 0, task->sequence, task.get()};
    TaskState* raw = task.get();
    raw->queued_self = std::move(task);
    // From here on a worker may run and free the task: touch only `entry` and `raw` as a value.
    if (to_io) {
        {
            std::lock_guard<std::mutex> lock(io_mutex);
            io_lane.push_back(entry);
            std::push_heap(io_lane.begin(), io_lane.end(), RunsLater{});
        }
        io_notifier.notify();
        return;
    }
    if (has_priority) {
        std::lock_guard<std::mutex> lock(lane_mutex);
        lane.push_back(entry);
        std::push_heap(lane.begin(), lane.end(), RunsLater{});
        lane_size.store(lane.size(), std::memory_order_relaxed);  // hint (see pop_injection)
    } else if (t_current.impl == this && !t_current.io) {
        t_current.worker->deque.push(raw);
    } else {
        std::lock_guard<std::mutex> lock(injection_mutex);
        injection.push_back(raw);
        injection_size.store(injection.size(), std::memory_order_relaxed);  // hint
    }
    notifier.notify();
}

void Scheduler::Impl::execute(Worker& self, TaskState* raw) {
    const std::shared_ptr<TaskState> task = std::move(raw->queued_self);
    TaskGroup* group = task->group;
    TaskStatus expected = TaskStatus::Queued;
    // Acq_rel (acquire on failure): stronger than the task needs, since fn and info are
    // published by the queue; it makes every status change a release that is_done(),
    // was_cancelled() and cancel() acquire, at no cost on x86, where any CAS is a locked op.
    const TaskStatus next = group->has_failed() ? TaskStatus::Cancelled : TaskStatus::Running;
    const bool won = task->status.compare_exchange_strong(expected, next, std::memory_order_acq_rel,
                                                          std::memory_order_acquire);
    TESSERA_DCHECK(won || expected == TaskStatus::Cancelled, "queued task in state {}",
                   static_cast<int>(expected));
    const bool skipped = !won || next == TaskStatus::Cancelled;
    std::int64_t start_ns = config.trace ? now_ns() : 0;
    std::int64_t end_ns = start_ns;
    if (!skipped) {
        try {
            task->fn();
        } catch (...) {
            group->fail(std::current_exception());
        }
        if (config.trace) end_ns = now_ns();
    }
    task->fn = nullptr;  // frees the captures now, on this thread, before the group is released
    // Release: is_done() acquire-loads Done and then sees the task's effects.
    if (!skipped) task->status.store(TaskStatus::Done, std::memory_order_release);
    if (config.trace) {
        std::lock_guard<std::mutex> lock(self.trace_mutex);
        self.trace.push_back(TraceEvent{start_ns, end_ns, self.index, task->info, skipped});
    }
    release_successors(*task);
    group->finish_one();  // last: afterwards the group may already be destroyed
}

void Scheduler::Impl::release_successors(TaskState& task) {
    std::vector<std::shared_ptr<TaskState>> successors;
    {
        std::lock_guard<std::mutex> lock(task.successors_mutex);
        task.successors_closed = true;
        successors.swap(task.successors);
    }
    for (std::shared_ptr<TaskState>& successor : successors) {
        // Acq_rel: release publishes this task's effects to the successor; acquire makes the
        // last decrementer (who queues it) see the other predecessors' effects and `sequence`.
        if (successor->dependencies.fetch_sub(1, std::memory_order_acq_rel) == 1) {
            make_ready(std::move(successor));
        }
    }
}

// ---- Scheduler ------------------------------------------------------------------------------

int available_cores() {
    cpu_set_t set;
    if (sched_getaffinity(0, sizeof(set), &set) == 0) return std::max(1, CPU_COUNT(&set));
    return std::max(1, static_cast<int>(std::thread::hardware_concurrency()));
}

Scheduler::Scheduler(Config config) : impl_(std::make_unique<Impl>(config)) {}

Scheduler::~Scheduler() = default;

int Scheduler::num_workers() const { return static_cast<int>(impl_->workers.size()); }

int Scheduler::num_io_workers() const { return static_cast<int>(impl_->io_workers.size()); }

double Scheduler::compute_cpu_seconds() const {
    double seconds = 0;
    for (const auto& w : impl_->workers) {
        // The threads run from the constructor to the destructor, so their clocks stay valid.
        clockid_t clock{};
        timespec t{};
        if (::pthread_getcpuclockid(w->thread.native_handle(), &clock) == 0 &&
            ::clock_gettime(clock, &t) == 0) {
            seconds += double(t.tv_sec) + double(t.tv_nsec) * 1e-9;
        }
    }
    return seconds;
}

int Scheduler::sleeping_workers() const { return impl_->sleeping.load(std::memory_order_relaxed); }

void Scheduler::set_idle_hook(std::function<void()> hook) {
    std::lock_guard lock(impl_->idle_hook_mutex);
    impl_->idle_hook = std::move(hook);
}

TaskRef Scheduler::create(TaskGroup& group, TaskInfo info, std::function<void()> fn) {
    TESSERA_CHECK(fn != nullptr, "Scheduler::create() needs a function (task kind {})",
                  to_string(info.kind));
    auto state = std::make_shared<TaskState>();
    state->fn = std::move(fn);
    state->info = info;
    state->group = &group;
    state->scheduler = impl_.get();
    group.add_outstanding();
    return TaskRef(std::move(state));
}

void Scheduler::precede(const TaskRef& before, const TaskRef& after) {
    TaskState* b = before.state_.get();
    TaskState* a = after.state_.get();
    TESSERA_CHECK(b != nullptr && a != nullptr, "precede() with an empty TaskRef");
    TESSERA_CHECK(b->scheduler == impl_.get() && a->scheduler == impl_.get(),
                  "precede() with a task of another scheduler");
    TESSERA_CHECK(a != b, "precede() of a task with itself");
    // Relaxed: a check of the caller's contract; the caller orders its own submit().
    TESSERA_CHECK(!a->submitted.load(std::memory_order_relaxed),
                  "precede(): `after` ({}) was already submitted", to_string(a->info.kind));
    std::lock_guard<std::mutex> lock(b->successors_mutex);
    // Relaxed: under the mutex only the closing flag matters; a Cancelled `before` counts as done
    // now, and a cancel() that lands after this read still releases the edge when skipped.
    if (b->successors_closed ||
        b->status.load(std::memory_order_relaxed) == TaskStatus::Cancelled) {
        return;
    }
    // Relaxed: `after` is not submitted, so its count keeps its hold of 1 and cannot reach 0 now.
    a->dependencies.fetch_add(1, std::memory_order_relaxed);
    b->successors.push_back(after.state_);
}

void Scheduler::submit(const TaskRef& task) {
    TaskState* t = task.state_.get();
    TESSERA_CHECK(t != nullptr, "submit() of an empty TaskRef");
    TESSERA_CHECK(t->scheduler == impl_.get(), "submit() of a task of another scheduler");
    // Relaxed: an atomic exchange detects a double submit; ordering comes from `dependencies`.
    const bool again = t->submitted.exchange(true, std::memory_order_relaxed);
    TESSERA_CHECK(!again, "task ({}) submitted twice", to_string(t->info.kind));
    // Relaxed: the counter only has to hand out distinct, increasing numbers.
    t->sequence = impl_->next_sequence.fetch_add(1, std::memory_order_relaxed);
    // Acq_rel: drops the "not submitted" hold; see release_successors().
    if (t->dependencies.fetch_sub(1, std::memory_order_acq_rel) == 1)
        impl_->make_ready(task.state_);
}

TaskRef Scheduler::spawn(TaskGroup& group, TaskInfo info, std::function<void()> fn) {
    TaskRef task = create(group, info, std::move(fn));
    submit(task);
    return task;
}

bool Scheduler::cancel(const TaskRef& task) {
    TaskState* t = task.state_.get();
    TESSERA_CHECK(t != nullptr, "cancel() of an empty TaskRef");
    TESSERA_CHECK(t->scheduler == impl_.get(), "cancel() of a task of another scheduler");
    // Acquire (load, CAS failure) and acq_rel (CAS success): as in execute(), each status change
    // is a release/acquire pair, so whoever reads Cancelled sees what the canceller did before.
    TaskStatus status = t->status.load(std::memory_order_acquire);
    while (status == TaskStatus::Created || status == TaskStatus::Queued) {
        if (t->status.compare_exchange_weak(status, TaskStatus::Cancelled,
                                            std::memory_order_acq_rel, std::memory_order_acquire)) {
            return true;
        }
    }
    return status == TaskStatus::Cancelled;
}

int Scheduler::current_worker() const {
    return t_current.impl == impl_.get() ? t_current.worker->index : -1;
}

std::vector<TraceEvent> Scheduler::take_trace() {
    std::vector<TraceEvent> events;
    for (auto* pool : {&impl_->workers, &impl_->io_workers}) {
        for (auto& worker : *pool) {
            std::lock_guard<std::mutex> lock(worker->trace_mutex);
            events.insert(events.end(), worker->trace.begin(), worker->trace.end());
            worker->trace.clear();
        }
    }
    std::sort(events.begin(), events.end(), [](const TraceEvent& a, const TraceEvent& b) {
        return std::tie(a.start_ns, a.worker, a.end_ns) < std::tie(b.start_ns, b.worker, b.end_ns);
    });
    return events;
}

}  // namespace tessera::runtime
