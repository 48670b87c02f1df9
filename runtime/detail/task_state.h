#pragma once
// Internal bookkeeping of one task, shared by TaskRef (runtime/scheduler.h) and the scheduler.
// Not part of the public interface: only runtime/*.cpp and the runtime tests include it.
//
// Life of a task (TaskStatus):
//   Created --(dependency count reaches 0: submitted and all predecessors done)--> Queued
//   Queued  --(a worker takes it from a queue)--> Running --(fn returned or threw)--> Done
//   Created or Queued --(cancel(), or its group failed when a worker takes it)--> Cancelled
// A task whose status is Cancelled is still pushed to a queue when its dependency count reaches
// 0; the worker that takes it skips fn and finishes it (trace, successors, group), so that every
// task is finished exactly once and by a worker, whatever the interleaving of cancel() with
// submit() and with the completion of its predecessors.

#include <atomic>
#include <cstdint>
#include <functional>
#include <memory>
#include <mutex>
#include <vector>

#include "runtime/task.h"

namespace tessera::runtime {

class TaskGroup;

// Where a task is in its life (see the top of this file). Changed only by compare-and-swap,
// except the final Running -> Done store by the worker that ran it.
enum class TaskStatus : std::uint8_t { Created, Queued, Running, Done, Cancelled };

// One task's bookkeeping. Shared (std::shared_ptr) by the TaskRef handles, the successor lists
// of its predecessors and, while it is queued, `queued_self`. Each member says which threads may
// touch it.
struct TaskState {
    // Set by Scheduler::create(), then read-only until the worker that runs or skips the task
    // resets `fn` (to free its captures early and break TaskRef cycles through captures).
    std::function<void()> fn;
    TaskInfo info;
    TaskGroup* group = nullptr;  // not owned; never dereferenced after group->finish_one()
    const void* scheduler = nullptr;  // the Scheduler::Impl that created the task (for checks)

    // Written by submit() before the task can become ready; read by whoever makes it ready.
    std::uint64_t sequence = 0;  // submission order: FIFO tie-break in the priority lane

    // Predecessors not yet done, plus 1 for "not yet submitted" (dropped by submit()). The
    // thread whose decrement reaches 0 makes the task ready, exactly once.
    std::atomic<std::int32_t> dependencies{1};
    std::atomic<TaskStatus> status{TaskStatus::Created};
    std::atomic<bool> submitted{false};

    // Successors, appended by precede() and taken by the finishing worker under the same mutex,
    // so an edge added concurrently with completion is either released by it or not added at
    // all (successors_closed). Held only for a push_back or a swap.
    std::mutex successors_mutex;
    bool successors_closed = false;  // guarded by successors_mutex
    std::vector<std::shared_ptr<TaskState>> successors;  // guarded by successors_mutex

    // The queues hold raw pointers; this reference keeps a queued task alive even if every
    // TaskRef to it was dropped. Set just before the push, moved out by the worker that pops it
    // (the queue's synchronization orders the two).
    std::shared_ptr<TaskState> queued_self;
};

}  // namespace tessera::runtime
