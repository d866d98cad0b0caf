// The shared-memory state ring (daemon/shm.hpp): what the daemon publishes a reader of
// the handed-out fd sees, in order and across the wrap; the fd cannot be written or
// mapped writable; a header that is not this build's is refused with the reason.
#include "daemon/shm.hpp"

#include <catch2/catch.hpp>

#include <fcntl.h>
#include <sys/mman.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cstring>
#include <string>
#include <thread>

using gfimu::daemon::PublishedState;
using gfimu::daemon::ShmError;
using gfimu::daemon::ShmHeader;
using gfimu::daemon::ShmView;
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
  CHECK_THAT(gfimu::daemon::shm_header_mismatch(bad, shm.size()), Catch::Contains("layout 99 where this client expects 1"));
  bad = h;
  bad.state_bytes += 8;
  CHECK_THAT(gfimu::daemon::shm_header_mismatch(bad, shm.size()), Catch::Contains("state of"));
  bad = h;
  bad.slots = 16;
  CHECK_THAT(gfimu::daemon::shm_header_mismatch(bad, shm.size()), Catch::Contains("ring of 16"));
}

TEST_CASE("ShmView refuses a file that is not a state ring, naming it", "[daemon][shm]") {
  const int small = ::memfd_create("small", MFD_CLOEXEC);
  REQUIRE(small >= 0);
  REQUIRE(::ftruncate(small, 16) == 0);
  CHECK_THROWS_WITH(ShmView(small, "shared memory from /x.sock"),
                    Catch::Contains("/x.sock") && Catch::Contains("too small"));
  ::close(small);
  const int zeros = ::memfd_create("zeros", MFD_CLOEXEC);
  REQUIRE(zeros >= 0);
  REQUIRE(::ftruncate(zeros, 1 << 20) == 0);
  CHECK_THROWS_AS(ShmView(zeros, "z"), ShmError);
  CHECK_THROWS_WITH(ShmView(zeros, "z"), Catch::Contains("bad magic"));
  ::close(zeros);
}
