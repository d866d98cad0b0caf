// The shared-memory state ring (daemon/shm.hpp): what the daemon publishes a reader of
// the handed-out fd sees, in order and across the wrap; the fd cannot be written or
// mapped writable; a header that is not this build's is refused with the reason, and so
// is a file without the ring's seals; a slot left mid-write by a writer that died does
// not hold a reader (ShmWatcher, against a fake daemon); each watcher's eventfd is its own.
#include "daemon/client.hpp"
#include "daemon/protocol.hpp"
#include "daemon/shm.hpp"

#include <catch2/catch.hpp>

#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <sys/eventfd.h>
#include <sys/mman.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <chrono>
#include <cstdlib>
#include <cstring>
#include <string>
#include <thread>
#include <type_traits>
#include <vector>

using gfimu::Fd;
using gfimu::daemon::ClientError;
using gfimu::daemon::PublishedState;
using gfimu::daemon::SeqLock;
using gfimu::daemon::ShmError;
using gfimu::daemon::ShmHeader;
using gfimu::daemon::ShmView;
using gfimu::daemon::ShmWakeup;
using gfimu::daemon::ShmWakeups;
using gfimu::daemon::ShmWatcher;
using gfimu::daemon::StateRing;
using gfimu::daemon::StateShm;

namespace {
PublishedState state(std::uint64_t i) {
  PublishedState p;
  p.index = i;
  p.seq = 1000 + i;
  p.t = 0.001 * static_cast<double>(i);
  for (std::size_t k = 0; k < p.x.size(); ++k) p.x[k] = static_cast<double>(i) + 0.1 * static_cast<double>(k);
  p.rx_ns = static_cast<std::int64_t>(i) * 7;
  return p;
}

// A memfd of `size` bytes holding `bytes` (zeros after them) with `seals` added.
int sealed_memfd(std::size_t size, int seals, const std::vector<char>& bytes = {}) {
  const int fd = ::memfd_create("test-ring", MFD_CLOEXEC | MFD_ALLOW_SEALING);
  REQUIRE(fd >= 0);
  REQUIRE(::ftruncate(fd, static_cast<off_t>(size)) == 0);
  if (!bytes.empty()) REQUIRE(::pwrite(fd, bytes.data(), bytes.size(), 0) == static_cast<ssize_t>(bytes.size()));
  if (seals) REQUIRE(::fcntl(fd, F_ADD_SEALS, seals) == 0);
  return fd;
}

std::vector<char> contents(const StateShm& shm) {
  std::vector<char> b(shm.size());
  REQUIRE(::pread(shm.fd(), b.data(), b.size(), 0) == static_cast<ssize_t>(b.size()));
  return b;
}

// The sequence word of one slot of the daemon's own (writable) ring: what a writer that
// died in the middle of SeqLock::store leaves odd. SeqRing starts with its slots, SeqLock
// with its sequence; the caller checks the value against the stores it made.
std::atomic<std::uint64_t>& slot_sequence(StateShm& shm, std::size_t slot) {
  using Slot = SeqLock<PublishedState>;
  static_assert(std::is_standard_layout_v<Slot> && std::is_standard_layout_v<StateRing>);
  char* base = reinterpret_cast<char*>(&shm.ring());
  return *reinterpret_cast<std::atomic<std::uint64_t>*>(base + slot * sizeof(Slot));
}

// A writer that dies while publishing state `index`: its slot's sequence odd for good,
// the count not advanced (SeqRing::publish stores the slot, then the count).
void die_while_publishing(StateShm& shm, std::uint64_t index) {
  std::atomic<std::uint64_t>& seq = slot_sequence(shm, index % StateRing::capacity());
  const std::uint64_t s = seq.load();
  REQUIRE(s == 2 * (index / StateRing::capacity()));  // the stores made so far: the layout is right
  seq.store(s + 1);
}

std::int64_t ms_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration_cast<std::chrono::milliseconds>(std::chrono::steady_clock::now() - t0).count();
}
}  // namespace

