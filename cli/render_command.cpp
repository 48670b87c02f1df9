#include "cli/render_command.h"

#include "cli/config.h"
#include "cli/frame_writer.h"
#include "cli/image_output.h"
#include "cli/run_stats.h"
#include "cli/time_series.h"
#include "cli/trace_output.h"
#include "composite/compositor.h"
#include "composite/node_blocks.h"
#include "composite/output_frame.h"
#include "composite/visibility.h"
#include "runtime/input_error.h"
#include "runtime/log.h"

#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <future>
#include <regex>

namespace tessera::cli {
namespace {

using Clock = std::chrono::steady_clock;

double seconds_since(Clock::time_point start) {
    return std::chrono::duration<double>(Clock::now() - start).count();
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

// Loads the blocks this rank holds in parallel on the scheduler.
void check_output_path_json(const std::string& path, const std::string& flag) {
    std::filesystem::path dir = std::filesystem::path(path).parent_path();
    if (!dir.empty() && !std::filesystem::is_directory(dir)) {
        throw InputError(flag + " " + path + ": directory " + dir.string() + " does not exist");
    }
}

// Every step of a time series before any frame: each step's file opens, and has the first step's
// dims, type and spacing. Throws InputError naming the step and its file.
void check_steps(const RenderOptions& options, const Config& first, const std::vector<int>& steps) {
    const render::VolumeDesc& want = first.volume.desc;
    for (size_t i = 0; i < steps.size(); ++i) {
        const std::string where =
            fmt::format("--timesteps {}: step {}", options.timesteps, steps[i]);
        try {
            const Config c = i == 0 ? first : load_config(options.config, options.sets, steps[i]);
            open_volume(c);  // a missing, short or unreadable file fails here
            const render::VolumeDesc& got = c.volume.desc;
            if (got.dims != want.dims || got.type != want.type ||
                !(got.spacing.x == want.spacing.x && got.spacing.y == want.spacing.y &&
                  got.spacing.z == want.spacing.z)) {
                throw InputError(fmt::format(
                    "{}: {} x {} x {} {} voxels, spacing {}; step {} ({}) has {} x {} x {} {}, "
                    "spacing {}: every step must have the same dims, type and spacing",
                    c.volume.path, got.dims[0], got.dims[1], got.dims[2],
                    render::to_string(got.type), got.spacing, steps[0], first.volume.path,
                    want.dims[0], want.dims[1], want.dims[2], render::to_string(want.type),
                    want.spacing));
            }
        } catch (const InputError& e) {
            throw InputError(fmt::format("{}: {}", where, e.what()));
        }
    }
}

// The config of the run: the file with its --set overrides, --orbit applied (for a time series:
// its first step, every step checked), and on rank 0 (the only rank that writes them) the output
// paths checked.
Config load_run_config(const RenderOptions& options, const std::vector<int>& steps, int rank) {
    Config config = steps.empty() ? load_config(options.config, options.sets)
                                  : load_config(options.config, options.sets,
                                                std::optional<std::int64_t>(steps[0]));
    if (!steps.empty()) check_steps(options, config, steps);
    if (options.orbit_frames > 0) {
        if (!config.orbit) config.orbit = render::Orbit{1, std::nullopt, config.camera.up};
        config.orbit->frames = options.orbit_frames;
        render::validate_orbit_cameras(
            config.camera, *config.orbit,
            fmt::format("--orbit {}: camera.orbit", options.orbit_frames));
    }
    if (rank != 0) return config;
    if (!options.output.empty()) check_output_path(options.output, "-o");
    if (!options.stats.empty()) check_output_path_json(options.stats, "--stats");
    if (!options.trace.empty()) check_output_path_json(options.trace, "--trace");
    return config;
}

// Refuses up front what no run on this machine can do, and warns about what will take very long:
// rank 0's frame buffers (the frame and its copy handed to the caller, 16 bytes a pixel each)
// must fit the machine's memory; a frame of more than 1e11 samples (pixels times the volume's
// diagonal over the step: an upper bound) gets a warning. Throws InputError naming the keys.
void check_resources(const Config& config) {
    const double pixels = double(config.width) * double(config.height);
    const double diagonal = render::length(config.volume.desc.world_extent());
    const double samples = pixels * diagonal / config.step_world();
    if (samples > 1e11) {
        logger("cli")->warn(
            "render.step = {} gives up to {:.2g} samples a frame ({} x {} pixels, a diagonal of {} "
            "world units over a step of {}), far beyond the usual 1e7-1e9: frames will take very "
            "long",
            config.step_voxels, samples, config.width, config.height, diagonal,
            config.step_world());
        const double frame_bytes = 2 * pixels * 16;
        const double memory = double(::sysconf(_SC_PHYS_PAGES)) * double(::sysconf(_SC_PAGE_SIZE));
        if (memory > 0 && frame_bytes > memory) {
            throw InputError(fmt::format(
                "image.width x image.height = {} x {}: rank 0's frame buffers take {:.1f} GiB (the "
                "frame and its copy, 16 bytes a pixel each), more than this machine's {:.1f} GiB "
                "of "
                "memory; lower image.width or image.height",
                config.width, config.height, frame_bytes / double(1 << 30),
                memory / double(1 << 30)));
        }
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

// "\r[#########.........] 12/36 frames, 4.1 s, ETA 8.2 s", redrawn in place; a newline after
// the last.
void draw_progress(int done, int total, double elapsed) {
    constexpr int kWidth = 30;
    const int filled = done * kWidth / total;
    const double eta = done > 0 ? elapsed / done * (total - done) : 0;
    std::fprintf(stderr, "\r[%s%s] %d/%d frames, %.1f s, ETA %.1f s%s",
                 std::string(filled, '#').c_str(), std::string(kWidth - filled, '.').c_str(), done,
                 total, elapsed, eta, done == total ? "\n" : "");
    std::fflush(stderr);
}

// One rank's run of `tessera render`: set-up (scheduler, transport, blocks, compositor), the
// frames, then statistics and trace gathered to rank 0. Members are declared in the order they
// are built; the transport is collective, so every rank builds them in the same order.
class RenderRun {
  public:
    // `steps`: a time series' steps (config: its first step's), or empty.
    RenderRun(Config config, const RenderOptions& options, std::vector<int> steps, int rank,
              int num_ranks);
    ~RenderRun();
    void render_frames();
    // Collective: drains the transport, gathers statistics and trace, writes them on rank 0.
    void finish();

  private:
    // Builds the compositor over source_ (collective); its first frame is `first_frame`.
    void open_compositor(int first_frame);
    // A time series: the compositor of frame f's step (collective), over the source read ahead
    // for it if there is one.
    void open_step(int f);
    // A time series, offline: opens frame f + 1's step and reads its blocks ahead on the I/O
    // workers while frame f renders.
    void read_ahead(int f, const composite::FrameSettings& next);
    // The config of step steps_[f].
    Config step_config(int f) const;
    // Blocks the current step's source has handed out from its read-ahead (0 unless a time
    // series offline).
    std::int64_t taken_ahead() const;
    void render_frame(int f, const composite::FrameSettings& settings,
                      const composite::FrameSettings* next);
    void log_frame(int f, const composite::FrameStats& stats);
    // Moves the scheduler's and the transport's trace events into trace_ (if tracing) and adds
    // the compute workers' busy time in frame tasks.
    void take_traces();

    const Config config_;
    const RenderOptions& options_;
    const std::vector<int> steps_;  // a time series' steps, or empty
    const int rank_, num_ranks_;
    const int threads_;
    const int frames_;
    // The volume of the frame being rendered (a time series: of its step); offline series read
    // the next step's blocks ahead into next_source_.
    std::shared_ptr<render::VolumeSource> source_;
    std::shared_ptr<PrefetchingSource> next_source_;
    // source_ as the time series' read-ahead wrapper (offline series: run_source), else null.
    PrefetchingSource* prefetching() const {
        return dynamic_cast<PrefetchingSource*>(source_.get());
    }
    std::set<std::int32_t> last_step_blocks_;  // blocks the previous step's frame read here
    const render::BlockLayout layout_;
    runtime::Scheduler scheduler_;
    composite::MpiTransport transport_;
    render::EmbreeDevice device_;
    // The node's shared copy of replicated blocks (composite/node_blocks.h): the compositor's
    // blocks view it, so it goes after the compositor (collectively, as the ranks build them).
    std::unique_ptr<composite::NodeMemory> node_memory_;
    std::unique_ptr<composite::Compositor> compositor_;

    RankStats totals_;
    std::vector<composite::FrameStats> stats_;
    std::vector<runtime::TraceEvent> trace_;
    double busy_seconds_ = 0, busy_cpu_seconds_ = 0;
    double run_seconds_ = 0;
    // Rank 0 with -o: writes the frames while the next ones render.
    std::unique_ptr<FrameWriter> writer_;
    // Rank 0: frame buffers for the compositor (back from writer_, frames not written, the
    // first one); kept here, so that a time series' next compositor gets them too.
    std::vector<std::vector<float>> spare_;
};

// A time series offline: the source wrapped so that the next step's blocks can be read ahead.
std::shared_ptr<render::VolumeSource> run_source(const Config& config, bool series) {
    std::shared_ptr<render::VolumeSource> source = open_volume(config);
    if (series && config.volume.offline) return std::make_shared<PrefetchingSource>(source);
    return source;
}

RenderRun::RenderRun(Config config, const RenderOptions& options, std::vector<int> steps, int rank,
                     int num_ranks)
    : config_(std::move(config)),
      options_(options),
      steps_(std::move(steps)),
      rank_(rank),
      num_ranks_(num_ranks),
      threads_(config_.threads > 0 ? config_.threads : runtime::available_cores()),
      frames_(!steps_.empty() ? static_cast<int>(steps_.size())
                              : (config_.orbit ? config_.orbit->frames : 1)),
      source_(run_source(config_, !steps_.empty())),
      layout_(config_.volume.desc, config_.block_size, "decomposition.block_size"),
      scheduler_({threads_, true, config_.volume.offline ? config_.io_threads : 0}),
      // Collective set-up before the loads, so that ranks that finish loading early wait in the
      // (non-spinning) exchange of block ranges rather than in a busy-polling MPI_Comm_dup.
      transport_(0,
                 config_.one_sided_tiles
                     ? static_cast<std::size_t>(config_.width) * config_.height * 4
                     : 0,
                 0) {
    if (!options_.trace.empty()) transport_.enable_trace();
    // First, so that OpenImageIO loads while the blocks do; after device_, whose first scene
    // commit (in its constructor) must not wait behind this thread's dlopen for the loader's lock.
    const std::size_t frame_floats = static_cast<std::size_t>(config_.width) * config_.height * 4;
    if (rank_ == 0 && !options_.output.empty())
        writer_ = std::make_unique<FrameWriter>(options_.output, frame_floats);
    // Without an image writer, whose thread makes the output rank's first frame buffers while
    // the blocks load, the first one is made here on a thread, while they load, and handed to
    // the compositor with frame 0. Made in frame 0 it took the output rank's frame thread
    // 90-100 ms at 1920x1080 on this VM (first touch of 33 MB), in which the other ranks began
    // without it and then ran up to 120 ms ahead into frame 1 (its busy times 1.25-1.95x apart).
    std::future<std::vector<float>> first_buffer;
    if (rank_ == 0 && !writer_) {
        first_buffer = std::async(std::launch::async,
                                  [frame_floats] { return composite::frame_buffer(frame_floats); });
    }
    open_compositor(0);
    if (first_buffer.valid()) spare_.push_back(first_buffer.get());
}

RenderRun::~RenderRun() {
    // Reads ahead hold the sources and run on the scheduler: done before either goes.
    if (next_source_) next_source_->wait();
    if (PrefetchingSource* p = prefetching()) p->wait();
}

std::int64_t RenderRun::taken_ahead() const {
    const PrefetchingSource* p = prefetching();
    return p ? p->blocks_taken() : 0;
}

Config RenderRun::step_config(int f) const {
    return load_config(options_.config, options_.sets, std::optional<std::int64_t>(steps_[f]));
}

void RenderRun::open_step(int f) {
    PrefetchingSource* previous = prefetching();
    if (previous) last_step_blocks_ = previous->loaded_ids();
    compositor_.reset();  // the previous step's blocks go before the next step's come
    node_memory_.reset();
    if (previous) previous->wait();
    if (next_source_) {
        source_ = std::move(next_source_);
    } else {
        source_ = run_source(step_config(f), true);
    }
    const auto start = Clock::now();
    open_compositor(f);
    totals_.load_seconds += seconds_since(start);
}

void RenderRun::read_ahead(int f, const composite::FrameSettings& next) {
    next_source_ = std::make_shared<PrefetchingSource>(open_volume(step_config(f + 1)));
    // What the next step's frame will read here: what the last step's frame read (the
    // assignment moves little from step to step); for the second step, this rank's own blocks
    // that the next camera sees and the transfer function does not make empty.
    std::vector<std::int32_t> ids(last_step_blocks_.begin(), last_step_blocks_.end());
    if (f == 0) {
        const std::vector<std::int32_t> owners =
            composite::assign_blocks(layout_, num_ranks_, config_.distribution);
        const render::CameraView view(next.camera, next.width, next.height);
        const render::TransferLut lut(next.transfer_function, next.step_world);
        for (std::int32_t id = 0; id < layout_.num_blocks(); ++id) {
            const render::BlockExtent& e = layout_.extent(id);
            if (owners[size_t(id)] != rank_ || view.footprint(e.world).empty()) continue;
            const auto range = next_source_->stored_range(e);
            if (range && lut.is_transparent(range->min, range->max)) continue;
            ids.push_back(id);
        }
    }
    const render::Index3 camera = composite::camera_block(layout_, next.camera.position);
    std::stable_sort(ids.begin(), ids.end(), [&](std::int32_t a, std::int32_t b) {
        return composite::manhattan_distance(layout_, camera, a) <
               composite::manhattan_distance(layout_, camera, b);
    });
    next_source_->read_ahead(ids, layout_, config_.max_block_memory, scheduler_);
}

// The ranks that hold each block in-situ: decomposition.replication (every rank when it is
// more than the ranks), or "auto": the largest R whose windows of R owner runs
// (composite::Holdings::replicated) take at most replication_memory on every rank.
int resolve_replication(const Config& config, const render::BlockLayout& layout, int num_ranks) {
    if (config.distribution != composite::Distribution::Contiguous) return 1;
    if (config.replication > 0) return std::min(config.replication, num_ranks);
    const std::vector<std::int32_t> curve = composite::morton_curve(layout);
    std::vector<double> prefix(curve.size() + 1, 0.0);  // bytes of curve positions [0, i)
    for (size_t i = 0; i < curve.size(); ++i) {
        prefix[i + 1] = prefix[i] + double(render::block_memory_bytes(layout.extent(curve[i]),
                                                                      layout.volume().type));
    }
    const auto n = static_cast<std::int32_t>(curve.size());
    for (int r = num_ranks; r > 1; --r) {
        double most = 0;
        for (int w = 0; w + r <= num_ranks; ++w) {
            most = std::max(most, prefix[size_t(composite::run_begin(n, num_ranks, w + r))] -
                                      prefix[size_t(composite::run_begin(n, num_ranks, w))]);
        }
        if (most <= double(config.replication_memory)) return r;
    }
    return 1;
}

void RenderRun::open_compositor(int first_frame) {
    auto log = logger("cli");
    const bool offline = config_.volume.offline;
    // Offline, any rank may read any block (contiguous distribution: the balancing's curve).
    const int replication =
        offline ? (config_.distribution == composite::Distribution::Contiguous ? num_ranks_ : 1)
                : resolve_replication(config_, layout_, num_ranks_);
    const composite::Holdings holdings =
        replication > 1 ? composite::Holdings::replicated(layout_, num_ranks_, replication)
                        : composite::Holdings(
                              composite::assign_blocks(layout_, num_ranks_, config_.distribution));
    const std::vector<std::int32_t>& owners = holdings.owners();
    // A time series' later steps log their volume at debug level only: the set-up is the same.
    if (first_frame > 0) {
        log->debug("step {}: {}", steps_[size_t(first_frame)], source_->name());
    } else {
        log->info("{}: {} blocks of {}x{}x{} over {} rank(s) ({}), {} thread(s) per rank{}",
                  source_->name(), layout_.num_blocks(), config_.block_size[0],
                  config_.block_size[1], config_.block_size[2], num_ranks_,
                  composite::to_string(config_.distribution), threads_,
                  offline ? fmt::format(", offline ({} I/O threads, {})", config_.io_threads,
                                        config_.max_block_memory > 0
                                            ? fmt::format("at most {} MiB of blocks",
                                                          config_.max_block_memory >> 20)
                                            : std::string("no memory bound"))
                          : std::string());
        if (num_ranks_ > 1) {
            log->info("each block on {} of {} rank(s){}{}",
                      holdings.can_balance() ? replication : 1, num_ranks_,
                      offline ? " (offline: any rank may read any block)" : "",
                      !config_.balance         ? "; balancing off"
                      : holdings.can_balance() ? "; render work balanced over the holders per frame"
                                               : "; every block rendered by its owner");
        }
        if (offline && !source_->stored_range(layout_.extent(0))) {
            log->info(
                "{} stores no per-block value ranges for this block size: every block is read once "
                "before the first frame (`tessera convert` writes a file that avoids this)",
                source_->name());
        }
        log->debug("effective config: {}", to_json(config_));
    }
    const auto start = Clock::now();
    if (first_frame == 0) {
        for (std::int32_t owner : owners) totals_.blocks += owner == rank_;
    }
    composite::CompositorParts parts{layout_, holdings, transport_, scheduler_,
                                     device_, 0,        first_frame};
    if (offline) {
        // Blocks are read by the frames' load tasks; only the ranges may need a first pass.
        compositor_ = composite::make_offline_compositor(
            std::move(parts), *source_, config_.max_block_memory, config_.node_shared_blocks);
    } else {
        // Each block read once per node, whatever the replication.
        composite::NodeBlocks loaded = composite::load_node_blocks(
            transport_, *source_, layout_, holdings, scheduler_, config_.node_shared_blocks);
        if (first_frame == 0 && loaded.shared_blocks > 0) {
            log->debug(
                "rank {}: {} of its {} blocks in memory shared by {} ranks of its node; {} "
                "read here ({} MiB of the node's copy)",
                rank_, loaded.shared_blocks, loaded.blocks.size(), transport_.node_ranks().size(),
                loaded.blocks_read, loaded.shared_bytes >> 20);
        }
        node_memory_ = std::move(loaded.memory);
        compositor_ =
            composite::make_compositor(config_.scheme, std::move(parts), std::move(loaded.blocks));
    }
    if (first_frame == 0) totals_.load_seconds = seconds_since(start);
}

void RenderRun::render_frames() {
    composite::FrameSettings settings = frame_settings(config_);
    const int fault_frame = fault_frame_for(rank_);
    const auto start = Clock::now();
    // With --orbit, a time series' steps take the orbit's cameras in turn.
    auto camera = [&](int f) {
        return config_.orbit
                   ? render::orbit_camera(config_.camera, *config_.orbit, f % config_.orbit->frames)
                   : config_.camera;
    };
    const bool series = !steps_.empty();
    for (int f = 0; f < frames_; ++f) {
        if (f == fault_frame) {
            throw std::runtime_error(
                fmt::format("injected fault before frame {} (TESSERA_FAULT_RANK)", f));
        }
        if (series && f > 0) open_step(f);
        settings.camera = camera(f);
        composite::FrameSettings next = settings;
        if (f + 1 < frames_) next.camera = camera(f + 1);
        if (series && config_.volume.offline && f + 1 < frames_) read_ahead(f, next);
        // A series' next frame is another step's (its blocks are read ahead above), so the
        // compositor prefetches none for it.
        render_frame(f, settings, f + 1 < frames_ && !series ? &next : nullptr);
        // What was read ahead for this step and not asked for goes now: while the next step
        // is read ahead, the blocks a rank holds stay within twice runtime.max_block_memory.
        if (PrefetchingSource* p = prefetching()) p->release_unused();
        // The step's source is new with the step: what it handed out from memory, set-up
        // reads (a source without stored ranges) included.
        stats_.back().blocks_read_ahead = taken_ahead();
        // On a terminal, an orbit shows a progress bar instead of a line per frame.
        if (rank_ == 0 && frames_ > 1 && ::isatty(STDERR_FILENO) == 1) {
            draw_progress(f + 1, frames_, seconds_since(start));
        }
    }
    if (writer_) writer_->finish();  // the run ends with its last frame on disk
    run_seconds_ = seconds_since(start);
}

void RenderRun::render_frame(int f, const composite::FrameSettings& settings,
                             const composite::FrameSettings* next) {
    // Frames written meanwhile give their buffers back: the next frame is then written into
    // pages already faulted in (composite/output_frame.h). The compositor keeps one; the others
    // wait in spare_ (at most the writer's two ready-made buffers and its two frames).
    if (writer_) {
        for (std::vector<float>& rgba : writer_->take_written()) spare_.push_back(std::move(rgba));
    }
    if (!spare_.empty()) {
        compositor_->recycle(std::move(spare_.back()));
        if (spare_.back().empty()) spare_.pop_back();  // taken (else the compositor has one)
    }
    const double cpu_start = scheduler_.compute_cpu_seconds();
    composite::FrameResult result = compositor_->render_frame(f, settings, next);
    // The workers run this frame's tasks during the call (a frame's tasks start once the call
    // plans it, and its group drains before it returns), and the scheduler's own work between
    // them; with runtime.io_threads = 0, also the reads ahead that run on them.
    result.stats.busy_cpu_seconds = scheduler_.compute_cpu_seconds() - cpu_start;
    busy_cpu_seconds_ += result.stats.busy_cpu_seconds;
    const double busy_before = busy_seconds_;
    take_traces();  // every frame: without --trace a long orbit then holds none of it
    result.stats.busy_seconds = busy_seconds_ - busy_before;
    stats_.push_back(result.stats);
    if (rank_ != 0) return;
    log_frame(f, result.stats);
    // Frame f's output path: the first printf integer field in the name is replaced by the frame
    // number (a time series: the step number), as printf would write it (cli/time_series.h);
    // names without one are used as they are, for frame 0 only.
    if (!options_.output.empty() && (f == 0 || with_step(options_.output, 1) != options_.output)) {
        // A time series' frames take their step number.
        const std::int64_t number = steps_.empty() ? f : steps_[size_t(f)];
        writer_->write({with_step(options_.output, number), std::move(result.rgba), config_.width,
                        config_.height, config_.background});
        return;
    }
    if (!result.rgba.empty()) spare_.push_back(std::move(result.rgba));
}

void RenderRun::log_frame(int f, const composite::FrameStats& s) {
    // The lines are there at --log-level debug when a progress bar replaces them; logs to a
    // file or pipe keep every line.
    const bool bar = frames_ > 1 && ::isatty(STDERR_FILENO) == 1;
    logger("cli")->log(
        bar ? spdlog::level::debug : spdlog::level::info,
        "frame {}/{}{}: {:.3f} s; rank 0: {} samples, {} render tasks ({} cancelled){}", f + 1,
        frames_, steps_.empty() ? std::string() : fmt::format(" (step {})", steps_[size_t(f)]),
        s.seconds, s.samples, s.render_tasks, s.render_tasks_cancelled,
        config_.volume.offline
            ? fmt::format(
                  "; blocks: {} hits, {} misses, {} prefetched, {} evicted, {} MiB resident",
                  s.cache.hits, s.cache.misses, s.cache.prefetches, s.cache.evictions,
                  s.cache.resident_bytes >> 20)
            : std::string());
}

void RenderRun::take_traces() {
    const bool tracing = !options_.trace.empty();
    for (runtime::TraceEvent& e : scheduler_.take_trace()) {
        // Compute workers' time in frame tasks (I/O workers' reads are not compute).
        if (e.info.frame >= 0 && e.worker < threads_) {
            busy_seconds_ += double(e.end_ns - e.start_ns) * 1e-9;
        }
        if (tracing) trace_.push_back(e);
    }
    // The progress agent's sends and receives get the lane after the workers and I/O threads.
    const int progress_lane = threads_ + scheduler_.num_io_workers();
    for (runtime::TraceEvent& e : transport_.take_trace()) {
        e.worker = progress_lane;
        trace_.push_back(e);
    }
}

void RenderRun::finish() {
    transport_.drain();  // every message of the frames counted on both sides
    const composite::TransportStats ts = transport_.stats();
    totals_.bytes_sent = ts.bytes_sent;
    totals_.bytes_received = ts.bytes_received;
    totals_.packets_sent = ts.messages_sent;
    totals_.packets_received = ts.messages_received;
    totals_.progress_wakeups = ts.progress_wakeups;
    // Worker time not spent in tasks during the frames: waiting for packets or for work.
    double frame_seconds = 0;
    for (const composite::FrameStats& s : stats_) frame_seconds += s.seconds;
    totals_.wait_seconds = std::max(0.0, threads_ * frame_seconds - busy_seconds_);
    totals_.busy_seconds = busy_seconds_;
    totals_.busy_cpu_seconds = busy_cpu_seconds_;
    totals_.peak_rss_bytes = peak_rss_bytes();
    // A time series has a cache per step: its peak is the largest step's.
    for (const composite::FrameStats& s : stats_) {
        totals_.peak_block_bytes = std::max(totals_.peak_block_bytes, s.cache.peak_resident_bytes);
    }
    const auto gathered = transport_.all_gather(pack_stats(totals_, stats_));
    if (!options_.trace.empty()) {
        take_traces();  // what the agent posted after the last frame ended here
        const auto traces = transport_.all_gather(pack_trace(trace_));
        if (rank_ == 0) {
            std::vector<std::vector<runtime::TraceEvent>> per_rank;
            for (const auto& bytes : traces) per_rank.push_back(unpack_trace(bytes));
            write_chrome_trace(options_.trace, per_rank, threads_, scheduler_.num_io_workers());
        }
    }
    if (rank_ != 0 || options_.stats.empty()) return;
    composite::FrameSettings settings = frame_settings(config_);
    RunSummary run{num_ranks_,
                   threads_,
                   run_seconds_,
                   layout_.num_blocks(),
                   compositor_->num_empty_blocks(settings),
                   to_json(config_),
                   steps_};
    write_stats(options_.stats, gathered, frames_, run);
}

}  // namespace

void run_render(const RenderOptions& options, composite::MpiSession& session) {
    const std::vector<int> steps = options.timesteps.empty()
                                       ? std::vector<int>{}
                                       : parse_timesteps(options.timesteps, "--timesteps");
    Config config = load_run_config(options, steps, session.world_rank());
    check_resources(config);
    RenderRun run(std::move(config), options, steps, session.world_rank(), session.world_size());
    run.render_frames();
    run.finish();
}

}  // namespace tessera::cli
