// ADXL355 driver and the SPI/I2C chip backend against a register-level emulator fed by
// the simulator's motion.
#include "adxl355_emulator.hpp"
#include "bounded_next.hpp"
#include "hal/chip/chip_backend.hpp"
#include "hal/chips/adxl355.hpp"
#include "sim/sim.hpp"

#include <catch2/catch.hpp>

#include <time.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <functional>
#include <random>
#include <thread>

using namespace hal;

TEST_CASE("ADXL355 data bytes decode as 20-bit two's complement, left-justified", "[hal][adxl355]") {
  const std::uint8_t pos[3] = {0x7F, 0xFF, 0xF0};
  const std::uint8_t neg[3] = {0x80, 0x00, 0x00};
  const std::uint8_t m1[3] = {0xFF, 0xFF, 0xF0};
  const std::uint8_t one[3] = {0x00, 0x00, 0x10};
  REQUIRE(adxl355::decode_axis(pos) == 524287);
  REQUIRE(adxl355::decode_axis(neg) == -524288);
  REQUIRE(adxl355::decode_axis(m1) == -1);
  REQUIRE(adxl355::decode_axis(one) == 1);
}

TEST_CASE("probe checks the three ID registers and names the device", "[hal][adxl355]") {
  auto emu = std::make_unique<Adxl355Emulator>("/dev/spidev0.3");
  emu->state()->regs[0x02] = 0xEC;
  try {
    Adxl355::probe(std::move(emu), Adxl355Config{});
    FAIL("a wrong PARTID was accepted");
  } catch (const std::runtime_error& e) {
    REQUIRE_THAT(e.what(), Catch::Contains("/dev/spidev0.3") && Catch::Contains("0xEC") && Catch::Contains("0xED"));
  }
  REQUIRE(Adxl355::probe(std::make_unique<Adxl355Emulator>("ok"), Adxl355Config{}) != nullptr);
}

TEST_CASE("configure writes the register table; a chip that reset is found and reconfigured", "[hal][adxl355]") {
  auto emu = std::make_unique<Adxl355Emulator>("chip");
  auto st = emu->state();
  Adxl355Config cfg;
  cfg.range_g = 4;
  cfg.odr_hz = 1000;
  auto chip = Adxl355::probe(std::move(emu), cfg);
  chip->configure();
  REQUIRE(st->regs[0x2C] == 0x82);        // RANGE: +/-4 g
  REQUIRE((st->regs[0x28] & 0x0F) == 2);  // ODR 4000 / 2^2 = 1000 Hz
  REQUIRE((st->regs[0x2D] & 0x01) == 0);  // measurement mode
  REQUIRE(chip->odr_hz() == 1000.0);
  REQUIRE(chip->scale() == Approx(7.8e-6 * 9.80665));
  REQUIRE_FALSE(chip->verify_and_repair());
  // A brown-out: registers back to power-on values.
  Adxl355Emulator("x", st).power_on();
  REQUIRE(st->regs[0x2D] == 0x01);
  REQUIRE(chip->verify_and_repair());
  REQUIRE(chip->reconfigurations() == 1);
  REQUIRE(st->regs[0x2C] == 0x82);
  REQUIRE((st->regs[0x2D] & 0x01) == 0);
}

TEST_CASE("read_sample returns m/s^2 within one LSB, through XDATA or the FIFO", "[hal][adxl355]") {
  for (bool fifo : {false, true}) {
    auto emu = std::make_unique<Adxl355Emulator>("chip");
    auto st = emu->state();
    st->samples = {{9.81, -0.5, 0.01}, {-19.0, 3.25, -7.5}};
    Adxl355Config cfg;
    cfg.range_g = 2;
    cfg.fifo = fifo;
    auto chip = Adxl355::probe(std::move(emu), cfg);
    chip->configure();
    for (const auto& want : st->samples) {
      std::array<double, 3> v{};
      REQUIRE(chip->read_sample(v));
      for (int a = 0; a < 3; ++a)
        REQUIRE(v[static_cast<size_t>(a)] == Approx(want[static_cast<size_t>(a)]).margin(chip->scale()));
    }
    st->fail_reads = 1;
    std::array<double, 3> v{};
    REQUIRE_FALSE(chip->read_sample(v));  // a bus error is reported, not thrown
  }
}

