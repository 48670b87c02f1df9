// FrameRenderer's set-up and its blocks (composite/frame_renderer.h): the in-situ and offline
// constructors, the exchange of value ranges, the transfer-function lookup table, and the
// offline prefetch for the next frame. The frame's task graph is in frame_renderer.cpp.

#include "composite/frame_renderer.h"

#include "composite/block_ranges.h"

#include "composite/visibility.h"
#include "runtime/check.h"
#include "runtime/input_error.h"
#include "runtime/log.h"

#include <algorithm>

namespace tessera::composite {

using runtime::TaskInfo;
using runtime::TaskKind;

FrameRenderer::FrameRenderer(render::BlockLayout layout, Holdings holdings, Transport& transport,
                             runtime::Scheduler& scheduler, const render::EmbreeDevice& device,
                             int output_rank, int first_frame)
    : layout_(std::move(layout)),
      holdings_(std::move(holdings)),
      transport_(transport),
      scheduler_(scheduler),
      device_(device),
      output_rank_(output_rank),
      finished_below_(first_frame) {
    TESSERA_CHECK_EQ(static_cast<std::int32_t>(holdings_.owners().size()), layout_.num_blocks(),
                     "owners against blocks");
    TESSERA_CHECK(!holdings_.can_balance() || holdings_.ranks() == transport_.num_ranks(),
                  "holdings for {} ranks on {}", holdings_.ranks(), transport_.num_ranks());
}

FrameRenderer::FrameRenderer(render::BlockLayout layout, Holdings holdings,
                             std::vector<render::BlockData> local_blocks, Transport& transport,
                             runtime::Scheduler& scheduler, const render::EmbreeDevice& device,
                             int output_rank, int first_frame)
    : FrameRenderer(std::move(layout), std::move(holdings), transport, scheduler, device,
                    output_rank, first_frame) {
    std::vector<std::int32_t> handed;
    for (const render::BlockData& block : local_blocks) handed.push_back(block.extent.id);
    std::sort(handed.begin(), handed.end());
    TESSERA_CHECK(handed == holdings_.held_by(transport_.rank()),
                  "rank {} was handed {} blocks, not the {} it holds", transport_.rank(),
                  handed.size(), holdings_.held_by(transport_.rank()).size());
    cache_ = std::make_unique<BlockCache>(std::move(local_blocks));
    exchange_summaries();
}

FrameRenderer::FrameRenderer(render::BlockLayout layout, Holdings holdings,
                             const render::VolumeSource& source, std::int64_t max_block_memory,
                             Transport& transport, runtime::Scheduler& scheduler,
                             const render::EmbreeDevice& device, int output_rank, int first_frame,
                             bool node_shared)
    : FrameRenderer(std::move(layout), std::move(holdings), transport, scheduler, device,
                    output_rank, first_frame) {
    const std::vector<std::int32_t> mine = holdings_.held_by(transport_.rank());
    if (max_block_memory > 0 && scheduler_.num_io_workers() == 0) {
        // A load waiting for room would hold a render worker, and with every worker waiting no
        // render could finish to make room.
        throw InputError(
            fmt::format("runtime.max_block_memory = {} bytes needs runtime.io_threads >= 1: loads "
                        "that wait for memory must not occupy the render threads",
                        max_block_memory));
    }
    cache_ = std::make_unique<BlockCache>(source, layout_, mine, max_block_memory);
    // Where a block may be resident on two ranks of the node (every rank decides alike); the
    // first frame decides whether the bound needs it (share_cache).
    share_pending_ = max_block_memory > 0 && node_shared && transport_.node_ranks().size() > 1 &&
                     holdings_.replication() > 1;
    if (max_block_memory > 0 && holdings_.replication() == transport_.num_ranks()) {
        // Every rank may read every block: cut each frame so that no rank's part must be read
        // again every frame, where the bound allows that (assign_work).
        std::vector<std::int64_t> bytes(static_cast<size_t>(layout_.num_blocks()));
        for (std::int32_t id = 0; id < layout_.num_blocks(); ++id) {
            bytes[static_cast<size_t>(id)] =
                render::block_memory_bytes(layout_.extent(id), layout_.volume().type);
        }
        holdings_.bound_residency(max_block_memory, std::move(bytes));
    }
    exchange_summaries();
}

void FrameRenderer::exchange_summaries() {
    std::vector<std::int32_t> owned;
    for (std::int32_t id = 0; id < layout_.num_blocks(); ++id) {
        if (holdings_.owners()[static_cast<size_t>(id)] == transport_.rank()) owned.push_back(id);
    }
    const int group = summary_group(layout_);
    std::vector<BlockSummary> all = exchange_block_summaries(
        transport_, cache_->summaries(owned, group, scheduler_), layout_, group);
    ranges_ = ranges_of(all);
    costs_.emplace(layout_, std::move(all), group);
    transport_.set_handler([this](Message&& message) { on_message(std::move(message)); });
}

void FrameRenderer::share_cache(const FrameSettings& settings) {
    share_pending_ = false;
    // Shared memory has 4 KiB pages here (shmem THP is off by default), private blocks huge
    // ones: rendering from the node's memory took ~10 % longer on jet1024 where every block fit
    // each rank (np 2, 768 MiB). So the caches share only where the bound is short of the
    // blocks the transfer function leaves non-empty, which is where a thief may lack room.
    const render::TransferLut lut(settings.transfer_function, settings.step_world);
    std::int64_t needed = 0;
    for (std::int32_t id = 0; id < layout_.num_blocks(); ++id) {
        const render::ValueRange& r = ranges_[static_cast<size_t>(id)];
        if (!lut.is_transparent(r.min, r.max))
            needed += render::block_memory_bytes(layout_.extent(id), layout_.volume().type);
    }
    const std::vector<int> node = transport_.node_ranks();
    if (needed <= cache_->max_bytes()) {
        logger("composite")
            ->debug(
                "rank {}: block cache not shared: the bound holds all {} MiB of non-empty "
                "blocks",
                transport_.rank(), needed >> 20);
        return;
    }
    // The blocks the set-up kept (read for their ranges) go first: the part is mapped whole,
    // and with them beside it a rank would hold twice its bound for a moment. The frame reads
    // them again.
    cache_->drop_resident();
    // Collective over all ranks (each node's together; every rank decides alike).
    const std::size_t part = BlockCache::node_part_bytes(layout_, cache_->max_bytes());
    std::unique_ptr<NodeMemory> memory = transport_.allocate_node_memory(part);
    if (!memory) return;
    const auto self = std::find(node.begin(), node.end(), transport_.rank()) - node.begin();
    cache_->share_node(std::move(memory), static_cast<int>(self), static_cast<int>(node.size()),
                       layout_);
    logger("composite")
        ->debug("rank {}: block cache shared by the {} ranks of its node ({} MiB part)",
                transport_.rank(), node.size(), part >> 20);
}

bool FrameRenderer::cache_shared() const { return cache_->node_shared(); }

FrameRenderer::~FrameRenderer() {
    stop_prefetch();
    transport_.clear_handler();
}

int FrameRenderer::num_empty_blocks(const FrameSettings& settings) const {
    return count_empty_blocks(ranges_, settings.transfer_function, settings.step_world);
}

void FrameRenderer::prepare_blocks(const FrameSettings& settings) {
    // Hulls are rebuilt on first use with the new classification.
    if (table_.update(settings.transfer_function, settings.step_world)) {
        cache_->reset_accels();
        costs_->set_table(table_.lut());
    }
}

namespace {

// I/O lane keys: a frame's demand loads (keys below 2^32, the tiles' schedule) go first, then the
// prefetches of the frame's blocks, then those of the next frame's, nearest the camera first,
// then the blocks of the tiles this rank may steal next frame, in the order it would take them.
constexpr std::int64_t kThisFrameKey = std::int64_t(1) << 32;
constexpr std::int64_t kNextFrameKey = std::int64_t(1) << 33;
constexpr std::int64_t kStealKey = kThisFrameKey + kNextFrameKey;

// Offline, the share of each other rank's estimated cost in the next frame whose tiles (those
// it reaches last) this rank reads ahead, so that they can be stolen: a thief takes only tiles
// whose blocks are resident on it (frame_renderer.cpp), and the ranks' busy times differ by up
// to ~30 % of a frame on a noisy host, so a quarter of the holder's work covers what stealing
// must move.
constexpr double kStealReadAhead = 0.25;

}  // namespace

void FrameRenderer::prefetch_frame(const FramePlan& plan, const Assignment& assignment,
                                   const FrameSettings& settings) {
    if (!cache_->offline()) return;
    std::vector<std::pair<std::int64_t, std::int32_t>> wanted;  // (key, block)
    // The next frame's hulls are built with the reads only under this frame's lookup table.
    bool next_hulls = false;
    auto keep =
        std::make_shared<std::vector<bool>>(static_cast<size_t>(layout_.num_blocks()), false);
    // This frame's blocks: those of the positions this rank renders.
    const int rank = transport_.rank();
    auto mark_assigned = [&](const FramePlan& p, const Assignment& a, std::vector<bool>& mark) {
        for (size_t t = 0; t < p.orders.size(); ++t) {
            for (size_t q = 0; q < p.orders[t].size(); ++q) {
                if (a.rank[t][q] == rank) mark[static_cast<size_t>(p.orders[t][q])] = true;
            }
        }
    };
    mark_assigned(plan, assignment, *keep);
    const render::Index3 camera = camera_block(layout_, settings.camera.position);
    for (std::int32_t id : cache_->ids()) {
        if (!(*keep)[static_cast<size_t>(id)]) continue;
        wanted.emplace_back(kThisFrameKey + manhattan_distance(layout_, camera, id), id);
    }
    // The next frame's: those of the positions this rank will render then, under the next
    // transfer function if it is the current one (otherwise every visible block held here
    // counts, which at worst reads a few extra). They take only room this frame's blocks leave,
    // the blocks read ahead for this frame's steals included (those only this frame's own reads
    // may evict).
    auto next_keep = std::make_shared<std::vector<bool>>(*keep);
    if (steals(settings, assignment)) {
        for (std::int32_t id : steal_read_ahead(plan, assignment))
            (*next_keep)[static_cast<size_t>(id)] = true;
    }
    std::vector<bool> queued(*keep);  // blocks in `wanted`
    std::shared_ptr<std::vector<bool>> steal_keep;
    if (next_settings_) {
        const FrameSettings next = holdings_.can_balance()
                                       ? tiles_for_balance(*next_settings_, transport_.num_ranks())
                                       : *next_settings_;
        std::vector<bool> next_blocks(static_cast<size_t>(layout_.num_blocks()), false);
        std::vector<std::int32_t> steal_blocks;
        if (table_.matches(next.transfer_function, next.step_world)) {
            next_hulls = next.skip_empty_space;
            FramePlan next_plan(layout_, ranges_, table_.lut(), next);
            const Assignment next_assignment = assign_frame(
                next_plan, holdings_, transport_.num_ranks(), *costs_, next, feedback_.current());
            mark_assigned(next_plan, next_assignment, next_blocks);
            if (steals(next, next_assignment))
                steal_blocks = steal_read_ahead(next_plan, next_assignment);
        } else {
            // Another transfer function: its plan is not known yet; this rank's own visible
            // blocks (with every block on every rank, all of them would be read).
            const render::CameraView view(next.camera, next.width, next.height);
            for (std::int32_t id : cache_->ids()) {
                next_blocks[static_cast<size_t>(id)] =
                    holdings_.owners()[static_cast<size_t>(id)] == rank &&
                    !view.footprint(layout_.extent(id).world).empty();
            }
        }
        const render::Index3 next_camera = camera_block(layout_, next.camera.position);
        for (std::int32_t id : cache_->ids()) {
            if (!next_blocks[static_cast<size_t>(id)] || queued[static_cast<size_t>(id)]) continue;
            (*next_keep)[static_cast<size_t>(id)] = true;
            queued[static_cast<size_t>(id)] = true;
            wanted.emplace_back(kNextFrameKey + manhattan_distance(layout_, next_camera, id), id);
        }
        // Last, what it may steal: these evict neither frame's blocks, nor this frame's
        // read-ahead, nor each other, and are read cold (BlockCache::prefetch): any read of a
        // block this rank uses evicts them first.
        steal_keep = std::make_shared<std::vector<bool>>(*next_keep);
        std::int64_t place = 0;
        for (std::int32_t id : steal_blocks) {
            (*steal_keep)[static_cast<size_t>(id)] = true;
            if (queued[static_cast<size_t>(id)]) continue;
            queued[static_cast<size_t>(id)] = true;
            wanted.emplace_back(kStealKey + place++, id);
        }
    }
    std::stable_sort(wanted.begin(), wanted.end());
    const std::function<void(std::int32_t)> this_hull = hull_builder(settings);
    const std::function<void(std::int32_t)> next_hull =
        next_hulls ? hull_builder(*next_settings_) : std::function<void(std::int32_t)>{};
    std::lock_guard lock(prefetch_mutex_);
    for (const auto& [key, id] : wanted) {
        if (cache_->is_resident(id)) {
            // Read cold for a steal, and this rank's own now: evicted like the blocks it uses.
            if (key < kStealKey) cache_->warm(id);
            continue;
        }
        // A block its holder has in memory on this node is borrowed when stolen, not read.
        if (key >= kStealKey && cache_->node_shared() && cache_->on_node(id)) continue;
        auto keep_set = key < kNextFrameKey ? keep : key < kStealKey ? next_keep : steal_keep;
        const auto& hull = key < kNextFrameKey ? this_hull : next_hull;
        // What it may steal is evicted first, before any block this rank used.
        const bool cold = key >= kStealKey;
        TaskInfo info{TaskKind::Prefetch, -1, -1, id, key, true};
        prefetch_tasks_.push_back(
            scheduler_.spawn(prefetch_group_, info, [this, id = id, keep_set, hull, cold] {
                if (prefetch_stop_.load()) return;
                try {
                    cache_->prefetch(id, *keep_set, hull, cold);
                } catch (const std::exception& e) {
                    // The frame that needs the block reads it again and reports the error there.
                    logger("composite")->debug("prefetch of block {} failed: {}", id, e.what());
                } catch (...) {
                    logger("composite")->debug("prefetch of block {} failed", id);
                }
            }));
    }
}

std::vector<std::int32_t> FrameRenderer::steal_read_ahead(const FramePlan& plan,
                                                          const Assignment& assignment) const {
    const int rank = transport_.rank();
    const std::vector<int> tiles =
        stealable_tiles(plan, assignment, holdings_, rank, transport_.claim_slots(),
                        tile_schedule(plan, assignment));
    // Per holder, its tiles (those it reaches last first) up to kStealReadAhead of its cost.
    std::vector<double> budget(assignment.cost.size());
    for (size_t r = 0; r < budget.size(); ++r) budget[r] = kStealReadAhead * assignment.cost[r];
    std::vector<std::int32_t> blocks;
    for (int t : tiles) {
        double& left = budget[size_t(assignment.rank[size_t(t)][0])];
        if (left <= 0) continue;
        left -= assignment.tile_cost[size_t(t)];
        const std::vector<std::int32_t>& order = plan.orders[size_t(t)];
        blocks.insert(blocks.end(), order.begin(), order.end());
    }
    return blocks;
}

std::function<void(std::int32_t)> FrameRenderer::hull_builder(const FrameSettings& settings) {
    if (!settings.skip_empty_space) return {};
    // The lookup table stays as it is while reads run: it changes only in prepare_blocks, after
    // stop_prefetch and once the previous frame's tasks (its loads among them) are done.
    return [this](std::int32_t id) { cache_->accel(id, device_, table_.lut()); };
}

void FrameRenderer::wait_for_prefetch() {
    try {
        prefetch_group_.wait();
    } catch (...) {
        // Prefetch tasks catch their own errors; nothing else can fail here.
    }
}

void FrameRenderer::stop_prefetch() {
    prefetch_stop_ = true;
    std::vector<runtime::TaskRef> tasks;
    {
        std::lock_guard lock(prefetch_mutex_);
        tasks.swap(prefetch_tasks_);
    }
    for (const runtime::TaskRef& t : tasks) scheduler_.cancel(t);
    wait_for_prefetch();  // prefetch tasks catch their errors; this never throws
    prefetch_stop_ = false;
}

std::vector<double> FrameRenderer::take_shares(int frame, const FrameSettings& settings) {
    const std::vector<double>* shares =
        feedback_.shares_for(transport_, frame, settings, holdings_);
    return shares ? *shares : std::vector<double>{};
}

}  // namespace tessera::composite
