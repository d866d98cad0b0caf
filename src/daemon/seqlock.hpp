// Lock-free publication of plain values from one writer to many readers.
//   SeqLock<T>: the latest value (Lamport/Linux seqcount). The payload is copied as
//     atomic 64-bit words, so readers racing a write are well-defined C++ (Boehm, "Can
//     seqlocks get along with programming language memory models?", 2012); a torn read
//     is detected by the sequence and retried. The order comes from release stores and
//     acquire loads of the words themselves, not from standalone fences, so
//     ThreadSanitizer models all of it (on x86 both are plain moves).
//   SeqRing<T, N>: the last N values by index, so a reader that woke late can still
//     hand every sample to a full-rate watcher.
// Threading: one writer thread, any number of reader threads; writers never wait,
// readers retry only while a write is in progress. A reader in another process, whose
// writer can die in the middle of a store and leave the sequence odd for good, uses the
// bounded try_load()/try_read() instead (shm.hpp). Errors: none; nothing allocates.
#pragma once

#include <array>
#include <atomic>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <type_traits>

namespace gfimu::daemon {

template <typename T>
class SeqLock {
  static_assert(std::is_trivially_copyable_v<T>);
  static constexpr std::size_t kWords = (sizeof(T) + 7) / 8;

 public:
  SeqLock() {
    store(T{});
    seq_.store(0, std::memory_order_relaxed);
  }

  void store(const T& v) noexcept {
    std::array<std::uint64_t, kWords> w{};
    std::memcpy(w.data(), &v, sizeof(T));
    const std::uint64_t s = seq_.load(std::memory_order_relaxed);
    seq_.store(s + 1, std::memory_order_relaxed);  // odd: write in progress
    // Release: a reader that loads a new word (acquire) also sees the odd sequence.
    for (std::size_t i = 0; i < kWords; ++i) data_[i].store(w[i], std::memory_order_release);
    seq_.store(s + 2, std::memory_order_release);
  }

  // The latest value. Returns the version (0 = never written; even numbers otherwise).
  std::uint64_t load(T& out) const noexcept {
    std::array<std::uint64_t, kWords> w{};
    for (;;) {
      const std::uint64_t s1 = seq_.load(std::memory_order_acquire);
      if (s1 & 1u) continue;
      // Acquire: the second load of the sequence cannot move before any word's load.
      for (std::size_t i = 0; i < kWords; ++i) w[i] = data_[i].load(std::memory_order_acquire);
      if (seq_.load(std::memory_order_relaxed) == s1) {
        std::memcpy(static_cast<void*>(&out), w.data(), sizeof(T));  // T is trivially copyable
        return s1;
      }
    }
  }

  // load() with at most `tries` attempts: false (and `out` untouched) when every one met a
  // write in progress, as it does for ever once a writer died in the middle of a store.
  // A live writer's store takes well under a microsecond, so a few hundred tries (each
  // with a pause) only fail when the writer stopped mid-store (died, or was descheduled).
  bool try_load(T& out, unsigned tries) const noexcept {
    std::array<std::uint64_t, kWords> w{};
    for (unsigned k = 0; k < tries; ++k) {
      if (k > 0) cpu_relax();
      const std::uint64_t s1 = seq_.load(std::memory_order_acquire);
      if (s1 & 1u) continue;
      for (std::size_t i = 0; i < kWords; ++i) w[i] = data_[i].load(std::memory_order_acquire);
      if (seq_.load(std::memory_order_relaxed) == s1) {
        std::memcpy(static_cast<void*>(&out), w.data(), sizeof(T));
        return true;
      }
    }
    return false;
  }

  std::uint64_t version() const noexcept { return seq_.load(std::memory_order_acquire); }

 private:
  static void cpu_relax() noexcept {
#if defined(__x86_64__) || defined(__i386__)
    __builtin_ia32_pause();
#elif defined(__aarch64__)
    asm volatile("yield" ::: "memory");
#endif
  }

  std::atomic<std::uint64_t> seq_{0};
  std::array<std::atomic<std::uint64_t>, kWords> data_{};
};

// T must have a `std::uint64_t index` member naming its position in the stream.
template <typename T, std::size_t N>
class SeqRing {
 public:
  // Writer: value.index must be one more than the previous value's.
  void publish(const T& v) noexcept {
    slots_[v.index % N].store(v);
    count_.store(v.index + 1, std::memory_order_release);
  }
  // Number of values published so far (the next index).
  std::uint64_t count() const noexcept { return count_.load(std::memory_order_acquire); }
  // The value with this index; false if it is not published yet or already overwritten.
  bool read(std::uint64_t index, T& out) const noexcept {
    if (index >= count()) return false;
    slots_[index % N].load(out);
    return out.index == index;
  }
  // read() for a reader that must not wait on a writer that may be gone: kBusy when the
  // slot was mid-write for all of `tries` attempts (SeqLock::try_load).
  enum class Read { kOk, kMissing, kBusy };
  Read try_read(std::uint64_t index, T& out, unsigned tries) const noexcept {
    if (index >= count()) return Read::kMissing;
    if (!slots_[index % N].try_load(out, tries)) return Read::kBusy;
    return out.index == index ? Read::kOk : Read::kMissing;
  }
  bool latest(T& out) const noexcept {
    for (;;) {
      const std::uint64_t c = count();
      if (c == 0) return false;
      if (read(c - 1, out)) return true;
    }
  }
  static constexpr std::size_t capacity() { return N; }

 private:
  std::array<SeqLock<T>, N> slots_;
  std::atomic<std::uint64_t> count_{0};
};

}  // namespace gfimu::daemon
