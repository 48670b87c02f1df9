#include "composite/frame_renderer.h"

#include "composite/blend.h"
#include "composite/opacity_culling.h"
#include "composite/visibility.h"
#include "render/block_renderer.h"
#include "runtime/check.h"
#include "runtime/input_error.h"
#include "runtime/log.h"

#include <algorithm>
#include <chrono>
#include <condition_variable>
#include <stdexcept>

namespace tessera::composite {

using render::PartialImage;
using render::Rect;
using runtime::TaskInfo;
using runtime::TaskKind;

// A render task and how many of its blocks are not resident yet.
struct FrameRenderer::PendingRender {
    runtime::TaskRef task;
    std::atomic<int> missing{0};
    std::atomic<bool> submitted{false};
};

// What this rank knows of one tile's chain in a frame.
struct FrameRenderer::Chain {
    // Per position: this rank's positions not yet rendered or skipped are Pending; the others'
    // are Remote.
    enum class Status : std::uint8_t { Remote, Pending, Rendering, Done };
    std::vector<Status> status;
    std::int64_t priority = 0;  // the tile's place in the frame's schedule (same on every rank)
    render::Rect rect;  // the footprints of all positions within the tile: where the rays are
    // Tile stealing (read-only after planning, except `stolen`): every position is this rank's
    // and another rank may take the tile, so this rank claims it before its first render at
    // which the rest of the chain's blocks are on the node, at the latest before its last block's
    // or its delivery (claim_due). `claimed`: this rank's claim won (set by the chain's own
    // tasks, which run one after another).
    bool claims = false;
    bool claimed = false;
    // This rank's own tile that another may take, not claimed yet (keep_chain decides).
    bool open() const { return claims && !stolen && !claimed; }
    // Its renders' time here (set by its own tasks): taken out of the frame's report if the
    // chain is dropped, whose cost goes with the tile (balance_feedback.h).
    std::int64_t render_ns = 0;
    // This rank took the tile from the rank it was assigned to: every position is now this
    // rank's. Set, under the state's mutex, before the chain starts here.
    bool stolen = false;
};

struct FrameRenderer::FrameState {
    int frame = 0;
    std::mutex mutex;
    std::condition_variable cv;
    runtime::TaskGroup group;
    // Everything below is guarded by `mutex`, except the read-only plan and chains' priorities
    // after `planned` is set, and the output frame's pixels, which assemble tasks write in
    // disjoint tiles.
    bool planned = false;
    bool closed = false;  // render_frame is draining the group: handlers add no more tasks
    FrameSettings settings;
    float stop = 2.0f;  // a ray stops once its alpha reaches this (termination and culling)
    std::shared_ptr<const render::Shading> shading;  // this frame's, or null
    std::optional<FramePlan> plan;
    Assignment assignment;  // who renders each position of the plan
    std::vector<double> shares;  // each rank's share of the estimate (empty: equal)
    std::vector<Chain> chains;  // by tile
    std::vector<Message> early;  // messages that arrived before the plan
    // Render tasks created but maybe not submitted (waiting for their blocks): a failed frame
    // submits the rest, so that its group drains.
    std::vector<std::shared_ptr<PendingRender>> pending_renders;
    std::int64_t positions_left = 0;  // this rank's positions not yet rendered or skipped
    std::int64_t tiles_left = 0;  // output rank: tiles not yet in the frame
    std::atomic<std::int64_t> samples{0}, render_tasks{0}, positions_skipped{0};
    std::atomic<std::int64_t> render_ns{0};  // this rank's workers' time in its render tasks
    // Tile stealing (guarded by `mutex`): whether this frame steals (the same on every rank);
    // the tiles other ranks were assigned whole whose blocks this rank holds, the last in the
    // frame's schedule first, and the next to try; per rank, whether a claim found a tile of
    // it taken by itself (its renders have come this far: stop taking its tiles); stolen
    // chains not delivered yet; a worker went idle (render_frame's thread should steal).
    bool steal = false;
    std::vector<int> candidates;
    size_t next_candidate = 0;
    std::vector<bool> reached;
    int stolen_in_flight = 0;
    bool idle = false;
    // A claim found its holder a frame behind: try again (`retry`) from `steal_after` on.
    bool retry = false;
    std::chrono::steady_clock::time_point steal_after{};
    std::int64_t tiles_stolen = 0;
    double cost_taken = 0, cost_lost = 0;  // estimated cost of the tiles stolen here / from here

