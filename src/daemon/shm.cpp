#include "daemon/shm.hpp"

#include "daemon/spsc_queue.hpp"

#include <fcntl.h>
#include <sched.h>
#include <sys/eventfd.h>
#include <sys/mman.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <new>
#include <string>

#ifndef F_SEAL_FUTURE_WRITE
#define F_SEAL_FUTURE_WRITE 0x0010  // Linux 5.1, include/uapi/linux/fcntl.h
#endif

namespace gfimu::daemon {

namespace {
constexpr char kMagic[8] = {'G', 'F', 'I', 'M', 'U', 'S', 'H', 'M'};
// The ring starts on its own cache line after the header.
constexpr std::size_t kRingOffset = (sizeof(ShmHeader) + kCacheLine - 1) / kCacheLine * kCacheLine;
constexpr std::size_t kShmBytes = kRingOffset + sizeof(StateRing);

static_assert(std::atomic<std::uint64_t>::is_always_lock_free,
              "the ring's words must be lock-free atomics to be shared between processes");
static_assert(std::is_trivially_destructible_v<StateRing>);
}  // namespace

StateShm::StateShm() : size_(kShmBytes) {
  fd_.reset(::memfd_create("gfimu-states", MFD_CLOEXEC | MFD_ALLOW_SEALING));
  if (!fd_) throw_errno("memfd_create");
  if (::ftruncate(fd_.get(), static_cast<off_t>(size_)) != 0) throw_errno("ftruncate of the state memfd");
  base_ = ::mmap(nullptr, size_, PROT_READ | PROT_WRITE, MAP_SHARED, fd_.get(), 0);
  if (base_ == MAP_FAILED) {
    base_ = nullptr;
    throw_errno("mmap of the state memfd");
  }
  auto* h = new (base_) ShmHeader{};
  std::memcpy(h->magic, kMagic, sizeof kMagic);
  h->layout = kShmLayout;
  h->header_bytes = sizeof(ShmHeader);
  h->ring_offset = kRingOffset;
  h->ring_bytes = sizeof(StateRing);
  h->slots = static_cast<std::uint32_t>(StateRing::capacity());
  h->state_bytes = sizeof(PublishedState);
  ring_ = new (static_cast<char*>(base_) + kRingOffset) StateRing();
  // From here on only this mapping may write: no new writable mapping, no write(2), no
  // resize, no further seals (memfd_create(2), "File sealing").
  if (::fcntl(fd_.get(), F_ADD_SEALS, shm_required_seals()) != 0) {
    const int e = errno;
    ::munmap(base_, size_);
    base_ = nullptr;
    errno = e;
    throw_errno("sealing the state memfd (F_SEAL_FUTURE_WRITE needs Linux 5.1)");
  }
}

StateShm::~StateShm() {
  if (base_) ::munmap(base_, size_);
}

std::string shm_header_mismatch(const ShmHeader& h, std::size_t size) {
  if (std::memcmp(h.magic, kMagic, sizeof kMagic) != 0) return "not a gfimu state ring (bad magic)";
  const auto differs = [](const char* what, std::uint64_t theirs, std::uint64_t ours) {
    return std::string(what) + " " + std::to_string(theirs) + " where this client expects " + std::to_string(ours) +
           " (client and daemon from different gfimu releases?)";
  };
  if (h.layout != kShmLayout) return differs("layout", h.layout, kShmLayout);
  if (h.header_bytes != sizeof(ShmHeader)) return differs("header of", h.header_bytes, sizeof(ShmHeader));
  if (h.state_bytes != sizeof(PublishedState)) return differs("state of", h.state_bytes, sizeof(PublishedState));
  if (h.slots != StateRing::capacity()) return differs("ring of", h.slots, StateRing::capacity());
  if (h.ring_bytes != sizeof(StateRing)) return differs("ring bytes", h.ring_bytes, sizeof(StateRing));
  if (h.ring_offset != kRingOffset) return differs("ring offset", h.ring_offset, kRingOffset);
  if (size < kShmBytes)
    return "size " + std::to_string(size) + " bytes, smaller than the ring's " + std::to_string(kShmBytes);
  return {};
}

int shm_required_seals() { return F_SEAL_SHRINK | F_SEAL_GROW | F_SEAL_FUTURE_WRITE | F_SEAL_SEAL; }

std::string shm_seals_missing(int seals) {
  // F_SEAL_WRITE forbids every write, the daemon's too: stronger than F_SEAL_FUTURE_WRITE.
  if (seals & F_SEAL_WRITE) seals |= F_SEAL_FUTURE_WRITE;
  std::string missing;
  for (const auto& [bit, name] :
       {std::pair{F_SEAL_SHRINK, "F_SEAL_SHRINK"}, std::pair{F_SEAL_GROW, "F_SEAL_GROW"},
        std::pair{F_SEAL_FUTURE_WRITE, "F_SEAL_FUTURE_WRITE"}, std::pair{F_SEAL_SEAL, "F_SEAL_SEAL"}}) {
    if (seals & bit) continue;
    missing += missing.empty() ? "" : ", ";
    missing += name;
  }
  if (missing.empty()) return {};
  return "not sealed as a gfimu state ring must be (missing " + missing +
         "): its size or contents could change under this reader";
}

ShmView::ShmView(int fd, const std::string& what) {
  // The seals first: until SHRINK and GROW are on, the size read below could change after
  // the check (a mapping past a shrunk end faults with SIGBUS), and without a write seal
  // anybody holding the fd could write the ring.
  const int seals = ::fcntl(fd, F_GET_SEALS);
  if (seals < 0) {
    throw ShmError(what + ": not a sealed memfd (F_GET_SEALS: " + std::strerror(errno) + ")");
  }
  if (const std::string why = shm_seals_missing(seals); !why.empty()) throw ShmError(what + ": " + why);
  struct stat st {};
  if (::fstat(fd, &st) != 0) throw ShmError(what + ": fstat: " + std::strerror(errno));
  if (st.st_size < static_cast<off_t>(sizeof(ShmHeader))) {
    throw ShmError(what + ": " + std::to_string(st.st_size) + " bytes, too small for a gfimu state ring");
  }
  ShmHeader h;
  const ssize_t n = ::pread(fd, &h, sizeof h, 0);
  if (n != static_cast<ssize_t>(sizeof h)) {
    throw ShmError(what + ": reading the header: " + (n < 0 ? std::strerror(errno) : "short read"));
  }
  if (const std::string why = shm_header_mismatch(h, static_cast<std::size_t>(st.st_size)); !why.empty()) {
    throw ShmError(what + ": " + why);
  }
  // The header matched this build, so the ring ends at kShmBytes, within the file.
  size_ = kShmBytes;
  void* p = ::mmap(nullptr, size_, PROT_READ, MAP_SHARED, fd, 0);
  if (p == MAP_FAILED) throw ShmError(what + ": mmap: " + std::strerror(errno));
  base_ = p;
  ring_ = reinterpret_cast<const StateRing*>(static_cast<const char*>(base_) + kRingOffset);
}

ShmView::~ShmView() { ::munmap(const_cast<void*>(base_), size_); }

int ShmWakeups::add() {
  Fd fd(::eventfd(0, EFD_NONBLOCK | EFD_CLOEXEC));
  if (!fd) throw_errno("eventfd for a shared-memory watcher");
  const int raw = fd.get();
  std::lock_guard lock(m_);
  fds_.push_back(std::move(fd));
  count_.fetch_add(1, std::memory_order_acq_rel);
  return raw;
}

void ShmWakeups::remove(int fd) noexcept {
  std::lock_guard lock(m_);
  const auto it = std::find_if(fds_.begin(), fds_.end(), [fd](const Fd& f) { return f.get() == fd; });
  if (it == fds_.end()) return;
  fds_.erase(it);  // closes it, under the lock: notify_all is not using it
  count_.fetch_sub(1, std::memory_order_acq_rel);
}

void ShmWakeups::notify_all(bool yield) noexcept {
  const std::uint64_t one = 1;
  std::lock_guard lock(m_);
  for (std::size_t i = 0; i < fds_.size(); ++i) {
    // EAGAIN: that watcher's counter is full (it wrote it so itself); it alone misses this.
    const ssize_t n = ::write(fds_[i].get(), &one, sizeof one);
    if (yield && n > 0 && i + 1 < fds_.size()) ::sched_yield();
  }
}

std::size_t ShmWakeups::size() const {
  std::lock_guard lock(m_);
  return fds_.size();
}

ssize_t send_shm_reply(int sock, std::string_view line, int memfd, int eventfd) noexcept {
  const int fds[2] = {memfd, eventfd};
  alignas(cmsghdr) char control[CMSG_SPACE(sizeof fds)] = {};
  iovec iov{const_cast<char*>(line.data()), line.size()};
  msghdr msg{};
  msg.msg_iov = &iov;
  msg.msg_iovlen = 1;
  msg.msg_control = control;
  msg.msg_controllen = sizeof control;
  cmsghdr* cm = CMSG_FIRSTHDR(&msg);
  cm->cmsg_level = SOL_SOCKET;
  cm->cmsg_type = SCM_RIGHTS;
  cm->cmsg_len = CMSG_LEN(sizeof fds);
  std::memcpy(CMSG_DATA(cm), fds, sizeof fds);
  ssize_t n;
  do {
    n = ::sendmsg(sock, &msg, MSG_NOSIGNAL | MSG_DONTWAIT);
  } while (n < 0 && errno == EINTR);
  return n;
}

}  // namespace gfimu::daemon