TEST_CASE("ADXL355 temperature: 1885 LSB is 25 degC, -9.05 LSB/degC, read with temperature processing on",
          "[hal][adxl355][temperature]") {
  auto emu = std::make_unique<Adxl355Emulator>("chip");
  auto st = emu->state();
  auto chip = Adxl355::probe(std::move(emu), Adxl355Config{});
  chip->configure();
  REQUIRE((st->regs[0x2D] & adxl355::kPowerTempOff) == 0);  // TEMP_OFF clear in the table
  double c = 0;
  SECTION("the datasheet's nominal line") {
    REQUIRE(chip->read_temperature(c));
    CHECK(c == Approx(25.0).margin(1e-9));
    st->temp_raw = 1885 - 90;  // 90 LSB below: 9.94 degC warmer
    REQUIRE(chip->read_temperature(c));
    CHECK(c == Approx(25.0 + 90.0 / 9.05).margin(1e-9));
    CHECK(adxl355::temperature_c(1885 - 90.5) == Approx(35.0).margin(1e-9));
    st->temp_raw = 0x0FFF;                     // the top nibble of TEMP2 is bits 11:8
    REQUIRE_FALSE(chip->read_temperature(c));  // -219 degC: no chip's, refused
  }
  SECTION("a value that changes between the two bytes is read again until two bursts agree") {
    st->temp_reads = {0x738, 0x836, 0x836};  // 29 degC, torn, then 1 degC twice
    REQUIRE(chip->read_temperature(c));
    CHECK(c == Approx(25.0 + (0x836 - 1885) / -9.05).margin(1e-9));
    st->temp_reads = {1800, 1801, 1802};  // never settles in three bursts: none this time
    REQUIRE_FALSE(chip->read_temperature(c));
  }
  SECTION("a bus error is no temperature, not an exception") {
    st->fail_reads = 1;
    REQUIRE_FALSE(chip->read_temperature(c));
  }
  SECTION("with TEMP_OFF set the registers read 0: no temperature") {
    st->regs[0x2D] |= adxl355::kPowerTempOff;
    REQUIRE_FALSE(chip->read_temperature(c));
  }
}

namespace {
struct Rig {
  std::vector<std::shared_ptr<Adxl355Emulator::State>> states;
  std::unique_ptr<ChipBackend> backend;
  DataReadyLine* line = nullptr;  // the backend's data-ready line, when the test gave one
  std::vector<double> y;          // the simulator's readings, samples x 12
  size_t n = 0;
};

// Four emulated chips holding the paper-like unit's 12 sensors; chip c axis a is sensor
// 3c + a, except chip 1's y axis, which is mounted reversed (sign -1).
Rig make_rig(double rate, double recheck_s, const std::function<void(ChipBackendOptions&)>& tweak = {}) {
  const double L = 0.05;
  const gfimu::Vec3 nodes[4] = {{L, 0, 0}, {-L / 2, L * 0.866, 0}, {-L / 2, -L * 0.866, 0}, {0, 0, L}};
  std::vector<gfimu::Sensor> unit;
  for (const auto& r : nodes) {
    for (int a = 0; a < 3; ++a) unit.push_back({"S" + std::to_string(unit.size() + 1), r, gfimu::Vec3::Unit(a), 0.05});
  }
  Rig rig;
  const auto tr = gfimu::sim::make_motion("table", 0.2, rate, 5);
  std::mt19937_64 rng(6);
  rig.y = gfimu::sim::measure(unit, tr, std::vector<double>(12, 0.0), rng);
  rig.n = tr.t.size();
  std::vector<ChipNode> chips;
  for (int c = 0; c < 4; ++c) {
    auto emu = std::make_unique<Adxl355Emulator>("/dev/spidev0." + std::to_string(c));
    auto st = emu->state();
    for (size_t k = 0; k < rig.n; ++k) {
      std::array<double, 3> v{};
      for (int a = 0; a < 3; ++a) {
        const double sign = (c == 1 && a == 1) ? -1.0 : 1.0;
        v[static_cast<size_t>(a)] = sign * rig.y[k * 12 + static_cast<size_t>(3 * c + a)];
      }
      st->samples.push_back(v);
    }
    rig.states.push_back(st);
    ChipNode node;
    node.chip = Adxl355::probe(std::move(emu), Adxl355Config{});
    for (int a = 0; a < 3; ++a) node.axes[static_cast<size_t>(a)] = {3 * c + a, (c == 1 && a == 1) ? -1.0 : 1.0};
    chips.push_back(std::move(node));
  }
  ChipBackendOptions o;
  o.type = "spi";
  o.rate_hz = rate;
  o.recheck_s = recheck_s;
  o.channels = 12;
  if (tweak) tweak(o);
  rig.line = o.data_ready.get();
  rig.backend = std::make_unique<ChipBackend>(std::move(chips), std::move(o));
  return rig;
}
}  // namespace

