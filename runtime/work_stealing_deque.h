#pragma once
// A growable Chase-Lev work-stealing deque, following
//   N. M. Lê, A. Pop, A. Cohen, F. Zappa Nardelli, "Correct and Efficient Work-Stealing for Weak
//   Memory Models", PPoPP 2013 (figure 1, the C11 version),
// which builds on D. Chase, Y. Lev, "Dynamic Circular Work-Stealing Deque", SPAA 2005.
//
// One owner thread pushes and pops at the bottom (LIFO); any number of thieves steal from the top
// (FIFO). The ring buffer doubles when full; a replaced buffer is retired, not freed, because a
// thief may still be reading it, and all buffers are freed by the destructor.
//
// One deliberate difference from the paper: the paper's two seq_cst fences (in take and steal)
// are expressed as seq_cst orderings on the neighbouring loads and stores of `top_` and `bottom_`,
// and its release fence in push as a release store of `bottom_`. This is the same store-load
// ordering (on x86-64 the seq_cst store of `bottom_` compiles to the xchg that the fence would
// have been), but ThreadSanitizer understands it: TSan does not model std::atomic_thread_fence
// (GCC warns with -Wtsan) and would otherwise report false races on the tasks passed through.

#include <atomic>
#include <cstdint>
#include <memory>
#include <type_traits>
#include <vector>

namespace tessera::runtime {

// Size of a cache line on the targets we build for (x86-64, aarch64). Not
// std::hardware_destructive_interference_size: GCC warns that its value may change between builds.
inline constexpr std::size_t kCacheLineBytes = 64;

// A single-owner, multi-thief deque of pointers. T must be a pointer type; nullptr is the "no
// item" result and must not be pushed. The deque never owns what the pointers point to.
// Thread safety: push() and pop() only from the owner thread (one thread for the deque's
// lifetime, or hand-overs that are externally synchronized); steal(), empty() and size() from any
// thread. Construction and destruction must not race with any other call.
template <typename T>
class WorkStealingDeque {
    static_assert(std::is_pointer_v<T>, "WorkStealingDeque holds pointers");

  public:
    // Creates an empty deque whose ring buffer holds `initial_capacity` items before it first
    // grows. `initial_capacity` is rounded up to a power of two (at least 2).
    explicit WorkStealingDeque(std::int64_t initial_capacity = 256);
    ~WorkStealingDeque();
    WorkStealingDeque(const WorkStealingDeque&) = delete;
    WorkStealingDeque& operator=(const WorkStealingDeque&) = delete;

    // Owner only. Adds `item` (non-null) at the bottom, growing the buffer if it is full.
    // Throws std::bad_alloc if growing fails (the deque is then unchanged).
    void push(T item);

    // Owner only. Removes and returns the most recently pushed item, or nullptr if the deque is
    // empty (or a thief took the last item first).
    T pop();

    // Any thread. Removes and returns the oldest item, or nullptr if the deque is empty. When it
    // loses a race for an item to another thief or the owner it retries, so nullptr means the
    // deque was seen empty (lock-free: a retry only happens when some other call took an item).
    T steal();

    // Any thread. A snapshot that may be stale by the time it returns.
    bool empty() const { return size() <= 0; }
    std::int64_t size() const;

    // Owner only. Number of items the current buffer holds (for tests of growth).
    std::int64_t capacity() const {
        // Relaxed: only the owner replaces buffer_, so it reads its own latest value.
        return buffer_.load(std::memory_order_relaxed)->capacity;
    }

  private:
    // A power-of-two ring of atomic slots, indexed by the unbounded top/bottom counters.
    struct Buffer {
        explicit Buffer(std::int64_t capacity_in)
            : capacity(capacity_in),
              mask(capacity_in - 1),
              slots(new std::atomic<T>[capacity_in]) {}
        // Slots are atomics so that a thief reading a slot the owner is rewriting is a race on
        // an atomic (its value is then discarded because the thief's CAS on top fails), not UB.
        // Both accesses are relaxed: the slot's publication is carried by bottom_/top_.
        T get(std::int64_t index) const {
            return slots[index & mask].load(std::memory_order_relaxed);
        }
        void put(std::int64_t index, T item) {
            slots[index & mask].store(item, std::memory_order_relaxed);
        }

        const std::int64_t capacity;
        const std::int64_t mask;
        std::unique_ptr<std::atomic<T>[]> slots;
    };

    Buffer* grow(Buffer* old, std::int64_t bottom, std::int64_t top);

