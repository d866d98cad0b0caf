// The recorder on a file system that runs full: a real ENOSPC from a small tmpfs that
// another file fills (mounting it needs root, as the CI runs).
#include "daemon/recorder.hpp"
#include "hal/sample.hpp"

#include <catch2/catch.hpp>

#include <fcntl.h>
#include <sys/inotify.h>
#include <sys/mount.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <optional>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

using namespace gfimu::daemon;
using namespace std::chrono_literals;

namespace {

struct Mount {
  std::string dir;
  Mount() {
    char tmpl[] = "/tmp/gfimu-rec-full-XXXXXX";
    REQUIRE(::mkdtemp(tmpl) != nullptr);
    dir = tmpl;
    const int r = ::mount("tmpfs", dir.c_str(), "tmpfs", 0, "size=64k,mode=0700");
    INFO("mount -t tmpfs " << dir << ": " << std::strerror(errno));
    REQUIRE(r == 0);
  }
  ~Mount() {
    ::umount2(dir.c_str(), MNT_DETACH);
    ::rmdir(dir.c_str());
  }
  Mount(const Mount&) = delete;
  Mount& operator=(const Mount&) = delete;
};

// Writes zeros into PATH until the file system is full.
void fill(const std::string& path) {
  const int fd = ::open(path.c_str(), O_WRONLY | O_CREAT | O_CLOEXEC, 0600);
  REQUIRE(fd >= 0);
  const std::vector<char> zeros(4096, 0);
  ssize_t n = 0;
  while ((n = ::write(fd, zeros.data(), zeros.size())) > 0) {
  }
  const int err = errno;
  ::close(fd);
  REQUIRE(n < 0);
  REQUIRE(err == ENOSPC);
}

std::string slurp(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  std::ostringstream s;
  s << f.rdbuf();
  return s.str();
}

// The index k of each data row "k,k,-k,2k" (checked whole and well formed).
std::vector<long> rows_of(const std::string& data) {
  REQUIRE(!data.empty());
  REQUIRE(data.back() == '\n');
  std::vector<long> ks;
  std::istringstream in(data);
  std::string line;
  int n = 0;
  while (std::getline(in, line)) {
    if (n++ < 2) continue;  // provenance comment and column names
    double t = 0, a = 0, b = 0, c = 0;
    char tail = 0;
    INFO("row '" << line << "'");
    REQUIRE(std::sscanf(line.c_str(), "%lf,%lf,%lf,%lf%c", &t, &a, &b, &c, &tail) == 4);
    REQUIRE(b == -a);
    REQUIRE(c == 2 * a);
    REQUIRE(t == a);
    ks.push_back(static_cast<long>(a));
  }
  return ks;
}

}  // namespace

