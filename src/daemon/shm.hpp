// The published-state ring in shared memory: the daemon's side (StateShm, which owns a
// sealed memfd holding the StateRing the estimation thread publishes to) and the
// client's (ShmView, a read-only mapping of the fd the daemon hands out with its SHM
// reply, docs/protocol.md "Shared memory").
//
// gpsd exports its fixes through shared memory for the same reason: a watcher reading
// the ring costs the daemon nothing per watcher. Socket watchers cost one send() each
// per sample, which is what limits the sample-to-client latency of the sixteenth
// (docs/performance.md). The memfd is sealed against growing, shrinking and any writable
// mapping but the daemon's own (F_SEAL_FUTURE_WRITE, memfd_create(2)): a client can read
// the ring and nothing else. The ring is SeqRing (seqlock.hpp), whose words are lock-free
// std::atomic, so readers in another process are as well-defined as readers in another
// thread.
//
// Threading: StateShm is built by the control thread before the estimation thread starts;
// ShmView is a reader like any SeqRing reader. Errors: std::system_error from StateShm's
// constructor; ShmError, with the reason, from ShmView's.
#pragma once

#include "daemon/fd.hpp"
#include "daemon/published.hpp"
#include "daemon/seqlock.hpp"

#include <cstddef>
#include <cstdint>
#include <stdexcept>

namespace gfimu::daemon {

// 4096 states: four seconds at 1 kHz for a reader that fell behind.
using StateRing = SeqRing<PublishedState, 4096>;

// The first bytes of the shared memory. A reader checks every field against its own
// build before it trusts the ring behind it (the layout is this build's C++ types, so a
// client must come from the same gfimu release as the daemon).
struct ShmHeader {
  char magic[8];              // "GFIMUSHM"
  std::uint32_t layout;       // kShmLayout
  std::uint32_t header_bytes; // sizeof(ShmHeader)
  std::uint64_t ring_offset;  // where the StateRing starts
  std::uint64_t ring_bytes;   // sizeof(StateRing)
  std::uint32_t slots;        // StateRing::capacity()
  std::uint32_t state_bytes;  // sizeof(PublishedState)
};
inline constexpr std::uint32_t kShmLayout = 1;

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

// The client's side: maps fd read-only after checking its size and header. `what` names
// the source in errors ("shared memory from /run/gfimu/gfimu.sock").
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

}  // namespace gfimu::daemon
