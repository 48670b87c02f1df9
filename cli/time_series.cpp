#include "cli/time_series.h"

#include "runtime/input_error.h"
#include "runtime/log.h"

#include <fmt/format.h>

#include <limits>
#include <regex>

namespace tessera::cli {
namespace {

const std::regex& step_field() {
    static const std::regex field(R"(%(0?)([1-9][0-9]?)?d)");
    return field;
}

// A non-negative integer in int range, or nullopt.
std::optional<int> parse_count(const std::string& text) {
    if (text.empty() || text.size() > 9 ||
        text.find_first_not_of("0123456789") != std::string::npos)
        return std::nullopt;
    return std::stoi(text);
}

// Reads ahead of the frames' own loads and prefetches (FrameRenderer's keys stay below 2^34).
constexpr std::int64_t kReadAheadKey = std::int64_t(1) << 34;

}  // namespace

std::vector<int> parse_timesteps(const std::string& spec, const std::string& flag) {
    std::vector<std::string> parts;
    for (size_t start = 0;;) {
        const size_t colon = spec.find(':', start);
        parts.push_back(spec.substr(start, colon - start));
        if (colon == std::string::npos) break;
        start = colon + 1;
    }
    auto bad = [&](const std::string& why) {
        return InputError(
            fmt::format("{} {}: {}; expected A:B or A:B:S (integers, 0 <= A <= B, "
                        "S >= 1): steps A, A+S, ... up to and including B",
                        flag, spec, why));
    };
    if (parts.size() < 2 || parts.size() > 3) throw bad("not of the form A:B[:S]");
    const auto first = parse_count(parts[0]), last = parse_count(parts[1]);
    const auto stride = parts.size() == 3 ? parse_count(parts[2]) : std::optional<int>(1);
    if (!first || !last || !stride) throw bad("not non-negative integers below 10^9");
    if (*first > *last) throw bad(fmt::format("A = {} is after B = {}", *first, *last));
    if (*stride < 1) throw bad("S = 0");
    const std::int64_t count = (std::int64_t(*last) - *first) / *stride + 1;
    if (count > 1000000) throw bad(fmt::format("{} steps; at most 1000000", count));
    std::vector<int> steps;
    for (std::int64_t s = *first; s <= *last; s += *stride) steps.push_back(static_cast<int>(s));
    return steps;
}

bool has_step_field(const std::string& pattern) { return std::regex_search(pattern, step_field()); }

std::string with_step(const std::string& pattern, std::int64_t number) {
    std::smatch m;
    if (!std::regex_search(pattern, m, step_field())) return pattern;
    const int width = m[2].matched ? std::stoi(m[2].str()) : 0;
    const std::string digits = m[1].length() > 0 ? fmt::format("{:0{}d}", number, width)
                                                 : fmt::format("{:>{}d}", number, width);
    return m.prefix().str() + digits + m.suffix().str();
}

PrefetchingSource::PrefetchingSource(std::shared_ptr<render::VolumeSource> inner)
    : ForwardingSource(std::move(inner)) {}

render::BlockData PrefetchingSource::load_block(const render::BlockExtent& extent) const {
    {
        std::lock_guard lock(mutex_);
        loaded_.insert(extent.id);
        auto it = ready_.find(extent.id);
        if (it != ready_.end()) {
            render::BlockData data = std::move(it->second);
            ready_.erase(it);
            ++taken_;
            return data;
        }
    }
    return inner().load_block(extent);
}

void PrefetchingSource::read_ahead(const std::vector<std::int32_t>& ids,
                                   const render::BlockLayout& layout, std::int64_t max_bytes,
                                   runtime::Scheduler& scheduler) {
    scheduler_ = &scheduler;
    std::int64_t bytes = 0;
    for (size_t i = 0; i < ids.size(); ++i) {
        const render::BlockExtent extent = layout.extent(ids[i]);
        bytes += render::block_memory_bytes(extent, layout.volume().type);
        if (max_bytes > 0 && bytes > max_bytes) break;
        runtime::TaskInfo info{runtime::TaskKind::Prefetch,
                               -1,
                               -1,
                               ids[i],
                               kReadAheadKey + static_cast<std::int64_t>(i),
                               true};
        tasks_.push_back(scheduler.spawn(group_, info, [this, extent] {
            try {
                {
                    // The step's frame may have asked for it already (and read it itself).
                    std::lock_guard lock(mutex_);
                    if (released_ || loaded_.count(extent.id) > 0) return;
                }
                render::BlockData data = inner().load_block(extent);
                std::lock_guard lock(mutex_);
                if (!released_ && loaded_.count(extent.id) == 0) {
                    ready_.emplace(extent.id, std::move(data));
                    ++read_;
                }
            } catch (const std::exception& e) {
                logger("cli")->debug("read-ahead of block {} failed: {}", extent.id, e.what());
            } catch (...) {
                logger("cli")->debug("read-ahead of block {} failed", extent.id);
            }
        }));
    }
}

void PrefetchingSource::wait() {
    if (scheduler_) {
        for (const runtime::TaskRef& t : tasks_) scheduler_->cancel(t);
    }
    try {
        group_.wait();
    } catch (...) {
        // The tasks catch their own errors.
    }
    tasks_.clear();
}

void PrefetchingSource::release_unused() {
    std::map<std::int32_t, render::BlockData> unused;  // freed after the lock is released
    std::lock_guard lock(mutex_);
    released_ = true;
    unused.swap(ready_);
}

std::int64_t PrefetchingSource::blocks_read_ahead() const {
    std::lock_guard lock(mutex_);
    return read_;
}

std::int64_t PrefetchingSource::blocks_taken() const {
    std::lock_guard lock(mutex_);
    return taken_;
}

std::set<std::int32_t> PrefetchingSource::loaded_ids() const {
    std::lock_guard lock(mutex_);
    return loaded_;
}

}  // namespace tessera::cli
