// Tests of runtime/work_stealing_deque.h: the owner's LIFO end, the thieves' FIFO end, growth,
// and exactly-once hand-out of every item under concurrent pop and steal.

#include "runtime/work_stealing_deque.h"

#include <atomic>
#include <catch2/catch.hpp>
#include <cstdint>
#include <thread>
#include <vector>

namespace tessera::runtime {
namespace {

// Items are pointers into one array, so a taken pointer maps back to its index.
std::vector<int> make_items(int count) {
    std::vector<int> items(static_cast<std::size_t>(count));
    for (int i = 0; i < count; ++i) items[static_cast<std::size_t>(i)] = i;
    return items;
}

TEST_CASE("the owner pops the items it pushed in last-in first-out order",
          "[runtime][work_stealing_deque]") {
    std::vector<int> items = make_items(5);
    WorkStealingDeque<int*> deque;
    for (int& item : items) deque.push(&item);
    CHECK(deque.size() == 5);
    for (int expected = 4; expected >= 0; --expected) {
        int* item = deque.pop();
        REQUIRE(item != nullptr);
        CHECK(*item == expected);
    }
    CHECK(deque.pop() == nullptr);
    CHECK(deque.empty());
}

TEST_CASE("a thief steals the oldest item first", "[runtime][work_stealing_deque]") {
    std::vector<int> items = make_items(4);
    WorkStealingDeque<int*> deque;
    for (int& item : items) deque.push(&item);
    int* first = deque.steal();
    REQUIRE(first != nullptr);
    CHECK(*first == 0);
    int* newest = deque.pop();
    REQUIRE(newest != nullptr);
    CHECK(*newest == 3);
    int* second = deque.steal();
    REQUIRE(second != nullptr);
    CHECK(*second == 1);
    CHECK(deque.size() == 1);
}

TEST_CASE("pop and steal on an empty deque return nullptr and leave it usable",
          "[runtime][work_stealing_deque]") {
    WorkStealingDeque<int*> deque;
    CHECK(deque.pop() == nullptr);
    CHECK(deque.steal() == nullptr);
    CHECK(deque.pop() == nullptr);
    int value = 7;
    deque.push(&value);
    CHECK(deque.steal() == &value);
    CHECK(deque.size() == 0);
}

TEST_CASE("the deque grows past its initial capacity and keeps every item in order",
          "[runtime][work_stealing_deque]") {
    constexpr int kCount = 1000;
    std::vector<int> items = make_items(kCount);
    WorkStealingDeque<int*> deque(2);
    CHECK(deque.capacity() == 2);
    // Take a few from the top first so that the live range wraps around the ring when it grows.
    for (int i = 0; i < 3; ++i) deque.push(&items[static_cast<std::size_t>(i)]);
    CHECK(*deque.steal() == 0);
    CHECK(*deque.steal() == 1);
    for (int i = 3; i < kCount; ++i) deque.push(&items[static_cast<std::size_t>(i)]);
    CHECK(deque.capacity() >= kCount - 2);
    CHECK(deque.size() == kCount - 2);
    CHECK(*deque.steal() == 2);
    for (int expected = kCount - 1; expected >= 3; --expected) {
        int* item = deque.pop();
        REQUIRE(item != nullptr);
        CHECK(*item == expected);
    }
    CHECK(deque.pop() == nullptr);
}

TEST_CASE("the initial capacity is rounded up to a power of two",
          "[runtime][work_stealing_deque]") {
    CHECK(WorkStealingDeque<int*>(0).capacity() == 2);
    CHECK(WorkStealingDeque<int*>(3).capacity() == 4);
    CHECK(WorkStealingDeque<int*>(64).capacity() == 64);
}

TEST_CASE("under concurrent pop and steal every item is taken exactly once",
          "[runtime][work_stealing_deque]") {
    const int num_thieves = GENERATE(1, 2, 3, 4, 8);
    CAPTURE(num_thieves);
    constexpr int kCount = 20000;
    std::vector<int> items = make_items(kCount);
    // A tiny initial buffer, so that growth happens while thieves are reading.
    WorkStealingDeque<int*> deque(2);
    std::atomic<bool> owner_done{false};

    // taken[k][i]: how often taker k got item i (taker 0 is the owner). Each taker writes its own
    // row; the rows are read after join().
    std::vector<std::vector<int>> taken(static_cast<std::size_t>(num_thieves) + 1,
                                        std::vector<int>(kCount, 0));
    std::vector<std::thread> thieves;
    for (int k = 1; k <= num_thieves; ++k) {
        thieves.emplace_back([&deque, &owner_done, &row = taken[static_cast<std::size_t>(k)]] {
            // Acquire: pairs with the owner's release store; only for exiting, items are counted
            // in per-thread rows.
            while (!owner_done.load(std::memory_order_acquire)) {
                if (int* item = deque.steal()) {
                    ++row[static_cast<std::size_t>(*item)];
                } else {
                    std::this_thread::yield();
                }
            }
        });
    }
    std::vector<int>& owner_row = taken[0];
    for (int i = 0; i < kCount; ++i) {
        deque.push(&items[static_cast<std::size_t>(i)]);
        // Pop now and then, so that the owner races thieves for the last item too.
        if (i % 3 == 0) {
            if (int* item = deque.pop()) ++owner_row[static_cast<std::size_t>(*item)];
        }
    }
    while (int* item = deque.pop()) ++owner_row[static_cast<std::size_t>(*item)];
    owner_done.store(true, std::memory_order_release);  // see the thieves' acquire load
    for (std::thread& thief : thieves) thief.join();

    CHECK(deque.empty());
    std::vector<int> not_taken_once;
    std::int64_t stolen = 0;
    for (int i = 0; i < kCount; ++i) {
        int times = 0;
        for (std::size_t k = 0; k < taken.size(); ++k) {
            times += taken[k][static_cast<std::size_t>(i)];
            if (k > 0) stolen += taken[k][static_cast<std::size_t>(i)];
        }
        if (times != 1) not_taken_once.push_back(i);
    }
    INFO("items stolen by thieves: " << stolen);
    CHECK(not_taken_once == std::vector<int>{});
}

}  // namespace
}  // namespace tessera::runtime
