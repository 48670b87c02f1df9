// TaskKind names, TaskRef queries and TaskGroup's completion counting. The scheduler proper is in
// scheduler.cpp; docs/runtime.md describes the design.

#include "runtime/task.h"

#include <mutex>

#include "runtime/check.h"
#include "runtime/detail/task_state.h"
#include "runtime/scheduler.h"

namespace tessera::runtime {

std::string_view to_string(TaskKind kind) {
    switch (kind) {
        case TaskKind::Generic:
            return "generic";
        case TaskKind::Render:
            return "render";
        case TaskKind::Composite:
            return "composite";
        case TaskKind::Load:
            return "load";
        case TaskKind::Assemble:
            return "assemble";
        case TaskKind::Send:
            return "send";
        case TaskKind::Receive:
            return "receive";
        case TaskKind::Prefetch:
            return "prefetch";
    }
    return "unknown";
}

bool TaskRef::is_done() const {
    if (!state_) return false;
    // Acquire: pairs with the worker's release store of Done, so a caller that sees Done also
    // sees what the task wrote.
    TaskStatus status = state_->status.load(std::memory_order_acquire);
    return status == TaskStatus::Done || status == TaskStatus::Cancelled;
}

bool TaskRef::was_cancelled() const {
    // Acquire: same pairing as is_done(), for the store of Cancelled.
    return state_ && state_->status.load(std::memory_order_acquire) == TaskStatus::Cancelled;
}

TaskGroup::~TaskGroup() {
    // Taking the mutex once waits out a finish_one() that is still notifying (it decrements to 0
    // and notifies under the mutex), so the mutex and condition variable are not destroyed while
    // in use even if the owner never called wait().
    { std::lock_guard<std::mutex> lock(mutex_); }
    TESSERA_CHECK(outstanding() == 0,
                  "TaskGroup destroyed with {} task(s) outstanding; wait() for them (a created "
                  "task must be submitted to finish, even if it was cancelled)",
                  outstanding());
}

void TaskGroup::wait() {
    std::unique_lock<std::mutex> lock(mutex_);
    // The decrement to zero happens under mutex_ (finish_one), so checking under it cannot miss
    // the notification, and returning cannot race with a finish_one() still using the group.
    // Acquire: what the group's tasks wrote happens before wait() returns.
    done_cv_.wait(lock, [this] { return outstanding_.load(std::memory_order_acquire) == 0; });
    if (error_) std::rethrow_exception(error_);
}

void TaskGroup::fail(std::exception_ptr error) {
    TESSERA_CHECK(error != nullptr, "TaskGroup::fail() needs an exception");
    std::lock_guard<std::mutex> lock(mutex_);
    if (!error_) error_ = std::move(error);
    // Release: a worker that acquire-loads failed_ (has_failed) and skips a task also sees the
    // reason; the error itself is read under mutex_ anyway.
    failed_.store(true, std::memory_order_release);
}

void TaskGroup::add_outstanding() {
    // Relaxed: the count only has to be exact, not ordered. A task added from inside a task of
    // the group cannot race with wait() returning, because the adding task is still outstanding.
    outstanding_.fetch_add(1, std::memory_order_relaxed);
}

void TaskGroup::finish_one() {
    // Fast path while other tasks are outstanding: no lock.
    std::int64_t count = outstanding_.load(std::memory_order_relaxed);
    while (count > 1) {
        // Acq_rel on success: release publishes this task's effects to the thread whose
        // decrement (or wait()) later reaches zero; acquire chains the earlier decrements.
        // Relaxed on failure: we only reread the count.
        if (outstanding_.compare_exchange_weak(count, count - 1, std::memory_order_acq_rel,
                                               std::memory_order_relaxed)) {
            return;
        }
    }
    // Possibly the last one: decrement under the mutex (see wait()).
    std::lock_guard<std::mutex> lock(mutex_);
    // Acq_rel: as above; wait() acquire-loads the result.
    std::int64_t before = outstanding_.fetch_sub(1, std::memory_order_acq_rel);
    TESSERA_CHECK_GE(before, 1, "TaskGroup finished more tasks than it created");
    if (before == 1) done_cv_.notify_all();
}

}  // namespace tessera::runtime
