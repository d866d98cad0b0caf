// Bounded single-producer single-consumer queue (Lamport ring with cached indices, as in
// folly::ProducerConsumerQueue / rigtorp::SPSCQueue). Storage is allocated once, at
// construction; push and pop never allocate, lock or block.
// Threading: exactly one thread calls try_push, exactly one other calls try_pop/front;
// size_approx/empty may be called by either. Errors: the constructor throws
// std::invalid_argument for a zero capacity; nothing else throws.
#pragma once

#include <atomic>
#include <cstddef>
#include <memory>
#include <new>
#include <stdexcept>
#include <type_traits>

namespace gfimu::daemon {

// 64 bytes on the x86-64 and aarch64 SBCs we target; the standard constant warns on GCC.
inline constexpr std::size_t kCacheLine = 64;

template <typename T>
class SpscQueue {
  static_assert(std::is_trivially_copyable_v<T>, "elements are copied by value between threads");

 public:
  // Holds up to `capacity` elements (one extra slot distinguishes full from empty).
  explicit SpscQueue(std::size_t capacity) : size_(capacity + 1), slots_(new T[capacity + 1]) {
    if (capacity == 0) throw std::invalid_argument("SpscQueue capacity must be > 0");
  }
  SpscQueue(const SpscQueue&) = delete;
  SpscQueue& operator=(const SpscQueue&) = delete;

  std::size_t capacity() const { return size_ - 1; }

  // Producer. False (and nothing stored) when the queue is full.
  bool try_push(const T& v) noexcept {
    const std::size_t w = write_.load(std::memory_order_relaxed);
    const std::size_t next = w + 1 == size_ ? 0 : w + 1;
    if (next == read_cache_) {
      read_cache_ = read_.load(std::memory_order_acquire);
      if (next == read_cache_) return false;
    }
    slots_[w] = v;
    write_.store(next, std::memory_order_release);
    return true;
  }

  // Consumer. False when empty.
  bool try_pop(T& out) noexcept {
    const std::size_t r = read_.load(std::memory_order_relaxed);
    if (r == write_cache_) {
      write_cache_ = write_.load(std::memory_order_acquire);
      if (r == write_cache_) return false;
    }
    out = slots_[r];
    read_.store(r + 1 == size_ ? 0 : r + 1, std::memory_order_release);
    return true;
  }

  bool empty() const noexcept {
    return read_.load(std::memory_order_acquire) == write_.load(std::memory_order_acquire);
  }
  std::size_t size_approx() const noexcept {
    const std::size_t w = write_.load(std::memory_order_acquire);
    const std::size_t r = read_.load(std::memory_order_acquire);
    return w >= r ? w - r : w + size_ - r;
  }

 private:
  const std::size_t size_;
  std::unique_ptr<T[]> slots_;
  // Producer and consumer indices on their own cache lines: no false sharing.
  alignas(kCacheLine) std::atomic<std::size_t> write_{0};
  std::size_t read_cache_ = 0;  // producer's copy of read_
  alignas(kCacheLine) std::atomic<std::size_t> read_{0};
  std::size_t write_cache_ = 0;  // consumer's copy of write_
};

}  // namespace gfimu::daemon
