#include "cli/render_command.h"

#include "cli/config.h"
#include "cli/image_output.h"
#include "cli/trace_output.h"
#include "composite/bsp_renderer.h"
#include "composite/frame_renderer.h"
#include "render/procedural_volume.h"
#include "render/raw_volume.h"
#include "runtime/input_error.h"
#include "runtime/log.h"

#include <unistd.h>
#include <nlohmann/json.hpp>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <regex>
#include <thread>

namespace tessera::cli {
namespace {

std::shared_ptr<render::VolumeSource> open_volume(const Config& c) {
    if (c.volume.procedural) return std::make_shared<render::ProceduralVolume>(c.volume.desc);
    if (c.volume.file) return c.volume.file;  // opened (and validated) with the config
    return std::make_shared<render::RawVolume>(c.volume.path, c.volume.desc, c.volume.header_bytes,
                                               c.volume.big_endian);
}

// Peak resident set of this process (VmHWM of /proc/self/status), bytes; 0 if unknown.
std::int64_t peak_rss_bytes() {
    std::ifstream status("/proc/self/status");
    std::string line;
    while (std::getline(status, line)) {
        if (line.rfind("VmHWM:", 0) == 0) return std::atoll(line.c_str() + 6) * 1024;
    }
    return 0;
}

// Frame f's output path: "%d" or "%0Nd" (N a digit) in the name is replaced by the frame number
// (frame_%04d.png); names without it are used as they are. Nothing else is interpreted.
std::string frame_path(const std::string& pattern, int frame) {
    const std::regex number(R"(%(0[1-9])?d)");
    std::smatch m;
    if (!std::regex_search(pattern, m, number)) return pattern;
    const int width = m[1].matched ? m[1].str()[1] - '0' : 0;
    return m.prefix().str() + fmt::format("{:0{}d}", frame, width) + m.suffix().str();
}

// Loads this rank's blocks in parallel on the scheduler.
std::vector<render::BlockData> load_local_blocks(const render::VolumeSource& source,
                                                 const render::BlockLayout& layout,
                                                 const std::vector<std::int32_t>& owners, int rank,
                                                 runtime::Scheduler& scheduler) {
    std::vector<std::int32_t> mine;
    for (std::int32_t id = 0; id < layout.num_blocks(); ++id) {
        if (owners[static_cast<size_t>(id)] == rank) mine.push_back(id);
    }
    std::vector<render::BlockData> blocks(mine.size());
    runtime::TaskGroup group;
    for (size_t i = 0; i < mine.size(); ++i) {
        runtime::TaskInfo info{runtime::TaskKind::Load, -1, -1, mine[i], 0, false};
        scheduler.spawn(group, info,
                        [&, i] { blocks[i] = source.load_block(layout.extent(mine[i])); });
    }
    group.wait();
    return blocks;
}

void check_output_path_json(const std::string& path, const std::string& flag) {
    std::filesystem::path dir = std::filesystem::path(path).parent_path();
    if (!dir.empty() && !std::filesystem::is_directory(dir)) {
        throw InputError(flag + " " + path + ": directory " + dir.string() + " does not exist");
    }
}

// Failure injection for the tests of job teardown (docs/running.md): TESSERA_FAULT_RANK=R and
// TESSERA_FAULT_FRAME=F make rank R throw just before frame F, while its peers are already
// waiting for its packets. Returns -1 when not set.
int fault_frame_for(int rank) {
    const char* r = std::getenv("TESSERA_FAULT_RANK");
    const char* f = std::getenv("TESSERA_FAULT_FRAME");
    if (!r || !f || std::atoi(r) != rank) return -1;
    return std::atoi(f);
}

// True if stderr is a terminal (where the progress bar goes).
bool progress_on_terminal() { return ::isatty(STDERR_FILENO) == 1; }

// "\r[#########.........] 12/36 frames, 4.1 s, ETA 8.2 s", redrawn in place; a newline after the
// last.
void draw_progress(int done, int total, double elapsed) {
    constexpr int kWidth = 30;
    const int filled = done * kWidth / total;
    const double eta = done > 0 ? elapsed / done * (total - done) : 0;
    std::fprintf(stderr, "\r[%s%s] %d/%d frames, %.1f s, ETA %.1f s%s",
                 std::string(filled, '#').c_str(), std::string(kWidth - filled, '.').c_str(), done,
                 total, elapsed, eta, done == total ? "\n" : "");
    std::fflush(stderr);
}

struct RankTotals {
    double load_seconds = 0;
    double wait_seconds = 0;
    std::int64_t bytes_sent = 0, bytes_received = 0, messages_sent = 0, messages_received = 0;
    std::int64_t blocks = 0;
    std::int64_t peak_rss_bytes = 0;
    std::int64_t peak_block_bytes = 0;
};

}  // namespace

void run_render(const RenderOptions& options, composite::MpiSession& session) {
    auto log = logger("cli");
    const int rank = session.world_rank();
    const int num_ranks = session.world_size();
    Config config = load_config(options.config, options.sets);
    if (options.orbit_frames > 0) {
        if (!config.orbit) config.orbit = render::Orbit{1, std::nullopt, config.camera.up};
        config.orbit->frames = options.orbit_frames;
    }
    if (!options.output.empty()) check_output_path(options.output, "-o");
    if (!options.stats.empty()) check_output_path_json(options.stats, "--stats");
    if (!options.trace.empty()) check_output_path_json(options.trace, "--trace");

    const int threads = config.threads > 0 ? config.threads : runtime::available_cores();
    const bool offline = config.volume.offline;
    auto source = open_volume(config);
    render::BlockLayout layout(config.volume.desc, config.block_size, "decomposition.block_size");
    std::vector<std::int32_t> owners =
        composite::assign_blocks(layout, num_ranks, config.distribution);
    log->info("{}: {} blocks of {}x{}x{} over {} rank(s) ({}), {} thread(s) per rank{}",
              source->name(), layout.num_blocks(), config.block_size[0], config.block_size[1],
              config.block_size[2], num_ranks, composite::to_string(config.distribution), threads,
              offline ? fmt::format(", offline ({} I/O threads, {})", config.io_threads,
                                    config.max_block_memory > 0
                                        ? fmt::format("at most {} MiB of blocks",
                                                      config.max_block_memory >> 20)
                                        : std::string("no memory bound"))
                      : std::string());
    if (offline && !source->stored_range(layout.extent(0))) {
        log->info(
            "{} stores no per-block value ranges for this block size: every block is read once "
            "before the first frame (`tessera convert` writes a file that avoids this)",
            source->name());
    }
    log->debug("effective config: {}", to_json(config));

    runtime::Scheduler scheduler({threads, true, offline ? config.io_threads : 0});
    // Collective set-up before the loads, so that ranks that finish loading early wait in the
    // (non-spinning) exchange of block ranges rather than in a busy-polling MPI_Comm_dup.
    composite::MpiTransport transport(
        0, config.one_sided_tiles ? static_cast<std::size_t>(config.width) * config.height * 4 : 0,
        0);
    const auto load_start = std::chrono::steady_clock::now();
    RankTotals totals;
    render::EmbreeDevice device;
    std::unique_ptr<composite::FrameRenderer> renderer_ptr;
    std::unique_ptr<composite::BspRenderer> bsp;  // composite.scheme = "bsp-direct-send"
    const bool task_scheme = config.scheme == "task";
    if (!task_scheme && offline) {
        throw InputError(
            fmt::format("{}: composite.scheme = \"{}\" renders in-situ blocks only; set "
                        "volume.mode = \"in-situ\" or composite.scheme = \"task\"",
                        options.config, config.scheme));
    }
    if (offline) {
        // Blocks are read by the frames' load tasks; only the ranges may need a first pass.
        renderer_ptr = std::make_unique<composite::FrameRenderer>(
            layout, owners, *source, config.max_block_memory, transport, scheduler, device);
        for (std::int32_t owner : owners) totals.blocks += owner == rank;
    } else {
        std::vector<render::BlockData> blocks =
            load_local_blocks(*source, layout, owners, rank, scheduler);
        totals.blocks = static_cast<std::int64_t>(blocks.size());
        if (task_scheme) {
            renderer_ptr = std::make_unique<composite::FrameRenderer>(
                layout, owners, std::move(blocks), transport, scheduler, device);
        } else {
            bsp = std::make_unique<composite::BspRenderer>(
                layout, owners, std::move(blocks), transport, scheduler, device,
                config.scheme == "bsp-binary-swap" ? composite::BspScheme::BinarySwap
                                                   : composite::BspScheme::DirectSend);
        }
    }
    totals.load_seconds =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - load_start).count();

