#pragma once
// Where one rank's blocks are. In-situ, every block is resident for good (the application's or
// loaded up front). Offline, blocks are loaded on demand from a VolumeSource, by the frame's load
// tasks, under a memory bound: a load first evicts the least recently used resident block that no
// pending render task of the frame needs, and waits while every resident block is still needed.
//
// The frame protocol (FrameRenderer, one frame at a time): when a render task of block `id`
// becomes ready, begin_use(id, ready, need_load) pins the block. If it is resident the render
// can run; if not, `ready` is called once it is (whoever reads it: a load or a prefetch), and
// if no read of it is pending the caller runs load(id) on an I/O thread. The render calls
// data(id) / accel(id), then end_use(id). end_frame() once the frame's tasks are drained.
// prefetch() reads blocks ahead into free room, concurrently with all of this.
//
// Offline under a bound, the caches of one node's ranks can share (share_node): each rank's
// blocks are then read into its own part of the node's memory (first fit), and a
// use of a block that is not resident here but is in another rank's part is served from that
// copy (borrowed): the use pins it there, so that its owner does not evict it until the use
// ends. Each rank's resident blocks stay within its own bound; a borrowed block costs the
// borrower no block memory and no read. The pin is one atomic word per block and part, in the
// node's memory (no message, no lock across processes).
//
// Why it cannot deadlock under a bound: a render is submitted only once its blocks are
// resident, so every resident block in use belongs to a render that can run and will end its
// use, and a block a read's `prepare` call holds (below) is held by a thread that does not wait
// for the cache; a load that waits for room therefore always gets it.
//
// Thread-safety: every member may be called from any thread; data()/accel() of a block only while
// one of its uses is pending, or from the `prepare` call of the read that made it resident (it
// cannot be evicted then).

#include "composite/block_summary.h"
#include "composite/transport.h"
#include "render/block.h"
#include "render/block_layout.h"
#include "render/embree_block_accel.h"
#include "render/transfer_function.h"
#include "render/volume_source.h"
#include "runtime/scheduler.h"

#include <condition_variable>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <vector>

namespace tessera::composite {

// Counts since the last take_stats() (i.e. per frame, as FrameRenderer uses it).
struct CacheStats {
    // Blocks whose first use in the frame found them resident (or being prefetched).
    std::int64_t hits = 0;
    // Reads by load(): a ready render's block was not resident (several per block and frame if
    // the bound evicted it in between).
    std::int64_t misses = 0;
    std::int64_t loads = 0;  // reads done by load() (= misses)
    std::int64_t prefetches = 0;  // reads done by prefetch()
    std::int64_t evictions = 0;
    std::int64_t bytes_read = 0;  // voxel bytes loaded (loads and prefetches)
    // Uses served from another rank's copy on the node (share_node) instead of a read.
    std::int64_t borrows = 0;
    // Now (a snapshot) and since the cache was made: the loaded blocks, plus in-situ the blocks
    // the cache was given with storage of their own (not views of application memory).
    std::int64_t resident_bytes = 0;
    std::int64_t peak_resident_bytes = 0;
};

class BlockCache {
  public:
    // In-situ: `blocks` are resident for good and not counted against any bound.
    explicit BlockCache(std::vector<render::BlockData> blocks);

    // Offline: the blocks `ids` of `layout`, read from `source` on demand. `max_bytes` bounds the
    // resident blocks' memory (render::block_memory_bytes); 0 means no bound. Throws InputError
    // naming `bound_key` if one block alone exceeds the bound. `source` must outlive the cache.
    BlockCache(const render::VolumeSource& source, const render::BlockLayout& layout,
               const std::vector<std::int32_t>& ids, std::int64_t max_bytes,
               const std::string& bound_key = "runtime.max_block_memory");

    ~BlockCache();

    // Offline under a bound (max_bytes > 0): the bytes of one rank's part of the node's memory
    // that share_node needs for caches of `layout` under `max_bytes` (the same on every rank):
    // a table of every block's state, and room for max_bytes of blocks (at least the largest).
    static std::size_t node_part_bytes(const render::BlockLayout& layout, std::int64_t max_bytes);
    // Shares with the caches of the node's other ranks (see above). `memory`'s parts are
    // node_part_bytes(layout, max_bytes) each, `parts` of them, part `self` this rank's. Call on
    // every rank of the node with the same layout and bound, while no use or read is under way:
    // it initialises this part's table, moves the blocks already resident (those the set-up
    // read for their ranges) into the part, and calls memory->publish() (collective over the
    // node). The memory is released when the cache is destroyed, which is collective as
    // NodeMemory's destruction is.
    void share_node(std::unique_ptr<NodeMemory> memory, int self, int parts,
                    const render::BlockLayout& layout);
    bool node_shared() const { return node_ != nullptr; }
    // Evicts every resident block that no use, read or prepare holds (e.g. the set-up's, before
    // share_node, so that they do not take memory beside the node's part while it is mapped).
    void drop_resident();
    BlockCache(const BlockCache&) = delete;
    BlockCache& operator=(const BlockCache&) = delete;

    bool offline() const { return source_ != nullptr; }
    std::int64_t max_bytes() const { return max_bytes_; }
    // This rank's block ids, ascending.
    std::vector<std::int32_t> ids() const;
    const render::BlockExtent& extent(std::int32_t id) const;

    // The summaries (cost_estimate.h: value range and coarse ranges with `group`) of the blocks
    // `ids` (each one of this cache's): from the data in-situ; offline from the source's stored
    // ranges, or else by reading each block once on `scheduler`'s load tasks (blocks that fit
    // under the bound stay resident).
    std::map<std::int32_t, BlockSummary> summaries(const std::vector<std::int32_t>& ids, int group,
                                                   runtime::Scheduler& scheduler);