    const std::vector<std::int32_t>& order(int tile) const {
        return plan->orders[static_cast<size_t>(tile)];
    }
    // Wakes render_frame's wait once nothing is left (the caller holds `mutex`). Not at every
    // count: a wake-up per finished task (~400 a second at np 2) took the worker's core each time.
    // (A tile being claimed for this rank counts as left: its claim may win.)
    bool done() const { return positions_left == 0 && tiles_left == 0 && stolen_in_flight == 0; }
    void notify_if_done() {
        if (done()) cv.notify_all();
    }
    // A candidate is left to try and fewer than `workers` stolen tiles are in flight (the caller
    // holds `mutex`); skips the candidates of reached ranks.
    bool can_steal(int workers) {
        if (!steal || closed || stolen_in_flight >= workers) return false;
        while (next_candidate < candidates.size() &&
               reached[size_t(assignment.rank[size_t(candidates[next_candidate])][0])])
            ++next_candidate;
        return next_candidate < candidates.size();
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

bool FrameRenderer::steals(const FrameSettings& settings, const Assignment& assignment) const {
    return settings.tile_stealing && settings.balance && holdings_.can_balance() &&
           transport_.num_ranks() > 1 && transport_.claim_slots() > 0 &&
           !assignment.tile_cost.empty();
}

int FrameRenderer::owner(const FrameState& s, int tile, int position) const {
    if (s.chains[static_cast<size_t>(tile)].stolen) return transport_.rank();
    return s.assignment.rank[static_cast<size_t>(tile)][static_cast<size_t>(position)];
}

void FrameRenderer::plan_frame(FrameState& s) {
    const FrameSettings& fs = s.settings;
    s.plan.emplace(layout_, ranges_, table_.lut(), fs);
    s.stop = stop_alpha(fs);
    s.shading = render::make_shading(fs.shading, s.plan->view.forward());
    s.assignment = assign_frame(*s.plan, holdings_, transport_.num_ranks(), *costs_, fs,
                                s.shares.empty() ? nullptr : &s.shares);
    const std::vector<std::int64_t> schedule = tile_schedule(*s.plan, s.assignment);
    const int rank = transport_.rank();
    // Tile stealing: whole tiles move, so chains (and pixels) stay as they are; the same
    // decision on every rank, so that a tile another rank may take is claimed by its own.
    s.steal = steals(fs, s.assignment);
    s.reached.assign(size_t(transport_.num_ranks()), false);
    if (s.steal) transport_.begin_claims(s.frame);
    s.chains.resize(s.plan->tiles.size());
    for (size_t t = 0; t < s.plan->tiles.size(); ++t) {
        const auto& order = s.plan->orders[t];
        Chain& c = s.chains[t];
        c.priority = schedule[t];
        c.rect = footprint_of_positions(order, s.plan->footprints, 0,
                                        static_cast<int>(order.size()), s.plan->tiles[t]);
        c.status.assign(order.size(), Chain::Status::Remote);
        if (!order.empty() && rank == output_rank_) ++s.tiles_left;
        for (size_t p = 0; p < order.size(); ++p) {
            if (s.assignment.rank[t][p] != rank) continue;
            c.status[p] = Chain::Status::Pending;
            ++s.positions_left;
        }
        if (!s.steal || order.empty() || t >= size_t(transport_.claim_slots())) continue;
        // Its own whole tiles are the ones another rank may take: their claims are made here.
        const std::vector<std::int32_t>& ranks = s.assignment.rank[t];
        c.claims =
            std::all_of(ranks.begin(), ranks.end(), [&](std::int32_t r) { return r == rank; });
    }
    if (s.steal) {
        s.candidates = stealable_tiles(*s.plan, s.assignment, holdings_, rank,
                                       transport_.claim_slots(), schedule);
    }
    if (rank == output_rank_) output_.open(transport_, s.frame, fs.width, fs.height, s.plan->tiles);
    s.planned = true;
}

FrameResult FrameRenderer::render_frame(int frame, const FrameSettings& settings,
                                        const FrameSettings* next) {
    const auto start = std::chrono::steady_clock::now();
    const FrameScope scope(transport_);
    stop_prefetch();  // the previous frame's prefetch
    if (next) {
        next_settings_ = *next;
    } else {
        next_settings_.reset();
    }
    prepare_blocks(settings);
    if (share_pending_) share_cache(settings);  // the first frame, before any read of it
    std::shared_ptr<FrameState> state = frame_state(frame);
    TESSERA_CHECK(state != nullptr, "frame {} rendered twice", frame);
    std::vector<Message> early;
    std::vector<double> shares = take_shares(frame, settings);
    {
        std::lock_guard lock(state->mutex);
        // More ranks than the tiles can balance: finer tiles (the pixels do not change).
        state->settings = holdings_.can_balance()
                              ? tiles_for_balance(settings, transport_.num_ranks())
                              : settings;
        state->shares = std::move(shares);
        plan_frame(*state);
        early.swap(state->early);
    }
    // From here on tasks hold raw pointers to `state` and `this`: whatever happens, close the
    // frame (so message handlers add no more tasks) and drain its group before leaving.
    try {
        // Chains first: the prefetch computes the next frame's assignment, which must not delay
        // this frame's first renders.
        start_chains(*state, early);
        prefetch_frame(*state->plan, state->assignment, state->settings);
        {
            std::lock_guard lock(active_mutex_);
            active_ = state.get();
        }
        // After active_: a worker that goes idle meanwhile still wakes this thread to steal.
        if (next && transport_.rank() == output_rank_)
            output_.prepare_next(next->width, next->height);
        wait_for_frame(*state);
    } catch (...) {
        state->group.fail(std::current_exception());
    }
    {
        std::lock_guard lock(active_mutex_);
        active_ = nullptr;
    }
    return finish_frame(*state, start);
}

void FrameRenderer::start_chains(FrameState& s, std::vector<Message>& early) {
    // In the schedule's order, so that workers that start while the rest are being submitted
    // already take the first tiles.
    std::vector<size_t> tiles(s.chains.size());
    for (size_t t = 0; t < tiles.size(); ++t) tiles[t] = t;
    std::sort(tiles.begin(), tiles.end(),
              [&](size_t a, size_t b) { return s.chains[a].priority < s.chains[b].priority; });
    for (size_t t : tiles) {
        const auto& order = s.order(static_cast<int>(t));
        if (order.empty() || owner(s, static_cast<int>(t), 0) != transport_.rank()) continue;
        // Fresh rays: the rectangle only, the pixels allocated when the first render runs (not
        // every tile's at once).
        PartialImage fresh;
        fresh.rect = s.chains[t].rect;
        advance(s, static_cast<int>(t), 0, std::move(fresh));
    }
    if (transport_.rank() == output_rank_) {
        // The tiles no block is seen in get no image: zeroed in a task of the frame, not by
        // this thread at close().
        std::vector<int> blank;
        for (size_t t = 0; t < s.chains.size(); ++t) {
            if (s.order(static_cast<int>(t)).empty()) blank.push_back(static_cast<int>(t));
        }
        if (!blank.empty()) {
            TaskInfo info{TaskKind::Assemble, s.frame, -1, -1, 0, false};
            scheduler_.spawn(s.group, info, [this, blank = std::move(blank)] {
                for (int t : blank) output_.clear(t);
            });
        }
    }
    for (Message& m : early) {
        switch (m.kind) {
            case MessageKind::Continue:
                continue_chain(s, std::move(m));
                break;
            case MessageKind::Cancel: {
                std::lock_guard lock(s.mutex);
                skip_local(s, m.tile, m.positions());
                break;
            }
            default:
                add_tile(s, std::move(m));
        }
    }
}

void FrameRenderer::wait_for_frame(FrameState& s) {
    std::unique_lock lock(s.mutex);
    for (;;) {
        if (s.group.has_failed()) return;
        if (transport_.job_failed()) {
            s.group.fail(
                std::make_exception_ptr(std::runtime_error("the job failed on another rank")));
            return;
        }
        // A worker went idle, or this rank's own part is done: take a tile from another rank
        // (later ones are taken by the worker that delivers it, try_steal).
        const auto now = std::chrono::steady_clock::now();
        const bool can = s.can_steal(scheduler_.num_workers());
        if ((s.idle || s.retry || s.positions_left == 0) && can && now >= s.steal_after) {
            s.idle = false;
            s.retry = false;
            lock.unlock();
            try_steal(s);
            lock.lock();
            continue;
        }
        s.idle = false;
        if (s.done()) {
            // Closed under the lock that saw the frame done: a worker about to steal (a thief
            // that delivered a tile claims the next, deliver_tile) then finds it closed, instead
            // of winning a claim after this check and dropping the tile at the frame's close,
            // which its holder, having lost the claim, would not render either (a hang).
            s.closed = true;
            return;
        }
        if (can && now < s.steal_after) {
            s.cv.wait_until(lock, s.steal_after);
        } else {
            s.cv.wait_for(lock, std::chrono::milliseconds(50));
        }
    }
}

void FrameRenderer::on_idle() {
    std::lock_guard active(active_mutex_);
    if (active_ == nullptr) return;
    FrameState& s = *active_;
    std::lock_guard lock(s.mutex);
    if (!s.can_steal(scheduler_.num_workers())) return;
    s.idle = true;
    s.cv.notify_all();
}

bool FrameRenderer::try_steal(FrameState& s) {
    for (;;) {
        int tile = -1;
        {
            std::lock_guard lock(s.mutex);
            if (s.group.has_failed() || !s.can_steal(scheduler_.num_workers())) return false;
            tile = s.candidates[s.next_candidate++];
            ++s.stolen_in_flight;
        }
        const int victim = s.assignment.rank[size_t(tile)][0];
        // Offline, only tiles whose blocks are here already, or in another rank's cache on this
        // node (BlockCache::share_node): a stolen tile must not read blocks (and evict the ones
        // this rank's own next frames need) to save the time it takes.
        const auto& order = s.order(tile);
        if (cache_->offline() && !std::all_of(order.begin(), order.end(),
                                              [&](std::int32_t b) { return cache_->on_node(b); })) {
            std::lock_guard lock(s.mutex);
            --s.stolen_in_flight;
            s.notify_if_done();
            continue;
        }
        const Transport::Claim claim = transport_.claim(victim, tile, s.frame);
        Rect rect;
        {
            std::lock_guard lock(s.mutex);
            if (claim == Transport::Claim::NotYet && !s.closed) {
                // The holder is a frame behind: the tile goes back (every candidate before
                // next_candidate is taken, so its place is free), tried again shortly.
                --s.stolen_in_flight;
                s.candidates[--s.next_candidate] = tile;
                s.retry = true;
                s.steal_after = std::chrono::steady_clock::now() + std::chrono::microseconds(200);
                s.cv.notify_all();
                return false;
            }
            if (claim != Transport::Claim::Won || s.closed) {  // closed: the frame failed
                --s.stolen_in_flight;
                if (claim == Transport::Claim::ByHolder) s.reached[size_t(victim)] = true;
                s.notify_if_done();
                if (s.closed) return false;
                continue;
            }
            Chain& c = s.chains[size_t(tile)];
            c.stolen = true;
            for (Chain::Status& status : c.status) status = Chain::Status::Pending;
            s.positions_left += static_cast<std::int64_t>(c.status.size());
            ++s.tiles_stolen;
            s.cost_taken += s.assignment.tile_cost[size_t(tile)];
            rect = c.rect;
        }
        // Its blocks were read ahead cold (prefetch_frame): used now, they are evicted like the
        // others, not before them while the chain still needs them.
        if (cache_->offline()) {
            for (std::int32_t b : order) cache_->warm(b);
        }
        PartialImage fresh;
        fresh.rect = rect;
        advance(s, tile, 0, std::move(fresh));
        return true;
    }
}

FrameResult FrameRenderer::finish_frame(FrameState& s,
                                        std::chrono::steady_clock::time_point start) {
    {
        std::lock_guard lock(s.mutex);
        s.closed = true;
    }
    // Renders still waiting for blocks (a failed frame's loads were skipped): submitted now,
    // they are skipped as well. A block's waiters are dropped by end_frame().
    std::vector<std::shared_ptr<PendingRender>> pending;
    {
        std::lock_guard lock(s.mutex);
        pending.swap(s.pending_renders);
    }
    for (const auto& p : pending) {
        if (!p->submitted.exchange(true)) scheduler_.submit(p->task);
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
        failed_ = true;
        if (output_.is_open()) output_.close();
        erase();
        throw;
    }
    FrameResult result;
    if (output_.is_open()) result.rgba = output_.close();
    FrameStats& st = result.stats;
    st.samples = s.samples.load();
    st.render_tasks = s.render_tasks.load();
    st.render_tasks_cancelled = s.positions_skipped.load();
    st.cache = cache_->take_stats();
    // What this rank rendered. A rank whose tiles were all taken subtracts from its share the
    // same terms that added up to it, in another order: the difference may round below 0.
    st.estimated_cost = std::max(0.0, s.assignment.cost[static_cast<size_t>(transport_.rank())] +
                                          s.cost_taken - s.cost_lost);
    st.tiles_stolen = s.tiles_stolen;
    st.tiles_split = s.assignment.tiles_split;
    if (uses_feedback(s.settings, holdings_, transport_.num_ranks())) {
        // What the frame two frames on learns from (take_shares): per worker, as a rank with
        // more workers does more in the same time.
        feedback_.report(transport_, s.frame,
                         double(s.render_ns.load()) * 1e-9 / scheduler_.num_workers(),
                         st.estimated_cost);
    }
    s.plan->count(st);
    erase();
    st.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    return result;
}

void FrameRenderer::advance(FrameState& s, int tile, int position, PartialImage&& rays) {
    if (s.group.has_failed()) return;  // the frame failed: its chains stop where they are
    const auto& order = s.order(tile);
    const int n = static_cast<int>(order.size());
    const Rect tile_rect = s.plan->tiles[static_cast<size_t>(tile)];
    int q = position;
    if (s.settings.opacity_culling && !rays.rgba.empty()) {
        // Saturated over everything still behind: the tile is finished. Otherwise skip the
        // positions whose block the rays already saturate, up to the first one they do not.
        const Rect behind = footprint_of_positions(order, s.plan->footprints, q, n, tile_rect);
        if (is_saturated(rays, behind, s.stop)) {
            q = n;
        } else {
            while (q < n && is_saturated(rays, s.plan->rect(tile, order[size_t(q)]), s.stop)) ++q;
        }
        if (q > position) skip_positions(s, tile, {position, q});
    }
    if (q == n) {
        deliver_tile(s, tile, std::move(rays));
    } else if (owner(s, tile, q) == transport_.rank()) {
        // The run of this rank's positions from q on renders as one task. Under a memory bound
        // a task pins one block only, so that every pinned block's render can run.
        int end = q + 1;
        const bool bounded = cache_->offline() && cache_->max_bytes() > 0;
        while (!bounded && end < n && owner(s, tile, end) == transport_.rank()) ++end;
        spawn_render(s, tile, {q, end}, std::move(rays));
    } else {
        // Only the rays that have taken light travel: the others are exact zeros, which the next
        // rank starts from anyway.
        transport_.send(owner(s, tile, q), Message::continuation(s.frame, tile, {q},
                                                                 crop_to_content(std::move(rays))));
    }
}

void FrameRenderer::skip_positions(FrameState& s, int tile, PositionSpan span) {
    std::vector<int> ranks;
    for (int p = span.first; p < span.last; ++p) {
        const int r = owner(s, tile, p);
        if (r != transport_.rank() && std::find(ranks.begin(), ranks.end(), r) == ranks.end()) {
            ranks.push_back(r);
        }
    }
    {
        std::lock_guard lock(s.mutex);
        skip_local(s, tile, span);
    }
    for (int r : ranks) transport_.send(r, Message::cancel(s.frame, tile, span));
}

void FrameRenderer::skip_local(FrameState& s, int tile, PositionSpan span) {
    if (s.closed) return;  // the frame failed
    if (!s.planned) {
        s.early.push_back(Message::cancel(s.frame, tile, span));
        return;
    }
    Chain& c = s.chains[static_cast<size_t>(tile)];
    TESSERA_CHECK(span.first >= 0 && span.first <= span.last &&
                      span.last <= static_cast<int>(c.status.size()),
                  "frame {} tile {}: skip [{}, {}) outside {} positions", s.frame, tile, span.first,
                  span.last, c.status.size());
    for (int p = span.first; p < span.last; ++p) {
        Chain::Status& status = c.status[static_cast<size_t>(p)];
        if (status == Chain::Status::Remote) continue;
        TESSERA_CHECK(status == Chain::Status::Pending,
                      "frame {} tile {}: position {} skipped after it was reached", s.frame, tile,
                      p);
        status = Chain::Status::Done;
        ++s.positions_skipped;
        --s.positions_left;
    }
    s.notify_if_done();
}

void FrameRenderer::spawn_render(FrameState& s, int tile, PositionSpan run, PartialImage&& rays) {
    const auto& order = s.order(tile);
    const Chain& chain = s.chains[static_cast<size_t>(tile)];
    TaskInfo info{
        TaskKind::Render,   s.frame, tile, order[static_cast<size_t>(run.first)], chain.priority,
        s.settings.priority};
    auto shared = std::make_shared<PartialImage>(std::move(rays));
    FrameState* sp = &s;
    auto pending = std::make_shared<PendingRender>();
    pending->task = scheduler_.create(
        s.group, info, [this, sp, tile, run, shared] { render(*sp, tile, run, *shared); });
    // Submitted once every block of the run is resident: a render never waits for a block, so
    // a block in use always belongs to a render that can run (no deadlock under a bound).
    pending->missing = run.last - run.first + 1;  // + 1: until every block is pinned
    auto release = [this, pending] {
        if (--pending->missing == 0 && !pending->submitted.exchange(true)) {
            scheduler_.submit(pending->task);
        }
    };
    {
        std::unique_lock lock(s.mutex);
        if (s.closed) {
            // The frame failed while a render ran: this one is skipped with the rest.
            lock.unlock();
            pending->submitted = true;
            scheduler_.submit(pending->task);
            return;
        }
        Chain& c = s.chains[static_cast<size_t>(tile)];
        for (int p = run.first; p < run.last; ++p) {
            Chain::Status& status = c.status[static_cast<size_t>(p)];
            TESSERA_CHECK(status == Chain::Status::Pending,
                          "frame {} tile {}: position {} reached twice", s.frame, tile, p);
            status = Chain::Status::Rendering;
        }
        s.pending_renders.push_back(pending);
    }
    for (int p = run.first; p < run.last; ++p) {
        const std::int32_t block = order[static_cast<size_t>(p)];
        bool need_load = false;
        // The blocks stay resident from now until the render ends (end_use in render()).
        if (cache_->begin_use(block, release, need_load)) release();
        if (!need_load) continue;
        TaskInfo load_info{TaskKind::Load, s.frame, -1, block, chain.priority, s.settings.priority};
        scheduler_.spawn(s.group, load_info, [this, sp, block] {
            cache_->load(
                block, [this, sp] { return sp->group.has_failed() || transport_.job_failed(); },
                hull_builder(sp->settings));
        });
    }
    release();
}

bool FrameRenderer::claim_due(FrameState& s, int tile, PositionSpan run) {
    // A chain that would wait for reads further on is left open: under a memory bound each task
    // pins one block, and in a cold frame every chain's front block arrives before the blocks
    // behind it, so claiming at the first render would claim all of them at once and leave a
    // thief nothing to take at the frame's end (its part of the frame undone on the holder).
    // The render done meanwhile is lost if a thief takes the tile, which it does only from
    // the end of the frame's schedule.
    const auto& order = s.order(tile);
    for (int p = run.last; p < static_cast<int>(order.size()); ++p) {
        if (!cache_->on_node(order[static_cast<size_t>(p)])) return false;
    }
    return true;
}

bool FrameRenderer::keep_chain(FrameState& s, int tile, bool claim) {
    const bool kept =
        claim ? transport_.claim(transport_.rank(), tile, s.frame) == Transport::Claim::Won
              : !transport_.taken(tile, s.frame);
    if (!kept) {
        drop_chain(s, tile);
    } else if (claim) {
        s.chains[static_cast<size_t>(tile)].claimed = true;
    }
    return kept;
}

void FrameRenderer::render(FrameState& s, int tile, PositionSpan run, PartialImage& rays) {
    Chain& chain = s.chains[static_cast<size_t>(tile)];
    if (chain.open() && !keep_chain(s, tile, claim_due(s, tile, run))) {
        end_uses(s, tile, run);
        return;
    }
    struct Timer {  // the task's time, for the frame's report (balance_feedback.h)
        std::atomic<std::int64_t>& total;
        std::chrono::steady_clock::time_point start = std::chrono::steady_clock::now();
        std::int64_t elapsed() const {
            return std::chrono::duration_cast<std::chrono::nanoseconds>(
                       std::chrono::steady_clock::now() - start)
                .count();
        }
        ~Timer() { total += elapsed(); }
    } timer{s.render_ns};
    const auto& order = s.order(tile);
    if (rays.rgba.empty()) rays = PartialImage(rays.rect);  // a chain's first render
    const int count = run.last - run.first;
    {
        // The blocks stay resident until these uses end, whatever the march throws.
        struct UseGuard {
            BlockCache& cache;
            const std::vector<std::int32_t>& order;
            PositionSpan run;
            ~UseGuard() {
                for (int p = run.first; p < run.last; ++p)
                    cache.end_use(order[static_cast<size_t>(p)]);
            }
        } guard{*cache_, order, run};
        const FrameSettings& fs = s.settings;
        std::vector<render::RunBlock> blocks;
        for (int p = run.first; p < run.last; ++p) {
            const std::int32_t block = order[static_cast<size_t>(p)];
            blocks.push_back(
                {&cache_->data(block),
                 fs.skip_empty_space ? cache_->accel(block, device_, table_.lut()) : nullptr,
                 s.plan->rect(tile, block)});
        }
        render::MarchStats stats;
        render::MarchParams params;
        params.step_world = fs.step_world;
        params.termination_alpha = s.stop;
        params.simd = fs.simd;
        params.shading = s.shading;
        const std::unique_ptr<bool[]> hit(new bool[static_cast<size_t>(count)]);
        render::continue_rays(blocks.data(), count, s.plan->view, table_.lut(), params, rays, stats,
                              hit.get());
        s.samples += stats.samples;
        ++s.render_tasks;
        if (fs.opacity_culling) {
            // Positions no ray reached before it stopped: hidden, as the skipped ones are.
            for (int i = 0; i < count; ++i) s.positions_skipped += !hit[i];
        }
    }
    {
        std::lock_guard lock(s.mutex);
        Chain& c = s.chains[static_cast<size_t>(tile)];
        for (int p = run.first; p < run.last; ++p)
            c.status[static_cast<size_t>(p)] = Chain::Status::Done;
        s.positions_left -= count;
        s.notify_if_done();
    }
    // Before advance: the chain's next task may start at once, on another worker.
    chain.render_ns += timer.elapsed();
    advance(s, tile, run.last, std::move(rays));
}

void FrameRenderer::end_uses(FrameState& s, int tile, PositionSpan run) {
    const auto& order = s.order(tile);
    for (int p = run.first; p < run.last; ++p) cache_->end_use(order[static_cast<size_t>(p)]);
}

void FrameRenderer::drop_chain(FrameState& s, int tile) {
    s.render_ns -= s.chains[static_cast<size_t>(tile)].render_ns;  // the work is the thief's
    std::lock_guard lock(s.mutex);
    Chain& c = s.chains[static_cast<size_t>(tile)];
    for (Chain::Status& status : c.status) {
        if (status == Chain::Status::Remote || status == Chain::Status::Done) continue;
        status = Chain::Status::Done;
        --s.positions_left;
    }
    s.cost_lost += s.assignment.tile_cost[static_cast<size_t>(tile)];
    s.notify_if_done();
}

void FrameRenderer::deliver_tile(FrameState& s, int tile, PartialImage&& rays) {
    // A chain left open (claim_due) that ends here, its last block rendered or the rest of its
    // positions skipped: claimed now, or another rank delivers the tile.
    if (s.chains[static_cast<size_t>(tile)].open() && !keep_chain(s, tile, true)) return;
    Message m = Message::tile_image(s.frame, tile, std::move(rays));
    if (output_rank_ == transport_.rank()) {
        m.source_rank = transport_.rank();
        add_tile(s, std::move(m));
    } else {
        // Only the non-transparent part travels: the output rank zeroes the rest of the tile.
        m.image = crop_to_content(std::move(m.image));
        transport_.send(output_rank_, std::move(m));
    }
    if (!s.chains[static_cast<size_t>(tile)].stolen) return;
    {
        std::lock_guard lock(s.mutex);
        --s.stolen_in_flight;
        s.notify_if_done();
    }
    try_steal(s);  // the next one, on this worker: no wake-up of render_frame's thread
}

void FrameRenderer::add_tile(FrameState& s, Message&& m) {
    std::lock_guard lock(s.mutex);
    TESSERA_CHECK_EQ(transport_.rank(), output_rank_,
                     "tile {} sent to a rank that does not assemble", m.tile);
    if (s.closed) return;  // the frame failed: what its running tasks still deliver is dropped
    if (!s.planned) {
        s.early.push_back(std::move(m));
        return;
    }
    TESSERA_CHECK(m.kind == MessageKind::Tile || output_.is_window(),
                  "frame {}: tile {} placed by rank {} without a window", s.frame, m.tile,
                  m.source_rank);
    // Spawned under the lock, so that it cannot race with render_frame closing the frame. The
    // tile's pixels go into the frame here, in a task of the frame: a TilePlaced tile's from the
    // window, where its peer put them.
    TaskInfo info{TaskKind::Assemble, s.frame, m.tile, -1, 0, false};
    auto message = std::make_shared<Message>(std::move(m));
    scheduler_.spawn(s.group, info, [this, &s, message] {
        if (message->kind == MessageKind::TilePlaced) {
            output_.placed(message->tile, message->image.rect);
        } else {
            output_.copy(message->tile, message->image);
        }
        std::lock_guard lock(s.mutex);
        --s.tiles_left;
        s.notify_if_done();
    });
}

void FrameRenderer::continue_chain(FrameState& s, Message&& m) {
    // Widen the cropped rays back to the chain's rectangle: the positions behind read pixels
    // anywhere in it.
    const Rect full = s.chains[static_cast<size_t>(m.tile)].rect;
    advance(s, m.tile, m.block().position, widen(std::move(m.image), full));
}

void FrameRenderer::on_message(Message&& m) {
    // Every message of a frame is needed before this rank can finish it (a position's rays or
    // its skip, a tile), so none arrives for a finished frame.
    std::shared_ptr<FrameState> state = frame_state(m.frame);
    if (!state && (failed_.load() || transport_.job_failed())) return;  // a failed frame's
    TESSERA_CHECK(state != nullptr, "rank {}: a message for finished frame {} from rank {}",
                  transport_.rank(), m.frame, m.source_rank);
    FrameState& s = *state;
    switch (m.kind) {
        case MessageKind::Cancel: {
            std::lock_guard lock(s.mutex);
            skip_local(s, m.tile, m.positions());
            return;
        }
        case MessageKind::Continue: {
            {
                std::lock_guard lock(s.mutex);
                if (!s.planned) {
                    s.early.push_back(std::move(m));
                    return;
                }
            }
            continue_chain(s, std::move(m));
            return;
        }
        case MessageKind::Tile:
        case MessageKind::TilePlaced:
            add_tile(s, std::move(m));
            return;
        default:
            TESSERA_CHECK(false, "rank {}: a {} message from rank {} for the task scheme",
                          transport_.rank(), static_cast<int>(m.kind), m.source_rank);
    }
}

}  // namespace tessera::composite