TEST_CASE("a reader of the state memfd sees the daemon's states, in order and across the wrap", "[daemon][shm]") {
  StateShm shm;
  ShmView view(shm.fd(), "test");
  CHECK(view.ring().count() == 0);
  const std::uint64_t n = StateRing::capacity() + 10;  // wraps
  for (std::uint64_t i = 0; i < n; ++i) shm.ring().publish(state(i));
  CHECK(view.ring().count() == n);
  PublishedState out;
  CHECK_FALSE(view.ring().read(5, out));  // overwritten by 5 + capacity
  for (std::uint64_t i = n - StateRing::capacity(); i < n; i += 97) {
    REQUIRE(view.ring().read(i, out));
    CHECK(out.seq == 1000 + i);
    CHECK(out.x[3] == state(i).x[3]);
    CHECK(out.rx_ns == static_cast<std::int64_t>(i) * 7);
  }
  REQUIRE(view.ring().latest(out));
  CHECK(out.index == n - 1);
}

TEST_CASE("a reader in a racing thread never sees a torn state through the mapping", "[daemon][shm]") {
  StateShm shm;
  ShmView view(shm.fd(), "test");
  std::atomic<bool> done{false};
  std::thread writer([&] {
    for (std::uint64_t i = 0; i < 200000; ++i) shm.ring().publish(state(i));
    done = true;
  });
  std::uint64_t checked = 0;
  PublishedState out;
  while (!done) {
    if (!view.ring().latest(out)) continue;
    for (std::size_t k = 0; k < out.x.size(); ++k) {
      REQUIRE(out.x[k] == static_cast<double>(out.index) + 0.1 * static_cast<double>(k));
    }
    REQUIRE(out.seq == 1000 + out.index);
    ++checked;
  }
  writer.join();
  CHECK(checked > 0);
}

TEST_CASE("the state memfd is sealed: no writable mapping, no write, no resize", "[daemon][shm]") {
  StateShm shm;
  const int fd = shm.fd();
  const int seals = ::fcntl(fd, F_GET_SEALS);
  CHECK((seals & F_SEAL_GROW) != 0);
  CHECK((seals & F_SEAL_SHRINK) != 0);
  CHECK((seals & F_SEAL_SEAL) != 0);
  errno = 0;
  CHECK(::mmap(nullptr, shm.size(), PROT_READ | PROT_WRITE, MAP_SHARED, fd, 0) == MAP_FAILED);
  CHECK(errno == EPERM);
  const char b = 'x';
  CHECK(::pwrite(fd, &b, 1, 0) == -1);
  CHECK(errno == EPERM);
  CHECK(::ftruncate(fd, 4096) == -1);
  CHECK(errno == EPERM);
  CHECK(::fcntl(fd, F_ADD_SEALS, F_SEAL_WRITE) == -1);  // F_SEAL_SEAL: no more seals either
  // A read-only mapping cannot be made writable afterwards.
  void* p = ::mmap(nullptr, shm.size(), PROT_READ, MAP_SHARED, fd, 0);
  REQUIRE(p != MAP_FAILED);
  CHECK(::mprotect(p, shm.size(), PROT_READ | PROT_WRITE) == -1);
  ::munmap(p, shm.size());
  // The daemon's own mapping still writes.
  shm.ring().publish(state(0));
  ShmView view(fd, "test");
  CHECK(view.ring().count() == 1);
}

TEST_CASE("a header that is not this build's ring is refused with the field that differs", "[daemon][shm]") {
  StateShm shm;
  ShmHeader h;
  void* m = ::mmap(nullptr, sizeof h, PROT_READ, MAP_SHARED, shm.fd(), 0);
  REQUIRE(m != MAP_FAILED);
  std::memcpy(&h, m, sizeof h);
  ::munmap(m, sizeof h);
  CHECK(gfimu::daemon::shm_header_mismatch(h, shm.size()).empty());
  CHECK_THAT(gfimu::daemon::shm_header_mismatch(h, shm.size() - 8), Catch::Contains("smaller than the ring"));
  ShmHeader bad = h;
  bad.magic[0] = 'X';
  CHECK_THAT(gfimu::daemon::shm_header_mismatch(bad, shm.size()), Catch::Contains("bad magic"));
  bad = h;
  bad.layout = 99;
  CHECK_THAT(gfimu::daemon::shm_header_mismatch(bad, shm.size()),
             Catch::Contains("layout 99 where this client expects " + std::to_string(gfimu::daemon::kShmLayout)));
  bad = h;
  bad.state_bytes += 8;
  CHECK_THAT(gfimu::daemon::shm_header_mismatch(bad, shm.size()), Catch::Contains("state of"));
  bad = h;
  bad.slots = 16;
  CHECK_THAT(gfimu::daemon::shm_header_mismatch(bad, shm.size()), Catch::Contains("ring of 16"));
}