    // See the protocol above. Pins the block for one use; it stays resident until the use ends.
    // Returns true if it is resident. Otherwise returns false, calls `ready` once it is resident
    // (or its read failed: the frame then fails), on the thread that read it, and sets
    // `need_load` if the caller must run load(id) to get it read.
    bool begin_use(std::int32_t id, const std::function<void()>& ready, bool& need_load);
    // Reads a block that is not resident, first making room, then calls the waiters of
    // begin_use. Skips the read if it is resident, being read, or no use is pending.
    // While it waits for room it polls `abandon` and throws std::runtime_error once it returns
    // true. Rethrows the source's errors (InputError naming the file). `prepare`, if given, is
    // called with the id once this call made the block resident, before the waiters (e.g. to
    // build its hull with accel() on this thread rather than in the first render); an error it
    // throws is dropped (the render that needs what it made meets it again).
    void load(std::int32_t id, const std::function<bool()>& abandon,
              const std::function<void(std::int32_t)>& prepare = {});
    void end_use(std::int32_t id);
    // Forgets uses still pending (a failed frame's), so that every block is evictable again.
    void end_frame();
    // Reads `id` if it is not resident and there is room without evicting a block in use or a
    // block with keep[id] set (keep is indexed by block id). Returns true if it read the block.
    // `prepare` as for load(); the block is not evicted while it runs. A `cold` block is made
    // resident as less recently used than every block used or read warm (cold ones among
    // themselves in the order they were read): until a use begins or warm() is called, any read
    // that needs room evicts it first (what may be needed takes only room nothing else needs).
    bool prefetch(std::int32_t id, const std::vector<bool>& keep,
                  const std::function<void(std::int32_t)>& prepare = {}, bool cold = false);
    // A resident block read cold is stamped as used now (it is needed after all); any other
    // block is left as it is.
    void warm(std::int32_t id);
    bool is_resident(std::int32_t id) const;
    // Resident here, or (share_node) resident in another rank's part of the node, so that a use
    // begun now would most likely not read it (the owner may evict it before the use pins it).
    bool on_node(std::int32_t id) const;

    const render::BlockData& data(std::int32_t id) const;
    // The block's Embree hull under `lut`, built on first use; reset_accels() after a transfer
    // function change.
    const render::BlockAccel* accel(std::int32_t id, const render::EmbreeDevice& device,
                                    const render::TransferLut& lut);
    void reset_accels();

    // The counts since the last call, and the current/peak residency.
    CacheStats take_stats();

  private:
    struct Entry;
    struct Node;
    Entry& entry(std::int32_t id);
    const Entry& entry(std::int32_t id) const;
    // What an eviction frees: voxels and hull, destroyed by the caller after it unlocks (an
    // munmap of megabytes must not stall every end_use of the frame).
    struct Evicted {
        render::BlockData data;
        std::unique_ptr<render::BlockAccel> accel;
    };
    // Evicts the least recently used evictable block (skipping keep[id] if keep is given) into
    // `out`. Caller holds mutex_. Returns false if there is none.
    bool evict_one(const std::vector<bool>* keep, std::vector<Evicted>& out);
    void make_resident(Entry& e, render::BlockData&& data);  // caller holds mutex_
    // Reads e's block with `lock` (on mutex_) released during the read, room already made;
    // moves the waiters to call into `ready` (the caller calls them after unlocking). On a read
    // error the waiters are called here, then the error is rethrown.
    void read_into(Entry& e, std::unique_lock<std::mutex>& lock,
                   std::vector<std::function<void()>>& ready);
    // Calls prepare(id) (if any) with mutex_ not held, e kept from eviction meanwhile; drops
    // its errors.
    void run_prepare(Entry& e, const std::function<void(std::int32_t)>& prepare);
    // Whether e fits now: its bytes within the bound, and (share_node) a free place for it in
    // this rank's part. take_place/give_place reserve and free it (e.place).
    bool room_for(const Entry& e) const;  // caller holds mutex_
    void take_place(Entry& e);  // caller holds mutex_; room_for(e)
    void give_place(Entry& e);  // caller holds mutex_
    // share_node: pins another part's resident copy of e's block and points e.data at it.
    bool borrow(Entry& e);  // caller holds mutex_
    void end_borrow(Entry& e);  // caller holds mutex_; e.borrowed
    // share_node: writes `data` into the place e reserved (the voxels copied unless they are
    // there already) and returns the block there (detail/block_region.h).
    render::BlockData into_place(const Entry& e, const render::BlockData& data) const;

    // Declared first, destroyed last: the node's memory outlives every view of it.
    std::unique_ptr<Node> node_;

    const render::VolumeSource* source_ = nullptr;
    render::ScalarType type_ = render::ScalarType::UInt8;
    std::int64_t max_bytes_ = 0;
    std::map<std::int32_t, std::unique_ptr<Entry>> entries_;  // the key set is fixed

    mutable std::mutex mutex_;
    std::condition_variable room_cv_;  // notified when a block becomes evictable or leaves
    std::int64_t resident_bytes_ = 0;  // guarded by mutex_ (offline blocks only)
    std::int64_t permanent_bytes_ = 0;  // in-situ blocks owned by the cache (set at construction)
    std::int64_t reserved_bytes_ = 0;  // guarded by mutex_: loads in progress
    // Guarded by mutex_: LRU time. Uses and warm reads stamp from kWarm up, cold reads below it.
    static constexpr std::uint64_t kWarm = std::uint64_t(1) << 62;
    std::uint64_t clock_ = kWarm;
    std::uint64_t cold_clock_ = 0;
    CacheStats stats_;  // guarded by mutex_
};

}  // namespace tessera::composite
