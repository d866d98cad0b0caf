#include "../hal/bounded_next.hpp"
#include "daemon/replay_backend.hpp"

#include <catch2/catch.hpp>

#include <unistd.h>

#include <cstdio>
#include <fstream>
#include <string>

using gfimu::daemon::ReplayBackend;
using gfimu::daemon::ReplayOptions;

namespace {
// A small log in the core format, columns deliberately not in model order.
class TempLog {
 public:
  explicit TempLog(const std::string& body) {
    char tmpl[] = "/tmp/gfimu-replay-test-XXXXXX";
    const int fd = mkstemp(tmpl);
    REQUIRE(fd >= 0);
    close(fd);
    path_ = tmpl;
    std::ofstream(path_) << "# provenance: hand-written for the replay backend tests\n" << body;
  }
  ~TempLog() { std::remove(path_.c_str()); }
  const std::string& path() const { return path_; }

 private:
  std::string path_;
};

ReplayOptions options(const TempLog& log, bool loop) {
  ReplayOptions o;
  o.file = log.path();
  o.channels = {"S1", "S2"};
  o.speed = 0.0;
  o.loop = loop;
  return o;
}
}  // namespace

TEST_CASE("replay delivers every row in order, channels by name, then ends", "[daemon][replay]") {
  TempLog log("t,S2,S1\n0,2,1\n0.01,4,3\n0.02,6,5\n");
  ReplayBackend b(options(log, false));
  CHECK(b.name() == "replay");
  CHECK(b.channels() == 2);
  CHECK_FALSE(b.paced());
  CHECK(b.time_base() == hal::TimeBase::kLog);  // t is the log's (STATE t_real: when delivered)
  CHECK(b.temperatures().empty());
  hal::Sample s;
  std::stop_source stop;
  for (int k = 0; k < 3; ++k) {
    REQUIRE(b.next(s, stop.get_token()) == hal::NextResult::kSample);
    CHECK(s.seq == static_cast<std::uint64_t>(k));
    CHECK(s.t == Approx(0.01 * k).margin(1e-15));
    CHECK(s.n == 2);
    CHECK(s.y[0] == 2 * k + 1);  // S1
    CHECK(s.y[1] == 2 * k + 2);  // S2
    CHECK(s.status == 0);
    CHECK(s.rx_ns > 0);
  }
  CHECK(b.next(s, stop.get_token()) == hal::NextResult::kEnd);
}

TEST_CASE("replay fills Sample::offset from the log's delay_ columns, 0 where it has none", "[daemon][replay]") {
  TempLog log("t,S2,S1,delay_S2\n0,2,1,0.00025\n0.01,4,3,-1e-5\n");
  ReplayBackend b(options(log, false));
  hal::Sample s;
  std::stop_source stop;
  REQUIRE(b.next(s, stop.get_token()) == hal::NextResult::kSample);
  CHECK(s.offset[0] == 0.0);  // S1: no column
  CHECK(s.offset[1] == 0.00025);
  REQUIRE(b.next(s, stop.get_token()) == hal::NextResult::kSample);
  CHECK(s.offset[1] == -1e-5);
  TempLog plain("t,S1,S2\n0,1,2\n");
  ReplayBackend p(options(plain, false));
  REQUIRE(p.next(s, stop.get_token()) == hal::NextResult::kSample);
  CHECK(s.offset[0] == 0.0);
  CHECK(s.offset[1] == 0.0);
}

TEST_CASE("replay refuses a delay_ value beyond 0.01 s, naming the line and the column", "[daemon][replay]") {
  TempLog log("t,S1,S2,delay_S1\n0,1,2,0\n0.01,1,2,0.5\n");
  ReplayBackend b(options(log, false));
  hal::Sample s;
  std::stop_source stop;
  REQUIRE(b.next(s, stop.get_token()) == hal::NextResult::kSample);
  try {
    b.next(s, stop.get_token());
    FAIL("no error");
  } catch (const hal::BackendError& e) {
    CHECK_THAT(e.what(), Catch::Contains(":4:") && Catch::Contains("column 'delay_S1'"));
  }
}

TEST_CASE("looping replay keeps time increasing and flags the restart", "[daemon][replay]") {
  TempLog log("t,S1,S2\n10,1,1\n10.5,2,2\n11,3,3\n");
  ReplayBackend b(options(log, true));
  hal::Sample s;
  std::stop_source stop;
  double last = -1;
  for (int k = 0; k < 7; ++k) {
    REQUIRE(b.next(s, stop.get_token()) == hal::NextResult::kSample);
    CHECK(s.t > last);
    last = s.t;
    CHECK(s.seq == static_cast<std::uint64_t>(k));
    // One pass (1 s) plus one sample period (0.5 s) later than the first row.
    if (k == 3) CHECK(s.t == Approx(11.5));
    if (k == 6) CHECK(s.t == Approx(13.0));
    CHECK(((s.status & hal::kSampleLooped) != 0) == (k == 3 || k == 6));
  }
}

