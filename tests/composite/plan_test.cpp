#include "composite/plan.h"

#include <catch2/catch.hpp>

#include <vector>

using namespace tessera::composite;

namespace {
// Symbolic compositing: every node holds the depth interval [lo, hi) it has accumulated. A step
// is depth-correct only if the received interval starts where the receiver's ends.
struct Interval {
    int lo, hi;
};

void check_plan(int n) {
    CAPTURE(n);
    std::vector<PlanNode> plan = make_plan(n);
    std::vector<int> sends(static_cast<size_t>(n), 0);
    std::vector<int> received(static_cast<size_t>(n), 0);
    // A node sends once all its steps are applied; process by level (the order every rank's
    // dependencies force), applying each step in order.
    std::vector<Interval> acc(static_cast<size_t>(n));
    for (int p = 0; p < n; ++p) acc[static_cast<size_t>(p)] = {p, p + 1};
    const int height = plan_height(n);
    for (int level = 1; level <= height; ++level) {
        for (int p = 0; p < n; ++p) {
            const PlanNode& node = plan[static_cast<size_t>(p)];
            if (node.parent < 0 || node.parent_step != level) continue;
            REQUIRE(received[static_cast<size_t>(p)] == node.num_receives);
            const PlanNode& parent = plan[static_cast<size_t>(node.parent)];
            REQUIRE(step_sender(node.parent, level) == p);
            REQUIRE(received[static_cast<size_t>(node.parent)] == level - 1);
            REQUIRE(level <= parent.num_receives);
            Interval& into = acc[static_cast<size_t>(node.parent)];
            REQUIRE(into.hi == acc[static_cast<size_t>(p)].lo);  // depth order preserved
            into.hi = acc[static_cast<size_t>(p)].hi;
            ++received[static_cast<size_t>(node.parent)];
            ++sends[static_cast<size_t>(p)];
        }
    }
    CHECK(sends[0] == 0);
    for (int p = 1; p < n; ++p) REQUIRE(sends[static_cast<size_t>(p)] == 1);
    for (int p = 0; p < n; ++p)
        REQUIRE(received[static_cast<size_t>(p)] == plan[static_cast<size_t>(p)].num_receives);
    CHECK(acc[0].lo == 0);
    CHECK(acc[0].hi == n);
    CHECK(plan[0].num_receives == height);
    int expected_height = 0;
    while ((1 << expected_height) < n) ++expected_height;
    CHECK(height == expected_height);
}
}  // namespace

TEST_CASE(
    "every block sends exactly once except the front one, depth order kept, height ceil(log2 n)",
    "[composite][plan]") {
    for (int n = 1; n <= 1000; ++n) check_plan(n);
    for (int n : {509, 576, 1024, 4097}) check_plan(n);
}

TEST_CASE("the plan of a few small trees matches the paper's figure", "[composite][plan]") {
    // n = 5: 1->0 (step 1), 3->2 (step 1), 2->0 (step 2), 4->0 (step 3).
    std::vector<PlanNode> plan = make_plan(5);
    CHECK(plan[1].parent == 0);
    CHECK(plan[1].parent_step == 1);
    CHECK(plan[3].parent == 2);
    CHECK(plan[2].parent == 0);
    CHECK(plan[2].parent_step == 2);
    CHECK(plan[2].num_receives == 1);
    CHECK(plan[4].parent == 0);
    CHECK(plan[4].parent_step == 3);
    CHECK(plan[4].num_receives == 0);
    CHECK(plan[0].num_receives == 3);
}