TEST_CASE("ShmView refuses a file that is not a state ring, naming it", "[daemon][shm]") {
  const int all = gfimu::daemon::shm_required_seals();
  const int small = sealed_memfd(16, all);
  CHECK_THROWS_WITH(ShmView(small, "shared memory from /x.sock"),
                    Catch::Contains("/x.sock") && Catch::Contains("too small"));
  ::close(small);
  const int zeros = sealed_memfd(1 << 20, all);
  CHECK_THROWS_AS(ShmView(zeros, "z"), ShmError);
  CHECK_THROWS_WITH(ShmView(zeros, "z"), Catch::Contains("bad magic"));
  ::close(zeros);
}

TEST_CASE("ShmView refuses a ring without the daemon's seals, before mapping it", "[daemon][shm]") {
  StateShm shm;
  shm.ring().publish(state(0));
  const std::vector<char> bytes = contents(shm);
  const int all = gfimu::daemon::shm_required_seals();
  // Every bit missing in turn: the message names it. Without SHRINK/GROW the file could
  // be shrunk under the mapping (SIGBUS); without a write seal anybody could write it.
  for (const auto& [seal, name] :
       {std::pair{F_SEAL_SHRINK, "F_SEAL_SHRINK"}, std::pair{F_SEAL_GROW, "F_SEAL_GROW"},
        std::pair{F_SEAL_FUTURE_WRITE, "F_SEAL_FUTURE_WRITE"}, std::pair{F_SEAL_SEAL, "F_SEAL_SEAL"}}) {
    INFO(name);
    const int fd = sealed_memfd(shm.size(), all & ~seal, bytes);
    CHECK_THROWS_WITH(ShmView(fd, "shared memory from /x.sock"),
                      Catch::Contains("/x.sock") && Catch::Contains("not sealed") && Catch::Contains(name));
    ::close(fd);
  }
  const int bare = sealed_memfd(shm.size(), 0, bytes);
  CHECK_THROWS_WITH(ShmView(bare, "b"),
                    Catch::Contains("F_SEAL_SHRINK, F_SEAL_GROW, F_SEAL_FUTURE_WRITE, F_SEAL_SEAL"));
  ::close(bare);
  // Not a memfd at all (no seals to read).
  int p[2];
  REQUIRE(::pipe(p) == 0);
  CHECK_THROWS_WITH(ShmView(p[0], "pipe"), Catch::Contains("not a sealed memfd"));
  ::close(p[0]);
  ::close(p[1]);
  // The same bytes with the daemon's seals (or F_SEAL_WRITE, which forbids all writes) map.
  for (const int seals : {all, (all & ~F_SEAL_FUTURE_WRITE) | F_SEAL_WRITE}) {
    const int fd = sealed_memfd(shm.size(), seals, bytes);
    ShmView view(fd, "copy");
    PublishedState out;
    CHECK(view.ring().read(0, out));
    CHECK(out.seq == 1000);
    ::close(fd);
  }
  CHECK(gfimu::daemon::shm_seals_missing(::fcntl(shm.fd(), F_GET_SEALS)).empty());
}

TEST_CASE("a slot left mid-write is given up on after a bounded number of tries", "[daemon][shm]") {
  StateShm shm;
  ShmView view(shm.fd(), "test");
  const std::uint64_t n = StateRing::capacity();
  for (std::uint64_t i = 0; i < n; ++i) shm.ring().publish(state(i));
  die_while_publishing(shm, n);  // overwriting slot 0, which holds state 0
  PublishedState out;
  const auto t0 = std::chrono::steady_clock::now();
  CHECK(view.ring().try_read(0, out, 256) == StateRing::Read::kBusy);
  CHECK(ms_since(t0) < 100);
  CHECK(view.ring().try_read(1, out, 256) == StateRing::Read::kOk);
  CHECK(out.seq == 1001);
  CHECK(view.ring().try_read(n, out, 256) == StateRing::Read::kMissing);  // not published (count stayed n)
}

