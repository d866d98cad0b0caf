// WATCH raw (SAMPLE), STATE t_real and the chips' temperatures in STATUS: the formatters,
// the clock mapping, and the pipeline publishing each raw sample beside its state.
#include "daemon/engine.hpp"
#include "daemon/pipeline.hpp"
#include "daemon/protocol.hpp"
#include "daemon/recorder.hpp"
#include "io/config.hpp"
#include "io/log_csv.hpp"

#include <catch2/catch.hpp>

#include <time.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <limits>
#include <memory>
#include <string>
#include <thread>
#include <vector>

using namespace gfimu::daemon;
using K = Request::Kind;

namespace {
constexpr float kNaNf = std::numeric_limits<float>::quiet_NaN();

std::int64_t clock_now(clockid_t c) {
  timespec ts{};
  ::clock_gettime(c, &ts);
  return static_cast<std::int64_t>(ts.tv_sec) * 1'000'000'000 + ts.tv_nsec;
}

// A 12-sensor unit (four triads), as in the CONFIG tests.
std::unique_ptr<Engine> unit_engine() {
  std::string yaml = "sensors:\n";
  const char* pos[4] = {"[0.05, 0, 0]", "[-0.025, 0.0433, 0]", "[-0.025, -0.0433, 0]", "[0, 0, 0.05]"};
  const char* axis[3] = {"[1, 0, 0]", "[0, 1, 0]", "[0, 0, 1]"};
  for (int i = 0; i < 12; ++i) {
    yaml += "  - {name: S" + std::to_string(i + 1) + ", position: " + pos[i / 3] + ", axis: " + axis[i % 3] +
            ", noise_std: 0.05}\n";
  }
  yaml += "backend: {type: replay, file: run.csv}\n";
  return make_engine(gfimu::parse_config(yaml, "unit.yaml"), 1);
}

// Four chips of three channels, samples on CLOCK_MONOTONIC 1 ms apart, chip k at 20 + k degC
// (chip 3 not read yet), as fast as the pipeline takes them, then the end.
class FakeChips final : public hal::Backend {
 public:
  explicit FakeChips(int samples) : left_(samples) {}
  std::string name() const override { return "fake"; }
  std::string source() const override { return "memory"; }
  std::size_t channels() const override { return 12; }
  bool paced() const override { return false; }
  hal::NextResult next(hal::Sample& out, std::stop_token) override {
    if (left_-- <= 0) return hal::NextResult::kEnd;
    if (t0_ == 0) t0_ = clock_now(CLOCK_MONOTONIC);
    out.t = static_cast<double>(t0_ + static_cast<std::int64_t>(seq_) * 1'000'000) * 1e-9;
    out.seq = seq_;
    out.rx_ns = clock_now(CLOCK_MONOTONIC);
    out.n = 12;
    out.status = 0;
    for (int i = 0; i < 12; ++i) {
      out.y[static_cast<std::size_t>(i)] = (i % 3 == 2 ? 9.80665 : 0.0) + 1e-4 * static_cast<double>(seq_ % 7);
      out.offset[static_cast<std::size_t>(i)] = 1e-5 * static_cast<double>(i / 3);
    }
    out.temperature = hal::no_temperatures();
    for (std::size_t k = 0; k < 3; ++k) out.temperature[k] = 20.0f + static_cast<float>(k);
    ++seq_;
    return hal::NextResult::kSample;
  }
  std::vector<hal::NodeInfo> nodes() const override {
    std::vector<hal::NodeInfo> n;
    for (int k = 0; k < 4; ++k) n.push_back({"chip" + std::to_string(k), {3 * k, 3 * k + 1, 3 * k + 2}});
    return n;
  }

 private:
  int left_;
  std::uint64_t seq_ = 0;
  std::int64_t t0_ = 0;
};

void wait_for(const Pipeline& p, std::uint64_t states) {
  for (int i = 0; i < 500 && p.states().count() < states; ++i)
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
}
}  // namespace

