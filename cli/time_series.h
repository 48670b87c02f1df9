#pragma once
// Time series for `tessera render --timesteps A:B[:S]`: the steps, the printf-style step field of
// volume.path (and of -o), and the prefetch of the next step's blocks while the current step
// renders (offline mode). docs/config.md ("Time series") says what a user sees.

#include "render/block_layout.h"
#include "render/volume_source.h"
#include "runtime/scheduler.h"

#include <cstdint>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <set>
#include <string>
#include <vector>

namespace tessera::cli {

// The steps of "A:B[:S]": A, A+S, ... up to and including B (S defaults to 1). Throws InputError
// naming `flag` unless A and B are integers >= 0 with A <= B, S is an integer >= 1, and there
// are at most 1e6 steps.
std::vector<int> parse_timesteps(const std::string& spec, const std::string& flag);

// True if `pattern` holds a printf integer field: "%d", "%Nd" or "%0Nd" (N of one or two digits).
bool has_step_field(const std::string& pattern);

// `pattern` with its first printf integer field replaced by `number` as printf writes it
// (t_%04d.raw and 7: t_0007.raw; %4d pads with spaces); a pattern without one is returned as it
// is. Nothing else is interpreted.
std::string with_step(const std::string& pattern, std::int64_t number);

// A volume source that serves blocks read ahead of time, then reads from the wrapped source. The
// next time step's blocks are read into it on I/O workers while the current step renders; the
// next step's frame then takes them from memory instead of the disk. Each block read ahead is
// handed out once (moved out on its first load_block), so the cache that takes it owns it and
// its memory bound counts it from then on. Thread-safe.
class PrefetchingSource : public render::ForwardingSource {
  public:
    explicit PrefetchingSource(std::shared_ptr<render::VolumeSource> inner);

    render::BlockData load_block(const render::BlockExtent& extent) const override;

    // Queues reads of `ids` (in this order of priority) on `scheduler`'s I/O workers (or its
    // compute workers if it has none), at a priority below every frame's loads and prefetches,
    // taking at most `max_bytes` of them (0: no bound). A read that fails is dropped (the frame
    // that needs the block reads it again and reports the error). Call once, from the
    // application thread; wait() before the source is destroyed.
    void read_ahead(const std::vector<std::int32_t>& ids, const render::BlockLayout& layout,
                    std::int64_t max_bytes, runtime::Scheduler& scheduler);
    // Cancels the reads not started yet and waits for the others. Never throws.
    void wait();
    // Drops the blocks read ahead that no load_block took, and every later read's (the step's
    // frame is done: they would only hold memory). Call from the application thread.
    void release_unused();

    // Blocks read ahead so far, and how many of them load_block has handed out.
    std::int64_t blocks_read_ahead() const;
    std::int64_t blocks_taken() const;
    // The ids load_block was asked for (read ahead or not): what this step's frame used.
    std::set<std::int32_t> loaded_ids() const;

  private:
    mutable std::mutex mutex_;
    mutable std::map<std::int32_t, render::BlockData> ready_;  // guarded by mutex_
    mutable std::set<std::int32_t> loaded_;  // guarded by mutex_
    bool released_ = false;  // guarded by mutex_
    std::int64_t read_ = 0;  // guarded by mutex_
    mutable std::int64_t taken_ = 0;  // guarded by mutex_
    runtime::TaskGroup group_;
    std::vector<runtime::TaskRef> tasks_;
    runtime::Scheduler* scheduler_ = nullptr;
};

}  // namespace tessera::cli
