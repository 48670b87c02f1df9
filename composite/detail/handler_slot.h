#pragma once
// The receiving end shared by the transports: holds the message handler, keeps messages that
// arrive while none is set (delivered by the next set()), and lets the receiver detach it
// (clear()) once no call is in progress. A handler may be set again after clear(): an
// application that makes a new FrameRenderer per time step gets the messages that arrived in
// between. Thread-safe.

#include "composite/message.h"

#include <condition_variable>
#include <functional>
#include <mutex>
#include <vector>

namespace tessera::composite::detail {

class HandlerSlot {
  public:
    using Handler = std::function<void(Message&&)>;

    // Installs the handler and delivers the messages kept so far, on the calling thread.
    void set(Handler handler) {
        std::vector<Message> early;
        {
            std::lock_guard lock(mutex_);
            handler_ = std::move(handler);
            accepting_ = true;
            early.swap(early_);
            ++delivering_;
        }
        for (Message& m : early) handler_(std::move(m));
        done_one();
    }

    // Calls the handler (outside the lock), or keeps the message while none is set.
    void deliver(Message&& message) {
        {
            std::lock_guard lock(mutex_);
            if (!accepting_) {
                early_.push_back(std::move(message));
                return;
            }
            ++delivering_;
        }
        handler_(std::move(message));
        done_one();
    }

    // Returns once no handler call is in progress; later messages are kept for the next set()
    // (or freed with the transport).
    void clear() {
        std::unique_lock lock(mutex_);
        accepting_ = false;
        idle_.wait(lock, [&] { return delivering_ == 0; });
        handler_ = nullptr;  // no call in progress, and none can start
    }

  private:
    void done_one() {
        std::lock_guard lock(mutex_);
        --delivering_;
        idle_.notify_all();
    }

    std::mutex mutex_;
    std::condition_variable idle_;
    Handler handler_;  // read outside the lock only while delivering_ > 0
    std::vector<Message> early_;
    bool accepting_ = false;  // a handler is set and not being cleared
    int delivering_ = 0;
};

}  // namespace tessera::composite::detail