TEST_CASE("WATCH takes raw: true or false, only with WATCH", "[daemon][protocol][raw]") {
  Request r = parse_request(R"({"class":"WATCH","raw":true,"rate":5})");
  CHECK(r.kind == K::kWatch);
  CHECK(r.raw);
  CHECK(r.rate == 5.0);
  CHECK_FALSE(parse_request(R"({"class":"WATCH"})").raw);
  CHECK_FALSE(parse_request(R"({"class":"WATCH","raw":false})").raw);
  r = parse_request(R"({"class":"WATCH","raw":1})");
  CHECK(r.kind == K::kInvalid);
  CHECK_THAT(r.error, Catch::Contains("\"raw\" must be true or false"));
  r = parse_request(R"({"class":"POLL","raw":true})");
  CHECK(r.kind == K::kInvalid);
  CHECK_THAT(r.error, Catch::Contains("apply to WATCH only"));
}

TEST_CASE("a SAMPLE line carries y, delay, fault per sensor and the known temperatures", "[daemon][protocol][raw]") {
  PublishedSample s;
  s.seq = 7;
  s.t = 2.5;
  s.t_real = 1767000000.25;
  s.n = 3;
  s.y = {};
  s.y[0] = 9.80665;
  s.y[1] = -0.5;
  s.y[2] = std::numeric_limits<double>::quiet_NaN();  // a channel that read no number
  s.offset[1] = 0.00025;
  s.fault_mask = 0b100;
  s.temperature.fill(kNaNf);
  s.temperature[0] = 25.0f;
  s.temperature[2] = 35.5f;
  std::string out;
  format_sample(out, s, {"/dev/spidev0.0", "/dev/spidev0.1", "/dev/spidev0.2"});
  CHECK(out ==
        "{\"class\":\"SAMPLE\",\"seq\":7,\"t\":2.5,\"t_real\":1767000000.25,\"y\":[9.80665,-0.5,null],"
        "\"delay\":[0,0.00025,0],\"fault\":[false,false,true],"
        "\"temperature\":{\"/dev/spidev0.0\":25,\"/dev/spidev0.2\":35.5}}\n");
  CHECK(out.find("nan") == std::string::npos);
  SECTION("no temperature known, no nodes: an empty object") {
    out.clear();
    format_sample(out, s, {});
    CHECK_THAT(out, Catch::EndsWith(",\"temperature\":{}}\n"));
  }
}