    composite::FrameSettings settings;
    settings.width = config.width;
    settings.height = config.height;
    settings.tile_width = config.tile_width;
    settings.tile_height = config.tile_height;
    settings.transfer_function = config.transfer_function;
    settings.step_world = config.step_world();
    settings.termination_alpha =
        static_cast<float>(config.termination_alpha >= 1.0 ? 2.0 : config.termination_alpha);
    settings.skip_empty_blocks = config.empty_blocks;
    settings.skip_empty_space = config.empty_space;
    settings.simd = config.simd;
    settings.opacity_culling = config.opacity_culling;
    settings.priority = config.priority;
    settings.opacity_threshold = static_cast<float>(config.opacity_threshold);
    const int frames = config.orbit ? config.orbit->frames : 1;
    const int empty_blocks =
        bsp ? bsp->num_empty_blocks(settings) : renderer_ptr->num_empty_blocks(settings);

    std::vector<composite::FrameStats> stats;
    const int fault_frame = fault_frame_for(rank);
    std::vector<runtime::TraceEvent> trace;
    // The progress agent's sends and receives get the lane after the workers and I/O threads.
    const int progress_lane = threads + scheduler.num_io_workers();
    if (!options.trace.empty()) transport.enable_trace();
    auto take_transport_trace = [&] {
        for (runtime::TraceEvent& e : transport.take_trace()) {
            e.worker = progress_lane;
            trace.push_back(e);
        }
    };
    double busy_seconds = 0;
    const auto run_start = std::chrono::steady_clock::now();
    for (int f = 0; f < frames; ++f) {
        if (f == fault_frame) {
            throw std::runtime_error(
                fmt::format("injected fault before frame {} (TESSERA_FAULT_RANK)", f));
        }
        settings.camera =
            config.orbit ? render::orbit_camera(config.camera, *config.orbit, f) : config.camera;
        composite::FrameSettings next = settings;
        if (f + 1 < frames) next.camera = render::orbit_camera(config.camera, *config.orbit, f + 1);
        composite::FrameResult result =
            bsp ? bsp->render_frame(f, settings)
                : renderer_ptr->render_frame(f, settings, f + 1 < frames ? &next : nullptr);
        stats.push_back(result.stats);
        // Drain the trace every frame: without --trace a long orbit then holds none of it.
        for (runtime::TraceEvent& e : scheduler.take_trace()) {
            // Compute workers' time in frame tasks (I/O workers' reads are not compute).
            if (e.info.frame >= 0 && e.worker < threads)
                busy_seconds += double(e.end_ns - e.start_ns) * 1e-9;
            if (!options.trace.empty()) trace.push_back(e);
        }
        take_transport_trace();
        if (rank == 0) {
            // On a terminal, an orbit shows a progress bar instead of a line per frame (the lines
            // are still there at --log-level debug); logs to a file or pipe keep every line.
            const bool bar = frames > 1 && progress_on_terminal();
            log->log(bar ? spdlog::level::debug : spdlog::level::info,
                     "frame {}/{}: {:.3f} s; rank 0: {} samples, {} render tasks ({} cancelled){}",
                     f + 1, frames, result.stats.seconds, result.stats.samples,
                     result.stats.render_tasks, result.stats.render_cancelled,
                     offline ? fmt::format("; blocks: {} hits, {} misses, {} prefetched, {} "
                                           "evicted, {} MiB resident",
                                           result.stats.cache_hits, result.stats.cache_misses,
                                           result.stats.blocks_prefetched, result.stats.evictions,
                                           result.stats.resident_bytes >> 20)
                             : std::string());
            if (bar) {
                const double elapsed =
                    std::chrono::duration<double>(std::chrono::steady_clock::now() - run_start)
                        .count();
                draw_progress(f + 1, frames, elapsed);
            }
            if (!options.output.empty() &&
                (f == 0 || frame_path(options.output, 1) != options.output)) {
                write_frame(frame_path(options.output, f), result.rgba, config.width, config.height,
                            config.background);
            }
        }
    }
    const double run_seconds =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - run_start).count();
    transport.drain();  // every message of the frames counted on both sides
    composite::TransportStats ts = transport.stats();
    totals.bytes_sent = ts.bytes_sent;
    totals.bytes_received = ts.bytes_received;
    totals.messages_sent = ts.messages_sent;
    totals.messages_received = ts.messages_received;
    // Worker time not spent in tasks during the frames: waiting for packets or for work.
    double frame_seconds = 0;
    for (const composite::FrameStats& s : stats) frame_seconds += s.seconds;
    totals.wait_seconds = std::max(0.0, threads * frame_seconds - busy_seconds);
    totals.peak_rss_bytes = peak_rss_bytes();
    totals.peak_block_bytes = stats.empty() ? 0 : stats.back().peak_resident_bytes;

    // Statistics: per-frame sums/maxima over ranks and per-rank totals, gathered after the frames.
    std::vector<std::byte> mine(sizeof(RankTotals) + stats.size() * sizeof(composite::FrameStats));
    std::memcpy(mine.data(), &totals, sizeof(RankTotals));
    std::memcpy(mine.data() + sizeof(RankTotals), stats.data(),
                stats.size() * sizeof(composite::FrameStats));
    std::vector<std::vector<std::byte>> all = transport.all_gather(mine);
    if (!options.trace.empty()) {
        take_transport_trace();  // what the agent posted after the last frame ended here
        std::vector<std::vector<std::byte>> traces = transport.all_gather(pack_trace(trace));
        if (rank == 0) {
            std::vector<std::vector<runtime::TraceEvent>> per_rank;
            for (const auto& bytes : traces) per_rank.push_back(unpack_trace(bytes));
            write_chrome_trace(options.trace, per_rank, threads, scheduler.num_io_workers());
        }
    }
    if (rank != 0 || options.stats.empty()) return;

    using nlohmann::json;
    json frames_json = json::array();
    for (int f = 0; f < frames; ++f) {
        json frame = {{"index", f},
                      {"seconds", 0.0},
                      {"samples", 0},
                      {"render_tasks", 0},
                      {"composite_steps", 0},
                      {"render_tasks_cancelled", 0},
                      {"steps_culled", 0},
                      {"cache_hits", 0},
                      {"cache_misses", 0},
                      {"blocks_loaded", 0},
                      {"blocks_prefetched", 0},
                      {"evictions", 0},
                      {"bytes_read", 0},
                      {"tiles", stats[size_t(f)].tiles},
                      {"visible_pairs", stats[size_t(f)].visible_pairs}};
        for (const auto& bytes : all) {
            composite::FrameStats s;
            std::memcpy(&s, bytes.data() + sizeof(RankTotals) + size_t(f) * sizeof(s), sizeof(s));
            frame["seconds"] = std::max(frame["seconds"].get<double>(), s.seconds);
            frame["samples"] = frame["samples"].get<std::int64_t>() + s.samples;
            frame["render_tasks"] = frame["render_tasks"].get<std::int64_t>() + s.render_tasks;
            frame["composite_steps"] =
                frame["composite_steps"].get<std::int64_t>() + s.composite_steps;
            frame["render_tasks_cancelled"] =
                frame["render_tasks_cancelled"].get<std::int64_t>() + s.render_cancelled;
            frame["steps_culled"] = frame["steps_culled"].get<std::int64_t>() + s.steps_culled;
            for (auto [key, value] : {std::pair{"cache_hits", s.cache_hits},
                                      {"cache_misses", s.cache_misses},
                                      {"blocks_loaded", s.blocks_loaded},
                                      {"blocks_prefetched", s.blocks_prefetched},
                                      {"evictions", s.evictions},
                                      {"bytes_read", s.bytes_read}}) {
                frame[key] = frame[key].get<std::int64_t>() + value;
            }
        }
        frames_json.push_back(frame);
    }
    json ranks_json = json::array();
    for (size_t r = 0; r < all.size(); ++r) {
        RankTotals t;
        std::memcpy(&t, all[r].data(), sizeof(t));
        ranks_json.push_back({{"rank", r},
                              {"blocks", t.blocks},
                              {"load_seconds", t.load_seconds},
                              {"bytes_sent", t.bytes_sent},
                              {"bytes_received", t.bytes_received},
                              {"packets_sent", t.messages_sent},
                              {"packets_received", t.messages_received},
                              {"wait_seconds", t.wait_seconds},
                              {"peak_rss_bytes", t.peak_rss_bytes},
                              {"peak_block_bytes", t.peak_block_bytes}});
    }
    json doc = {
        {"frames", frames_json},
        {"blocks", {{"total", layout.num_blocks()}, {"empty", empty_blocks}}},
        {"run", {{"ranks", num_ranks}, {"threads_per_rank", threads}, {"seconds", run_seconds}}},
        {"ranks", ranks_json},
        {"config", json::parse(to_json(config))},
    };
    const std::filesystem::path final_path(options.stats);
    const std::string temp = options.stats + ".tmp" + std::to_string(::getpid());
    {
        std::ofstream out(temp);
        out << doc.dump(2) << "\n";
        if (!out) throw std::runtime_error("writing " + temp + " failed");
    }
    std::filesystem::rename(temp, final_path);
}

}  // namespace tessera::cli
