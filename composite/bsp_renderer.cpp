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
    std::map<std::pair<int, int>, PartialImage> images;  // (tile, position) -> image (compositors)
    std::map<std::tuple<int, int, int>, std::vector<PartialImage>>
        pieces;  // (tile, to, round): swap
    std::int64_t num_pieces = 0;
    std::vector<Message> tiles;  // finished tiles (output rank)
    std::int64_t placed = 0;  // TilePlaced notices (output rank)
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

BspRenderer::BspRenderer(render::BlockLayout layout, std::vector<std::int32_t> owners,
                         std::vector<render::BlockData> local_blocks, Transport& transport,
                         runtime::Scheduler& scheduler, const render::EmbreeDevice& device,
                         BspScheme scheme, int output_rank)
    : scheme_(scheme),
      layout_(std::move(layout)),
      owners_(std::move(owners)),
      transport_(transport),
      scheduler_(scheduler),
      device_(device),
      output_rank_(output_rank) {
    std::map<std::int32_t, render::ValueRange> mine;
    for (render::BlockData& b : local_blocks) {
        mine[b.extent.id] = b.range;
        local_.emplace(b.extent.id, std::move(b));
    }
    ranges_ = exchange_block_ranges(transport_, mine, layout_.num_blocks());
    transport_.set_handler([this](Message&& m) { on_message(std::move(m)); });
}

BspRenderer::~BspRenderer() { transport_.clear_handler(); }

void BspRenderer::deliver(Message&& m, int dest) {
    if (dest == transport_.rank()) {
        on_message(std::move(m));
    } else {
        transport_.send(dest, std::move(m));
    }
}