namespace {
// A fake gfimud for one ShmWatcher: answers SHM with the memfd of `shm` and an eventfd of
// its own, then lets the test write the ring.
class FakeDaemon {
 public:
  FakeDaemon() {
    char tmpl[] = "/tmp/gfimu-shm-test-XXXXXX";
    REQUIRE(::mkdtemp(tmpl) != nullptr);
    dir_ = tmpl;
    path_ = dir_ + "/gfimu.sock";
    listen_.reset(::socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0));
    REQUIRE(listen_);
    sockaddr_un a{};
    a.sun_family = AF_UNIX;
    std::memcpy(a.sun_path, path_.c_str(), path_.size() + 1);
    REQUIRE(::bind(listen_.get(), reinterpret_cast<sockaddr*>(&a), sizeof a) == 0);
    REQUIRE(::listen(listen_.get(), 4) == 0);
    event_.reset(::eventfd(0, EFD_NONBLOCK | EFD_CLOEXEC));
    REQUIRE(event_);
  }
  ~FakeDaemon() {
    ::unlink(path_.c_str());
    ::rmdir(dir_.c_str());
  }
  const std::string& path() const { return path_; }
  StateShm& shm() { return shm_; }
  // Accepts the watcher's connection, reads its SHM request and answers it.
  void serve_shm() {
    conn_.reset(::accept4(listen_.get(), nullptr, nullptr, SOCK_CLOEXEC));
    REQUIRE(conn_);
    char buf[256];
    std::string in;
    while (in.find('\n') == std::string::npos) {
      const ssize_t r = ::recv(conn_.get(), buf, sizeof buf, 0);
      REQUIRE(r > 0);
      in.append(buf, static_cast<std::size_t>(r));
    }
    REQUIRE(in.find("\"SHM\"") != std::string::npos);
    std::string reply;
    gfimu::daemon::format_shm(reply, gfimu::daemon::kShmLayout, shm_.size(), StateRing::capacity());
    REQUIRE(gfimu::daemon::send_shm_reply(conn_.get(), reply, shm_.fd(), event_.get()) ==
            static_cast<ssize_t>(reply.size()));
  }
  void wake() {
    const std::uint64_t one = 1;
    REQUIRE(::write(event_.get(), &one, sizeof one) == 8);
  }
  void close_connection() { conn_.reset(); }

 private:
  std::string dir_, path_;
  Fd listen_, conn_, event_;
  StateShm shm_;
};

// Runs a ShmWatcher in a child process against `d` (a watcher stuck in a spin cannot be
// stopped from inside its own process) and returns what ended its next(): the message of
// the ClientError, "state", "timeout", or "still running" if it was killed after
// `deadline_ms`. `after_attach` runs in the parent once the child's watcher has attached;
// the child starts to read only when it calls its argument, go(), so what the parent
// publishes before is not read while it is being written (on a slow machine, under a
// sanitizer, the watcher would otherwise keep pace with the writer).
template <typename F>
std::string watch_in_child(FakeDaemon& d, int deadline_ms, F after_attach) {
  int ready[2], result[2], go[2];
  REQUIRE(::pipe2(ready, O_CLOEXEC) == 0);
  REQUIRE(::pipe2(result, O_CLOEXEC) == 0);
  REQUIRE(::pipe2(go, O_CLOEXEC) == 0);
  const pid_t pid = ::fork();
  REQUIRE(pid >= 0);
  if (pid == 0) {
    std::string what;
    try {
      ShmWatcher w(d.path(), 2000);
      char c = 'r';
      [[maybe_unused]] ssize_t r = ::write(ready[1], &c, 1);
      r = ::read(go[0], &c, 1);
      PublishedState p;
      // A state first if the test published one, then the one that stays mid-write.
      while (w.next(p, 5000)) {
      }
      what = "timeout";
    } catch (const std::exception& e) {
      what = e.what();
    }
    [[maybe_unused]] ssize_t r = ::write(result[1], what.data(), what.size());
    ::_exit(0);
  }
  ::close(ready[1]);
  ::close(result[1]);
  ::close(go[0]);
  d.serve_shm();
  char c = 0;
  REQUIRE(::read(ready[0], &c, 1) == 1);
  after_attach([&] { REQUIRE(::write(go[1], "g", 1) == 1); });
  ::close(go[1]);
  pollfd pfd{result[0], POLLIN, 0};
  std::string out;
  if (::poll(&pfd, 1, deadline_ms) == 1) {
    char buf[1024];
    for (ssize_t r; (r = ::read(result[0], buf, sizeof buf)) > 0;) out.append(buf, static_cast<std::size_t>(r));
  } else {
    ::kill(pid, SIGKILL);
    out = "still running";
  }
  int status = 0;
  ::waitpid(pid, &status, 0);
  ::close(ready[0]);
  ::close(result[0]);
  return out;
}
}  // namespace