TEST_CASE("replay honours a stop request and reports bad rows with file and line", "[daemon][replay]") {
  TempLog log("t,S1,S2\n0,1,1\n0.01,x,1\n");
  ReplayOptions o = options(log, false);
  o.speed = 1.0;
  ReplayBackend b(o);
  CHECK(b.paced());
  hal::Sample s;
  std::stop_source stop;
  REQUIRE(b.next(s, stop.get_token()) == hal::NextResult::kSample);
  SECTION("stop") {
    stop.request_stop();
    CHECK(b.next(s, stop.get_token()) == hal::NextResult::kStopped);
  }
  SECTION("a bad row") {
    try {
      b.next(s, stop.get_token());
      FAIL("no BackendError");
    } catch (const hal::BackendError& e) {
      CHECK_THAT(e.what(), Catch::Contains(log.path() + ":4"));
      CHECK_THAT(e.what(), Catch::Contains("S1"));
    }
  }
}

TEST_CASE("a missing log or column is a construction error naming it", "[daemon][replay]") {
  ReplayOptions o;
  o.file = "/nonexistent/gfimu.csv";
  o.channels = {"S1"};
  CHECK_THROWS_WITH(ReplayBackend(o), Catch::Contains("/nonexistent/gfimu.csv"));
  TempLog log("t,S1\n0,1\n");
  o.file = log.path();
  o.channels = {"S1", "S9"};
  CHECK_THROWS_WITH(ReplayBackend(o), Catch::Contains("S9"));
}

// ---- hardware faults: time jumps in a log ----

TEST_CASE("a forward jump of 1e6 s in a paced log is skipped, flagged and counted, not slept through",
          "[daemon][replay][fault]") {
  TempLog log("t,S1,S2\n0,1,1\n0.01,2,2\n1000000.01,3,3\n1000000.02,4,4\n");
  ReplayOptions o = options(log, false);
  o.speed = 1.0;
  ReplayBackend b(o);
  hal::Sample s;
  for (int k = 0; k < 2; ++k) REQUIRE(next_bounded(b, s, 2.0).result == hal::NextResult::kSample);
  const BoundedNext jump = next_bounded(b, s, 3.0);
  REQUIRE(jump.result == hal::NextResult::kSample);
  CHECK(jump.seconds < 1.0);
  CHECK(s.t == Approx(1000000.01));  // the log's own time: the estimator sees the gap
  CHECK(s.y[0] == 3);
  CHECK((s.status & hal::kSampleGapSkipped) != 0);
  CHECK(backend_counter(b, "skipped_gaps") == 1);
  // Pacing goes on from the row after the gap, at the log's rate.
  const BoundedNext after = next_bounded(b, s, 2.0);
  REQUIRE(after.result == hal::NextResult::kSample);
  CHECK(after.seconds < 0.5);
  CHECK(s.t == Approx(1000000.02));
  CHECK((s.status & hal::kSampleGapSkipped) == 0);
  CHECK(next_bounded(b, s, 2.0).result == hal::NextResult::kEnd);
  CHECK(backend_counter(b, "skipped_gaps") == 1);
}

TEST_CASE("a gap shorter than max_wait is replayed in real time, as a silent sensor", "[daemon][replay][fault]") {
  TempLog log("t,S1,S2\n0,1,1\n0.3,2,2\n");
  ReplayOptions o = options(log, false);
  o.speed = 1.0;
  o.max_wait_s = 1.0;
  ReplayBackend b(o);
  hal::Sample s;
  REQUIRE(next_bounded(b, s, 2.0).result == hal::NextResult::kSample);
  const BoundedNext r = next_bounded(b, s, 2.0);
  REQUIRE(r.result == hal::NextResult::kSample);
  CHECK(r.seconds > 0.25);
  CHECK((s.status & hal::kSampleGapSkipped) == 0);
  CHECK(backend_counter(b, "skipped_gaps") == 0);
}

TEST_CASE("a step back in a paced log restarts pacing from it instead of racing through the rest",
          "[daemon][replay][fault]") {
  TempLog log("t,S1,S2\n100,1,1\n100.01,2,2\n0,3,3\n0.2,4,4\n");
  ReplayOptions o = options(log, false);
  o.speed = 1.0;
  ReplayBackend b(o);
  hal::Sample s;
  for (int k = 0; k < 3; ++k) REQUIRE(next_bounded(b, s, 2.0).result == hal::NextResult::kSample);
  CHECK(s.t == 0.0);  // delivered with its own t: the estimator flags the time fault
  CHECK(backend_counter(b, "backward_steps") == 1);
  const BoundedNext r = next_bounded(b, s, 2.0);
  REQUIRE(r.result == hal::NextResult::kSample);
  CHECK(r.seconds > 0.15);  // paced again: 0.2 s after the row it restarted from
  CHECK((s.status & hal::kSampleOverrun) == 0);
}
