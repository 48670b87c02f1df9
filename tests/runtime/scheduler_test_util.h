#pragma once
// Helpers shared by the scheduler tests: a gate that holds a task until the test opens it, and
// logical time stamps for checking "ran after".

#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <mutex>

namespace tessera::runtime::test {

// Holds the task that calls pass() until open() is called. Lets a test know that the task has
// started (wait_until_entered) so that it can act while the task is running. Thread-safe.
class Gate {
  public:
    // Called from inside a task: marks the gate entered, then blocks until open().
    void pass() {
        std::unique_lock<std::mutex> lock(mutex_);
        entered_ = true;
        cv_.notify_all();
        cv_.wait(lock, [this] { return open_; });
    }
    // Blocks until some task called pass().
    void wait_until_entered() {
        std::unique_lock<std::mutex> lock(mutex_);
        cv_.wait(lock, [this] { return entered_; });
    }
    void open() {
        std::lock_guard<std::mutex> lock(mutex_);
        open_ = true;
        cv_.notify_all();
    }

  private:
    std::mutex mutex_;
    std::condition_variable cv_;
    bool entered_ = false;  // guarded by mutex_
    bool open_ = false;  // guarded by mutex_
};

// A logical clock: each tick() returns a distinct, increasing number, across threads.
class Ticker {
  public:
    std::int64_t tick() { return next_.fetch_add(1); }

  private:
    std::atomic<std::int64_t> next_{0};
};

}  // namespace tessera::runtime::test
