#include "composite/block_cache.h"

#include "composite/detail/block_region.h"

#include "runtime/check.h"
#include "runtime/input_error.h"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <limits>
#include <new>
#include <stdexcept>

namespace tessera::composite {

namespace {

constexpr std::size_t kPage = 4096;
std::size_t round_page(std::size_t n) { return (n + kPage - 1) / kPage * kPage; }

// A part's table word per block: bit 63 resident, bits 32..62 the generation (times made
// resident in that part), bits 0..31 the pins of other ranks' uses.
constexpr std::uint64_t kResident = std::uint64_t(1) << 63;
constexpr std::uint64_t kGenMask = (std::uint64_t(1) << 31) - 1;
std::uint64_t generation_of(std::uint64_t word) { return (word >> 32) & kGenMask; }

// The geometry of every part: the same on every rank of the node. The table (a state word, then
// an offset word, per block), then the space the blocks are placed in: room for any set of
// blocks whose bytes (render::block_memory_bytes) are within the bound, unfragmented (a place
// takes less than 80 bytes more than those: the block's range, and whole cache lines), and no more
// than all blocks take.
struct PartGeometry {
    std::size_t table_bytes = 0;
    std::size_t space_bytes = 0;
    std::size_t bytes() const { return table_bytes + space_bytes; }
};

PartGeometry part_geometry(const render::BlockLayout& layout, std::int64_t max_bytes) {
    TESSERA_CHECK_GT(max_bytes, 0, "a node-shared block cache needs a bound");
    const render::ScalarType type = layout.volume().type;
    std::size_t largest = 0, all = 0;
    std::int64_t smallest = max_bytes;
    for (std::int32_t id = 0; id < layout.num_blocks(); ++id) {
        const std::size_t b = detail::region_of(layout.extent(id), type).bytes();
        largest = std::max(largest, b);
        all += b;
        smallest = std::min(smallest, render::block_memory_bytes(layout.extent(id), type));
    }
    const auto most_blocks = static_cast<std::size_t>(std::min<std::int64_t>(
        layout.num_blocks(), max_bytes / std::max<std::int64_t>(1, smallest)));
    PartGeometry g;
    g.table_bytes =
        round_page(2 * static_cast<std::size_t>(layout.num_blocks()) * sizeof(std::uint64_t));
    g.space_bytes =
        round_page(std::max(largest, std::min(all, std::size_t(max_bytes) + 80 * most_blocks)));
    return g;
}

// The free space of a part: first fit, lowest offset first; a freed place merges with its free
// neighbours.
class PartSpace {
  public:
    static constexpr std::size_t kNone = ~std::size_t(0);
    PartSpace() = default;
    PartSpace(std::size_t begin, std::size_t bytes) { free_[begin] = bytes; }
    bool fits(std::size_t bytes) const {
        for (const auto& [at, length] : free_) {
            if (length >= bytes) return true;
        }
        return false;
    }
    std::size_t take(std::size_t bytes) {
        for (auto it = free_.begin(); it != free_.end(); ++it) {
            if (it->second < bytes) continue;
            const std::size_t at = it->first, left = it->second - bytes;
            free_.erase(it);
            if (left > 0) free_[at + bytes] = left;
            return at;
        }
        return kNone;
    }
    void give(std::size_t at, std::size_t bytes) {
        auto next = free_.lower_bound(at);
        TESSERA_CHECK(next == free_.end() || next->first >= at + bytes,
                      "place [{}, {}) given back over free space", at, at + bytes);
        if (next != free_.end() && next->first == at + bytes) {
            bytes += next->second;
            next = free_.erase(next);
        }
        if (next != free_.begin()) {
            auto prev = std::prev(next);
            TESSERA_CHECK_LE(prev->first + prev->second, at, "place given back over free space");
            if (prev->first + prev->second == at) {
                prev->second += bytes;
                return;
            }
        }
        free_[at] = bytes;
    }

  private:
    std::map<std::size_t, std::size_t> free_;  // offset -> bytes
};

}  // namespace

struct BlockCache::Node {
    std::unique_ptr<NodeMemory> memory;
    int self = 0;
    int parts = 0;
    std::int32_t blocks = 0;
    PartGeometry geometry;
    PartSpace space;  // guarded by the cache's mutex_

