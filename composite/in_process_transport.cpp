#include "composite/in_process_transport.h"

#include "composite/detail/handler_slot.h"

#include "runtime/check.h"

#include <cstdlib>
#include <cstring>
#include <new>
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
    // Every part of node memory allocated (also held by each rank's NodeMemory).
    std::vector<std::shared_ptr<std::byte>> node_parts;  // guarded by mutex
    // Tile claims: kClaimSlots per rank, rank r's from r * kClaimSlots; per rank the frame it
    // has begun.
    std::unique_ptr<std::atomic<std::int64_t>[]> claims;
    std::unique_ptr<std::atomic<std::int64_t>[]> begun;
};

namespace {
constexpr int kClaimSlots = 32768;
}  // namespace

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

    // One process is one node: every simulated rank shares memory with every other.
    std::vector<int> node_ranks() const override {
        std::vector<int> all(static_cast<size_t>(num_ranks()));
        for (int r = 0; r < num_ranks(); ++r) all[static_cast<size_t>(r)] = r;
        return all;
    }

    std::unique_ptr<NodeMemory> allocate_node_memory(std::size_t bytes) override;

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

    int claim_slots() const override { return kClaimSlots; }
    void begin_claims(int frame) override { hub_.shared_->begun[size_t(rank_)].store(frame); }
    Claim claim(int holder, int slot, int frame) override {
        TESSERA_CHECK(holder >= 0 && holder < num_ranks() && slot >= 0 && slot < kClaimSlots,
                      "claim of slot {} of rank {}", slot, holder);
        if (holder != rank_ && hub_.shared_->begun[size_t(holder)].load() < frame) {
            return Claim::NotYet;
        }
        std::atomic<std::int64_t>& word =
            hub_.shared_->claims[size_t(holder) * kClaimSlots + size_t(slot)];
        const std::int64_t mine = claim_value(frame, holder == rank_);
        std::int64_t before = word.load();
        while (before < mine && !word.compare_exchange_weak(before, mine)) {
        }
        return claim_outcome(before, frame);
    }
    bool taken(int slot, int frame) override {
        TESSERA_CHECK(slot >= 0 && slot < kClaimSlots, "read of claim slot {}", slot);
        return hub_.shared_->claims[size_t(rank_) * kClaimSlots + size_t(slot)].load() ==
               claim_value(frame, false);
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

// Parts allocated by each simulated rank and exchanged by address; each NodeMemory holds every
// part, so the memory lives while any rank's does. publish() is a rendezvous (its mutex orders
// the writes before it against the reads after it).
class InProcessNodeMemory : public NodeMemory {
  public:
    InProcessNodeMemory(Transport& endpoint, std::vector<std::shared_ptr<std::byte>> parts)
        : endpoint_(endpoint), parts_(std::move(parts)) {}
    std::byte* part(int index) const override {
        return parts_.at(static_cast<size_t>(index)).get();
    }
    void publish() override { endpoint_.all_gather({}); }

  private:
    Transport& endpoint_;
    std::vector<std::shared_ptr<std::byte>> parts_;
};

std::unique_ptr<NodeMemory> InProcessHub::Endpoint::allocate_node_memory(std::size_t bytes) {
    if (num_ranks() < 2) return nullptr;
    constexpr std::size_t kPage = 4096;
    std::shared_ptr<std::byte> part(
        static_cast<std::byte*>(std::aligned_alloc(kPage, (bytes + kPage) / kPage * kPage)),
        [](std::byte* p) { std::free(p); });
    if (!part) throw std::bad_alloc();
    {
        std::lock_guard lock(hub_.shared_->mutex);
        hub_.shared_->node_parts.push_back(part);
    }
    std::vector<std::byte> address(sizeof(std::byte*));
    std::byte* mine = part.get();
    std::memcpy(address.data(), &mine, sizeof mine);
    std::vector<std::shared_ptr<std::byte>> parts;
    for (const std::vector<std::byte>& a : all_gather(address)) {
        std::byte* p = nullptr;
        std::memcpy(&p, a.data(), sizeof p);
        std::lock_guard lock(hub_.shared_->mutex);
        for (const std::shared_ptr<std::byte>& q : hub_.shared_->node_parts) {
            if (q.get() == p) parts.push_back(q);
        }
    }
    return std::make_unique<InProcessNodeMemory>(*this, std::move(parts));
}

InProcessHub::InProcessHub(int num_ranks) : shared_(std::make_unique<Shared>()) {
    TESSERA_CHECK_GE(num_ranks, 1);
    shared_->num_ranks = num_ranks;
    const size_t slots = size_t(num_ranks) * kClaimSlots;
    shared_->claims = std::make_unique<std::atomic<std::int64_t>[]>(slots);
    for (size_t i = 0; i < slots; ++i) shared_->claims[i].store(-1, std::memory_order_relaxed);
    shared_->begun = std::make_unique<std::atomic<std::int64_t>[]>(size_t(num_ranks));
    for (int r = 0; r < num_ranks; ++r) shared_->begun[size_t(r)].store(-1);
    for (int r = 0; r < num_ranks; ++r) endpoints_.push_back(std::make_unique<Endpoint>(*this, r));
}

InProcessHub::~InProcessHub() = default;
int InProcessHub::num_ranks() const { return shared_->num_ranks; }
Transport& InProcessHub::endpoint(int rank) { return *endpoints_.at(static_cast<size_t>(rank)); }

}  // namespace tessera::composite
