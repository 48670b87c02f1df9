#include "cli/run_stats.h"

#include "runtime/temp_file.h"

#include <unistd.h>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <stdexcept>

namespace tessera::cli {
namespace {

static_assert(sizeof(double) == sizeof(std::int64_t), "statistics pack as 8-byte fields");

template <typename Stats>
void pack(const Stats& stats, std::vector<std::byte>& out) {
    Stats::fields([&](const char*, auto get, auto...) {
        const auto& field = get(stats);
        const size_t at = out.size();
        out.resize(at + sizeof(field));
        std::memcpy(out.data() + at, &field, sizeof(field));
    });
}

template <typename Stats>
void unpack(const std::vector<std::byte>& bytes, size_t& at, Stats& stats) {
    Stats::fields([&](const char*, auto get, auto...) {
        auto& field = get(stats);
        if (at + sizeof(field) > bytes.size())
            throw std::runtime_error("statistics record too short");
        std::memcpy(&field, bytes.data() + at, sizeof(field));
        at += sizeof(field);
    });
}

using nlohmann::json;

// A frame's figures from every rank's statistics of it.
json frame_json(int index, const std::vector<composite::FrameStats>& ranks) {
    json frame = {{"index", index}};
    composite::FrameStats::fields([&](const char* key, auto get, composite::Reduction how) {
        if (how == composite::Reduction::Rank) return;
        if (how == composite::Reduction::PerRank) {
            json list = json::array();
            for (const composite::FrameStats& s : ranks) list.push_back(get(s));
            frame[key] = list;
            return;
        }
        auto value = get(ranks.front());
        if (how == composite::Reduction::Sum) value = {};
        for (const composite::FrameStats& s : ranks) {
            if (how == composite::Reduction::Sum) value += get(s);
            if (how == composite::Reduction::Max) value = std::max(value, get(s));
        }
        frame[key] = value;
    });
    return frame;
}

void write_atomically(const std::string& path, const std::string& text) {
    runtime::TempFile temp(path);  // removed unless renamed, or if the process is interrupted
    temp.write_all(text.data(), text.size());
    temp.commit();
}

}  // namespace

std::vector<std::byte> pack_stats(const RankStats& totals,
                                  const std::vector<composite::FrameStats>& frames) {
    std::vector<std::byte> out;
    pack(totals, out);
    for (const composite::FrameStats& f : frames) pack(f, out);
    return out;
}

void unpack_stats(const std::vector<std::byte>& bytes, int num_frames, RankStats& totals,
                  std::vector<composite::FrameStats>& frames) {
    size_t at = 0;
    unpack(bytes, at, totals);
    frames.assign(static_cast<size_t>(num_frames), {});
    for (composite::FrameStats& f : frames) unpack(bytes, at, f);
    if (at != bytes.size()) throw std::runtime_error("statistics record too long");
}

void write_stats(const std::string& path, const std::vector<std::vector<std::byte>>& gathered,
                 int num_frames, const RunSummary& run) {
    std::vector<RankStats> totals(gathered.size());
    std::vector<std::vector<composite::FrameStats>> per_rank(gathered.size());
    for (size_t r = 0; r < gathered.size(); ++r) {
        unpack_stats(gathered[r], num_frames, totals[r], per_rank[r]);
    }
    json frames = json::array();
    for (int f = 0; f < num_frames; ++f) {
        std::vector<composite::FrameStats> ranks;
        for (const auto& rank_frames : per_rank) ranks.push_back(rank_frames[size_t(f)]);
        frames.push_back(frame_json(f, ranks));
        if (!run.timesteps.empty()) frames.back()["timestep"] = run.timesteps[size_t(f)];
    }
    json ranks = json::array();
    for (size_t r = 0; r < totals.size(); ++r) {
        json rank = {{"rank", r}};
        RankStats::fields([&](const char* key, auto get) { rank[key] = get(totals[r]); });
        ranks.push_back(rank);
    }
    const json doc = {
        {"frames", frames},
        {"blocks", {{"total", run.blocks}, {"empty", run.empty_blocks}}},
        {"run",
         {{"ranks", run.ranks},
          {"threads_per_rank", run.threads_per_rank},
          {"seconds", run.seconds}}},
        {"ranks", ranks},
        {"config", json::parse(run.config_json)},
    };
    write_atomically(path, doc.dump(2) + "\n");
}

}  // namespace tessera::cli
