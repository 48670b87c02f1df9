#pragma once
// Writes a run's frames on a thread of its own, so that the output rank begins frame f + 1 while
// frame f is encoded and written. Written inline, a 1920x1080 PNG held rank 0 back 0.13-0.17 s a
// frame, and the first one (which loads OpenImageIO's ~260 libraries) 1.1 s; the other ranks'
// chains of the next frame, whose rays continue into rank 0's blocks, waited for it, so every
// frame after the first took that much longer (docs/performance.md, "Orbits").

#include <array>
#include <condition_variable>
#include <cstddef>
#include <exception>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

namespace tessera::cli {

class FrameWriter {
  public:
    struct Frame {
        std::string path;
        std::vector<float> rgba;  // premultiplied RGBA, width * height * 4 floats, top row first
        int width = 0, height = 0;
        std::array<float, 3> background{};
    };

    // Starts the thread, which makes two zeroed frame buffers of `frame_floats` floats
    // (composite::frame_buffer) for take_written to hand out, while the blocks load (a fresh
    // 1920x1080 buffer's first touch took 0.15-0.25 s of the frame that opened it; the module
    // loads for longer than the set-up and the first frame take), then loads the image writer
    // module and readies it for the format of `path` (an output name: its extension). A module
    // that does not load is the first write's error.
    FrameWriter(const std::string& path, std::size_t frame_floats);
    // Writes the frame still queued (complete) and joins; while an exception unwinds (the run is
    // failing, an abort follows) drops the queued frame and waits only for the write in
    // progress. Does not throw: an error then is lost only when the run is already failing
    // (finish() reports it otherwise).
    ~FrameWriter();
    FrameWriter(const FrameWriter&) = delete;
    FrameWriter& operator=(const FrameWriter&) = delete;

    // Queues `frame` (cli/image_output.h's write_frame on the thread). Waits while a frame is
    // queued besides the one being written, so at most two frames are held. Rethrows the
    // first error of an earlier write; the frames after a failed one are not written. One
    // thread calls write, take_written and finish.
    void write(Frame frame);
    // The buffers of the frames written since the last call, and the ready-made ones, for reuse.
    std::vector<std::vector<float>> take_written();
    // Waits until every queued frame is on disk; rethrows the first error of a write.
    void finish();

  private:
    void run(const std::string& path, std::size_t frame_floats);
    void rethrow_locked();

    std::mutex mutex_;
    std::condition_variable changed_;
    std::vector<Frame> queue_;  // at most kQueued, oldest first
    bool writing_ = false;  // the thread holds a frame
    bool stop_ = false;
    std::exception_ptr error_;
    std::vector<std::vector<float>> written_;
    std::thread thread_;  // last: started once the rest is built
};

}  // namespace tessera::cli
