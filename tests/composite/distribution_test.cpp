#include "composite/distribution.h"

#include <catch2/catch.hpp>

using namespace tessera;
using namespace tessera::composite;

TEST_CASE("every block gets one owner and ranks get near-equal shares",
          "[composite][distribution]") {
    render::VolumeDesc desc{{101, 77, 50}, {1, 1, 1}, render::ScalarType::UInt8};
    render::BlockLayout layout(desc, {16, 16, 16});
    auto ranks = GENERATE(1, 2, 3, 4, 7, 64);
    auto how = GENERATE(Distribution::Contiguous, Distribution::RoundRobin);
    auto owners = assign_blocks(layout, ranks, how);
    REQUIRE(static_cast<int>(owners.size()) == layout.num_blocks());
    std::vector<int> count(static_cast<size_t>(ranks), 0);
    for (auto o : owners) {
        REQUIRE(o >= 0);
        REQUIRE(o < ranks);
        ++count[static_cast<size_t>(o)];
    }
    const int n = layout.num_blocks();
    for (int c : count) {
        CAPTURE(ranks, c, n);
        CHECK(c >= n / ranks);
        CHECK(c <= (n + ranks - 1) / ranks);
    }
}
