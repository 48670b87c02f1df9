#include "composite/plan.h"

#include "runtime/check.h"

namespace tessera::composite {

int plan_height(int n) {
    int height = 0;
    while ((std::int64_t(1) << height) < n) ++height;
    return height;
}

PlanNode plan_node(int n, int p) {
    TESSERA_CHECK(p >= 0 && p < n, "position {} outside a plan of {}", p, n);
    PlanNode node;
    node.position = p;
    // The level at which p sends is one more than its number of trailing zero bits; it receives
    // at every lower level whose sender exists.
    int send_level = 1;
    if (p == 0) {
        send_level = plan_height(n) + 1;
    } else {
        while ((p & ((1 << send_level) - 1)) == 0) ++send_level;
        node.parent = p - (1 << (send_level - 1));
        node.parent_step = send_level;
    }
    for (int level = 1; level < send_level; ++level) {
        if (step_sender(p, level) >= n) break;
        node.num_receives = level;
    }
    return node;
}

std::vector<PlanNode> make_plan(int n) {
    std::vector<PlanNode> plan;
    plan.reserve(static_cast<size_t>(n));
    for (int p = 0; p < n; ++p) plan.push_back(plan_node(n, p));
    return plan;
}

}  // namespace tessera::composite