TEST_CASE("epoch assembly: one timestamped 12-vector per trigger, mapped with signs", "[hal][epoch]") {
  Rig rig = make_rig(2000.0, 1e9);
  std::stop_source stop;
  Sample s;
  double t_prev = 0;
  for (size_t k = 0; k < 20; ++k) {
    REQUIRE(rig.backend->next(s, stop.get_token()) == NextResult::kSample);
    REQUIRE(s.n == 12);
    REQUIRE(s.seq == k);
    if (k > 0) {  // timer due times: on the 2 kHz grid (a busy machine may skip ticks)
      const double ticks = (s.t - t_prev) * 2000;
      REQUIRE(ticks >= 0.999);
      REQUIRE(std::abs(ticks - std::round(ticks)) < 1e-5);
    }
    t_prev = s.t;
    for (size_t i = 0; i < 12; ++i) REQUIRE(s.y[i] == Approx(rig.y[k * 12 + i]).margin(4e-5));
  }
}

namespace {
std::uint64_t counter(const Backend& b, const std::string& k) {
  for (const auto& [name, v] : b.counters()) {
    if (name == k) return v;
  }
  FAIL("no counter " << k);
  return 0;
}
}  // namespace

TEST_CASE("each chip's temperature is read at the re-check, not per sample, and carried in every Sample",
          "[hal][epoch][temperature]") {
  Rig rig = make_rig(2000.0, 0.05);                         // re-check every 50 ms
  CHECK(rig.backend->time_base() == TimeBase::kMonotonic);  // the timer's due times
  for (std::size_t c = 0; c < 4; ++c)
    rig.states[c]->temp_raw = static_cast<std::uint16_t>(1885 - 90.5 * static_cast<double>(c));
  std::stop_source stop;
  Sample s;
  REQUIRE(rig.backend->next(s, stop.get_token()) == NextResult::kSample);
  for (std::size_t k = 0; k < 4; ++k) CHECK(std::isnan(s.temperature[k]));  // not read yet
  CHECK(std::isnan(rig.backend->temperatures()[0]));
  const std::uint64_t bursts0 = rig.states[0]->temp_bursts;
  // Past the first re-check: every sample carries the temperatures read there.
  std::this_thread::sleep_for(std::chrono::milliseconds(60));
  int samples = 0;
  for (; samples < 40; ++samples) REQUIRE(rig.backend->next(s, stop.get_token()) == NextResult::kSample);
  for (std::size_t k = 0; k < 4; ++k) {
    // 1885 - 90.5 k truncated to whole LSB: 25 + 10 k degC within 0.06 degC.
    CHECK(s.temperature[k] == Approx(25.0 + 10.0 * static_cast<double>(k)).margin(0.06));
    CHECK(rig.backend->temperatures()[k] == Approx(s.temperature[k]));
  }
  for (std::size_t k = 4; k < s.temperature.size(); ++k) CHECK(std::isnan(s.temperature[k]));  // no such node
  // Two bursts (the agreeing pair) per re-check, far fewer than one per sample.
  CHECK(rig.states[0]->temp_bursts - bursts0 >= 2);
  CHECK(rig.states[0]->temp_bursts - bursts0 <= 8);
  SECTION("a chip whose temperature cannot be read goes back to unknown at the next re-check") {
    rig.states[2]->temp_reads = {1800, 1801, 1802};
    std::this_thread::sleep_for(std::chrono::milliseconds(60));
    REQUIRE(rig.backend->next(s, stop.get_token()) == NextResult::kSample);
    CHECK(std::isnan(s.temperature[2]));
    CHECK(s.temperature[1] == Approx(35.0).margin(0.06));
  }
}

TEST_CASE("a chip that fails a read drops the whole epoch; no stale value is fused", "[hal][epoch]") {
  Rig rig = make_rig(2000.0, 1e9);
  std::stop_source stop;
  Sample s;
  REQUIRE(rig.backend->next(s, stop.get_token()) == NextResult::kSample);
  rig.states[0]->fail_reads = 1;  // the next data read of chip 0 fails with EIO
  REQUIRE(rig.backend->next(s, stop.get_token()) == NextResult::kSample);
  REQUIRE(counter(*rig.backend, "dropped_epochs") == 1);
  REQUIRE(counter(*rig.backend, "epochs") == 3);
  REQUIRE(s.seq == 1);  // seq counts delivered samples
  // The delivered sample is one whole, fresh epoch: every chip's value of sample 1.
  for (const auto& st : rig.states) REQUIRE(st->next == 2);
  for (size_t i = 0; i < 12; ++i) REQUIRE(s.y[i] == Approx(rig.y[12 + i]).margin(4e-5));
}

