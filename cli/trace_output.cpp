#include "cli/trace_output.h"

#include "runtime/temp_file.h"

#include <unistd.h>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <stdexcept>

namespace tessera::cli {

std::vector<std::byte> pack_trace(const std::vector<runtime::TraceEvent>& events) {
    std::vector<std::byte> bytes(events.size() * sizeof(runtime::TraceEvent));
    if (!events.empty()) std::memcpy(bytes.data(), events.data(), bytes.size());
    return bytes;
}

std::vector<runtime::TraceEvent> unpack_trace(const std::vector<std::byte>& bytes) {
    std::vector<runtime::TraceEvent> events(bytes.size() / sizeof(runtime::TraceEvent));
    if (!events.empty())
        std::memcpy(events.data(), bytes.data(), events.size() * sizeof(runtime::TraceEvent));
    return events;
}

void write_chrome_trace(const std::string& path,
                        const std::vector<std::vector<runtime::TraceEvent>>& per_rank,
                        int threads_per_rank, int io_threads_per_rank) {
    using nlohmann::json;
    std::int64_t t0 = std::numeric_limits<std::int64_t>::max();
    for (const auto& events : per_rank) {
        for (const auto& e : events) t0 = std::min(t0, e.start_ns);
    }
    json events = json::array();
    for (size_t rank = 0; rank < per_rank.size(); ++rank) {
        events.push_back({{"name", "process_name"},
                          {"ph", "M"},
                          {"pid", rank},
                          {"args", {{"name", "rank " + std::to_string(rank)}}}});
        for (int w = 0; w <= threads_per_rank + io_threads_per_rank; ++w) {
            const std::string name = w < threads_per_rank ? "worker " + std::to_string(w)
                                     : w < threads_per_rank + io_threads_per_rank
                                         ? "I/O " + std::to_string(w - threads_per_rank)
                                         : std::string("progress");
            events.push_back({{"name", "thread_name"},
                              {"ph", "M"},
                              {"pid", rank},
                              {"tid", w},
                              {"args", {{"name", name}}}});
        }
        for (const runtime::TraceEvent& e : per_rank[rank]) {
            json args = {{"frame", e.info.frame}, {"tile", e.info.tile}, {"block", e.info.block}};
            if (e.info.has_priority) args["priority"] = e.info.priority;
            if (e.cancelled) args["cancelled"] = true;
            if (e.peer >= 0) args["peer"] = e.peer, args["bytes"] = e.bytes;
            events.push_back({{"name", std::string(runtime::to_string(e.info.kind))},
                              {"cat", std::string(runtime::to_string(e.info.kind))},
                              {"ph", "X"},
                              {"ts", double(e.start_ns - t0) * 1e-3},
                              {"dur", double(e.end_ns - e.start_ns) * 1e-3},
                              {"pid", rank},
                              {"tid", e.worker},
                              {"args", args}});
        }
    }
    // The origin on the steady clock (CLOCK_MONOTONIC), to line the tasks up with a system trace
    // of the same host (perf sched record -k CLOCK_MONOTONIC).
    json doc = {{"traceEvents", events},
                {"displayTimeUnit", "ms"},
                {"otherData",
                 {{"clock", "CLOCK_MONOTONIC"},
                  {"origin_ns", t0 == std::numeric_limits<std::int64_t>::max() ? 0 : t0}}}};
    runtime::TempFile temp(path);  // removed unless renamed, or if the process is interrupted
    const std::string text = doc.dump() + "\n";
    temp.write_all(text.data(), text.size());
    temp.commit();
}

}  // namespace tessera::cli
