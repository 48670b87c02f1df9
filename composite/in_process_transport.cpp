#include "composite/in_process_transport.h"

#include "composite/detail/handler_slot.h"

#include "runtime/check.h"

#include <stdexcept>

namespace tessera::composite {

struct InProcessHub::Shared {
    int num_ranks = 0;
    std::atomic<bool> failed{false};
    // all_gather: a generation-counted rendezvous.
    std::mutex mutex;
    std::condition_variable cv;
    std::vector<std::vector<std::byte>> gather;
    int arrived = 0;
    std::int64_t generation = 0;
    std::vector<std::vector<std::byte>> last_result;
};

class InProcessHub::Endpoint : public Transport {
  public:
    Endpoint(InProcessHub& hub, int rank) : hub_(hub), rank_(rank) {}

    int rank() const override { return rank_; }
    int num_ranks() const override { return hub_.shared_->num_ranks; }

    void set_handler(Handler handler) override { slot_.set(std::move(handler)); }
    void clear_handler() override { slot_.clear(); }

    void send(int dest, Message&& message) override {
        TESSERA_CHECK(dest >= 0 && dest < num_ranks() && dest != rank_,
                      "bad destination {} from {}", dest, rank_);
        const std::int64_t bytes =
            static_cast<std::int64_t>(encoded_size(message));  // what MPI would move
        message.source_rank = rank_;
        bytes_sent_ += bytes;
        ++messages_sent_;
        hub_.endpoints_[static_cast<size_t>(dest)]->deliver(std::move(message), bytes);
    }

    std::vector<std::vector<std::byte>> all_gather(const std::vector<std::byte>& mine) override {
        Shared& s = *hub_.shared_;
        std::unique_lock lock(s.mutex);
        if (s.arrived == 0) s.gather.assign(static_cast<size_t>(s.num_ranks), {});
        s.gather[static_cast<size_t>(rank_)] = mine;
        const std::int64_t generation = s.generation;
        if (++s.arrived == s.num_ranks) {
            s.last_result = std::move(s.gather);
            s.arrived = 0;
            ++s.generation;
            s.cv.notify_all();
        } else {
            s.cv.wait(lock, [&] { return s.generation != generation || s.failed.load(); });
            if (s.generation == generation)
                throw std::runtime_error("job failed during all_gather");
        }
        return s.last_result;
    }

    // Delivery is synchronous: a barrier is all it takes.
    void drain() override { all_gather({}); }

    void abort_job(const std::string&, int) override {
        hub_.shared_->failed.store(true);
        std::lock_guard lock(hub_.shared_->mutex);
        hub_.shared_->cv.notify_all();
    }
    bool job_failed() const override { return hub_.shared_->failed.load(); }

    TransportStats stats() const override {
        return {bytes_sent_.load(), bytes_received_.load(), messages_sent_.load(),
                messages_received_.load()};
    }

    void deliver(Message&& message, std::int64_t bytes) {
        bytes_received_ += bytes;
        ++messages_received_;
        slot_.deliver(std::move(message));
    }

  private:
    InProcessHub& hub_;
    int rank_;
    detail::HandlerSlot slot_;
    std::atomic<std::int64_t> bytes_sent_{0}, bytes_received_{0}, messages_sent_{0},
        messages_received_{0};
};

InProcessHub::InProcessHub(int num_ranks) : shared_(std::make_unique<Shared>()) {
    TESSERA_CHECK_GE(num_ranks, 1);
    shared_->num_ranks = num_ranks;
    for (int r = 0; r < num_ranks; ++r) endpoints_.push_back(std::make_unique<Endpoint>(*this, r));
}

InProcessHub::~InProcessHub() = default;
int InProcessHub::num_ranks() const { return shared_->num_ranks; }
Transport& InProcessHub::endpoint(int rank) { return *endpoints_.at(static_cast<size_t>(rank)); }

}  // namespace tessera::composite