TEST_CASE("a chip that reset is found by the periodic re-check, reconfigured and counted", "[hal][epoch]") {
  Rig rig = make_rig(2000.0, 1e-9);  // re-check on every epoch
  std::stop_source stop;
  Sample s;
  REQUIRE(rig.backend->next(s, stop.get_token()) == NextResult::kSample);
  REQUIRE(counter(*rig.backend, "reconfigured") == 0);
  Adxl355Emulator("x", rig.states[3]).power_on();  // a brown-out: standby, default range
  REQUIRE(rig.states[3]->regs[0x2D] == 0x01);
  REQUIRE(rig.backend->next(s, stop.get_token()) == NextResult::kSample);
  REQUIRE(counter(*rig.backend, "reconfigured") == 1);
  REQUIRE((rig.states[3]->regs[0x2D] & 0x01) == 0);
  for (size_t i = 9; i < 12; ++i) REQUIRE(s.y[i] == Approx(rig.y[12 + i]).margin(4e-5));  // not zeros from standby
}

TEST_CASE("a bus that keeps failing (EIO) is counted, backed off, re-checked and recovers", "[hal][epoch][fault]") {
  Rig rig = make_rig(2000.0, 1e9);
  std::stop_source stop;
  Sample s;
  REQUIRE(rig.backend->next(s, stop.get_token()) == NextResult::kSample);
  rig.states[0]->fail_reads = 6;  // chip 0 fails its next six register reads
  REQUIRE(rig.backend->next(s, stop.get_token()) == NextResult::kSample);
  REQUIRE(counter(*rig.backend, "bus_errors") >= 3);
  REQUIRE(counter(*rig.backend, "dropped_epochs") >= 3);
  REQUIRE(counter(*rig.backend, "backoffs") >= 1);
  REQUIRE(counter(*rig.backend, "recoveries") == 1);
  REQUIRE(s.seq == 1);
  // The sample after the failures is one whole, fresh epoch.
  const std::size_t k = rig.states[0]->next - 1;
  for (const auto& st : rig.states) REQUIRE(st->next == k + 1);
  for (size_t i = 0; i < 12; ++i) REQUIRE(s.y[i] == Approx(rig.y[k * 12 + i]).margin(4e-5));
}

// ---- hardware faults: an unplugged chip, a data-ready line that stops ----

TEST_CASE("an unplugged chip (bus reads 0x00 or 0xFF) fails the ID/STATUS re-check: epochs dropped, never fused",
          "[hal][epoch][fault]") {
  const std::uint8_t idle = GENERATE(std::uint8_t{0x00}, std::uint8_t{0xFF});
  INFO("the bus reads 0x" << std::hex << int{idle});
  Rig rig = make_rig(2000.0, 0.02);  // re-check every 20 ms
  Sample s;
  REQUIRE(next_bounded(*rig.backend, s, 2.0).result == NextResult::kSample);
  rig.states[2]->floating = idle;                              // chip 2 unplugged: MISO floats, no bus error
  std::this_thread::sleep_for(std::chrono::milliseconds(30));  // the next epoch is re-checked
  // While it is unplugged, no epoch is delivered: none carries its idle-level data.
  const BoundedNext gone = next_bounded(*rig.backend, s, 0.5);
  CHECK(gone.result == NextResult::kStopped);
  CHECK(backend_counter(*rig.backend, "bus_errors") >= 1);
  CHECK(backend_counter(*rig.backend, "dropped_epochs") >= 1);
  CHECK(backend_counter(*rig.backend, "reconfigured") == 0);  // not taken for a chip that reset
  // Plugged in again: it powers on with its reset values, is reconfigured, data flow again.
  rig.states[2]->floating.reset();
  Adxl355Emulator("x", rig.states[2]).power_on();
  REQUIRE(next_bounded(*rig.backend, s, 3.0).result == NextResult::kSample);
  CHECK(backend_counter(*rig.backend, "reconfigured") == 1);
  CHECK(backend_counter(*rig.backend, "recoveries") == 1);
  const std::size_t k = rig.states[0]->next - 1;
  for (size_t i = 0; i < 12; ++i) REQUIRE(s.y[i] == Approx(rig.y[k * 12 + i]).margin(4e-5));
}

