#include "composite/block_cache.h"

#include "runtime/check.h"
#include "runtime/input_error.h"

#include <chrono>
#include <limits>
#include <stdexcept>

namespace tessera::composite {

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
    : source_(&source), max_bytes_(max_bytes) {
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
            if (max_bytes_ == 0 || resident_bytes_ + e->bytes <= max_bytes_)
                make_resident(*e, std::move(data));
        });
    }
    group_tasks.wait();
    return out;
}

void BlockCache::make_resident(Entry& e, render::BlockData&& data) {
    e.data = std::move(data);
    e.resident = true;
    e.last_used = ++clock_;
    resident_bytes_ += e.bytes;
    stats_.peak_resident_bytes =
        std::max(stats_.peak_resident_bytes, resident_bytes_ + reserved_bytes_);
}

bool BlockCache::begin_use(std::int32_t id, const std::function<void()>& ready, bool& need_load) {
    std::lock_guard lock(mutex_);
    Entry& e = entry(id);
    ++e.uses;
    e.last_used = ++clock_;
    const bool available = e.permanent || e.resident;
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
    for (auto& [id, e] : entries_) {
        if (e->permanent || !e->resident || e->uses > 0 || e->loading || e->preparing > 0) continue;
        if (keep && (*keep)[static_cast<size_t>(id)]) continue;
        if (!victim || e->last_used < victim->last_used) victim = e.get();
    }
    if (!victim) return false;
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
        while (max_bytes_ > 0 && resident_bytes_ + reserved_bytes_ + e.bytes > max_bytes_) {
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
    lock.unlock();
    render::BlockData data;
    try {
        data = source_->load_block(e.extent);
    } catch (...) {
        lock.lock();
        reserved_bytes_ -= e.bytes;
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
    if (--e.uses == 0) room_cv_.notify_all();
}

void BlockCache::end_frame() {
    std::lock_guard lock(mutex_);
    for (auto& [id, e] : entries_) {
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
        if (e.permanent || e.resident || e.loading) return false;
        while (max_bytes_ > 0 && resident_bytes_ + reserved_bytes_ + e.bytes > max_bytes_) {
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

const render::BlockData& BlockCache::data(std::int32_t id) const {
    const Entry& e = entry(id);
    TESSERA_DCHECK(e.resident, "data() of block {} that is not resident", id);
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