    // top_ is written by thieves (CAS) and by the owner taking the last item; bottom_ only by the
    // owner. Each sits on its own cache line so that the owner's bottom_ updates do not bounce
    // the line thieves CAS on, and vice versa.
    alignas(kCacheLineBytes) std::atomic<std::int64_t> top_{0};
    alignas(kCacheLineBytes) std::atomic<std::int64_t> bottom_{0};
    alignas(kCacheLineBytes) std::atomic<Buffer*> buffer_;
    std::vector<std::unique_ptr<Buffer>> retired_;  // owner only; freed by the destructor
};

// ---- implementation -------------------------------------------------------------------------

template <typename T>
WorkStealingDeque<T>::WorkStealingDeque(std::int64_t initial_capacity) {
    std::int64_t capacity = 2;
    while (capacity < initial_capacity) capacity *= 2;
    // Relaxed: nothing else can see the deque before its construction is complete and published
    // by whatever hands it to other threads (e.g. std::thread's constructor).
    buffer_.store(new Buffer(capacity), std::memory_order_relaxed);
}

template <typename T>
WorkStealingDeque<T>::~WorkStealingDeque() {
    // Relaxed: the destructor runs after every other call has finished (precondition).
    delete buffer_.load(std::memory_order_relaxed);
}

template <typename T>
void WorkStealingDeque<T>::push(T item) {
    // Relaxed: only the owner writes bottom_ and buffer_, so it reads its own latest values.
    std::int64_t b = bottom_.load(std::memory_order_relaxed);
    // Acquire: pairs with a thief's successful CAS of top_, so that thief's read of the slot
    // happens before we overwrite that slot (paper: load_explicit(&q->top, acquire)).
    std::int64_t t = top_.load(std::memory_order_acquire);
    Buffer* buffer = buffer_.load(std::memory_order_relaxed);  // owner's own value (see above)
    if (b - t > buffer->capacity - 1) buffer = grow(buffer, b, t);
    buffer->put(b, item);
    // Release: publishes the slot (and everything the owner wrote to *item before pushing) to a
    // thief that acquire-loads bottom_; replaces the paper's release fence + relaxed store.
    bottom_.store(b + 1, std::memory_order_release);
}

template <typename T>
T WorkStealingDeque<T>::pop() {
    // Relaxed: owner's own values.
    std::int64_t b = bottom_.load(std::memory_order_relaxed) - 1;
    Buffer* buffer = buffer_.load(std::memory_order_relaxed);
    // Seq_cst: this store must be ordered before the load of top_ below (store-load), so that a
    // thief either sees the reserved bottom or we see its increment of top_; the paper's fence.
    bottom_.store(b, std::memory_order_seq_cst);
    // Seq_cst: second half of the same store-load pairing with steal().
    std::int64_t t = top_.load(std::memory_order_seq_cst);
    if (t > b) {
        // Empty: undo the reservation. Relaxed: nothing is published by restoring bottom_.
        bottom_.store(b + 1, std::memory_order_relaxed);
        return nullptr;
    }
    T item = buffer->get(b);
    if (t == b) {
        // The last item: thieves may be racing for it, so take it the way they do.
        // Seq_cst on success: orders against the thieves' seq_cst accesses of top_ (paper: the
        // CAS is seq_cst). Relaxed on failure: we only learn that a thief won.
        if (!top_.compare_exchange_strong(t, t + 1, std::memory_order_seq_cst,
                                          std::memory_order_relaxed)) {
            item = nullptr;
        }
        // Relaxed: the deque is empty again (top == bottom); there is nothing to publish.
        bottom_.store(b + 1, std::memory_order_relaxed);
    }
    return item;
}

template <typename T>
T WorkStealingDeque<T>::steal() {
    while (true) {
        // Seq_cst: must be ordered before the load of bottom_ (load-load across the owner's
        // seq_cst store in pop); the paper's acquire load + seq_cst fence.
        std::int64_t t = top_.load(std::memory_order_seq_cst);
        // Seq_cst: the other side of pop()'s store-load pairing; it is also an acquire that
        // synchronizes with push()'s release store, which publishes slot t.
        std::int64_t b = bottom_.load(std::memory_order_seq_cst);
        if (t >= b) return nullptr;
        // Acquire: pairs with grow()'s release store, so the copied slots are visible. An older
        // buffer is fine too: retired buffers stay valid and still hold slot t if t is current.
        Buffer* buffer = buffer_.load(std::memory_order_acquire);
        T item = buffer->get(t);
        // Seq_cst on success: claims slot t against the owner's pop() and other thieves (paper:
        // seq_cst CAS). Relaxed on failure: we just retry from a fresh top_.
        if (top_.compare_exchange_strong(t, t + 1, std::memory_order_seq_cst,
                                         std::memory_order_relaxed)) {
            return item;
        }
    }
}

template <typename T>
std::int64_t WorkStealingDeque<T>::size() const {
    // Relaxed: a snapshot for heuristics and tests; it synchronizes with nothing.
    std::int64_t b = bottom_.load(std::memory_order_relaxed);
    std::int64_t t = top_.load(std::memory_order_relaxed);
    return b - t;
}

template <typename T>
typename WorkStealingDeque<T>::Buffer* WorkStealingDeque<T>::grow(Buffer* old, std::int64_t bottom,
                                                                  std::int64_t top) {
    auto bigger = std::make_unique<Buffer>(old->capacity * 2);
    for (std::int64_t i = top; i < bottom; ++i) bigger->put(i, old->get(i));
    retired_.reserve(retired_.size() + 1);  // may throw; do it before anything is changed
    retired_.emplace_back(old);
    Buffer* raw = bigger.release();
    // Release: a thief that acquire-loads buffer_ must see the copied slots and the new
    // buffer's capacity/mask.
    buffer_.store(raw, std::memory_order_release);
    return raw;
}

}  // namespace tessera::runtime
