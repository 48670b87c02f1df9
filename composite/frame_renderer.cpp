#include "composite/frame_renderer.h"

#include "composite/blend.h"
#include "composite/opacity_culling.h"
#include "composite/plan.h"
#include "composite/visibility.h"
#include "render/block_renderer.h"
#include "runtime/check.h"
#include "runtime/input_error.h"
#include "runtime/log.h"

#include <algorithm>
#include <array>
#include <chrono>
#include <condition_variable>
#include <cstring>
#include <stdexcept>
#include <unordered_map>

namespace tessera::composite {

using render::PartialImage;
using render::Rect;
using runtime::TaskInfo;
using runtime::TaskKind;

namespace {
std::int64_t node_key(int tile, int position) {
    return (static_cast<std::int64_t>(tile) << 32) | static_cast<std::uint32_t>(position);
}
}  // namespace

struct FrameRenderer::Node {
    bool planned = false;
    bool have_own = false;
    bool busy = false;  // a composite task owns `acc`
    bool done = false;
    bool cancelled = false;  // culled by a node in front: never sends, drops what arrives
    bool culled = false;  // this node skipped its remaining steps (opacity culling)
    int cull_checked_step = 0;
    runtime::TaskRef render;
    int num_receives = 0;
    int next_step = 1;
    int parent = -1;
    int parent_step = 0;
    PartialImage acc;
    std::map<int, PartialImage> held;  // steps that arrived before they could be applied
};

struct FrameRenderer::FrameState {
    int frame = 0;
    std::mutex mutex;
    std::condition_variable cv;
    runtime::TaskGroup group;
    // Everything below is guarded by `mutex`, except the read-only plan after `planned` is set
    // and the frame buffer's pixels, which assemble tasks write in disjoint tiles.
    bool planned = false;
    bool closed = false;  // render_frame is draining the group: handlers add no more tasks
    FrameSettings settings;
    std::unique_ptr<render::CameraView> view;
    std::vector<Rect> tiles;
    std::vector<std::vector<std::int32_t>> orders;
    std::vector<Rect> footprints;
    std::unordered_map<std::int64_t, Node> nodes;
    std::vector<Message> early_tiles;
    std::vector<std::array<int, 3>> early_cancels;  // (tile, first, last) before planning
    std::int64_t nodes_left = 0;
    std::int64_t tiles_left = 0;
    float* pixels = nullptr;  // the frame buffer: frame_pixels_ or the transport's window
    bool window = false;  // pixels is the transport's one-sided window
    std::atomic<std::int64_t> samples{0}, render_tasks{0}, composite_steps{0};
    std::atomic<std::int64_t> render_cancelled{0}, steps_culled{0};
    std::atomic<std::int64_t> loads_left{0};  // this frame's load tasks not yet finished
};

std::shared_ptr<FrameRenderer::FrameState> FrameRenderer::frame_state(int frame) {
    std::lock_guard lock(frames_mutex_);
    if (frame < finished_below_) return nullptr;
    auto& slot = frames_[frame];
    if (!slot) {
        slot = std::make_shared<FrameState>();
        slot->frame = frame;
    }
    return slot;
}

void FrameRenderer::plan_frame(FrameState& s) {
    const FrameSettings& fs = s.settings;
    s.view = std::make_unique<render::CameraView>(fs.camera, fs.width, fs.height);
    s.tiles = make_tiles(fs.width, fs.height, fs.tile_width, fs.tile_height);
    std::vector<std::int32_t> candidates;
    s.footprints.assign(static_cast<size_t>(layout_.num_blocks()), Rect{});
    for (std::int32_t id = 0; id < layout_.num_blocks(); ++id) {
        const render::ValueRange& r = ranges_[static_cast<size_t>(id)];
        if (fs.skip_empty_blocks && lut_.is_transparent(r.min, r.max)) continue;
        s.footprints[static_cast<size_t>(id)] = s.view->footprint(layout_.extent(id).world);
        candidates.push_back(id);
    }
    s.orders = visibility_orders(layout_, s.footprints, candidates, s.tiles, fs.tile_width,
                                 fs.tile_height, fs.camera.position);
    const int rank = transport_.rank();
    for (size_t t = 0; t < s.tiles.size(); ++t) {
        const auto& order = s.orders[t];
        const int n = static_cast<int>(order.size());
        if (n == 0) continue;
        if (rank == output_rank_) ++s.tiles_left;
        for (int p = 0; p < n; ++p) {
            if (owners_[static_cast<size_t>(order[static_cast<size_t>(p)])] != rank) continue;
            const PlanNode plan = plan_node(n, p);
            Node& node = s.nodes[node_key(static_cast<int>(t), p)];
            node.planned = true;
            node.num_receives = plan.num_receives;
            for (const auto& [step, image] : node.held) {
                TESSERA_CHECK(step >= 1 && step <= node.num_receives,
                              "frame {} tile {} position {}: early step {} outside [1, {}]",
                              s.frame, t, p, step, node.num_receives);
            }
            node.parent = plan.parent;
            node.parent_step = plan.parent_step;
            ++s.nodes_left;
        }
    }
    std::vector<std::array<int, 3>> cancels;
    cancels.swap(s.early_cancels);
    s.planned = true;  // cancel_local needs the plan
    for (const auto& c : cancels) cancel_local(s, c[0], c[1], c[2]);
    s.planned = false;
    if (rank == output_rank_) {
        const size_t floats = static_cast<size_t>(fs.width) * static_cast<size_t>(fs.height) * 4;
        s.pixels = transport_.open_frame_buffer(s.frame, fs.width, fs.height);
        s.window = s.pixels != nullptr;
        if (!s.window) {
            frame_pixels_.assign(floats, 0.0f);  // keeps its capacity: no new pages per frame
            s.pixels = frame_pixels_.data();
        }
    }
    s.planned = true;
}

FrameResult FrameRenderer::render_frame(int frame, const FrameSettings& settings,
                                        const FrameSettings* next) {
    const auto start = std::chrono::steady_clock::now();
    stop_prefetch();  // the previous frame's prefetch: no load may run beside begin_use()
    if (next) {
        next_settings_ = *next;
    } else {
        next_settings_.reset();
    }
    prepare_blocks(settings);
    std::shared_ptr<FrameState> state = frame_state(frame);
    TESSERA_CHECK(state != nullptr, "frame {} rendered twice", frame);
    std::vector<std::pair<std::int64_t, std::int32_t>> renders;  // (node key, block)
    std::vector<Message> early_tiles;
    {
        std::lock_guard lock(state->mutex);
        state->settings = settings;
        plan_frame(*state);
        for (size_t t = 0; t < state->tiles.size(); ++t) {
            const auto& order = state->orders[t];
            for (size_t p = 0; p < order.size(); ++p) {
                if (owners_[static_cast<size_t>(order[p])] == transport_.rank() &&
                    !state->nodes.at(node_key(static_cast<int>(t), static_cast<int>(p)))
                         .cancelled) {
                    renders.emplace_back(node_key(static_cast<int>(t), static_cast<int>(p)),
                                         order[p]);
                }
            }
        }
        early_tiles.swap(state->early_tiles);
    }
    // Submit nearest-first too, so that workers that start while the rest are still being
    // submitted already take the most useful work.
    if (settings.priority) {
        const render::Index3 camera = camera_block(layout_, settings.camera.position);
        std::stable_sort(renders.begin(), renders.end(), [&](const auto& a, const auto& b) {
            return manhattan_distance(layout_, camera, a.second) <
                   manhattan_distance(layout_, camera, b.second);
        });
    }
    auto erase = [&] {
        std::lock_guard lock(frames_mutex_);
        frames_.erase(frame);
        finished_below_ = frame + 1;
    };
    // From here on tasks hold raw pointers to `state` and `this`: whatever happens, close the
    // frame (so message handlers add no more tasks) and drain its group before leaving.
    auto close = [&] {
        std::lock_guard lock(state->mutex);
        state->closed = true;
    };
    try {
        // Block uses: resident blocks are pinned for the frame; the others get a load task that
        // precedes their render tasks, submitted nearest-first like the renders.
        std::map<std::int32_t, int> uses;
        std::vector<std::int32_t> use_order;
        for (const auto& [key, block] : renders) {
            if (uses[block]++ == 0) use_order.push_back(block);
        }
        std::map<std::int32_t, runtime::TaskRef> loads;
        const render::Index3 camera = camera_block(layout_, settings.camera.position);
        std::vector<std::int32_t> misses;
        for (std::int32_t block : use_order) {
            if (!cache_->begin_use(block, uses[block])) misses.push_back(block);
        }
        state->loads_left = static_cast<std::int64_t>(misses.size());
        FrameState* sp = state.get();
        for (std::int32_t block : misses) {
            TaskInfo info{
                TaskKind::Load,   frame, -1, block, manhattan_distance(layout_, camera, block),
                settings.priority};
            loads[block] = scheduler_.spawn(state->group, info, [this, sp, block] {
                cache_->load(block, [this, sp] {
                    return sp->group.has_failed() || transport_.job_failed();
                });
                if (--sp->loads_left == 0) start_prefetch();
            });
        }
        if (misses.empty()) start_prefetch();
        for (const auto& [key, block] : renders) {
            auto it = loads.find(block);
            spawn_render(*state, static_cast<int>(key >> 32), static_cast<int>(key & 0xffffffff),
                         block, it == loads.end() ? nullptr : &it->second);
        }
        for (Message& m : early_tiles) add_tile(*state, std::move(m));
        std::unique_lock lock(state->mutex);
        while (!(state->nodes_left == 0 && state->tiles_left == 0)) {
            if (state->group.has_failed()) break;
            if (transport_.job_failed()) {
                state->group.fail(
                    std::make_exception_ptr(std::runtime_error("the job failed on another rank")));
                break;
            }
            state->cv.wait_for(lock, std::chrono::milliseconds(50));
        }
    } catch (...) {
        state->group.fail(std::current_exception());
    }
    close();
    try {
        state->group.wait();
    } catch (...) {
        cache_->end_frame();
        erase();
        throw;
    }
    cache_->end_frame();
    erase();

    FrameResult result;
    if (state->window) {
        transport_.close_frame_buffer(frame);
        const size_t floats =
            static_cast<size_t>(settings.width) * static_cast<size_t>(settings.height) * 4;
        result.rgba.assign(state->pixels, state->pixels + floats);
    } else if (state->pixels) {
        result.rgba = frame_pixels_;
    }
    FrameStats& st = result.stats;
    st.samples = state->samples.load();
    st.render_tasks = state->render_tasks.load();
    st.composite_steps = state->composite_steps.load();
    st.render_cancelled = state->render_cancelled.load();
    st.steps_culled = state->steps_culled.load();
    const CacheStats cs = cache_->take_stats();
    st.cache_hits = cs.hits;
    st.cache_misses = cs.misses;
    st.blocks_loaded = cs.loads;
    st.blocks_prefetched = cs.prefetches;
    st.evictions = cs.evictions;
    st.bytes_read = cs.bytes_read;
    st.resident_bytes = cs.resident_bytes;
    st.peak_resident_bytes = cs.peak_resident_bytes;
    for (const auto& order : state->orders) {
        st.tiles += !order.empty();
        st.visible_pairs += static_cast<std::int64_t>(order.size());
    }
    st.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    return result;
}

void FrameRenderer::spawn_render(FrameState& state, int tile, int position, std::int32_t block,
                                 const runtime::TaskRef* load) {
    FrameState* s = &state;
    const render::Index3 camera = camera_block(layout_, s->settings.camera.position);
    TaskInfo info{
        TaskKind::Render,    s->frame, tile, block, manhattan_distance(layout_, camera, block),
        s->settings.priority};
    runtime::TaskRef task = scheduler_.create(s->group, info, [this, s, block, tile, position] {
        // The block stays resident until this use ends, whatever the march throws.
        struct UseGuard {
            BlockCache& cache;
            std::int32_t id;
            ~UseGuard() { cache.end_use(id); }
        } guard{*cache_, block};
        const FrameSettings& fs = s->settings;
        const render::BlockData& data = cache_->data(block);
        const render::BlockAccel* accel =
            fs.skip_empty_space ? cache_->accel(block, device_, lut_) : nullptr;
        const Rect rect = render::intersect(s->footprints[static_cast<size_t>(block)],
                                            s->tiles[static_cast<size_t>(tile)]);
        render::MarchStats stats;
        render::MarchParams params{fs.step_world, fs.termination_alpha, fs.simd};
        PartialImage image = render::march_block(data, accel, *s->view, rect, lut_, params, stats);
        s->samples += stats.samples;
        ++s->render_tasks;
        add_own_image(*s, tile, position, std::move(image));
    });
    if (load) scheduler_.precede(*load, task);
    bool cancelled = false;
    {
        std::lock_guard lock(s->mutex);
        Node& node = s->nodes.at(node_key(tile, position));
        node.render = task;
        cancelled = node.cancelled;  // culled between planning and now
    }
    if (cancelled && scheduler_.cancel(task)) {
        ++s->render_cancelled;
        cache_->end_use(block);  // the task will not run, so its guard will not
    }
    scheduler_.submit(task);  // a cancelled task is skipped, but must be submitted to finish
}

void FrameRenderer::add_own_image(FrameState& s, int tile, int position, PartialImage&& image) {
    std::lock_guard lock(s.mutex);
    const std::int64_t key = node_key(tile, position);
    Node& node = s.nodes.at(key);
    if (node.cancelled) return;  // culled while rendering: the image is not needed
    TESSERA_CHECK(!node.have_own, "tile {} position {} rendered twice", tile, position);
    node.acc = std::move(image);
    node.have_own = true;
    maybe_schedule(s, key, node);
}

void FrameRenderer::add_step(FrameState& s, Message&& m) {
    std::lock_guard lock(s.mutex);
    const std::int64_t key = node_key(m.tile, m.position);
    if (s.closed) return;
    Node& node = s.nodes[key];  // may precede planning: then only `held` is filled
    // Late packets of culled work are dropped (freed, never blended).
    if (node.cancelled || node.done || (node.culled && m.step > node.num_receives)) return;
    if (node.planned) {
        TESSERA_CHECK(m.step >= node.next_step && m.step <= node.num_receives,
                      "frame {} tile {} position {}: step {} from rank {} outside [{}, {}]",
                      m.frame, m.tile, m.position, m.step, m.source_rank, node.next_step,
                      node.num_receives);
    }
    TESSERA_CHECK(node.held.count(m.step) == 0, "frame {} tile {} position {}: step {} twice",
                  m.frame, m.tile, m.position, m.step);
    node.held.emplace(m.step, std::move(m.image));
    maybe_schedule(s, key, node);
}

void FrameRenderer::maybe_schedule(FrameState& s, std::int64_t key, Node& node) {
    if (s.closed || !node.planned || !node.have_own || node.busy || node.done) return;
    if (node.next_step <= node.num_receives && node.held.count(node.next_step) == 0) return;
    node.busy = true;
    const int tile = static_cast<int>(key >> 32);
    TaskInfo info{TaskKind::Composite, s.frame, tile, -1, 0, false};
    scheduler_.spawn(s.group, info, [this, &s, key] { run_composite(s, key); });
}

void FrameRenderer::run_composite(FrameState& s, std::int64_t key) {
    const int tile = static_cast<int>(key >> 32);
    const int position = static_cast<int>(key & 0xffffffff);
    const auto& order = s.orders[static_cast<size_t>(tile)];
    const int n = static_cast<int>(order.size());
    std::unique_lock lock(s.mutex);
    Node& node = s.nodes.at(key);  // unordered_map references stay valid across inserts
    // Apply every step that is ready, in step order; `acc` is ours while `busy` is set.
    while (true) {
        if (node.cancelled) {
            node.busy = false;
            return;
        }
        if (node.next_step > node.num_receives) break;
        if (s.settings.opacity_culling && node.cull_checked_step != node.next_step) {
            // Saturated over everything still behind in this subtree? Then skip the rest.
            node.cull_checked_step = node.next_step;
            const PositionRange behind =
                remaining_positions(n, position, node.next_step, node.num_receives);
            lock.unlock();
            const Rect region = footprint_of_positions(
                order, s.footprints, behind.first, behind.last, s.tiles[static_cast<size_t>(tile)]);
            const bool saturated = is_saturated(node.acc, region, s.settings.opacity_threshold);
            lock.lock();
            if (saturated && !node.cancelled) {
                s.steps_culled += node.num_receives - node.next_step + 1;
                node.num_receives = node.next_step - 1;
                node.culled = true;
                node.held.clear();
                lock.unlock();
                cull_positions(s, tile, behind.first, behind.last);
                lock.lock();
                continue;
            }
        }
        auto it = node.held.find(node.next_step);
        if (it == node.held.end()) {
            node.busy = false;
            return;
        }
        PartialImage back = std::move(it->second);
        node.held.erase(it);
        lock.unlock();
        blend_under(node.acc, back);
        ++s.composite_steps;
        lock.lock();
        ++node.next_step;
    }
    node.done = true;
    node.busy = false;
    PartialImage result = std::move(node.acc);
    lock.unlock();
    finish_node(s, tile, position, std::move(result));
}

void FrameRenderer::cull_positions(FrameState& s, int tile, int first, int last) {
    const auto& order = s.orders[static_cast<size_t>(tile)];
    std::vector<int> ranks;
    for (int p = first; p < last; ++p) {
        const int r = owners_[static_cast<size_t>(order[static_cast<size_t>(p)])];
        if (std::find(ranks.begin(), ranks.end(), r) == ranks.end()) ranks.push_back(r);
    }
    for (int r : ranks) {
        if (r == transport_.rank()) {
            std::lock_guard lock(s.mutex);
            cancel_local(s, tile, first, last);
            continue;
        }
        Message m;
        m.kind = MessageKind::Cancel;
        m.frame = s.frame;
        m.tile = tile;
        m.position = first;
        m.step = last;
        transport_.send(r, std::move(m));
    }
}

void FrameRenderer::cancel_local(FrameState& s, int tile, int first, int last) {
    if (s.closed) return;
    if (!s.planned) {
        s.early_cancels.push_back({tile, first, last});
        return;
    }
    const auto& order = s.orders[static_cast<size_t>(tile)];
    TESSERA_CHECK(first >= 0 && last <= static_cast<int>(order.size()) && first <= last,
                  "frame {} tile {}: cancel range [{}, {}) outside {} positions", s.frame, tile,
                  first, last, order.size());
    for (int p = first; p < last; ++p) {
        if (owners_[static_cast<size_t>(order[static_cast<size_t>(p)])] != transport_.rank())
            continue;
        Node& node = s.nodes.at(node_key(tile, p));
        if (node.done || node.cancelled) continue;
        node.cancelled = true;
        node.held.clear();
        --s.nodes_left;
        if (!node.render.empty() && scheduler_.cancel(node.render)) {
            ++s.render_cancelled;
            cache_->end_use(order[static_cast<size_t>(p)]);  // its task will not run
        }
    }
    s.cv.notify_all();
}

void FrameRenderer::finish_node(FrameState& s, int tile, int position, PartialImage&& image) {
    int parent = -1, parent_step = 0;
    {
        std::lock_guard lock(s.mutex);
        const Node& node = s.nodes.at(node_key(tile, position));
        parent = node.parent;
        parent_step = node.parent_step;
    }
    Message m;
    m.frame = s.frame;
    m.tile = tile;
    m.source_rank = transport_.rank();
    m.image = std::move(image);
    int dest;
    if (parent < 0) {
        m.kind = MessageKind::Tile;
        dest = output_rank_;
    } else {
        m.kind = MessageKind::Composite;
        m.position = parent;
        m.step = parent_step;
        dest = owners_[static_cast<size_t>(
            s.orders[static_cast<size_t>(tile)][static_cast<size_t>(parent)])];
    }
    if (dest == transport_.rank()) {
        if (m.kind == MessageKind::Tile) {
            add_tile(s, std::move(m));
        } else {
            add_step(s, std::move(m));
        }
    } else {
        // Only the non-transparent part travels: bit-identical after blending, and the output
        // rank's frame buffer is zeroed every frame, so a tile may shrink as well.
        m.image = crop_to_content(std::move(m.image));
        transport_.send(dest, std::move(m));
    }
    std::lock_guard lock(s.mutex);
    --s.nodes_left;
    s.cv.notify_all();
}

void FrameRenderer::add_tile(FrameState& s, Message&& m) {
    std::lock_guard lock(s.mutex);
    TESSERA_CHECK(transport_.rank() == output_rank_, "tile {} sent to rank {}", m.tile,
                  transport_.rank());
    if (s.closed) return;
    if (!s.planned) {
        s.early_tiles.push_back(std::move(m));
        return;
    }
    if (m.kind == MessageKind::TilePlaced) {
        // The pixels are already in the window; only count the tile.
        TESSERA_CHECK(s.window, "frame {}: tile {} placed by rank {} without a window", s.frame,
                      m.tile, m.source_rank);
        --s.tiles_left;
        s.cv.notify_all();
        return;
    }
    // Spawned under the lock, so that it cannot race with render_frame closing the frame.
    TaskInfo info{TaskKind::Assemble, s.frame, m.tile, -1, 0, false};
    auto message = std::make_shared<Message>(std::move(m));
    scheduler_.spawn(s.group, info, [&s, message] {
        const Rect tile = s.tiles.at(static_cast<size_t>(message->tile));
        const PartialImage& image = message->image;
        TESSERA_CHECK(render::contains(tile, image.rect), "tile {} image {} outside {}",
                      message->tile, image.rect, tile);
        const int width = s.settings.width;
        for (int y = image.rect.y0; y < image.rect.y1; ++y) {
            std::memcpy(s.pixels + (static_cast<size_t>(y) * width + image.rect.x0) * 4,
                        image.row(y), static_cast<size_t>(image.rect.width()) * 4 * sizeof(float));
        }
        std::lock_guard lock(s.mutex);
        --s.tiles_left;
        s.cv.notify_all();
    });
}

void FrameRenderer::on_message(Message&& m) {
    std::shared_ptr<FrameState> state = frame_state(m.frame);
    if (!state) {
        // Late cancels and late packets of culled work are normal (culling raced with
        // completion); a late tile is not.
        if (m.kind == MessageKind::Tile || m.kind == MessageKind::TilePlaced) {
            logger("composite")
                ->warn("rank {}: dropped a message for finished frame {} from rank {}",
                       transport_.rank(), m.frame, m.source_rank);
        }
        return;
    }
    if (m.kind == MessageKind::Cancel) {
        std::lock_guard lock(state->mutex);
        cancel_local(*state, m.tile, m.position, m.step);
        return;
    }
    if (m.kind == MessageKind::Composite) {
        add_step(*state, std::move(m));
    } else {
        add_tile(*state, std::move(m));
    }
}

}  // namespace tessera::composite
