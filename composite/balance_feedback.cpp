#include "composite/balance_feedback.h"

#include "runtime/check.h"

#include <algorithm>

namespace tessera::composite {

BalanceFeedback::BalanceFeedback(int num_ranks)
    : seconds_(static_cast<size_t>(num_ranks), 0.0),
      cost_(static_cast<size_t>(num_ranks), 0.0),
      shares_(static_cast<size_t>(num_ranks), 1.0 / num_ranks) {
    TESSERA_CHECK_GE(num_ranks, 1);
}

void BalanceFeedback::add(const std::vector<RankReport>& reports) {
    TESSERA_CHECK_EQ(reports.size(), shares_.size(), "reports of a frame");
    const size_t n = shares_.size();
    for (size_t r = 0; r < n; ++r) {
        TESSERA_CHECK(reports[r].seconds >= 0 && reports[r].cost >= 0,
                      "rank {} reported {} s for cost {}", r, reports[r].seconds, reports[r].cost);
        seconds_[r] = kKeep * seconds_[r] + reports[r].seconds;
        cost_[r] = kKeep * cost_[r] + reports[r].cost;
    }
    std::vector<double> speed(n, 0.0);
    double sum = 0;
    size_t known = 0;
    for (size_t r = 0; r < n; ++r) {
        if (seconds_[r] > 0 && cost_[r] > 0) {
            speed[r] = cost_[r] / seconds_[r];
            sum += speed[r];
            ++known;
        }
    }
    if (known == 0) return;  // nothing measured yet: the shares stay
    const double mean = sum / static_cast<double>(known);
    double total = 0;
    for (size_t r = 0; r < n; ++r) {
        if (speed[r] == 0) speed[r] = mean;
        speed[r] = std::clamp(speed[r], mean / kMaxSpeedRatio, mean * kMaxSpeedRatio);
        total += speed[r];
    }
    // Half way from the shares the last cut used to the measured ones: the estimate's error
    // moves with the view, and a frame's timing carries the host's noise, so a full step
    // would chase both.
    for (size_t r = 0; r < n; ++r)
        shares_[r] = kStep * (speed[r] / total) + (1 - kStep) * shares_[r];
}

void BalanceFeedback::take_reports(Transport& transport, int frame) {
    const std::vector<std::vector<double>> reports = transport.take_frame_reports(frame - 2);
    if (reports.empty()) return;
    std::vector<RankReport> frame_reports;
    for (const std::vector<double>& r : reports) {
        TESSERA_CHECK_EQ(r.size(), 2u, "values in a frame report");
        frame_reports.push_back({r[0], r[1]});
    }
    add(frame_reports);
}

void BalanceFeedback::post_report(Transport& transport, int frame, RankReport mine) {
    transport.post_frame_report(frame, {mine.seconds, mine.cost});
}

const std::vector<double>* RendererFeedback::shares_for(Transport& transport, int frame,
                                                        const FrameSettings& settings,
                                                        const Holdings& holdings) {
    if (!uses_feedback(settings, holdings, transport.num_ranks())) return nullptr;
    if (!feedback_) feedback_.emplace(transport.num_ranks());
    feedback_->take_reports(transport, frame);
    return &feedback_->shares();
}

void RendererFeedback::report(Transport& transport, int frame, double seconds_per_worker,
                              double cost) {
    const bool warm = frames_reported_++ > 0;
    BalanceFeedback::post_report(transport, frame,
                                 warm ? RankReport{seconds_per_worker, cost} : RankReport{});
}

bool uses_feedback(const FrameSettings& settings, const Holdings& holdings, int num_ranks) {
    return settings.balance && settings.balance_feedback && holdings.can_balance() && num_ranks > 1;
}

}  // namespace tessera::composite
