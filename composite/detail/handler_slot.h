#pragma once
// The receiving end shared by the transports: holds the message handler, keeps messages that
// arrive before it is set (delivered by set()), and lets the receiver detach it (clear()) while
// no call is in progress, after which messages are dropped. Thread-safe.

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
            early.swap(early_);
            ++delivering_;
        }
        for (Message& m : early) handler_(std::move(m));
        done_one();
    }

    // Calls the handler (outside the lock), keeps the message if none is set yet, or drops it
    // after clear().
    void deliver(Message&& message) {
        {
            std::lock_guard lock(mutex_);
            if (cleared_) return;
            if (!handler_) {
                early_.push_back(std::move(message));
                return;
            }
            ++delivering_;
        }
        handler_(std::move(message));
        done_one();
    }

    // Returns once no handler call is in progress; later messages are dropped.
    void clear() {
        std::unique_lock lock(mutex_);
        cleared_ = true;
        idle_.wait(lock, [&] { return delivering_ == 0; });
    }

private:
    void done_one() {
        std::lock_guard lock(mutex_);
        --delivering_;
        idle_.notify_all();
    }

    std::mutex mutex_;
    std::condition_variable idle_;
    Handler handler_;            // set once; read outside the lock only while delivering_ > 0
    std::vector<Message> early_;
    bool cleared_ = false;
    int delivering_ = 0;
};

}  // namespace tessera::composite::detail