TEST_CASE("STATE carries t_real; t_real maps each backend's clock to CLOCK_REALTIME", "[daemon][protocol][clock]") {
  PublishedState p;
  p.t = 10.0;
  p.t_real = 1767000000.25;
  std::string out;
  format_state(out, p);
  CHECK_THAT(out, Catch::Contains(",\"t_real\":1767000000.25"));
  const std::int64_t mono = 5'000'000'000, real = 1'767'000'000'000'000'000;
  // Monotonic t: moved by the clocks' offset.
  CHECK(real_time_of(hal::TimeBase::kMonotonic, 4.75, 0, mono, real) == Approx(1767000000.0 - 0.25).epsilon(1e-15));
  // Kernel timestamps on CLOCK_REALTIME: t itself.
  CHECK(real_time_of(hal::TimeBase::kRealtime, 1767000001.5, 0, mono, real) == 1767000001.5);
  // A log's t: the instant the row was delivered, whatever t says.
  CHECK(real_time_of(hal::TimeBase::kLog, 0.001, 4'500'000'000, mono, real) ==
        Approx(1767000000.0 - 0.5).epsilon(1e-15));
}

TEST_CASE("STATUS lists each chip with its temperature, null until known", "[daemon][protocol][temperature]") {
  StatusReport r;
  r.nodes = {{"/dev/spidev0.0", {0, 1, 2}}, {"/dev/spidev0.1", {3, 4, 5}}};
  r.temperatures = {24.875, std::numeric_limits<double>::quiet_NaN()};
  std::string out;
  format_status(out, r);
  CHECK_THAT(out, Catch::Contains("\"chips\":[{\"name\":\"/dev/spidev0.0\",\"temperature\":24.875},"
                                  "{\"name\":\"/dev/spidev0.1\",\"temperature\":null}]"));
  CHECK(out.find("nan") == std::string::npos);
  const auto rows = parse_status_chips(out);
  REQUIRE(rows);
  REQUIRE(rows->size() == 2);
  CHECK((*rows)[0].name == "/dev/spidev0.0");
  CHECK(*(*rows)[0].temperature == 24.875);
  CHECK_FALSE((*rows)[1].temperature);
  // A backend without temperatures (a log replay, CAN): an empty list.
  out.clear();
  format_status(out, StatusReport{});
  REQUIRE(parse_status_chips(out));
  CHECK(parse_status_chips(out)->empty());
  CHECK_FALSE(parse_status_chips("{\"class\":\"STATUS\"}"));
}

TEST_CASE("the pipeline publishes each raw sample under its state's index only while asked",
          "[daemon][pipeline][raw]") {
  SECTION("asked: every state has its sample, with the backend's values and temperatures") {
    Pipeline p(std::make_unique<FakeChips>(1000), unit_engine(), PipelineOptions{});
    p.want_samples(true);
    p.start();
    wait_for(p, 1000);
    p.stop();
    REQUIRE(p.states().count() == 1000);
    const std::int64_t offset = clock_now(CLOCK_REALTIME) - clock_now(CLOCK_MONOTONIC);
    int paired = 0;
    for (std::uint64_t i = 1000 - SampleRing::capacity(); i < 1000; ++i) {
      PublishedState st;
      PublishedSample sm;
      REQUIRE(p.states().read(i, st));
      REQUIRE(p.samples().read(i, sm));
      CHECK(sm.seq == st.seq);
      CHECK(sm.t == Approx(st.t).margin(1e-9));
      CHECK(sm.n == 12);
      CHECK(sm.y[2] == Approx(9.80665 + 1e-4 * static_cast<double>(sm.seq % 7)));
      CHECK(sm.offset[4] == 1e-5);
      CHECK(sm.temperature[1] == 21.0f);
      CHECK(std::isnan(sm.temperature[3]));
      // A monotonic backend: t_real is t on CLOCK_REALTIME (the clocks' offset within 5 ms).
      CHECK(std::abs(st.t_real - st.t - static_cast<double>(offset) * 1e-9) < 5e-3);
      CHECK(sm.t_real == Approx(st.t_real).margin(1e-6));
      ++paired;
    }
    CHECK(paired == static_cast<int>(SampleRing::capacity()));
  }
  SECTION("not asked: the sample ring stays empty") {
    Pipeline p(std::make_unique<FakeChips>(50), unit_engine(), PipelineOptions{});
    p.start();
    wait_for(p, 50);
    p.stop();
    CHECK(p.states().count() == 50);
    CHECK(p.samples().count() == 0);
  }
}

TEST_CASE("the recording carries temp_<chip> columns, which the log reader ignores",
          "[daemon][recorder][temperature]") {
  char dir[] = "/tmp/gfimu-rec-temp-XXXXXX";
  REQUIRE(::mkdtemp(dir) != nullptr);
  const std::string path = std::string(dir) + "/rec.csv";
  {
    RecorderOptions ro;
    ro.path = path;
    ro.names = {"S1", "S2", "S3"};
    ro.offsets = true;
    ro.temperatures = {"/dev/spidev0.0", "/dev/i2c-1@0x53"};
    Recorder rec(ro);
    hal::Sample s;
    s.n = 3;
    for (int k = 0; k < 3; ++k) {
      s.t = 0.001 * k;
      s.seq = static_cast<std::uint64_t>(k);
      s.y[0] = 1.0 + k;
      s.temperature = hal::no_temperatures();
      s.temperature[0] = 24.123f;
      if (k > 0) s.temperature[1] = 30.5f;  // unknown in the first row
      rec.offer(s);
    }
    for (int i = 0; i < 200 && rec.status().samples < 3; ++i)
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    REQUIRE(rec.status().samples == 3);
  }
  std::FILE* f = std::fopen(path.c_str(), "r");
  REQUIRE(f);
  char buf[512];
  std::vector<std::string> lines;
  while (std::fgets(buf, sizeof buf, f)) lines.emplace_back(buf);
  std::fclose(f);
  REQUIRE(lines.size() == 5);
  CHECK(lines[1] == "t,S1,S2,S3,delay_S1,delay_S2,delay_S3,temp_/dev/spidev0.0,temp_/dev/i2c-1@0x53\n");
  CHECK(lines[2] == "0,1,0,0,0,0,0,24.12,\n");  // 0.01 degC; empty while unknown
  CHECK(lines[3] == "0.001,2,0,0,0,0,0,24.12,30.5\n");
  gfimu::LogReader reader(path, {"S1", "S2", "S3"});
  gfimu::LogRow row;
  int n = 0;
  while (reader.next(row)) {
    CHECK(row.y[0] == 1.0 + n);
    ++n;
  }
  CHECK(n == 3);
  std::remove(path.c_str());
  ::rmdir(dir);
}
