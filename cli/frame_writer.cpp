#include "cli/frame_writer.h"

#include "cli/image_output.h"
#include "composite/output_frame.h"
#include "runtime/thread_name.h"

#include <utility>

namespace tessera::cli {
namespace {
constexpr std::size_t kQueued = 1;  // frames waiting besides the one being written
}  // namespace

FrameWriter::FrameWriter(const std::string& path, std::size_t frame_floats)
    : thread_([this, path, frame_floats] {
          runtime::name_this_thread("tsr-writer");
          run(path, frame_floats);
      }) {}

FrameWriter::~FrameWriter() {
    {
        std::lock_guard lock(mutex_);
        stop_ = true;
        // The run is failing: the job is about to be aborted, so the queued frame is dropped
        // rather than written first (a write in progress is waited for).
        if (std::uncaught_exceptions() > 0) queue_.clear();
    }
    changed_.notify_all();
    thread_.join();
}

void FrameWriter::rethrow_locked() {
    if (error_) std::rethrow_exception(error_);
}

void FrameWriter::write(Frame frame) {
    std::unique_lock lock(mutex_);
    changed_.wait(lock, [&] { return error_ || queue_.size() < kQueued; });
    rethrow_locked();
    queue_.push_back(std::move(frame));
    changed_.notify_all();
}

std::vector<std::vector<float>> FrameWriter::take_written() {
    std::lock_guard lock(mutex_);
    return std::exchange(written_, {});
}

void FrameWriter::finish() {
    std::unique_lock lock(mutex_);
    changed_.wait(lock, [&] { return error_ || (queue_.empty() && !writing_); });
    rethrow_locked();
}

void FrameWriter::run(const std::string& path, std::size_t frame_floats) {
    try {
        // The buffers first: frames 0 and 1 want them, and loading the module takes longer
        // than the set-up and a frame (0.6 s here), the buffers 10-70 ms on huge pages.
        for (int i = 0; i < 2; ++i) {
            std::vector<float> ready = composite::frame_buffer(frame_floats);
            std::lock_guard lock(mutex_);
            written_.push_back(std::move(ready));
        }
        load_image_writer(path);
    } catch (...) {
        std::lock_guard lock(mutex_);
        error_ = std::current_exception();
        changed_.notify_all();
        return;
    }
    std::unique_lock lock(mutex_);
    for (;;) {
        changed_.wait(lock, [&] { return stop_ || !queue_.empty(); });
        if (queue_.empty()) return;  // stopping with nothing left
        Frame frame = std::move(queue_.front());
        queue_.erase(queue_.begin());
        writing_ = true;
        changed_.notify_all();  // room in the queue
        lock.unlock();
        std::exception_ptr error;
        try {
            write_frame(frame.path, frame.rgba, frame.width, frame.height, frame.background);
        } catch (...) {
            error = std::current_exception();
        }
        lock.lock();
        writing_ = false;
        written_.push_back(std::move(frame.rgba));
        if (error) error_ = error;
        changed_.notify_all();
        if (error_) return;
    }
}

}  // namespace tessera::cli