namespace {
// A data-ready line the test drives: while `on`, an edge every `period`; while off, wait()
// times out as a line without edges does.
class FakeDataReady final : public DataReadyLine {
 public:
  explicit FakeDataReady(std::chrono::nanoseconds period) : period_(period) {}
  std::atomic<bool> on{true};
  std::atomic<std::uint64_t> waits{0};
  bool wait(std::chrono::nanoseconds timeout, std::int64_t& ts) override {
    ++waits;
    const auto until = std::chrono::steady_clock::now() + timeout;
    for (;;) {
      if (on) {
        std::this_thread::sleep_for(period_);
        ts = mono();
        return true;
      }
      if (std::chrono::steady_clock::now() >= until) return false;
      std::this_thread::sleep_for(std::min<std::chrono::nanoseconds>(std::chrono::milliseconds(1), timeout));
    }
  }
  std::uint64_t missed() const override { return 0; }
  const std::string& name() const override { return name_; }

 private:
  static std::int64_t mono() {
    timespec t;
    ::clock_gettime(CLOCK_MONOTONIC, &t);
    return static_cast<std::int64_t>(t.tv_sec) * 1'000'000'000 + t.tv_nsec;
  }
  std::chrono::nanoseconds period_;
  std::string name_ = "/dev/gpiochip9 line 3";
};
}  // namespace

TEST_CASE("a data-ready line that goes silent: counted, chips re-checked, polled by timer until edges return",
          "[hal][epoch][fault][drdy]") {
  Rig rig = make_rig(1000.0, 1e9, [](ChipBackendOptions& o) {
    auto line = std::make_unique<FakeDataReady>(std::chrono::microseconds(500));
    o.data_ready = std::move(line);
    o.drdy_timeout_s = 0.2;
  });
  auto& line = dynamic_cast<FakeDataReady&>(*rig.line);
  Sample s;
  REQUIRE(next_bounded(*rig.backend, s, 2.0).result == NextResult::kSample);
  CHECK((s.status & kSampleNoDataReady) == 0);
  CHECK(rig.backend->degraded().empty());
  // The wire comes off, and chip 1 resets into standby (POWER_CTL back to 0x01).
  line.on = false;
  Adxl355Emulator("x", rig.states[1]).power_on();
  const BoundedNext first = next_bounded(*rig.backend, s, 3.0);
  REQUIRE(first.result == NextResult::kSample);
  CHECK(first.seconds >= 0.15);  // the line's silence was waited for, once
  CHECK(first.seconds < 1.0);    // within backend.timeout (0.2 s) plus a re-check
  CHECK((s.status & kSampleNoDataReady) != 0);
  CHECK(backend_counter(*rig.backend, "drdy_timeouts") == 1);
  CHECK(backend_counter(*rig.backend, "reconfigured") == 1);  // the re-check found chip 1 reset
  CHECK((rig.states[1]->regs[0x2D] & 0x01) == 0);             // and put it back to measuring
  CHECK_THAT(rig.backend->degraded(), Catch::Contains("gpiochip9 line 3") && Catch::Contains("polling"));
  const std::size_t k = rig.states[0]->next - 1;
  for (size_t i = 0; i < 12; ++i) REQUIRE(s.y[i] == Approx(rig.y[k * 12 + i]).margin(4e-5));
  // Polled at `rate` meanwhile: the next samples come one timer period apart, flagged.
  double t_prev = s.t;
  for (int j = 0; j < 5; ++j) {
    const BoundedNext r = next_bounded(*rig.backend, s, 1.0);
    REQUIRE(r.result == NextResult::kSample);
    CHECK(r.seconds < 0.1);
    CHECK((s.status & kSampleNoDataReady) != 0);
    const double ticks = (s.t - t_prev) * 1000;
    CHECK(std::abs(ticks - std::round(ticks)) < 1e-5);
    t_prev = s.t;
  }
  CHECK(backend_counter(*rig.backend, "drdy_timeouts") == 1);
  // Edges again: back on the line, no flag, and a later silence is counted again.
  line.on = true;
  REQUIRE(next_bounded(*rig.backend, s, 1.0).result == NextResult::kSample);
  REQUIRE(next_bounded(*rig.backend, s, 1.0).result == NextResult::kSample);
  CHECK((s.status & kSampleNoDataReady) == 0);
  CHECK(rig.backend->degraded().empty());
  line.on = false;
  REQUIRE(next_bounded(*rig.backend, s, 3.0).result == NextResult::kSample);
  CHECK(backend_counter(*rig.backend, "drdy_timeouts") == 2);
}