std::int64_t BspRenderer::binary_swap(int frame, const std::vector<Rect>& tiles,
                                      const std::vector<std::vector<std::int32_t>>& orders,
                                      std::map<std::pair<int, int>, PartialImage>& held,
                                      std::int64_t& steps) {
    const int rank = transport_.rank();
    std::vector<SwapSchedule> plans;
    int rounds = 0;
    for (size_t t = 0; t < tiles.size(); ++t) {
        plans.push_back(swap_schedule(static_cast<int>(orders[t].size()), tiles[t]));
        rounds = std::max(rounds, plans.back().rounds);
    }
    auto owner = [&](size_t t, int position) {
        return owners_[static_cast<size_t>(orders[t][static_cast<size_t>(position)])];
    };
    auto send = [&](int tile, int to, int round, PartialImage&& image, int dest, MessageKind kind) {
        Message m;
        m.kind = kind;
        m.frame = frame;
        m.tile = tile;
        m.position = to;
        m.step = round;
        m.source_rank = rank;
        m.image = std::move(image);
        deliver(std::move(m), dest);
    };
    for (int k = 1; k <= rounds; ++k) {
        // Send every piece of this round first (from the images as they were after round k-1).
        std::int64_t expected = 0;
        for (size_t t = 0; t < tiles.size(); ++t) {
            if (k > plans[t].rounds) continue;
            for (const SwapSchedule::Transfer& x : plans[t].transfers[static_cast<size_t>(k - 1)]) {
                if (owner(t, x.to) == rank) ++expected;
                if (owner(t, x.from) != rank) continue;
                send(static_cast<int>(t), x.to, k,
                     crop(held[{static_cast<int>(t), x.from}], x.region), owner(t, x.to),
                     MessageKind::Composite);
            }
        }
        std::map<std::tuple<int, int, int>, std::vector<PartialImage>> got;
        // Pieces of later rounds may already be here; count only this round's.
        wait_for(frame, [&](Inbox& box) {
            std::int64_t n = 0;
            for (const auto& [key, v] : box.pieces)
                n += std::get<2>(key) == k ? static_cast<std::int64_t>(v.size()) : 0;
            return n >= expected;
        });
        {
            std::lock_guard lock(mutex_);
            auto& pieces = inbox(frame).pieces;
            for (auto it = pieces.begin(); it != pieces.end();) {
                if (std::get<2>(it->first) == k) {
                    got.emplace(it->first, std::move(it->second));
                    it = pieces.erase(it);
                } else {
                    ++it;
                }
            }
        }
        // Composite: every participant of mine does its step of this round (tiles in parallel).
        // The entries of `held` and `got` that the tasks use are made first: the tasks then only
        // look them up (std::map nodes are stable), each its own tile's.
        std::vector<std::pair<size_t, std::vector<SwapSchedule::Step>>> work;
        for (size_t t = 0; t < tiles.size(); ++t) {
            if (k > plans[t].rounds) continue;
            std::vector<SwapSchedule::Step> mine;
            for (const SwapSchedule::Step& st : plans[t].steps[static_cast<size_t>(k - 1)]) {
                if (owner(t, st.participant) != rank) continue;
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
                    PartialImage& h = held.at({static_cast<int>(t), st.participant});
                    std::vector<PartialImage>& in =
                        got.at({static_cast<int>(t), st.participant, k});
                    switch (st.role) {
                        case SwapSchedule::Role::Front: {
                            PartialImage front = crop(h, st.keep);
                            for (const PartialImage& back : in) blend_under(front, back);
                            h = std::move(front);
                            break;
                        }
                        case SwapSchedule::Role::Back: {
                            TESSERA_CHECK(in.size() == 1, "binary swap: {} front pieces",
                                          in.size());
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
            });
            steps += static_cast<std::int64_t>(mine.size());
        }
        group.wait();
    }
    // The final regions to the output rank.
    std::int64_t pieces = 0;
    for (size_t t = 0; t < tiles.size(); ++t) {
        pieces += static_cast<std::int64_t>(plans[t].final_regions.size());
        for (const auto& [q, region] : plans[t].final_regions) {
            if (owner(t, q) != rank) continue;
            send(static_cast<int>(t), q, 0, crop(held[{static_cast<int>(t), q}], region),
                 output_rank_, MessageKind::Tile);
        }
    }
    return pieces;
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
    if (m.kind == MessageKind::Composite && m.step > 0) {
        box.pieces[{m.tile, m.position, m.step}].push_back(std::move(m.image));
        ++box.num_pieces;
    } else if (m.kind == MessageKind::Composite) {
        box.images[{m.tile, m.position}] = std::move(m.image);
    } else if (m.kind == MessageKind::Tile) {
        box.tiles.push_back(std::move(m));
    } else if (m.kind == MessageKind::TilePlaced) {
        ++box.placed;
    }
    cv_.notify_all();
}

FrameResult BspRenderer::render_frame(int frame, const FrameSettings& fs) {
    const auto start = std::chrono::steady_clock::now();
    const int rank = transport_.rank(), ranks = transport_.num_ranks();
    if (lut_step_ != fs.step_world ||
        !render::same_transfer_function(lut_tf_, fs.transfer_function)) {
        lut_ = render::TransferLut(fs.transfer_function, fs.step_world);
        lut_tf_ = fs.transfer_function;
        lut_step_ = fs.step_world;
        accels_.clear();
    }
    const render::CameraView view(fs.camera, fs.width, fs.height);
    const std::vector<Rect> tiles = make_tiles(fs.width, fs.height, fs.tile_width, fs.tile_height);
    std::vector<Rect> footprints(static_cast<size_t>(layout_.num_blocks()));
    std::vector<std::int32_t> candidates;
    for (std::int32_t id = 0; id < layout_.num_blocks(); ++id) {
        const render::ValueRange& r = ranges_[static_cast<size_t>(id)];
        if (fs.skip_empty_blocks && lut_.is_transparent(r.min, r.max)) continue;
        footprints[static_cast<size_t>(id)] = view.footprint(layout_.extent(id).world);
        candidates.push_back(id);
    }
    const auto orders = visibility_orders(layout_, footprints, candidates, tiles, fs.tile_width,
                                          fs.tile_height, fs.camera.position);
    float* pixels = nullptr;
    bool window = false;
    if (rank == output_rank_) {
        pixels = transport_.open_frame_buffer(frame, fs.width, fs.height);
        window = pixels != nullptr;
        if (!window) {
            frame_pixels_.assign(static_cast<size_t>(fs.width) * fs.height * 4, 0.0f);
            pixels = frame_pixels_.data();
        }
    }
    FrameResult result;
    std::atomic<std::int64_t> samples{0}, renders{0}, steps{0};

    // Phase 1: render everything this rank owns, then wait.
    std::map<std::pair<int, int>, PartialImage> rendered;
    std::mutex rendered_mutex;
    {
        runtime::TaskGroup group;
        for (size_t t = 0; t < tiles.size(); ++t) {
            for (size_t p = 0; p < orders[t].size(); ++p) {
                const std::int32_t block = orders[t][p];
                if (owners_[static_cast<size_t>(block)] != rank) continue;
                std::unique_ptr<render::BlockAccel>& accel = accels_[block];
                if (fs.skip_empty_space && !accel)
                    accel = std::make_unique<render::BlockAccel>(device_, local_.at(block), lut_);
                runtime::TaskInfo info{
                    runtime::TaskKind::Render, frame, static_cast<int>(t), block, 0, false};
                scheduler_.spawn(group, info, [&, t, p, block, a = accel.get()] {
                    render::MarchStats st;
                    render::MarchParams params{fs.step_world, fs.termination_alpha, fs.simd};
                    PartialImage image = render::march_block(
                        local_.at(block), fs.skip_empty_space ? a : nullptr, view,
                        render::intersect(footprints[static_cast<size_t>(block)], tiles[t]), lut_,
                        params, st);
                    samples += st.samples;
                    ++renders;
                    std::lock_guard lock(rendered_mutex);
                    rendered[{static_cast<int>(t), static_cast<int>(p)}] = std::move(image);
                });
            }
        }
        group.wait();
    }
    std::int64_t tiles_expected = 0;  // pieces of the frame the output rank receives
    if (scheme_ == BspScheme::BinarySwap) {
        std::int64_t swap_steps = 0;
        tiles_expected = binary_swap(frame, tiles, orders, rendered, swap_steps);
        steps += swap_steps;
    } else {
        // Phase 2: every image to its tile's compositor; wait for all images of my tiles.
        std::int64_t expected = 0;
        for (size_t t = 0; t < tiles.size(); ++t) {
            if (static_cast<int>(t) % ranks == rank)
                expected += static_cast<std::int64_t>(orders[t].size());
        }
        for (auto& [key, image] : rendered) {
            const int dest = key.first % ranks;
            Message m;
            m.kind = MessageKind::Composite;
            m.frame = frame;
            m.tile = key.first;
            m.position = key.second;
            m.source_rank = rank;
            m.image = std::move(image);
            deliver(std::move(m), dest);
        }
        wait_for(frame, [&](Inbox& box) {
            return static_cast<std::int64_t>(box.images.size()) >= expected;
        });
        // Phase 3: composite my tiles (in parallel), send them to the output rank; it waits for
        // all.
        std::map<std::pair<int, int>, PartialImage> mine;
        {
            std::lock_guard lock(mutex_);
            mine.swap(inbox(frame).images);
        }
        {
            runtime::TaskGroup group;
            for (size_t t = 0; t < tiles.size(); ++t) {
                if (static_cast<int>(t) % ranks != rank || orders[t].empty()) continue;
                runtime::TaskInfo info{
                    runtime::TaskKind::Composite, frame, static_cast<int>(t), -1, 0, false};
                std::vector<PartialImage> images(orders[t].size());
                for (size_t p = 0; p < images.size(); ++p)
                    images[p] = std::move(mine.at({static_cast<int>(t), static_cast<int>(p)}));
                scheduler_.spawn(group, info, [&, t, images = std::move(images)]() mutable {
                    steps += static_cast<std::int64_t>(images.size()) - 1;
                    Message m;
                    m.kind = MessageKind::Tile;
                    m.frame = frame;
                    m.tile = static_cast<int>(t);
                    m.source_rank = rank;
                    m.image = composite_plan(images);
                    deliver(std::move(m), output_rank_);
                });
            }
            group.wait();
        }
        for (const auto& order : orders) tiles_expected += !order.empty();
    }
    if (rank == output_rank_) {
        std::int64_t copied = 0;
        wait_for(frame, [&](Inbox& box) {
            for (Message& m : box.tiles) {
                const PartialImage& img = m.image;
                for (int y = img.rect.y0; y < img.rect.y1; ++y) {
                    std::memcpy(pixels + (static_cast<size_t>(y) * fs.width + img.rect.x0) * 4,
                                img.row(y),
                                static_cast<size_t>(img.rect.width()) * 4 * sizeof(float));
                }
                ++copied;
            }
            box.tiles.clear();
            return copied + box.placed >= tiles_expected;
        });
        const size_t floats = static_cast<size_t>(fs.width) * fs.height * 4;
        result.rgba.assign(pixels, pixels + floats);
        if (window) transport_.close_frame_buffer(frame);
    }
    {
        std::lock_guard lock(mutex_);
        inboxes_.erase(frame);
    }
    result.stats.samples = samples.load();
    result.stats.render_tasks = renders.load();
    result.stats.composite_steps = steps.load();
    for (const auto& order : orders) {
        result.stats.tiles += !order.empty();
        result.stats.visible_pairs += static_cast<std::int64_t>(order.size());
    }
    result.stats.seconds =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    return result;
}

}  // namespace tessera::composite
