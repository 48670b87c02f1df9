// The measured shares of the load balancing (composite/balance_feedback.h): pure arithmetic on
// the ranks' frame reports, the same on every rank.

#include "composite/balance_feedback.h"

#include <catch2/catch.hpp>

#include <numeric>

namespace tessera::composite {
namespace {

double sum(const std::vector<double>& v) { return std::accumulate(v.begin(), v.end(), 0.0); }

}  // namespace

TEST_CASE("shares are equal until a frame is reported", "[composite][balance_feedback]") {
    for (int ranks : {1, 2, 3, 7}) {
        const BalanceFeedback f(ranks);
        REQUIRE(f.shares().size() == size_t(ranks));
        for (double s : f.shares()) CHECK(s == Approx(1.0 / ranks));
    }
}

TEST_CASE("a rank slower per unit of the estimate gets a smaller share",
          "[composite][balance_feedback]") {
    BalanceFeedback f(2);
    // Equal estimates; rank 0 took 1.5x as long: its speed is 2/3 of rank 1's, so its share
    // is 0.4; one frame moves the shares half way there.
    f.add({{0.15, 100}, {0.10, 100}});
    CHECK(sum(f.shares()) == Approx(1.0));
    CHECK(f.shares()[0] == Approx(0.45));
    CHECK(f.shares()[1] == Approx(0.55));
    // Frames cut by the shares, the ranks as fast as before: the shares settle at 0.4 / 0.6.
    const double speed[2] = {100 / 0.15, 100 / 0.10};
    for (int frame = 0; frame < 30; ++frame) {
        std::vector<RankReport> reports;
        for (int r = 0; r < 2; ++r) {
            const double cost = f.shares()[size_t(r)] * 200;
            reports.push_back({cost / speed[r], cost});
        }
        f.add(reports);
    }
    CHECK(f.shares()[0] == Approx(0.4).margin(1e-4));
    CHECK(sum(f.shares()) == Approx(1.0));
    // The same reports on another rank give the same shares, bit for bit.
    BalanceFeedback g(2), h(2);
    for (BalanceFeedback* b : {&g, &h}) {
        b->add({{0.15, 100}, {0.10, 100}});
        b->add({{0.10, 80}, {0.10, 120}});
    }
    CHECK(g.shares() == h.shares());
}

TEST_CASE("older frames weigh half as much with every newer one", "[composite][balance_feedback]") {
    BalanceFeedback f(2);
    f.add({{0.2, 100}, {0.1, 100}});  // rank 0 at half speed: 1/3 measured, 5/12 after the step
    CHECK(f.shares()[0] == Approx(0.5 * (1.0 / 3) + 0.5 * 0.5));
    f.add({{0.1, 100}, {0.1, 100}});  // then equal
    // Decayed sums: rank 0 0.5 * 0.2 + 0.1 = 0.2 s for 150, rank 1 0.15 s for 150; half way
    // from 5/12 to that.
    const double measured = (150 / 0.2) / (150 / 0.2 + 150 / 0.15);
    CHECK(f.shares()[0] == Approx(0.5 * measured + 0.5 * (5.0 / 12)));
    for (int i = 0; i < 40; ++i) f.add({{0.1, 100}, {0.1, 100}});
    CHECK(f.shares()[0] == Approx(0.5).margin(1e-6));
}

TEST_CASE("speeds stay within 2x of their mean, and a rank without work counts as the mean",
          "[composite][balance_feedback]") {
    BalanceFeedback f(3);
    // Rank 2 took 100x as long (a stalled spell): its speed (10) is held at half the mean of
    // the three (670), not at a hundredth of the others'.
    f.add({{0.1, 100}, {0.1, 100}, {10.0, 100}});
    const std::vector<double> s = f.shares();
    CHECK(sum(s) == Approx(1.0));
    CHECK(s[0] == Approx(s[1]));
    CHECK(s[2] == Approx(0.5 * 335.0 / (1000 + 1000 + 335) + 0.5 / 3));
    // A rank that was given nothing (no time, no cost) is neither favoured nor starved: it
    // counts at the mean speed of the others (750).
    BalanceFeedback g(3);
    g.add({{0.1, 100}, {0.2, 100}, {0, 0}});
    CHECK(g.shares()[0] == Approx(0.5 * 1000 / 2250 + 0.5 / 3));
    CHECK(g.shares()[2] == Approx(0.5 * 750 / 2250 + 0.5 / 3));
    // Nothing measured anywhere: the shares stay equal.
    BalanceFeedback h(2);
    h.add({{0, 0}, {0, 0}});
    CHECK(h.shares()[0] == Approx(0.5));
}

}  // namespace tessera::composite
