#include "composite/bsp_renderer.h"

#include "composite/blend.h"
#include "composite/block_ranges.h"
#include "composite/plan.h"
#include "composite/visibility.h"
#include "render/block_renderer.h"
#include "runtime/check.h"

#include <atomic>
#include <chrono>
#include <cstring>
#include <stdexcept>
#include <tuple>

namespace tessera::composite {

using render::PartialImage;
using render::Rect;

// What has arrived for one frame, from any rank, possibly before this rank started it.
struct BspRenderer::Inbox {
    Images images;  // direct send: (tile, position) -> image, at the tile's compositor
    Pieces pieces;  // binary swap: (tile, participant, round) -> pieces
    std::vector<Message> tiles;  // finished tiles and TilePlaced notices (output rank)
};

namespace {

// The pixels of `image` inside `region` (an empty rect if none).
PartialImage crop(const PartialImage& image, const Rect& region) {
    const Rect r = render::intersect(image.rect, region);
    PartialImage out(r);
    for (int y = r.y0; y < r.y1; ++y) {
        std::memcpy(out.row(y), image.row(y) + (r.x0 - image.rect.x0) * 4,
                    static_cast<size_t>(r.width()) * 4 * sizeof(float));
    }
    return out;
}

// Halves of `r` along its longer side (the second may be empty for a 1-pixel side).
std::pair<Rect, Rect> split(const Rect& r) {
    if (r.width() >= r.height()) {
        const int mid = r.x0 + r.width() / 2;
        return {{r.x0, r.y0, mid, r.y1}, {mid, r.y0, r.x1, r.y1}};
    }
    const int mid = r.y0 + r.height() / 2;
    return {{r.x0, r.y0, r.x1, mid}, {r.x0, mid, r.x1, r.y1}};
}

// The subtree [g, g + m) of the plan, merged at level ceil(log2 m): returns its participants
// (in a fixed order, so that two full subtrees of one size pair up index by index) with regions.
std::vector<std::pair<int, Rect>> build(int g, int m, const Rect& region, SwapSchedule& out) {
    if (m == 1) return {{g, region}};
    const int k = plan_height(m);
    const int half = 1 << (k - 1);
    std::vector<std::pair<int, Rect>> left = build(g, half, region, out);
    std::vector<std::pair<int, Rect>> right = build(g + half, m - half, region, out);
    auto& transfers = out.transfers[static_cast<size_t>(k - 1)];
    auto& steps = out.steps[static_cast<size_t>(k - 1)];
    if (m == 2 * half) {  // two full subtrees: swap halves pairwise
        std::vector<std::pair<int, Rect>> active;
        std::vector<std::pair<int, Rect>> right_active;
        for (size_t i = 0; i < left.size(); ++i) {
            const auto [l, lr] = left[i];
            const int r = right[i].first;
            const auto [a, b] = split(lr);
            transfers.push_back({r, l, a});
            transfers.push_back({l, r, b});
            steps.push_back({l, SwapSchedule::Role::Front, a});
            steps.push_back({r, SwapSchedule::Role::Back, b});
            active.push_back({l, a});
            right_active.push_back({r, b});
        }
        active.insert(active.end(), right_active.begin(), right_active.end());
        return active;
    }
    // The right subtree is smaller: it sends each left participant the pixels of its region.
    for (const auto& [r, rr] : right) {
        for (const auto& [l, lr] : left) transfers.push_back({r, l, render::intersect(lr, rr)});
        steps.push_back({r, SwapSchedule::Role::Retire, Rect{}});
    }
    for (const auto& [l, lr] : left) steps.push_back({l, SwapSchedule::Role::Merge, lr});
    return left;
}

}  // namespace

SwapSchedule swap_schedule(int n, Rect tile) {
    SwapSchedule s;
    s.rounds = plan_height(n);
    s.transfers.resize(static_cast<size_t>(s.rounds));
    s.steps.resize(static_cast<size_t>(s.rounds));
    if (n > 0) s.final_regions = build(0, n, tile, s);
    return s;
}

PartialImage composite_plan(std::vector<PartialImage>& images) {
    const int n = static_cast<int>(images.size());
    TESSERA_CHECK(n > 0, "composite_plan() of no images");
    for (int p = n - 1; p >= 0; --p) {
        const PlanNode node = plan_node(n, p);
        for (int s = 1; s <= node.num_receives; ++s)
            blend_under(images[static_cast<size_t>(p)],
                        images[static_cast<size_t>(step_sender(p, s))]);
    }
    return std::move(images[0]);
}

// Atomic counts of a frame's work (tasks of several tiles add to them at once).
struct BspRenderer::Counters {
    std::atomic<std::int64_t> samples{0}, renders{0}, steps{0};
};

BspRenderer::BspRenderer(render::BlockLayout layout, Holdings holdings,
                         std::vector<render::BlockData> local_blocks, Transport& transport,
                         runtime::Scheduler& scheduler, const render::EmbreeDevice& device,
                         Scheme scheme, int output_rank)
    : scheme_(scheme),
      layout_(std::move(layout)),
      holdings_(std::move(holdings)),
      transport_(transport),
      scheduler_(scheduler),
      device_(device),
      output_rank_(output_rank) {
    TESSERA_CHECK(scheme == Scheme::BspDirectSend || scheme == Scheme::BspBinarySwap,
                  "BspRenderer for scheme {}", to_string(scheme));
    const int group = summary_group(layout_);
    std::map<std::int32_t, BlockSummary> mine;
    for (render::BlockData& b : local_blocks) {
        TESSERA_CHECK(holdings_.holds(transport_.rank(), b.extent.id),
                      "block {} handed to rank {}, which does not hold it", b.extent.id,
                      transport_.rank());
        if (holdings_.owners()[static_cast<size_t>(b.extent.id)] == transport_.rank())
            mine[b.extent.id] = summarize(b, group);
        local_.emplace(b.extent.id, std::move(b));
    }
    std::vector<BlockSummary> all = exchange_block_summaries(transport_, mine, layout_, group);
    ranges_ = ranges_of(all);
    costs_.emplace(layout_, std::move(all), group);
    transport_.set_handler([this](Message&& m) { on_message(std::move(m)); });
}

BspRenderer::~BspRenderer() { transport_.clear_handler(); }

void BspRenderer::deliver(Message&& m, int dest) {
    if (dest == transport_.rank()) {
        m.source_rank = transport_.rank();
        on_message(std::move(m));
    } else {
        transport_.send(dest, std::move(m));
    }
}

int BspRenderer::owner(const FramePlan& plan, size_t tile, int position) const {
    TESSERA_DCHECK(assignment_.rank.size() == plan.orders.size(), "assignment of another plan");
    return assignment_.rank[tile][static_cast<size_t>(position)];
}

std::int64_t BspRenderer::binary_swap(int frame, const FramePlan& plan, Images& held,
                                      Counters& counts) {
    std::vector<SwapSchedule> plans;
    int rounds = 0;
    for (size_t t = 0; t < plan.tiles.size(); ++t) {
        plans.push_back(swap_schedule(static_cast<int>(plan.orders[t].size()), plan.tiles[t]));
        rounds = std::max(rounds, plans.back().rounds);
    }
    for (int k = 1; k <= rounds; ++k) swap_round(frame, k, plan, plans, held, counts);
    // The final regions to the output rank.
    std::int64_t pieces = 0;
    for (size_t t = 0; t < plan.tiles.size(); ++t) {
        pieces += static_cast<std::int64_t>(plans[t].final_regions.size());
        for (const auto& [q, region] : plans[t].final_regions) {
            if (owner(plan, t, q) != transport_.rank()) continue;
            deliver(Message::tile_image(frame, static_cast<int>(t),
                                        crop(held[{static_cast<int>(t), q}], region)),
                    output_rank_);
        }
    }
    return pieces;
}

namespace {

// One participant's step of a binary-swap round: `h` is its image, `in` what it received.
void swap_step(const SwapSchedule::Step& st, PartialImage& h, std::vector<PartialImage>& in) {
    switch (st.role) {
        case SwapSchedule::Role::Front: {
            PartialImage front = crop(h, st.keep);
            for (const PartialImage& back : in) blend_under(front, back);
            h = std::move(front);
            break;
        }
        case SwapSchedule::Role::Back: {
            TESSERA_CHECK_EQ(in.size(), 1u, "binary swap: front pieces of a back half");
            PartialImage front = std::move(in[0]);
            blend_under(front, crop(h, st.keep));
            h = std::move(front);
            break;
        }
        case SwapSchedule::Role::Merge:
            for (const PartialImage& back : in) blend_under(h, back);
            break;
        case SwapSchedule::Role::Retire:
            h = PartialImage{};
            break;
    }
}

}  // namespace

void BspRenderer::swap_round(int frame, int k, const FramePlan& plan,
                             const std::vector<SwapSchedule>& plans, Images& held,
                             Counters& counts) {
    const int rank = transport_.rank();
    // Send every piece of this round first (from the images as they were after round k-1).
    std::int64_t expected = 0;
    for (size_t t = 0; t < plan.tiles.size(); ++t) {
        if (k > plans[t].rounds) continue;
        for (const SwapSchedule::Transfer& x : plans[t].transfers[static_cast<size_t>(k - 1)]) {
            if (owner(plan, t, x.to) == rank) ++expected;
            if (owner(plan, t, x.from) != rank) continue;
            deliver(Message::swap_piece(frame, static_cast<int>(t), {x.to, k},
                                        crop(held[{static_cast<int>(t), x.from}], x.region)),
                    owner(plan, t, x.to));
        }
    }
    // Pieces of later rounds may already be here; count only this round's.
    wait_for(frame, [&](Inbox& box) {
        std::int64_t n = 0;
        for (const auto& [key, v] : box.pieces) {
            n += std::get<2>(key) == k ? static_cast<std::int64_t>(v.size()) : 0;
        }
        return n >= expected;
    });
    Pieces got;
    {
        std::lock_guard lock(mutex_);
        auto& pieces = inbox(frame).pieces;
        for (auto it = pieces.begin(); it != pieces.end();) {
            if (std::get<2>(it->first) != k) {
                ++it;
                continue;
            }
            got.emplace(it->first, std::move(it->second));
            it = pieces.erase(it);
        }
    }
    // Every participant of mine does its step of this round (tiles in parallel). The entries of
    // `held` and `got` that the tasks use are made first: the tasks then only look them up
    // (std::map nodes are stable), each its own tile's.
    std::vector<std::pair<size_t, std::vector<SwapSchedule::Step>>> work;
    for (size_t t = 0; t < plan.tiles.size(); ++t) {
        if (k > plans[t].rounds) continue;
        std::vector<SwapSchedule::Step> mine;
        for (const SwapSchedule::Step& st : plans[t].steps[static_cast<size_t>(k - 1)]) {
            if (owner(plan, t, st.participant) != rank) continue;
            mine.push_back(st);
            held[{static_cast<int>(t), st.participant}];
            got[{static_cast<int>(t), st.participant, k}];
        }
        if (!mine.empty()) work.emplace_back(t, std::move(mine));
    }
    runtime::TaskGroup group;
    for (const auto& [t, mine] : work) {
        runtime::TaskInfo info{
            runtime::TaskKind::Composite, frame, static_cast<int>(t), -1, 0, false};
        scheduler_.spawn(group, info, [&, t = t, k, mine = mine] {
            for (const SwapSchedule::Step& st : mine) {
                swap_step(st, held.at({static_cast<int>(t), st.participant}),
                          got.at({static_cast<int>(t), st.participant, k}));
            }
        });
        counts.steps += static_cast<std::int64_t>(mine.size());
    }
    group.wait();
}

int BspRenderer::num_empty_blocks(const FrameSettings& settings) const {
    return count_empty_blocks(ranges_, settings.transfer_function, settings.step_world);
}

void BspRenderer::wait_for(int frame, const std::function<bool(Inbox&)>& done) {
    std::unique_lock lock(mutex_);
    while (!done(inbox(frame))) {
        if (transport_.job_failed()) throw std::runtime_error("the job failed on another rank");
        cv_.wait_for(lock, std::chrono::milliseconds(50));
    }
}

BspRenderer::Inbox& BspRenderer::inbox(int frame) {
    auto& slot = inboxes_[frame];
    if (!slot) slot = std::make_unique<Inbox>();
    return *slot;
}

void BspRenderer::on_message(Message&& m) {
    std::lock_guard lock(mutex_);
    Inbox& box = inbox(m.frame);
    switch (m.kind) {
        case MessageKind::SwapPiece:
            box.pieces[{m.tile, m.swap().participant, m.swap().round}].push_back(
                std::move(m.image));
            break;
        case MessageKind::BlockImage:
            box.images[{m.tile, m.block().position}] = std::move(m.image);
            break;
        case MessageKind::Tile:
        case MessageKind::TilePlaced:  // the pixels are in the window
            box.tiles.push_back(std::move(m));
            break;
        default:
            TESSERA_CHECK(false, "rank {}: a {} message from rank {} for a bulk-synchronous scheme",
                          transport_.rank(), static_cast<int>(m.kind), m.source_rank);
    }
    cv_.notify_all();
}

BspRenderer::Images BspRenderer::render_all(int frame, const FramePlan& plan,
                                            const FrameSettings& fs, Counters& counts) {
    Images rendered;
    std::mutex rendered_mutex;
    runtime::TaskGroup group;
    render::MarchParams params;
    params.step_world = fs.step_world;
    params.termination_alpha = fs.termination_alpha;
    params.simd = fs.simd;
    params.shading = render::make_shading(fs.shading, plan.view.forward());
    for (size_t t = 0; t < plan.tiles.size(); ++t) {
        for (size_t p = 0; p < plan.orders[t].size(); ++p) {
            const std::int32_t block = plan.orders[t][p];
            if (owner(plan, t, static_cast<int>(p)) != transport_.rank()) continue;
            std::unique_ptr<render::BlockAccel>& accel = accels_[block];
            if (fs.skip_empty_space && !accel) {
                accel =
                    std::make_unique<render::BlockAccel>(device_, local_.at(block), table_.lut());
            }
            runtime::TaskInfo info{
                runtime::TaskKind::Render, frame, static_cast<int>(t), block, 0, false};
            scheduler_.spawn(group, info, [&, t, p, block, a = accel.get()] {
                render::MarchStats st;
                PartialImage image = render::march_block(
                    local_.at(block), fs.skip_empty_space ? a : nullptr, plan.view,
                    plan.rect(static_cast<int>(t), block), table_.lut(), params, st);
                counts.samples += st.samples;
                ++counts.renders;
                std::lock_guard lock(rendered_mutex);
                rendered[{static_cast<int>(t), static_cast<int>(p)}] = std::move(image);
            });
        }
    }
    group.wait();
    return rendered;
}

std::int64_t BspRenderer::direct_send(int frame, const FramePlan& plan, Images& rendered,
                                      Counters& counts) {
    const int rank = transport_.rank(), ranks = transport_.num_ranks();
    // Every image to its tile's compositor; wait for all images of my tiles.
    std::int64_t expected = 0;
    for (size_t t = 0; t < plan.tiles.size(); ++t) {
        if (static_cast<int>(t) % ranks == rank)
            expected += static_cast<std::int64_t>(plan.orders[t].size());
    }
    for (auto& [key, image] : rendered) {
        deliver(Message::block_image(frame, key.first, {key.second}, std::move(image)),
                key.first % ranks);
    }
    wait_for(frame,
             [&](Inbox& box) { return static_cast<std::int64_t>(box.images.size()) >= expected; });
    // Composite my tiles (in parallel) and send them to the output rank.
    Images mine;
    {
        std::lock_guard lock(mutex_);
        mine.swap(inbox(frame).images);
    }
    runtime::TaskGroup group;
    for (size_t t = 0; t < plan.tiles.size(); ++t) {
        if (static_cast<int>(t) % ranks != rank || plan.orders[t].empty()) continue;
        runtime::TaskInfo info{
            runtime::TaskKind::Composite, frame, static_cast<int>(t), -1, 0, false};
        std::vector<PartialImage> images(plan.orders[t].size());
        for (size_t p = 0; p < images.size(); ++p) {
            images[p] = std::move(mine.at({static_cast<int>(t), static_cast<int>(p)}));
        }
        scheduler_.spawn(group, info, [&, t, images = std::move(images)]() mutable {
            counts.steps += static_cast<std::int64_t>(images.size()) - 1;
            deliver(Message::tile_image(frame, static_cast<int>(t), composite_plan(images)),
                    output_rank_);
        });
    }
    group.wait();
    std::int64_t pieces = 0;
    for (const auto& order : plan.orders) pieces += !order.empty();
    return pieces;
}

void BspRenderer::assemble(int frame, const FramePlan& plan, std::int64_t pieces) {
    // Binary swap's tiles arrive in pieces (each the part of one region with pixels): the tiles
    // are zeroed first. Direct send's come whole.
    const OutputFrame::Part part =
        scheme_ == Scheme::BspBinarySwap ? OutputFrame::Part::Piece : OutputFrame::Part::Whole;
    if (part == OutputFrame::Part::Piece) {
        for (size_t t = 0; t < plan.tiles.size(); ++t) output_.clear(static_cast<int>(t));
    }
    std::int64_t copied = 0;
    wait_for(frame, [&](Inbox& box) {
        for (const Message& m : box.tiles) {
            if (m.kind == MessageKind::TilePlaced) {
                output_.placed(m.tile, m.image.rect, part);
            } else {
                output_.copy(m.tile, m.image, part);
            }
        }
        copied += static_cast<std::int64_t>(box.tiles.size());
        box.tiles.clear();
        return copied >= pieces;
    });
}

FrameResult BspRenderer::render_frame(int frame, const FrameSettings& settings,
                                      const FrameSettings*) {
    // The task scheme's tiles for the same frame (finer when balancing needs them).
    const FrameSettings fs =
        holdings_.can_balance() ? tiles_for_balance(settings, transport_.num_ranks()) : settings;
    const auto start = std::chrono::steady_clock::now();
    const FrameScope scope(transport_);
    if (table_.update(fs.transfer_function, fs.step_world)) {
        accels_.clear();
        costs_->set_table(table_.lut());
    }
    FramePlan plan(layout_, ranges_, table_.lut(), fs);
    // The task scheme's assignment (and tiles) for the same frame: the baselines balance alike,
    // measured shares included.
    const std::vector<double>* shares = feedback_.shares_for(transport_, frame, fs, holdings_);
    assignment_ = assign_frame(plan, holdings_, transport_.num_ranks(), *costs_, fs, shares);
    const bool output = transport_.rank() == output_rank_;
    if (output) output_.open(transport_, frame, fs.width, fs.height, plan.tiles);
    Counters counts;
    const auto render_start = std::chrono::steady_clock::now();
    Images rendered = render_all(frame, plan, fs, counts);
    // The render phase keeps every worker busy until its end: its wall time is per worker.
    const double render_seconds =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - render_start).count();
    const std::int64_t pieces = scheme_ == Scheme::BspBinarySwap
                                    ? binary_swap(frame, plan, rendered, counts)
                                    : direct_send(frame, plan, rendered, counts);
    FrameResult result;
    if (output) {
        assemble(frame, plan, pieces);
        result.rgba = output_.close();
    }
    {
        std::lock_guard lock(mutex_);
        inboxes_.erase(frame);
    }
    result.stats.samples = counts.samples.load();
    result.stats.render_tasks = counts.renders.load();
    result.stats.composite_steps = counts.steps.load();
    plan.count(result.stats);
    result.stats.tiles_split = assignment_.tiles_split;
    result.stats.estimated_cost = assignment_.cost[static_cast<size_t>(transport_.rank())];
    if (shares) feedback_.report(transport_, frame, render_seconds, result.stats.estimated_cost);
    result.stats.seconds =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    return result;
}

}  // namespace tessera::composite