TEST_CASE("a ShmWatcher reports a daemon stuck in the middle of a write instead of spinning", "[daemon][shm]") {
  FakeDaemon d;
  for (std::uint64_t i = 0; i < 10; ++i) d.shm().ring().publish(state(i));
  const auto t0 = std::chrono::steady_clock::now();
  // The watcher starts at state 10. The writer then fills the ring (states 10 .. 10 +
  // capacity - 1) and dies overwriting state 10's slot with the next: the watcher, a whole
  // ring behind, finds state 10's slot mid-write for good. The connection stays open (a
  // hung daemon), so only the watcher's own bound can end the wait.
  const std::string what = watch_in_child(d, 8000, [&](auto go) {
    const std::uint64_t end = 10 + StateRing::capacity();
    for (std::uint64_t i = 10; i < end; ++i) d.shm().ring().publish(state(i));
    die_while_publishing(d.shm(), end);
    d.wake();
    go();
  });
  CHECK_THAT(what, Catch::Contains("stuck in the middle of a write") && Catch::Contains("state 10)"));
  CHECK(ms_since(t0) >= ShmWatcher::kShmStuckMs);
  CHECK(ms_since(t0) < 6000);
}

TEST_CASE("a ShmWatcher sees a daemon that died in the middle of a write go", "[daemon][shm]") {
  FakeDaemon d;
  const auto t0 = std::chrono::steady_clock::now();
  const std::string what = watch_in_child(d, 8000, [&](auto go) {
    const std::uint64_t end = StateRing::capacity();
    for (std::uint64_t i = 0; i < end; ++i) d.shm().ring().publish(state(i));
    die_while_publishing(d.shm(), end);
    d.wake();
    go();
    // The watcher has met the stuck slot by now; then the process is gone: its end of the
    // connection closes. (Closed at once, a watcher could see the EOF before the ring.)
    std::this_thread::sleep_for(std::chrono::milliseconds(300));
    d.close_connection();
  });
  // The EOF ended the wait, not the stuck bound (whose message would say "stuck").
  CHECK_THAT(what, Catch::Contains("closed the connection"));
  CHECK(ms_since(t0) < 6000);
}

TEST_CASE("each shared-memory watcher's eventfd is its own: one written full silences nobody else", "[daemon][shm]") {
  ShmWakeups w;
  CHECK_FALSE(w.any());
  auto a = std::make_unique<ShmWakeup>(w);
  ShmWakeup b(w);
  CHECK(w.any());
  CHECK(w.size() == 2);
  REQUIRE(a->fd() != b.fd());
  // Watcher a fills its own counter: the daemon's writes to it fail from now on.
  const std::uint64_t full = 0xfffffffffffffffeULL;
  REQUIRE(::write(a->fd(), &full, sizeof full) == 8);
  std::uint64_t got = 0;
  for (int i = 0; i < 3; ++i) w.notify_all();
  REQUIRE(::read(b.fd(), &got, sizeof got) == 8);
  CHECK(got == 3);  // b still gets every wake-up
  REQUIRE(::read(a->fd(), &got, sizeof got) == 8);
  CHECK(got == full);  // a alone missed them
  // b reading its own counter takes nothing from a.
  w.notify_all();
  REQUIRE(::read(b.fd(), &got, sizeof got) == 8);
  REQUIRE(::read(a->fd(), &got, sizeof got) == 8);
  CHECK(got == 1);
  // A closed connection's eventfd is closed and no longer written.
  const int afd = a->fd();
  a.reset();
  CHECK(w.size() == 1);
  errno = 0;
  CHECK(::fcntl(afd, F_GETFD) == -1);
  CHECK(errno == EBADF);
  w.notify_all();
  REQUIRE(::read(b.fd(), &got, sizeof got) == 8);
  CHECK(got == 1);
}
