#pragma once
// Task descriptions shared by the scheduler and its trace. A task is a std::function<void()> plus
// a TaskInfo that says what it is (for the trace and for debugging); it never carries results.

#include <cstdint>
#include <string_view>

namespace tessera::runtime {

// What a task does. The trace and the stats group tasks by kind.
// Load and Prefetch tasks are reads: they run on the scheduler's I/O workers when it has some.
enum class TaskKind : std::uint8_t {
    Generic,
    Render,
    Composite,
    Load,
    Assemble,
    Send,
    Receive,
    Prefetch
};

// True for the kinds that run on I/O workers (Load, Prefetch).
constexpr bool is_io_kind(TaskKind kind) {
    return kind == TaskKind::Load || kind == TaskKind::Prefetch;
}

// Short lowercase name of a kind ("render", "composite", ...), for traces and logs.
std::string_view to_string(TaskKind kind);

// What a task works on. -1 means "not applicable".
struct TaskInfo {
    TaskKind kind = TaskKind::Generic;
    std::int32_t frame = -1;
    std::int32_t tile = -1;
    std::int32_t block = -1;
    // Priority key for the priority lane (lower runs first); only read when the task is
    // submitted with has_priority = true. Render tasks use the Manhattan distance to the camera.
    std::int64_t priority = 0;
    bool has_priority = false;
};

// One executed (or cancelled) task. Times are nanoseconds of std::chrono::steady_clock since its
// epoch, which on Linux is CLOCK_MONOTONIC and therefore comparable between processes on a host.
struct TraceEvent {
    std::int64_t start_ns = 0;
    std::int64_t end_ns = 0;
    std::int32_t worker = -1;  // -1: not run on a worker (e.g. recorded by an external thread)
    TaskInfo info;
    bool cancelled = false;  // skipped because it was cancelled before it started
    // Send and Receive events of a transport's progress agent: the other rank and the bytes
    // moved (-1 and 0 for tasks).
    std::int32_t peer = -1;
    std::int64_t bytes = 0;
};

}  // namespace tessera::runtime
