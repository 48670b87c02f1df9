#pragma once
// In-memory blocks read once per node. With replication (decomposition.replication > 1) several
// ranks hold each block, and ranks of one node would each read it and keep a copy: R times the
// reads, the value-range passes and the memory. Here every block that two or more ranks of a
// node hold is read by one of them, straight into memory the node's ranks share
// (Transport::allocate_node_memory), and the others use that copy.

#include "composite/transport.h"
#include "composite/work_assignment.h"
#include "render/block.h"
#include "render/block_layout.h"
#include "render/volume_source.h"
#include "runtime/scheduler.h"

#include <cstdint>
#include <memory>
#include <vector>

namespace tessera::composite {

struct NodeBlocks {
    // The blocks the rank holds, ascending ids. Those in the node's memory are views (their
    // `storage` is set only on the rank that read them, so that its memory is counted once).
    std::vector<render::BlockData> blocks;
    // The node's copy of the shared blocks, or null if none: must outlive `blocks`, and its
    // release is collective over the node's ranks (see NodeMemory).
    std::unique_ptr<NodeMemory> memory;
    int blocks_read = 0;  // blocks this rank read from the source
    int shared_blocks = 0;  // blocks of `blocks` in the node's memory
    std::int64_t shared_bytes = 0;  // this rank's part of the node's memory
};

// Loads the blocks `holdings` gives transport.rank(), reading each block once per node: a block
// that several ranks of the node hold is read by the one of them with the fewest bytes to read so
// far (ties: the lowest rank), with its value ranges, into that rank's part of the node's memory.
// A transport whose node is this rank alone, or `share` false, or a node whose shared memory
// could not be had (allocate_node_memory returned null on every rank of it), reads every block
// the rank holds into its own memory. The reads are
// tasks on `scheduler`. Collective over all ranks of the transport (set-up, not in a frame): each
// node's ranks allocate and publish together, and every rank computes the same readers from the
// holdings alone. Throws what the source throws (InputError naming the file); the job must then
// be aborted, as a node's other ranks wait for this one.
NodeBlocks load_node_blocks(Transport& transport, const render::VolumeSource& source,
                            const render::BlockLayout& layout, const Holdings& holdings,
                            runtime::Scheduler& scheduler, bool share = true);

}  // namespace tessera::composite
