#include "composite/distribution.h"

#include "runtime/check.h"

#include <algorithm>

namespace tessera::composite {
namespace {

std::uint64_t morton(render::Index3 c) {
    std::uint64_t code = 0;
    for (int bit = 0; bit < 21; ++bit) {
        for (int a = 0; a < 3; ++a) {
            code |= ((static_cast<std::uint64_t>(c[a]) >> bit) & 1u) << (3 * bit + a);
        }
    }
    return code;
}

}  // namespace

std::string_view to_string(Distribution d) {
    return d == Distribution::Contiguous ? "contiguous" : "round-robin";
}

std::optional<Distribution> parse_distribution(std::string_view name) {
    if (name == "contiguous") return Distribution::Contiguous;
    if (name == "round-robin") return Distribution::RoundRobin;
    return std::nullopt;
}

std::vector<std::int32_t> assign_blocks(const render::BlockLayout& layout, int num_ranks,
                                        Distribution distribution) {
    TESSERA_CHECK_GE(num_ranks, 1);
    const std::int32_t n = layout.num_blocks();
    std::vector<std::int32_t> owner(static_cast<size_t>(n));
    if (distribution == Distribution::RoundRobin) {
        for (std::int32_t id = 0; id < n; ++id) owner[static_cast<size_t>(id)] = id % num_ranks;
        return owner;
    }
    const std::vector<std::int32_t> curve = morton_curve(layout);
    for (std::int64_t i = 0; i < n; ++i) {
        owner[static_cast<size_t>(curve[static_cast<size_t>(i)])] =
            static_cast<std::int32_t>(i * num_ranks / n);
    }
    return owner;
}

std::vector<std::int32_t> morton_curve(const render::BlockLayout& layout) {
    const std::int32_t n = layout.num_blocks();
    std::vector<std::pair<std::uint64_t, std::int32_t>> keyed;
    keyed.reserve(static_cast<size_t>(n));
    for (std::int32_t id = 0; id < n; ++id) keyed.emplace_back(morton(layout.extent(id).coord), id);
    std::sort(keyed.begin(), keyed.end());
    std::vector<std::int32_t> curve;
    curve.reserve(keyed.size());
    for (const auto& k : keyed) curve.push_back(k.second);
    return curve;
}

std::int32_t run_begin(std::int32_t num_blocks, int num_ranks, int rank) {
    return static_cast<std::int32_t>(
        (static_cast<std::int64_t>(rank) * num_blocks + num_ranks - 1) / num_ranks);
}

}  // namespace tessera::composite