TEST_CASE("a full disk keeps whole rows only, counts the rows it loses and resumes by itself",
          "[daemon][recorder][disk_full]") {
  if (::geteuid() != 0) {
    WARN("mounting a tmpfs needs root: not run");
    return;
  }
  // reserve: space taken with fallocate first; without it, rows are written and cut back.
  const bool reserve = GENERATE(true, false);
  INFO("reserve " << reserve);
  Mount m;
  const std::string path = m.dir + "/rec.csv";
  const std::string filler = m.dir + "/filler";
  RecorderOptions ro;
  ro.path = path;
  ro.names = {"S1", "S2", "S3"};
  ro.retry = 20ms;
  ro.reserve = reserve;
  std::optional<Recorder> rec(std::in_place, ro);

  long sent = 0;
  // Offers a sample a millisecond until DONE holds (at most 5 s).
  const auto offer_until = [&](auto done) {
    for (int i = 0; i < 5000 && !done(rec->status()); ++i) {
      hal::Sample s;
      s.n = 3;
      s.seq = static_cast<std::uint64_t>(sent);
      // Integers: a row is never shorter than the one before it.
      s.t = static_cast<double>(sent);
      s.y[0] = static_cast<double>(sent);
      s.y[1] = -static_cast<double>(sent);
      s.y[2] = 2.0 * static_cast<double>(sent);
      rec->offer(s);
      ++sent;
      std::this_thread::sleep_for(1ms);
    }
    REQUIRE(done(rec->status()));
  };
  using State = RecorderStatus::State;
  offer_until([](const RecorderStatus& s) { return s.samples >= 200; });

  fill(filler);
  offer_until([](const RecorderStatus& s) { return s.state == State::kDiskFull; });
  const RecorderStatus full = rec->status();
  CHECK(full.error.find("No space left") != std::string::npos);
  // Rows keep coming and each retry (every 20 ms) that fits in what is left of the file's last
  // page resumes the recording. Once nothing fits (rows only grow), every retry fails: 25
  // samples (25 ms) hold at least one.
  auto round_of_retries = [&, lost = full.disk_full_dropped]() mutable {
    offer_until([&](const RecorderStatus& s) { return s.disk_full_dropped >= lost + 25; });
    lost = rec->status().disk_full_dropped;
  };
  struct stat st {};
  std::uint64_t events = 0;
  for (int settled = 0, i = 0; settled < 10; ++i) {
    REQUIRE(i < 400);
    round_of_retries();
    const RecorderStatus now = rec->status();
    settled = now.state == State::kDiskFull && now.disk_full_events == events ? settled + 1 : 0;
    events = now.disk_full_events;
  }
  REQUIRE(::stat(path.c_str(), &st) == 0);
  const auto size_full = st.st_size;
  // With reserve nothing of a failed row reaches the file; without, each retry writes what
  // fits of it and cuts that off again (a reader could catch the partial row in between).
  const int ino = ::inotify_init1(IN_NONBLOCK | IN_CLOEXEC);
  REQUIRE(ino >= 0);
  REQUIRE(::inotify_add_watch(ino, path.c_str(), IN_MODIFY) >= 0);
  int modified = 0;  // rounds in which the file was written to (inotify's events coalesce)
  alignas(inotify_event) char ev[4096];
  for (int i = 0; i < 100; ++i) {
    round_of_retries();
    if (::read(ino, ev, sizeof ev) > 0) ++modified;
    if (reserve) rows_of(slurp(path));
  }
  ::close(ino);
  CHECK(rec->status().disk_full_events == events);
  CHECK(rec->status().state == State::kDiskFull);
  if (reserve) {
    CHECK(modified == 0);
    REQUIRE(::stat(path.c_str(), &st) == 0);
    CHECK(st.st_size == size_full);                       // write-and-cut would race this
  } else if (size_full % ::sysconf(_SC_PAGESIZE) != 0) {  // room for part of a row
    CHECK(modified > 50);
  }

  ::unlink(filler.c_str());
  offer_until([](const RecorderStatus& s) { return s.state == State::kRecording; });
  const std::uint64_t resumed = rec->status().samples;
  offer_until([&](const RecorderStatus& s) { return s.samples >= resumed + 200; });
  // Every sample offered is written, lost to the full disk or (not expected here) dropped.
  const auto all_in = [&](const RecorderStatus& s) {
    return s.samples + s.disk_full_dropped + s.dropped == static_cast<std::uint64_t>(sent);
  };
  for (int i = 0; i < 500 && !all_in(rec->status()); ++i) std::this_thread::sleep_for(10ms);
  const RecorderStatus end = rec->status();
  REQUIRE(all_in(end));
  rec.reset();

  const std::vector<long> ks = rows_of(slurp(path));
  REQUIRE(ks.size() == end.samples);
  CHECK(end.dropped == 0);
  CHECK(ks.front() == 0);
  CHECK(ks.back() == sent - 1);
  for (std::size_t i = 1; i < ks.size(); ++i) REQUIRE(ks[i] > ks[i - 1]);
  // The rows missing between the first and the last are exactly those counted as lost.
  CHECK(static_cast<std::uint64_t>(ks.back() - ks.front() + 1) - ks.size() == end.disk_full_dropped);
}