    std::atomic<std::uint64_t>* state(int part) const {
        return reinterpret_cast<std::atomic<std::uint64_t>*>(memory->part(part));
    }
    std::atomic<std::uint64_t>* offset(int part) const { return state(part) + blocks; }
    std::byte* at(std::size_t offset) const { return memory->part(self) + offset; }
};

struct BlockCache::Entry {
    render::BlockExtent extent;
    std::int64_t bytes = 0;  // when resident (render::block_memory_bytes)
    bool permanent = false;  // in-situ: never evicted, not counted
    bool resident = false;  // guarded by mutex_
    bool loading = false;  // guarded by mutex_
    int uses = 0;  // guarded by mutex_: render uses begun and not ended
    bool used_this_frame = false;  // guarded by mutex_: counted as a hit or a miss this frame
    bool load_pending = false;  // guarded by mutex_: a load() for it is queued or running
    int preparing = 0;  // guarded by mutex_: reads whose prepare() runs (not evictable)
    // Guarded by mutex_: called once the block is resident (or its read failed), outside it.
    std::vector<std::function<void()>> waiters;
    std::uint64_t last_used = 0;  // guarded by mutex_
    // Written under mutex_ when made resident or evicted; read without it while a use pins it.
    render::BlockData data;
    std::mutex accel_mutex;
    std::unique_ptr<render::BlockAccel> accel;  // guarded by accel_mutex
    // share_node, guarded by mutex_: the offset of this rank's copy in its part (resident or
    // being read), or PartSpace::kNone; the times it was made resident here (its table word's
    // generation); whether a use holds a pin on another part's copy, which `data` then views;
    // the part and generation `data` (and `accel`) were made from while not resident here (-1:
    // none), kept for the next borrow.
    std::size_t place = PartSpace::kNone;
    std::uint64_t generation = 0;
    bool borrowed = false;
    int view_part = -1;
    std::uint64_t view_generation = 0;
};

BlockCache::BlockCache(std::vector<render::BlockData> blocks) {
    for (render::BlockData& b : blocks) {
        auto e = std::make_unique<Entry>();
        e->extent = b.extent;
        e->permanent = true;
        e->resident = true;
        e->data = std::move(b);
        TESSERA_CHECK_EQ(entries_.count(e->extent.id), 0u, "block {} handed over twice",
                         e->extent.id);
        // Counted in the statistics (not against any bound): what the rank's blocks take.
        if (e->data.storage) {
            permanent_bytes_ += static_cast<std::int64_t>(
                e->data.storage->size() + e->data.macro_ranges.size() * sizeof(render::ValueRange));
        }
        entries_.emplace(e->extent.id, std::move(e));
    }
}

BlockCache::BlockCache(const render::VolumeSource& source, const render::BlockLayout& layout,
                       const std::vector<std::int32_t>& ids, std::int64_t max_bytes,
                       const std::string& bound_key)
    : source_(&source), type_(layout.volume().type), max_bytes_(max_bytes) {
    for (std::int32_t id : ids) {
        auto e = std::make_unique<Entry>();
        e->extent = layout.extent(id);
        e->bytes = render::block_memory_bytes(e->extent, layout.volume().type);
        if (max_bytes_ > 0 && e->bytes > max_bytes_) {
            const render::Index3 d = e->extent.voxel_dims();
            throw InputError(
                fmt::format("{} = {} bytes is less than one block: block {} ({}x{}x{} voxels with "
                            "ghosts) takes {} "
                            "bytes; raise the bound or lower decomposition.block_size",
                            bound_key, max_bytes_, id, d[0], d[1], d[2], e->bytes));
        }
        entries_.emplace(id, std::move(e));
    }
}

BlockCache::~BlockCache() = default;

std::size_t BlockCache::node_part_bytes(const render::BlockLayout& layout, std::int64_t max_bytes) {
    return part_geometry(layout, max_bytes).bytes();
}

void BlockCache::share_node(std::unique_ptr<NodeMemory> memory, int self, int parts,
                            const render::BlockLayout& layout) {
    TESSERA_CHECK(offline() && max_bytes_ > 0, "share_node() of a cache without a bound");
    auto node = std::make_unique<Node>();
    node->memory = std::move(memory);
    node->self = self;
    node->parts = parts;
    node->blocks = layout.num_blocks();
    node->geometry = part_geometry(layout, max_bytes_);
    for (std::int32_t i = 0; i < 2 * node->blocks; ++i) {
        new (node->memory->part(self) + size_t(i) * sizeof(std::uint64_t))
            std::atomic<std::uint64_t>(0);
    }
    node->space = PartSpace(node->geometry.table_bytes, node->geometry.space_bytes);
    NodeMemory& shared = *node->memory;
    {
        std::lock_guard lock(mutex_);
        TESSERA_CHECK_EQ(reserved_bytes_, 0, "share_node() during a read");
        node_ = std::move(node);
        // Blocks the set-up kept (read for their ranges) move into the part: they fit, as their
        // bytes are within the bound and nothing else is placed yet.
        for (auto& [id, e] : entries_) {
            if (!e->resident || e->permanent) continue;
            TESSERA_CHECK(e->uses == 0 && e->preparing == 0,
                          "share_node() while block {} is in use", id);
            take_place(*e);
            {
                std::lock_guard accel_lock(e->accel_mutex);
                e->accel.reset();  // built on the voxels' old place
            }
            render::BlockData moved = into_place(*e, e->data);
            resident_bytes_ -= e->bytes;
            make_resident(*e, std::move(moved));  // published
        }
    }
    shared.publish();  // (collective) every part's table set before a peer reads it
}

void BlockCache::drop_resident() {
    std::vector<Evicted> freed;  // destroyed after the lock is released (declared first)
    std::lock_guard lock(mutex_);
    while (evict_one(nullptr, freed)) {
    }
}

bool BlockCache::room_for(const Entry& e) const {
    if (max_bytes_ > 0 && resident_bytes_ + reserved_bytes_ + e.bytes > max_bytes_) return false;
    return !node_ || node_->space.fits(detail::region_of(e.extent, type_).bytes());
}

void BlockCache::take_place(Entry& e) {
    e.place = node_->space.take(detail::region_of(e.extent, type_).bytes());
    TESSERA_CHECK(e.place != PartSpace::kNone, "block {}: no place although room_for", e.extent.id);
}

void BlockCache::give_place(Entry& e) {
    node_->space.give(e.place, detail::region_of(e.extent, type_).bytes());
    e.place = PartSpace::kNone;
}

render::BlockData BlockCache::into_place(const Entry& e, const render::BlockData& data) const {
    const detail::BlockRegion region = detail::region_of(e.extent, type_);
    std::byte* at = node_->at(e.place);
    detail::store_block(data, region, at);
    return detail::block_at(e.extent, type_, region, at, true);
}

bool BlockCache::borrow(Entry& e) {
    const auto id = static_cast<size_t>(e.extent.id);
    // From the next rank on, so that the pins (which hold off an owner's evictions) spread.
    for (int k = 1; k < node_->parts; ++k) {
        const int part = (node_->self + k) % node_->parts;
        std::atomic<std::uint64_t>& word = node_->state(part)[id];
        std::uint64_t w = word.load(std::memory_order_acquire);
        while ((w & kResident) && !word.compare_exchange_weak(w, w + 1, std::memory_order_acq_rel,
                                                              std::memory_order_acquire)) {
        }
        if (!(w & kResident)) continue;
        // Pinned: its owner evicts it only once the pin is gone, and wrote the offset (and the
        // block) before it published the word this acquire read.
        const std::uint64_t generation = generation_of(w);
        if (e.view_part != part || e.view_generation != generation) {
            std::byte* at =
                node_->memory->part(part) + node_->offset(part)[id].load(std::memory_order_relaxed);
            render::BlockData view =
                detail::block_at(e.extent, type_, detail::region_of(e.extent, type_), at, false);
            {
                std::lock_guard accel_lock(e.accel_mutex);
                e.accel.reset();  // another copy's hull (no use is pending: see begin_use)
            }
            e.data = std::move(view);
            e.view_part = part;
            e.view_generation = generation;
        }
        e.borrowed = true;
        return true;
    }
    return false;
}

void BlockCache::end_borrow(Entry& e) {
    node_->state(e.view_part)[static_cast<size_t>(e.extent.id)].fetch_sub(
        1, std::memory_order_release);
    e.borrowed = false;
}

std::vector<std::int32_t> BlockCache::ids() const {
    std::vector<std::int32_t> out;
    for (const auto& [id, e] : entries_) out.push_back(id);
    return out;
}

BlockCache::Entry& BlockCache::entry(std::int32_t id) {
    auto it = entries_.find(id);
    TESSERA_CHECK(it != entries_.end(), "block {} is not one of this rank's", id);
    return *it->second;
}

const BlockCache::Entry& BlockCache::entry(std::int32_t id) const {
    auto it = entries_.find(id);
    TESSERA_CHECK(it != entries_.end(), "block {} is not one of this rank's", id);
    return *it->second;
}

const render::BlockExtent& BlockCache::extent(std::int32_t id) const { return entry(id).extent; }

std::map<std::int32_t, BlockSummary> BlockCache::summaries(const std::vector<std::int32_t>& ids,
                                                           int group,
                                                           runtime::Scheduler& scheduler) {
    std::map<std::int32_t, BlockSummary> out;
    std::vector<Entry*> unknown, given;
    for (std::int32_t id : ids) {
        Entry& e = entry(id);
        if (e.permanent) {
            given.push_back(&e);
            continue;
        }
        if (auto s = stored_summary(*source_, e.extent, group)) {
            out[id] = std::move(*s);
        } else {
            unknown.push_back(&e);
        }
    }
    std::mutex out_mutex;
    runtime::TaskGroup group_tasks;
    // In-situ blocks: their histograms take a pass over the voxels, in parallel.
    for (Entry* e : given) {
        runtime::TaskInfo info{runtime::TaskKind::Load, -1, -1, e->extent.id, 0, false};
        scheduler.spawn(group_tasks, info, [e, group, &out, &out_mutex] {
            BlockSummary s = summarize(e->data, group);
            std::lock_guard lock(out_mutex);
            out[e->extent.id] = std::move(s);
        });
    }
    // No stored ranges (raw, NRRD, NIfTI, HDF5): read each block once. Keep what fits, so that
    // without a bound this is the in-situ load and the first frame reads nothing again.
    for (Entry* e : unknown) {
        runtime::TaskInfo info{runtime::TaskKind::Load, -1, -1, e->extent.id, 0, false};
        scheduler.spawn(group_tasks, info, [this, e, group, &out, &out_mutex] {
            render::BlockData data = source_->load_block(e->extent);
            {
                std::lock_guard lock(out_mutex);
                out[e->extent.id] = summarize(data, group);
            }
            std::lock_guard lock(mutex_);
            stats_.bytes_read += static_cast<std::int64_t>(data.storage ? data.storage->size() : 0);
            if (!room_for(*e)) return;
            if (node_) {  // (a cache shared before its range pass; FrameRenderer shares after)
                take_place(*e);
                data = into_place(*e, data);
            }
            make_resident(*e, std::move(data));
        });
    }
    group_tasks.wait();
    return out;
}

void BlockCache::make_resident(Entry& e, render::BlockData&& data) {
    if (e.view_part >= 0) {  // the view of another part's copy, unused now (not borrowed)
        std::lock_guard accel_lock(e.accel_mutex);
        e.accel.reset();
        e.view_part = -1;
    }
    e.data = std::move(data);
    e.resident = true;
    e.last_used = ++clock_;
    resident_bytes_ += e.bytes;
    if (node_) {
        // Published to the node's other ranks: the offset first, then the word (release).
        const auto id = static_cast<size_t>(e.extent.id);
        node_->offset(node_->self)[id].store(e.place, std::memory_order_relaxed);
        e.generation = (e.generation + 1) & kGenMask;
        node_->state(node_->self)[id].store(kResident | (e.generation << 32),
                                            std::memory_order_release);
    }
    stats_.peak_resident_bytes =
        std::max(stats_.peak_resident_bytes, resident_bytes_ + reserved_bytes_);
}

bool BlockCache::begin_use(std::int32_t id, const std::function<void()>& ready, bool& need_load) {
    std::lock_guard lock(mutex_);
    Entry& e = entry(id);
    ++e.uses;
    e.last_used = ++clock_;
    bool available = e.permanent || e.resident || e.borrowed;
    // Not here: another rank's copy on the node, if no read of it is under way here (a read
    // would replace the view while this use renders from it).
    if (!available && node_ && !e.loading && !e.load_pending && e.waiters.empty() && borrow(e)) {
        available = true;
        ++stats_.borrows;
    }
    // A hit: the frame's first use found the block resident, or being read by a prefetch.
    // Misses are counted by the reads of load().
    if (!e.used_this_frame && (available || e.loading)) ++stats_.hits;
    e.used_this_frame = true;
    need_load = false;
    if (available) return true;
    e.waiters.push_back(ready);
    // A load is needed even while a prefetch reads it: should that read fail, the load reads
    // it again and reports the error to the frame.
    if (!e.load_pending) {
        e.load_pending = true;
        need_load = true;
    }
    return false;
}

bool BlockCache::evict_one(const std::vector<bool>* keep, std::vector<Evicted>& out) {
    Entry* victim = nullptr;
    std::vector<const Entry*> pinned;  // share_node: in use by another rank
    for (;;) {
        victim = nullptr;
        for (auto& [id, e] : entries_) {
            if (e->permanent || !e->resident || e->uses > 0 || e->loading || e->preparing > 0)
                continue;
            if (keep && (*keep)[static_cast<size_t>(id)]) continue;
            if (std::find(pinned.begin(), pinned.end(), e.get()) != pinned.end()) continue;
            if (!victim || e->last_used < victim->last_used) victim = e.get();
        }
        if (!victim) return false;
        if (!node_) break;
        // Unpublished only if no other rank pins it: after this, none can.
        std::uint64_t word = kResident | (victim->generation << 32);
        if (node_->state(node_->self)[static_cast<size_t>(victim->extent.id)]
                .compare_exchange_strong(word, victim->generation << 32,
                                         std::memory_order_acq_rel)) {
            give_place(*victim);
            break;
        }
        pinned.push_back(victim);
    }
    Evicted freed;
    {
        std::lock_guard accel_lock(victim->accel_mutex);
        freed.accel = std::move(victim->accel);
    }
    freed.data = std::move(victim->data);
    victim->data = render::BlockData{};
    out.push_back(std::move(freed));
    victim->resident = false;
    resident_bytes_ -= victim->bytes;
    ++stats_.evictions;
    return true;
}

void BlockCache::load(std::int32_t id, const std::function<bool()>& abandon,
                      const std::function<void(std::int32_t)>& prepare) {
    std::vector<Evicted> freed;  // destroyed after the lock is released (declared first)
    std::vector<std::function<void()>> ready;
    Entry* read = nullptr;
    {
        std::unique_lock lock(mutex_);
        Entry& e = entry(id);
        TESSERA_CHECK(!e.permanent, "load() of in-situ block {}", id);
        struct Done {
            Entry& e;
            ~Done() { e.load_pending = false; }
        } done{e};
        // A prefetch is reading it: its end (which wakes the waiters) comes first.
        while (e.loading) room_cv_.wait_for(lock, std::chrono::milliseconds(20));
        if (e.resident || e.uses == 0) return;
        while (!room_for(e)) {
            if (evict_one(nullptr, freed)) continue;
            if (abandon && abandon()) {
                throw std::runtime_error(fmt::format("load of block {} abandoned", id));
            }
            // Every resident block is in use by a render that can run (renders start only once
            // their blocks are resident): one will end its use.
            room_cv_.wait_for(lock, std::chrono::milliseconds(20));
            if (e.resident || e.uses == 0) return;
        }
        read_into(e, lock, ready);
        ++stats_.loads;
        ++stats_.misses;
        read = &e;
    }
    freed.clear();  // what the read evicted goes before the prepare, not after
    if (read) run_prepare(*read, prepare);
    for (auto& f : ready) f();
}

void BlockCache::run_prepare(Entry& e, const std::function<void(std::int32_t)>& prepare) {
    if (!prepare) return;
    {
        std::lock_guard lock(mutex_);
        if (!e.resident) return;
        ++e.preparing;
    }
    try {
        prepare(e.extent.id);
    } catch (...) {
        // Dropped: the render that needs what it makes meets the error again and reports it.
    }
    std::lock_guard lock(mutex_);
    if (--e.preparing == 0) room_cv_.notify_all();  // evictable again
}

void BlockCache::read_into(Entry& e, std::unique_lock<std::mutex>& lock,
                           std::vector<std::function<void()>>& ready) {
    reserved_bytes_ += e.bytes;
    stats_.peak_resident_bytes =
        std::max(stats_.peak_resident_bytes, resident_bytes_ + reserved_bytes_);
    e.loading = true;
    if (node_) take_place(e);  // room_for: there is room
    lock.unlock();
    render::BlockData data;
    try {
        if (node_) {
            // Straight into its place where the source allocates with allocate_block.
            render::ScopedBlockPlacement place(
                e.extent.id, detail::region_of(e.extent, type_).voxel_bytes, node_->at(e.place));
            data = into_place(e, source_->load_block(e.extent));
        } else {
            data = source_->load_block(e.extent);
        }
    } catch (...) {
        lock.lock();
        reserved_bytes_ -= e.bytes;
        if (node_) give_place(e);
        e.loading = false;
        // The waiters stay: the pending load reads it again (after a failed prefetch), or the
        // frame fails with this error and skips their renders.
        room_cv_.notify_all();
        throw;
    }
    lock.lock();
    reserved_bytes_ -= e.bytes;
    e.loading = false;
    stats_.bytes_read += static_cast<std::int64_t>(data.storage->size());
    make_resident(e, std::move(data));
    ready.swap(e.waiters);  // called by the caller once it released the lock
    room_cv_.notify_all();  // (no use pending) evictable room
}

void BlockCache::end_use(std::int32_t id) {
    std::lock_guard lock(mutex_);
    Entry& e = entry(id);
    TESSERA_CHECK_GT(e.uses, 0, "end_use() of block {} without a pending use", id);
    e.last_used = ++clock_;
    if (--e.uses == 0) {
        if (e.borrowed) end_borrow(e);
        room_cv_.notify_all();
    }
}

void BlockCache::end_frame() {
    std::lock_guard lock(mutex_);
    for (auto& [id, e] : entries_) {
        if (e->borrowed) end_borrow(*e);
        e->uses = 0;
        e->used_this_frame = false;
        e->waiters.clear();  // a failed frame's: its renders were submitted by the frame
    }
    room_cv_.notify_all();
}

bool BlockCache::prefetch(std::int32_t id, const std::vector<bool>& keep,
                          const std::function<void(std::int32_t)>& prepare, bool cold) {
    std::vector<Evicted> freed;  // destroyed after the lock is released (declared first)
    std::vector<std::function<void()>> ready;
    Entry* read = nullptr;
    {
        std::unique_lock lock(mutex_);
        Entry& e = entry(id);
        // (A borrowed block's view must stay while its use renders.)
        if (e.permanent || e.resident || e.loading || e.borrowed) return false;
        while (!room_for(e)) {
            if (!evict_one(&keep, freed)) return false;  // no room without hurting these frames
        }
        read_into(e, lock, ready);
        // Below every warm stamp, unless a use pinned it meanwhile (its end stamps it).
        if (cold && e.uses == 0) e.last_used = ++cold_clock_;
        ++stats_.prefetches;
        read = &e;
    }
    freed.clear();  // what the read evicted goes before the prepare, not after
    run_prepare(*read, prepare);
    for (auto& f : ready) f();  // renders that pinned it meanwhile run now
    return true;
}

void BlockCache::warm(std::int32_t id) {
    std::lock_guard lock(mutex_);
    Entry& e = entry(id);
    if (e.resident && e.last_used < kWarm) e.last_used = ++clock_;
}

bool BlockCache::is_resident(std::int32_t id) const {
    std::lock_guard lock(mutex_);
    return entry(id).resident;
}

bool BlockCache::on_node(std::int32_t id) const {
    {
        std::lock_guard lock(mutex_);
        const Entry& e = entry(id);
        if (e.resident || e.borrowed) return true;
    }
    if (!node_) return false;
    for (int part = 0; part < node_->parts; ++part) {
        if (part != node_->self &&
            (node_->state(part)[static_cast<size_t>(id)].load(std::memory_order_acquire) &
             kResident)) {
            return true;
        }
    }
    return false;
}

const render::BlockData& BlockCache::data(std::int32_t id) const {
    const Entry& e = entry(id);
    TESSERA_DCHECK(e.resident || e.borrowed, "data() of block {} that is not resident", id);
    return e.data;
}

const render::BlockAccel* BlockCache::accel(std::int32_t id, const render::EmbreeDevice& device,
                                            const render::TransferLut& lut) {
    Entry& e = entry(id);
    std::lock_guard lock(e.accel_mutex);
    if (!e.accel) e.accel = std::make_unique<render::BlockAccel>(device, e.data, lut);
    return e.accel.get();
}

void BlockCache::reset_accels() {
    for (auto& [id, e] : entries_) {
        std::lock_guard lock(e->accel_mutex);
        e->accel.reset();
    }
}

CacheStats BlockCache::take_stats() {
    std::lock_guard lock(mutex_);

    CacheStats out = stats_;
    out.resident_bytes = resident_bytes_ + permanent_bytes_;
    out.peak_resident_bytes += permanent_bytes_;
    const std::int64_t peak = stats_.peak_resident_bytes;
    stats_ = CacheStats{};
    stats_.peak_resident_bytes = peak;
    return out;
}

}  // namespace tessera::composite
