// The published-state ring in shared memory: the daemon's side (StateShm, which owns a
// sealed memfd holding the StateRing the estimation thread publishes to, and ShmWakeups,
// one eventfd per shared-memory watcher) and the client's (ShmView, a read-only mapping
// of the fd the daemon hands out with its SHM reply, docs/protocol.md "Shared memory").
//
// gpsd exports its fixes through shared memory for the same reason: a watcher reading
// the ring costs the daemon nothing per watcher. Socket watchers cost one send() each
// per sample, which is what limits the sample-to-client latency of the sixteenth
// (docs/performance.md). The memfd is sealed against growing, shrinking and any writable
// mapping but the daemon's own (F_SEAL_FUTURE_WRITE, memfd_create(2)): a client can read
// the ring and nothing else. The ring is SeqRing (seqlock.hpp), whose words are lock-free
// std::atomic, so readers in another process are as well-defined as readers in another
// thread. A client checks those seals before it maps the fd (ShmView), so nobody else
// can change the ring's size under it or write it, and reads with bounded retries
// (SeqRing::try_read), so a daemon that died in the middle of a write cannot hold it.
//
// The wake-up is per watcher: each connection that asks SHM gets an eventfd of its own,
// which the daemon's shared-memory notifier thread writes after each publish. A client
// can read or write only its own, so whatever it does to it (read it, or write it full
// so that the daemon's writes fail) silences nobody but itself.
//
// Threading: StateShm is built by the control thread before the estimation thread starts;
// ShmView is a reader like any SeqRing reader. ShmWakeups: add/remove from the socket
// thread, notify_all from the notifier thread, any() from the estimation thread.
// Errors: std::system_error from StateShm's constructor and ShmWakeups::add; ShmError,
// with the reason, from ShmView's.
#pragma once

#include "base/fd.hpp"
#include "daemon/published.hpp"
#include "daemon/seqlock.hpp"

#include <sys/types.h>

#include <atomic>
#include <cstddef>
#include <cstdint>
#include <mutex>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

namespace gfimu::daemon {

// 4096 states: four seconds at 1 kHz for a reader that fell behind.
using StateRing = SeqRing<PublishedState, 4096>;

// The first bytes of the shared memory. A reader checks every field against its own
// build before it trusts the ring behind it (the layout is this build's C++ types, so a
// client must come from the same gfimu release as the daemon).
struct ShmHeader {
  char magic[8];               // "GFIMUSHM"
  std::uint32_t layout;        // kShmLayout
  std::uint32_t header_bytes;  // sizeof(ShmHeader)
  std::uint64_t ring_offset;   // where the StateRing starts
  std::uint64_t ring_bytes;    // sizeof(StateRing)
  std::uint32_t slots;         // StateRing::capacity()
  std::uint32_t state_bytes;   // sizeof(PublishedState)
};
inline constexpr std::uint32_t kShmLayout = 2;  // 2: PublishedState::t_real

class ShmError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// The daemon's side: a memfd named "gfimu-states", mapped read-write here, sealed.
class StateShm {
 public:
  StateShm();
  ~StateShm();
  StateShm(const StateShm&) = delete;
  StateShm& operator=(const StateShm&) = delete;

  StateRing& ring() { return *ring_; }
  const StateRing& ring() const { return *ring_; }
  int fd() const { return fd_.get(); }  // hand this out: it cannot be mapped writable
  std::size_t size() const { return size_; }

 private:
  Fd fd_;
  void* base_ = nullptr;
  std::size_t size_ = 0;
  StateRing* ring_ = nullptr;
};

// The seals StateShm applies and ShmView requires (F_SEAL_WRITE, which would also stop the
// daemon, counts for F_SEAL_FUTURE_WRITE).
int shm_required_seals();
// Why a file's seals (F_GET_SEALS) are not the ones a state ring must carry ("" when they are).
std::string shm_seals_missing(int seals);

// The client's side: maps fd read-only after checking, before any mapping, that it is
// sealed (shm_required_seals: its size and contents can then change only through the
// daemon's own mapping), its size and its header. `what` names the source in errors
// ("shared memory from /run/gfimu/gfimu.sock").
class ShmView {
 public:
  ShmView(int fd, const std::string& what);
  ~ShmView();
  ShmView(const ShmView&) = delete;
  ShmView& operator=(const ShmView&) = delete;

  const StateRing& ring() const { return *ring_; }

 private:
  const void* base_ = nullptr;
  std::size_t size_ = 0;
  const StateRing* ring_ = nullptr;
};

// Why a header does not describe this build's ring of `size` bytes ("" when it does).
std::string shm_header_mismatch(const ShmHeader& h, std::size_t size);

// The shared-memory watchers' wake-ups: one non-blocking eventfd per watcher, owned here.
// notify_all() writes 1 to each; a write that fails (the counter is full: only the
// watcher holding that eventfd can have filled it) is skipped, so each watcher's
// wake-ups depend on nobody but itself.
class ShmWakeups {
 public:
  ShmWakeups() = default;
  ShmWakeups(const ShmWakeups&) = delete;
  ShmWakeups& operator=(const ShmWakeups&) = delete;

  // A new watcher's eventfd, written by every notify_all() from now on; it stays owned
  // here until remove(). Throws std::system_error when no eventfd can be created.
  int add();
  // Stops writing fd and closes it (notify_all never writes a closed or reused number).
  void remove(int fd) noexcept;
  // yield: sched_yield() after each write but the last, so that a watcher woken on this
  // CPU runs at once. The fair scheduler lets the waker run on after a wake-up, and with
  // the watchers and the notifier on one CPU (realtime.cpu) the first watcher would wait
  // for every other watcher's write (about 20 us more at the p50 with 16). A real-time
  // notifier needs none: a real-time watcher preempts it, a normal one waits anyway.
  void notify_all(bool yield = false) noexcept;
  // Whether any watcher is registered, for the publishing thread after each publish. A
  // read-modify-write, like add()'s increment: if it reads 0, add() reads from it, and
  // whoever add() then hands the eventfd to sees every state published before (so a
  // watcher attaching while the daemon publishes never waits for a state it missed).
  bool any() noexcept { return count_.fetch_add(0, std::memory_order_acq_rel) != 0; }
  std::size_t size() const;

 private:
  mutable std::mutex m_;
  std::vector<Fd> fds_;
  std::atomic<std::uint32_t> count_{0};
};

// One connection's shared-memory wake-up: its eventfd in a ShmWakeups, removed again
// when this is destroyed (the connection closed).
class ShmWakeup {
 public:
  explicit ShmWakeup(ShmWakeups& w) : w_(w), fd_(w.add()) {}
  ~ShmWakeup() { w_.remove(fd_); }
  ShmWakeup(const ShmWakeup&) = delete;
  ShmWakeup& operator=(const ShmWakeup&) = delete;
  int fd() const { return fd_; }

 private:
  ShmWakeups& w_;
  int fd_;
};

// Sends one SHM reply line on a Unix stream socket with the ring's memfd and the
// watcher's eventfd attached (unix(7), SCM_RIGHTS), in that order, without blocking.
// Returns what sendmsg(2) returns (EINTR retried): the bytes of `line` sent, or -1 and errno.
ssize_t send_shm_reply(int sock, std::string_view line, int memfd, int eventfd) noexcept;

}  // namespace gfimu::daemon
