#pragma once
// The measured half of the load balancing (docs/compositing.md, "Load balancing"). The cut of a
// frame's render items gives every rank a share of the estimated cost (work_assignment.h); the
// estimate is the same for every rank, but a rank's work does not take the same time per unit
// of it: the output rank also assembles the frame, a rank's image region may be estimated high
// or low, a node may be slower or busier. So every rank reports, per frame, its workers' time in
// the frame's render work and the estimate it was given (Transport::post_frame_report, an
// exchange of two doubles without a barrier), and the frame two frames later cuts by shares
// proportional to each rank's measured speed (estimated cost per second). Every rank gets the
// same reports, and the shares are plain arithmetic on them (no libm), so every rank computes
// the same cut. The frame's pixels do not depend on the cut.

#include "composite/frame.h"
#include "composite/transport.h"
#include "composite/work_assignment.h"

#include <optional>
#include <vector>

namespace tessera::composite {

// One rank's report of one frame.
struct RankReport {
    double seconds = 0;  // its workers' seconds in the frame's render work, per worker
    double cost = 0;  // the estimated cost it was given (cost_estimate.h units)
};

// Each rank's share of a frame's estimated cost, learned from the reports of earlier frames.
// Not thread-safe: the rendering thread owns it.
class BalanceFeedback {
  public:
    // Equal shares until the first reports.
    explicit BalanceFeedback(int num_ranks);

    // Folds in one frame's reports, reports[r] from rank r (as many as ranks). Older frames
    // weigh half as much with every newer one. A rank whose sums hold no time or no cost yet
    // (it rendered nothing) counts as the mean speed of the others.
    void add(const std::vector<RankReport>& reports);

    // Folds in the reports of frame `frame` - 2, if it was posted (Transport::take_frame_reports):
    // every rank posted it when it finished that frame, normally long before it begins this
    // one, so this rarely waits (and then for the slowest rank's frame - 2). Call once per frame
    // before its cut, in frame order, on every rank.
    void take_reports(Transport& transport, int frame);
    // Posts this rank's report of `frame` (Transport::post_frame_report), once it finished it.
    static void post_report(Transport& transport, int frame, RankReport mine);

    // Each rank's share (positive, summing to 1): proportional to its speed, the speeds kept
    // within kMaxSpeedRatio of their mean so that one slow spell cannot take a rank's work away.
    const std::vector<double>& shares() const { return shares_; }

    static constexpr double kKeep = 0.5;  // weight of the sums so far against a new frame
    static constexpr double kStep = 0.5;  // how far one frame moves the shares
    static constexpr double kMaxSpeedRatio = 2.0;

  private:
    std::vector<double> seconds_, cost_;  // decayed sums per rank
    std::vector<double> shares_;
};

// One renderer's side of the exchange, the same for every scheme: the shares a frame is cut by,
// and the report posted when it is done. A renderer's first report is zeros: its first frame
// faults in pages and warms the caches, which later frames do not pay. Rendering thread only.
class RendererFeedback {
  public:
    // The shares for `frame` (folding in frame - 2's reports), or nullptr when frames under
    // `settings` are not cut by measured shares (uses_feedback). Once per frame, in order.
    const std::vector<double>* shares_for(Transport& transport, int frame,
                                          const FrameSettings& settings, const Holdings& holdings);
    // Posts this rank's report of `frame`: its workers' seconds in the frame's render work, per
    // worker, and the estimate it was given. Only for a frame shares_for gave shares.
    void report(Transport& transport, int frame, double seconds_per_worker, double cost);
    // The shares of the last shares_for, or nullptr before the first (a guess for the next
    // frame, e.g. which blocks to read ahead).
    const std::vector<double>* current() const {
        return feedback_ ? &feedback_->shares() : nullptr;
    }

  private:
    std::optional<BalanceFeedback> feedback_;  // made at first use
    int frames_reported_ = 0;
};

// True if frames under `settings` are cut by measured shares: balance and balance_feedback on,
// holdings that let work move, more than one rank. The same on every rank.
bool uses_feedback(const FrameSettings& settings, const Holdings& holdings, int num_ranks);

}  // namespace tessera::composite
