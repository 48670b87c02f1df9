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
    // and the output frame's pixels, which assemble tasks write in disjoint tiles.
    bool planned = false;
    bool closed = false;  // render_frame is draining the group: handlers add no more tasks
    FrameSettings settings;
    std::optional<FramePlan> plan;
    std::unordered_map<NodeKey, Node, NodeKeyHash> nodes;
    std::vector<Message> early_tiles;
    std::vector<std::pair<int, PositionSpan>> early_cancels;  // (tile, span) before planning
    std::int64_t nodes_left = 0;
    std::int64_t tiles_left = 0;
    std::atomic<std::int64_t> samples{0}, render_tasks{0}, composite_steps{0};
    std::atomic<std::int64_t> render_cancelled{0}, steps_culled{0};
    std::atomic<std::int64_t> loads_left{0};  // this frame's load tasks not yet finished

    const std::vector<std::int32_t>& order(int tile) const {
        return plan->orders[static_cast<size_t>(tile)];
    }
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

void FrameRenderer::plan_nodes(FrameState& s) {
    const int rank = transport_.rank();
    for (size_t t = 0; t < s.plan->tiles.size(); ++t) {
        const auto& order = s.plan->orders[t];
        const int n = static_cast<int>(order.size());
        if (n == 0) continue;
        if (rank == output_rank_) ++s.tiles_left;
        for (int p = 0; p < n; ++p) {
            if (owners_[static_cast<size_t>(order[static_cast<size_t>(p)])] != rank) continue;
            const PlanNode plan = plan_node(n, p);
            Node& node = s.nodes[{static_cast<int>(t), p}];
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
}

std::vector<FrameRenderer::RenderWork> FrameRenderer::plan_frame(FrameState& s) {
    const FrameSettings& fs = s.settings;
    s.plan.emplace(layout_, ranges_, table_.lut(), fs);
    plan_nodes(s);
    std::vector<std::pair<int, PositionSpan>> cancels;
    cancels.swap(s.early_cancels);
    s.planned = true;  // cancel_local needs the plan
    for (const auto& [tile, span] : cancels) cancel_local(s, tile, span);
    if (transport_.rank() == output_rank_) output_.open(transport_, s.frame, fs.width, fs.height);
    std::vector<RenderWork> renders;
    for (size_t t = 0; t < s.plan->tiles.size(); ++t) {
        const auto& order = s.plan->orders[t];
        for (size_t p = 0; p < order.size(); ++p) {
            const NodeKey key{static_cast<int>(t), static_cast<int>(p)};
            if (owners_[static_cast<size_t>(order[p])] == transport_.rank() &&
                !s.nodes.at(key).cancelled) {
                renders.push_back({key, order[p]});
            }
        }
    }
    // Submitted nearest-first too, so that workers that start while the rest are still being
    // submitted already take the most useful work.
    if (fs.priority) {
        const render::Index3 camera = camera_block(layout_, fs.camera.position);
        std::stable_sort(renders.begin(), renders.end(), [&](const auto& a, const auto& b) {
            return manhattan_distance(layout_, camera, a.block) <
                   manhattan_distance(layout_, camera, b.block);
        });
    }
    return renders;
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
    std::vector<RenderWork> renders;
    std::vector<Message> early_tiles;
    {
        std::lock_guard lock(state->mutex);
        state->settings = settings;
        renders = plan_frame(*state);
        early_tiles.swap(state->early_tiles);
    }
    // From here on tasks hold raw pointers to `state` and `this`: whatever happens, close the
    // frame (so message handlers add no more tasks) and drain its group before leaving.
    try {
        spawn_frame(*state, renders, early_tiles);
        wait_for_frame(*state);
    } catch (...) {
        state->group.fail(std::current_exception());
    }
    return finish_frame(*state, start);
}

void FrameRenderer::spawn_frame(FrameState& s, const std::vector<RenderWork>& renders,
                                std::vector<Message>& early_tiles) {
    // Block uses: resident blocks are pinned for the frame; the others get a load task that
    // precedes their render tasks, submitted nearest-first like the renders.
    std::map<std::int32_t, int> uses;
    std::vector<std::int32_t> use_order;
    for (const RenderWork& r : renders) {
        if (uses[r.block]++ == 0) use_order.push_back(r.block);
    }
    std::vector<std::int32_t> misses;
    for (std::int32_t block : use_order) {
        if (!cache_->begin_use(block, uses[block])) misses.push_back(block);
    }
    s.loads_left = static_cast<std::int64_t>(misses.size());
    const render::Index3 camera = camera_block(layout_, s.settings.camera.position);
    std::map<std::int32_t, runtime::TaskRef> loads;
    FrameState* sp = &s;
    for (std::int32_t block : misses) {
        TaskInfo info{
            TaskKind::Load,     s.frame, -1, block, manhattan_distance(layout_, camera, block),
            s.settings.priority};
        loads[block] = scheduler_.spawn(s.group, info, [this, sp, block] {
            cache_->load(block,
                         [this, sp] { return sp->group.has_failed() || transport_.job_failed(); });
            if (--sp->loads_left == 0) start_prefetch();
        });
    }
    if (misses.empty()) start_prefetch();
    for (const RenderWork& r : renders) {
        auto it = loads.find(r.block);
        spawn_render(s, r.node, r.block, it == loads.end() ? nullptr : &it->second);
    }
    for (Message& m : early_tiles) add_tile(s, std::move(m));
}

void FrameRenderer::wait_for_frame(FrameState& s) {
    std::unique_lock lock(s.mutex);
    while (!(s.nodes_left == 0 && s.tiles_left == 0)) {
        if (s.group.has_failed()) return;
        if (transport_.job_failed()) {
            s.group.fail(
                std::make_exception_ptr(std::runtime_error("the job failed on another rank")));
            return;
        }
        s.cv.wait_for(lock, std::chrono::milliseconds(50));
    }
}

FrameResult FrameRenderer::finish_frame(FrameState& s,
                                        std::chrono::steady_clock::time_point start) {
    {
        std::lock_guard lock(s.mutex);
        s.closed = true;
    }
    auto erase = [&] {
        cache_->end_frame();
        std::lock_guard lock(frames_mutex_);
        frames_.erase(s.frame);
        finished_below_ = s.frame + 1;
    };
    try {
        s.group.wait();
    } catch (...) {
        if (output_.is_open()) output_.close();
        erase();
        throw;
    }
    FrameResult result;
    if (output_.is_open()) result.rgba = output_.close();
    FrameStats& st = result.stats;
    st.samples = s.samples.load();
    st.render_tasks = s.render_tasks.load();
    st.composite_steps = s.composite_steps.load();
    st.render_tasks_cancelled = s.render_cancelled.load();
    st.steps_culled = s.steps_culled.load();
    st.cache = cache_->take_stats();
    s.plan->count(st);
    erase();
    st.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    return result;
}

void FrameRenderer::spawn_render(FrameState& s, NodeKey key, std::int32_t block,
                                 const runtime::TaskRef* load) {
    FrameState* sp = &s;
    const render::Index3 camera = camera_block(layout_, s.settings.camera.position);
    TaskInfo info{
        TaskKind::Render,   s.frame, key.tile, block, manhattan_distance(layout_, camera, block),
        s.settings.priority};
    runtime::TaskRef task =
        scheduler_.create(s.group, info, [this, sp, key, block] { render_node(*sp, key, block); });
    if (load) scheduler_.precede(*load, task);
    bool cancelled = false;
    {
        std::lock_guard lock(s.mutex);
        Node& node = s.nodes.at(key);
        node.render = task;
        cancelled = node.cancelled;  // culled between planning and now
    }
    if (cancelled && scheduler_.cancel(task)) {
        ++s.render_cancelled;
        cache_->end_use(block);  // the task will not run, so its guard will not
    }
    scheduler_.submit(task);  // a cancelled task is skipped, but must be submitted to finish
}

void FrameRenderer::render_node(FrameState& s, NodeKey key, std::int32_t block) {
    // The block stays resident until this use ends, whatever the march throws.
    struct UseGuard {
        BlockCache& cache;
        std::int32_t id;
        ~UseGuard() { cache.end_use(id); }
    } guard{*cache_, block};
    const FrameSettings& fs = s.settings;
    const render::BlockData& data = cache_->data(block);
    const render::BlockAccel* accel =
        fs.skip_empty_space ? cache_->accel(block, device_, table_.lut()) : nullptr;
    render::MarchStats stats;
    const render::MarchParams params{fs.step_world, fs.termination_alpha, fs.simd};
    PartialImage image = render::march_block(
        data, accel, s.plan->view, s.plan->rect(key.tile, block), table_.lut(), params, stats);
    s.samples += stats.samples;
    ++s.render_tasks;
    add_own_image(s, key, std::move(image));
}

void FrameRenderer::add_own_image(FrameState& s, NodeKey key, PartialImage&& image) {
    std::lock_guard lock(s.mutex);
    Node& node = s.nodes.at(key);
    if (node.cancelled) return;  // culled while rendering: the image is not needed
    TESSERA_CHECK(!node.have_own, "tile {} position {} rendered twice", key.tile, key.position);
    node.acc = std::move(image);
    node.have_own = true;
    maybe_schedule(s, key, node);
}

void FrameRenderer::add_step(FrameState& s, Message&& m) {
    std::lock_guard lock(s.mutex);
    const StepAddress to = m.step();
    const NodeKey key{m.tile, to.position};
    if (s.closed) return;
    Node& node = s.nodes[key];  // may precede planning: then only `held` is filled
    // Late packets of culled work are dropped (freed, never blended).
    if (node.cancelled || node.done || (node.culled && to.step > node.num_receives)) return;
    if (node.planned) {
        TESSERA_CHECK(to.step >= node.next_step && to.step <= node.num_receives,
                      "frame {} tile {} position {}: step {} from rank {} outside [{}, {}]",
                      m.frame, m.tile, to.position, to.step, m.source_rank, node.next_step,
                      node.num_receives);
    }
    TESSERA_CHECK_EQ(node.held.count(to.step), 0u, "frame {} tile {} position {}: step {} twice",
                     m.frame, m.tile, to.position, to.step);
    node.held.emplace(to.step, std::move(m.image));
    maybe_schedule(s, key, node);
}

void FrameRenderer::maybe_schedule(FrameState& s, NodeKey key, Node& node) {
    if (s.closed || !node.planned || !node.have_own || node.busy || node.done) return;
    if (node.next_step <= node.num_receives && node.held.count(node.next_step) == 0) return;
    node.busy = true;
    TaskInfo info{TaskKind::Composite, s.frame, key.tile, -1, 0, false};
    scheduler_.spawn(s.group, info, [this, &s, key] { run_composite(s, key); });
}

bool FrameRenderer::cull_remaining(FrameState& s, NodeKey key, Node& node,
                                   std::unique_lock<std::mutex>& lock) {
    // Saturated over everything still behind in this subtree? Then skip the rest.
    node.cull_checked_step = node.next_step;
    const auto& order = s.order(key.tile);
    const int n = static_cast<int>(order.size());
    const PositionSpan behind =
        remaining_positions(n, key.position, node.next_step, node.num_receives);
    lock.unlock();
    const Rect region = footprint_of_positions(order, s.plan->footprints, behind.first, behind.last,
                                               s.plan->tiles[static_cast<size_t>(key.tile)]);
    const bool saturated = is_saturated(node.acc, region, s.settings.opacity_threshold);
    lock.lock();
    if (!saturated || node.cancelled) return false;
    s.steps_culled += node.num_receives - node.next_step + 1;
    node.num_receives = node.next_step - 1;
    node.culled = true;
    node.held.clear();
    lock.unlock();
    cull_positions(s, key.tile, behind);
    lock.lock();
    return true;
}

void FrameRenderer::run_composite(FrameState& s, NodeKey key) {
    std::unique_lock lock(s.mutex);
    Node& node = s.nodes.at(key);  // unordered_map references stay valid across inserts
    // Apply every step that is ready, in step order; `acc` is ours while `busy` is set.
    while (true) {
        if (node.cancelled) {
            node.busy = false;
            return;
        }
        if (node.next_step > node.num_receives) break;
        if (s.settings.opacity_culling && node.cull_checked_step != node.next_step &&
            cull_remaining(s, key, node, lock)) {
            continue;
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
    finish_node(s, key, std::move(result));
}

void FrameRenderer::cull_positions(FrameState& s, int tile, PositionSpan span) {
    const auto& order = s.order(tile);
    std::vector<int> ranks;
    for (int p = span.first; p < span.last; ++p) {
        const int r = owners_[static_cast<size_t>(order[static_cast<size_t>(p)])];
        if (std::find(ranks.begin(), ranks.end(), r) == ranks.end()) ranks.push_back(r);
    }
    for (int r : ranks) {
        if (r == transport_.rank()) {
            std::lock_guard lock(s.mutex);
            cancel_local(s, tile, span);
            continue;
        }
        transport_.send(r, Message::cancel(s.frame, tile, span));
    }
}

void FrameRenderer::cancel_local(FrameState& s, int tile, PositionSpan span) {
    if (s.closed) return;
    if (!s.planned) {
        s.early_cancels.emplace_back(tile, span);
        return;
    }
    const auto& order = s.order(tile);
    TESSERA_CHECK(
        span.first >= 0 && span.last <= static_cast<int>(order.size()) && span.first <= span.last,
        "frame {} tile {}: cancel range [{}, {}) outside {} positions", s.frame, tile, span.first,
        span.last, order.size());
    for (int p = span.first; p < span.last; ++p) {
        const std::int32_t block = order[static_cast<size_t>(p)];
        if (owners_[static_cast<size_t>(block)] != transport_.rank()) continue;
        Node& node = s.nodes.at({tile, p});
        if (node.done || node.cancelled) continue;
        node.cancelled = true;
        node.held.clear();
        --s.nodes_left;
        if (!node.render.empty() && scheduler_.cancel(node.render)) {
            ++s.render_cancelled;
            cache_->end_use(block);  // its task will not run
        }
    }
    s.cv.notify_all();
}

void FrameRenderer::finish_node(FrameState& s, NodeKey key, PartialImage&& image) {
    int parent = -1, parent_step = 0;
    {
        std::lock_guard lock(s.mutex);
        const Node& node = s.nodes.at(key);
        parent = node.parent;
        parent_step = node.parent_step;
    }
    Message m;
    int dest;
    if (parent < 0) {
        m = Message::tile_image(s.frame, key.tile, std::move(image));
        dest = output_rank_;
    } else {
        m = Message::composite(s.frame, key.tile, {parent, parent_step}, std::move(image));
        dest = owners_[static_cast<size_t>(s.order(key.tile)[static_cast<size_t>(parent)])];
    }
    m.source_rank = transport_.rank();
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
    TESSERA_CHECK_EQ(transport_.rank(), output_rank_,
                     "tile {} sent to a rank that does not assemble", m.tile);
    if (s.closed) return;
    if (!s.planned) {
        s.early_tiles.push_back(std::move(m));
        return;
    }
    if (m.kind == MessageKind::TilePlaced) {
        // The pixels are already in the window; only count the tile.
        TESSERA_CHECK(output_.is_window(), "frame {}: tile {} placed by rank {} without a window",
                      s.frame, m.tile, m.source_rank);
        --s.tiles_left;
        s.cv.notify_all();
        return;
    }
    // Spawned under the lock, so that it cannot race with render_frame closing the frame.
    TaskInfo info{TaskKind::Assemble, s.frame, m.tile, -1, 0, false};
    auto message = std::make_shared<Message>(std::move(m));
    scheduler_.spawn(s.group, info, [this, &s, message] {
        const Rect tile = s.plan->tiles.at(static_cast<size_t>(message->tile));
        TESSERA_CHECK(render::contains(tile, message->image.rect), "tile {} image {} outside {}",
                      message->tile, message->image.rect, tile);
        output_.copy(message->image);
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
    switch (m.kind) {
        case MessageKind::Cancel: {
            std::lock_guard lock(state->mutex);
            cancel_local(*state, m.tile, m.positions());
            return;
        }
        case MessageKind::Composite:
            add_step(*state, std::move(m));
            return;
        case MessageKind::Tile:
        case MessageKind::TilePlaced:
            add_tile(*state, std::move(m));
            return;
        default:
            TESSERA_CHECK(false, "rank {}: a {} message from rank {} for the task scheme",
                          transport_.rank(), static_cast<int>(m.kind), m.source_rank);
    }
}

}  // namespace tessera::composite
