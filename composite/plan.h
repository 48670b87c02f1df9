#pragma once
// The binary compositing tree over a tile's visibility order (positions 0 = front ... n-1 = back),
// after Biedert et al. 2017, Section 3.3. At level l (1-based) every position j with
// j mod 2^l == 2^(l-1) sends its accumulated image to j - 2^(l-1), which blends it UNDER its own.
// Position 0 receives ceil(log2 n) times and ends with the tile. A pure function of n: every rank
// derives the same plan on its own, without messages.
//
// A receiver's steps are numbered 1..num_receives by level; step s comes from position
// p + 2^(s-1) and covers the depth range [p + 2^(s-1), p + 2^s), so applying the steps in order
// keeps depth order (over is associative but not commutative).

#include <cstdint>
#include <vector>

namespace tessera::composite {

struct PlanNode {
    int position = 0;
    int num_receives = 0;  // steps 1..num_receives
    int parent = -1;  // position this node sends to; -1 for position 0 (the root)
    int parent_step = 0;  // the step number of this node's image at the parent
};

// Height of the tree: ceil(log2 n), 0 for n <= 1.
int plan_height(int n);

// The plan of position `p` in a tree over `n` positions. Precondition: 0 <= p < n.
PlanNode plan_node(int n, int p);

// Position that sends step `step` (1-based) to `p`: p + 2^(step-1).
inline int step_sender(int p, int step) { return p + (1 << (step - 1)); }

// The whole plan: plan_node for every position.
std::vector<PlanNode> make_plan(int n);

}  // namespace tessera::composite
