#pragma once
// Which rank owns which block. Every rank computes the same assignment from the layout alone.
//   Contiguous: blocks sorted along a Morton (Z-order) curve of their grid coordinates and cut
//     into num_ranks runs of near-equal length, so each rank owns a compact brick of the volume.
//   RoundRobin: block id modulo num_ranks, which spreads every region over all ranks.

#include "render/block_layout.h"

#include <cstdint>
#include <optional>
#include <string_view>
#include <vector>

namespace tessera::composite {

enum class Distribution { Contiguous, RoundRobin };

std::string_view to_string(Distribution d);
std::optional<Distribution> parse_distribution(std::string_view name);

// owner[id] for every block id. Precondition: num_ranks >= 1.
std::vector<std::int32_t> assign_blocks(const render::BlockLayout& layout, int num_ranks,
                                        Distribution distribution);

// The blocks in Morton order of their grid coordinates (ties by id): curve[i] is a block id.
std::vector<std::int32_t> morton_curve(const render::BlockLayout& layout);

// Contiguous distribution: rank `rank`'s blocks are curve positions
// [run_begin(n, ranks, rank), run_begin(n, ranks, rank + 1)).
std::int32_t run_begin(std::int32_t num_blocks, int num_ranks, int rank);

}  // namespace tessera::composite
