// When each chip's reading was taken (Sample::offset) and what the ADXL355 synchronisation
// modes do to it, against the register-level emulator on a virtual clock: its data are a
// sawtooth of the instant they were converted at, so every test can check the reported
// instant t + offset against the true one. And the per-node statistics STATUS reports.
#include "adxl355_emulator.hpp"
#include "bounded_next.hpp"
#include "hal/chip/chip_backend.hpp"
#include "hal/chips/adxl355.hpp"
#include "hal/timing/timing_stats.hpp"

#include <catch2/catch.hpp>

#include <cmath>
#include <stop_token>

using namespace hal;

namespace {
// The first epochs start on an edge that came while the later chips were still being
// configured, and are read late; the exact checks begin once the reads have caught up.
constexpr std::uint64_t kWarmUp = 10;
// x = 150 m/s^2 per s of (t mod 0.1 s): 0.26 us per LSB at +/-2 g.
constexpr double kSawPeriod = 0.1;
constexpr double kSawSlope = 150.0;

// The instant a reading of x was converted at, the one nearest to `near` (s).
double decode_instant(double x, double near) {
  const double phase = x / kSawSlope;
  return std::round((near - phase) / kSawPeriod) * kSawPeriod + phase;
}

struct TimedRig {
  std::shared_ptr<VirtualClock> clock = std::make_shared<VirtualClock>();
  std::shared_ptr<SyncLines> sync = std::make_shared<SyncLines>();
  std::vector<std::shared_ptr<Adxl355Emulator::State>> chips;
  std::unique_ptr<ChipBackend> backend;
  double t0 = 0;  // s: the sawtooth's origin
};

struct TimedSetup {
  double rate = 1000;
  ChipSync sync = ChipSync::kInternal;
  bool ext_clk = false;
  bool fifo = false;
  std::array<double, 4> ppm{};
  std::array<std::int64_t, 4> phase_ns{};
  std::int64_t byte_ns = 0;  // bus time per byte
  // The common data-ready line: chip 0's DRDY, or the SBC's SYNC line read back.
  bool trigger_is_sync = false;
  bool own_lines = false;  // chips 1..3 have their own lines; chip 0 drives the common one
  std::int64_t drdy_delay_ns = 0;
};

TimedRig make_timed_rig(const TimedSetup& u) {
  TimedRig rig;
  rig.sync->t0_ns = rig.clock->now + 200'000;
  rig.sync->period_ns = static_cast<std::int64_t>(std::llround(1e9 / u.rate));
  rig.t0 = static_cast<double>(rig.clock->now) * 1e-9;
  std::vector<ChipNode> nodes;
  Adxl355Config cfg;
  cfg.odr_hz = u.rate;
  cfg.fifo = u.fifo;
  cfg.sync = u.sync;
  cfg.ext_clk = u.ext_clk;
  for (std::size_t c = 0; c < 4; ++c) {
    auto emu = std::make_unique<Adxl355Emulator>("/dev/spidev0." + std::to_string(c));
    auto st = emu->state();
    st->clock = rig.clock;
    st->sync = rig.sync;
    st->ppm = u.ppm[c];
    st->phase_ns = u.phase_ns[c];
    st->byte_ns = u.byte_ns;
    st->drdy_delay_ns = u.drdy_delay_ns;
    st->signal = [](double t) { return std::array<double, 3>{kSawSlope * std::fmod(t, kSawPeriod), 1.0, -1.0}; };
    rig.chips.push_back(st);
    ChipNode node;
    node.chip = Adxl355::probe(std::move(emu), cfg);
    for (int a = 0; a < 3; ++a) node.axes[static_cast<size_t>(a)] = {static_cast<int>(3 * c) + a, 1.0};
    if (u.own_lines && c > 0) {
      node.drdy = std::make_unique<VirtualEdges>(
          rig.clock, [st](std::int64_t t) { return Adxl355Emulator::drdy_after(*st, t); }, "line " + std::to_string(c));
    }
    node.drdy_is_trigger = u.own_lines && c == 0 && !u.trigger_is_sync;
    nodes.push_back(std::move(node));
  }
  ChipBackendOptions o;
  o.type = "spi";
  o.rate_hz = u.rate;
  o.recheck_s = 1e9;
  o.channels = 12;
  o.fifo = u.fifo;
  o.synchronised = u.sync != ChipSync::kInternal;
  o.clock = [c = rig.clock] { return c->now; };
  if (u.trigger_is_sync) {
    auto sync = rig.sync;
    o.data_ready = std::make_unique<VirtualEdges>(
        rig.clock,
        [sync](std::int64_t t) {
          const std::int64_t n = t < sync->t0_ns ? 0 : (t - sync->t0_ns) / sync->period_ns + 1;
          return sync->t0_ns + n * sync->period_ns;
        },
        "SYNC loopback");
  } else {
    auto st0 = rig.chips[0];
    o.data_ready = std::make_unique<VirtualEdges>(
        rig.clock, [st0](std::int64_t t) { return Adxl355Emulator::drdy_after(*st0, t); }, "chip 0 DRDY");
  }
  rig.backend = std::make_unique<ChipBackend>(std::move(nodes), std::move(o));
  return rig;
}

// Runs `n` samples; calls check(sample) for each and feeds the statistics.
TimingSnapshot run(TimedRig& rig, int n, const std::function<void(const Sample&)>& check = {}) {
  std::vector<int> first;
  for (const auto& node : rig.backend->nodes()) first.push_back(node.channels.front());
  TimingStats stats(first, 1.0);
  std::stop_source stop;
  Sample s;
  for (int k = 0; k < n; ++k) {
    REQUIRE(rig.backend->next(s, stop.get_token()) == NextResult::kSample);
    if (check) check(s);
    stats.add(s);
  }
  return stats.snapshot();
}
}  // namespace

TEST_CASE("chips read one after another: each chip's offset is its own transfer's midpoint", "[hal][timing]") {
  TimedSetup u;
  u.byte_ns = 22'500;  // I2C at 400 kHz: 9 bits a byte
  TimedRig rig = make_timed_rig(u);
  // A 9-byte data burst and its address byte: 10 bytes, 225 us on this bus.
  const double burst = 10 * 22.5e-6;
  int checked = 0;
  run(rig, 80, [&](const Sample& s) {
    if (s.seq < kWarmUp) return;
    for (std::size_t c = 0; c < 4; ++c) {
      INFO("chip " << c);
      for (std::size_t a = 0; a < 3; ++a) REQUIRE(s.offset[3 * c + a] == s.offset[3 * c]);
      CHECK(s.offset[3 * c] == Approx((static_cast<double>(c) + 0.5) * burst).margin(1e-9));
      // The chip holds its newest conversion: the reading is from at most one period
      // before the reported instant, never after it.
      const double reported = s.t + s.offset[3 * c];
      const double taken = decode_instant(s.y[3 * c], reported);
      CHECK(taken <= reported + 1e-6);
      CHECK(taken >= reported - 1e-3 - 1e-6);
    }
    ++checked;
  });
  CHECK(checked == 80 - kWarmUp);
  CHECK(rig.backend->nodes().size() == 4);
  CHECK(rig.backend->nodes()[3].name == "/dev/spidev0.3");
  CHECK(rig.backend->nodes()[3].channels == std::vector<int>{9, 10, 11});

  SECTION("with fifo, the transfer's start: the FIFO_ENTRIES read fixes the newest entry") {
    u.fifo = true;
    u.byte_ns = 16'000;  // four FIFO reads at 22.5 us a byte would not fit in a 1 ms period
    TimedRig f = make_timed_rig(u);
    // FIFO_ENTRIES (1 byte + address) then one 9-byte FIFO_DATA burst (+ address).
    const double fifo_read = 12 * 16e-6;
    run(f, 80, [&](const Sample& s) {
      if (s.seq < kWarmUp) return;
      for (std::size_t c = 0; c < 4; ++c) {
        CHECK(s.offset[3 * c] == Approx(static_cast<double>(c) * fifo_read).margin(1e-9));
      }
    });
  }
}

TEST_CASE("internal synchronisation: chips with their own DRDY lines drift apart, and the spread shows it",
          "[hal][timing][sync]") {
  TimedSetup u;
  u.own_lines = true;
  u.ppm = {0.0, 300.0, -250.0, 150.0};  // each chip's own oscillator
  u.phase_ns = {0, 300'000, 600'000, 450'000};
  u.byte_ns = 1'600;  // SPI at 5 MHz
  TimedRig rig = make_timed_rig(u);
  const TimingSnapshot t = run(rig, 3000, [&](const Sample& s) {
    for (std::size_t c = 0; c < 4; ++c) {
      INFO("sample " << s.seq << " chip " << c);
      // Each reading's instant is its chip's data-ready edge: exact, whatever the drift.
      const double reported = s.t + s.offset[3 * c];
      CHECK(decode_instant(s.y[3 * c], reported) == Approx(reported).margin(0.5e-6));
    }
    CHECK(s.offset[0] == 0.0);  // chip 0 drives the common line
  });
  REQUIRE(t.nodes == 4);
  CHECK(t.node[0].spread == 0.0);
  // Over the 1 s window a chip p ppm off drifts p us against chip 0 (more where its
  // offset wraps by a period).
  for (std::size_t c = 1; c < 4; ++c) {
    INFO("chip " << c << ": spread " << t.node[c].spread << " s");
    CHECK(t.node[c].samples >= 890);  // 0.9 to 1 s
    CHECK(t.node[c].spread >= 0.85 * std::abs(u.ppm[c]) * 1e-6);
    CHECK(t.node[c].spread < 1.1e-3);
  }
  CHECK(backend_counter(*rig.backend, "node_drdy_timeouts") == 0);
}

TEST_CASE("external synchronisation keeps the chips together: every chip converts on the SBC's SYNC edge",
          "[hal][timing][sync]") {
  SECTION("external (EXT_SYNC 01, EXT_CLK): no DRDY, t is the SYNC edge read back, offsets 0") {
    TimedSetup u;
    u.sync = ChipSync::kExternal;
    u.ext_clk = true;
    u.trigger_is_sync = true;
    u.ppm = {0.0, 300.0, -250.0, 150.0};  // the oscillators no longer matter
    u.byte_ns = 22'500;                   // slow reads do not either
    TimedRig rig = make_timed_rig(u);
    for (const auto& st : rig.chips) {
      CHECK(st->regs[0x2B] == 0x05);
      CHECK_FALSE(Adxl355Emulator::has_data_ready(*st));  // DRDY is the SYNC input (Table 12)
    }
    const TimingSnapshot t = run(rig, 2000, [&](const Sample& s) {
      for (std::size_t c = 0; c < 4; ++c) {
        const double reported = s.t + s.offset[3 * c];
        CHECK(decode_instant(s.y[3 * c], reported) == Approx(reported).margin(0.5e-6));
        if (s.seq >= kWarmUp) CHECK(s.offset[3 * c] == 0.0);
      }
    });
    for (std::size_t c = 0; c < 4; ++c) CHECK(t.node[c].spread == 0.0);
  }
  SECTION("external_interpolated (EXT_SYNC 10): each chip's DRDY on INT2 follows SYNC by the same delay") {
    TimedSetup u;
    u.sync = ChipSync::kExternalInterpolated;
    u.own_lines = true;
    u.trigger_is_sync = true;
    u.ppm = {0.0, 300.0, -250.0, 150.0};
    u.drdy_delay_ns = 14'000;
    u.byte_ns = 1'600;
    TimedRig rig = make_timed_rig(u);
    CHECK(rig.chips[1]->regs[0x2B] == 0x02);
    const TimingSnapshot t = run(rig, 2000, [&](const Sample& s) {
      if (s.seq < kWarmUp) return;
      for (std::size_t c = 1; c < 4; ++c) {
        CHECK(s.offset[3 * c] == Approx(14e-6).margin(1e-9));
        // Interpolated to the SYNC edge: the reading is of t; DRDY is the delay later.
        CHECK(decode_instant(s.y[3 * c], s.t) == Approx(s.t).margin(0.5e-6));
      }
    });
    for (std::size_t c = 1; c < 4; ++c) {
      CHECK(t.node[c].spread < 1e-9);
      CHECK(t.node[c].mean == Approx(14e-6).margin(1e-9));
    }
  }
}

TEST_CASE("a chip slower than the trigger slips a conversion: that epoch is dropped, no reading is used twice",
          "[hal][timing][sync]") {
  TimedSetup u;
  u.own_lines = true;
  u.ppm = {0.0, 0.0, -2000.0, 2000.0};  // chip 2 slower, chip 3 faster: 2 us a sample
  u.phase_ns = {0, 0, 300'000, -300'000};
  u.byte_ns = 1'600;
  TimedRig rig = make_timed_rig(u);
  double last[4] = {};
  run(rig, 1000, [&](const Sample& s) {
    for (std::size_t c = 0; c < 4; ++c) {
      const double reported = s.t + s.offset[3 * c];
      CHECK(decode_instant(s.y[3 * c], reported) == Approx(reported).margin(0.5e-6));
      CHECK(reported > last[c]);  // every reading a new conversion
      last[c] = reported;
      CHECK(std::abs(s.offset[3 * c]) <= 0.5e-3 + 1e-9);  // the conversion nearest t
    }
  });
  // Chip 2 drifts 2 ms over the run: its offset crosses +T/2 twice.
  CHECK(backend_counter(*rig.backend, "drdy_slips") >= 2);
  CHECK(backend_counter(*rig.backend, "drdy_slips") <= 3);
  CHECK(backend_counter(*rig.backend, "node_drdy_timeouts") == 0);
}

TEST_CASE("a chip's own data-ready line that stops: counted, degraded, transfer times meanwhile",
          "[hal][timing][fault]") {
  TimedSetup u;
  u.own_lines = true;
  u.byte_ns = 1'600;
  TimedRig rig = make_timed_rig(u);
  run(rig, 5);
  CHECK(rig.backend->degraded().empty());
  rig.chips[2]->regs[0x2B] = 0x05;  // chip 2 now has no data-ready output (and converts on SYNC)
  std::stop_source stop;
  Sample s;
  const double before = static_cast<double>(rig.clock->now) * 1e-9;
  REQUIRE(rig.backend->next(s, stop.get_token()) == NextResult::kSample);
  // Epochs without chip 2 are dropped until its line has been silent for drdy_timeout (0.5 s).
  CHECK(s.t - before == Approx(0.5).margin(0.01));
  CHECK(backend_counter(*rig.backend, "drdy_slips") >= 400);
  CHECK((s.status & kSampleNoDataReady) != 0);
  CHECK(backend_counter(*rig.backend, "node_drdy_timeouts") == 1);
  CHECK_THAT(rig.backend->degraded(), Catch::Contains("1 chip data-ready line silent"));
  CHECK(s.offset[6] > 0.0);  // its read's midpoint, after chips 0 and 1
  CHECK(s.offset[6] < 1e-3);
  // Chip 3, on its own line still: its edge.
  CHECK(decode_instant(s.y[9], s.t + s.offset[9]) == Approx(s.t + s.offset[9]).margin(0.5e-6));
}

TEST_CASE("the driver writes SYNC as configured, the periodic check repairs it, and 01 needs EXT_CLK",
          "[hal][adxl355][sync]") {
  const struct {
    ChipSync sync;
    bool ext_clk;
    std::uint8_t reg;
  } cases[] = {{ChipSync::kInternal, false, 0x00},
               {ChipSync::kInternal, true, 0x04},
               {ChipSync::kExternal, true, 0x05},
               {ChipSync::kExternalInterpolated, false, 0x02},
               {ChipSync::kExternalInterpolated, true, 0x06}};
  for (const auto& k : cases) {
    INFO("SYNC 0x" << std::hex << int{k.reg});
    auto emu = std::make_unique<Adxl355Emulator>("/dev/spidev0.1");
    auto st = emu->state();
    Adxl355Config cfg;
    cfg.sync = k.sync;
    cfg.ext_clk = k.ext_clk;
    auto chip = Adxl355::probe(std::move(emu), cfg);
    chip->configure();
    CHECK(st->regs[0x2B] == k.reg);
    CHECK(adxl355_has_data_ready(k.sync, k.ext_clk) == Adxl355Emulator::has_data_ready(*st));
    REQUIRE_FALSE(chip->verify_and_repair());
    st->regs[0x2B] = k.reg ^ 0x03;  // SYNC lost (a chip that reset part-way)
    CHECK(chip->verify_and_repair());
    CHECK(st->regs[0x2B] == k.reg);
  }
  Adxl355Config bad;
  bad.sync = ChipSync::kExternal;
  CHECK_THROWS_WITH(Adxl355::probe(std::make_unique<Adxl355Emulator>("/dev/spidev0.2"), bad),
                    Catch::Contains("/dev/spidev0.2") && Catch::Contains("EXT_CLK") && Catch::Contains("Table 12"));
}

TEST_CASE("timing statistics: mean, std and spread per node over a sliding window of sample time", "[hal][timing]") {
  TimingStats stats({0, 3, -1}, 1.0);  // the third node fills no channel
  Sample s;
  s.n = 6;
  // Node 0 constant at 100 us; node 1 a ramp of 200 us a second from 1 ms.
  for (int k = 0; k < 3000; ++k) {
    s.t = 10.0 + k * 1e-3;
    for (int c = 0; c < 3; ++c) s.offset[static_cast<size_t>(c)] = 100e-6;
    for (int c = 3; c < 6; ++c) s.offset[static_cast<size_t>(c)] = 1e-3 + 200e-6 * (s.t - 10.0);
    stats.add(s);
  }
  TimingSnapshot t = stats.snapshot();
  REQUIRE(t.nodes == 3);
  CHECK(t.node[2].samples == 0);
  CHECK(t.window == Approx(1.0));
  CHECK(t.node[0].mean == Approx(100e-6).margin(1e-12));
  CHECK(t.node[0].std == Approx(0.0).margin(1e-12));
  CHECK(t.node[0].spread == 0.0);
  // The window holds the last 0.9-1.0 s: the ramp's last second, 1.4 ms to 1.6 ms.
  CHECK(t.node[1].samples >= 900);
  CHECK(t.node[1].samples <= 1000);
  CHECK(t.node[1].spread == Approx(200e-6 * static_cast<double>(t.node[1].samples - 1) * 1e-3).margin(1e-9));
  CHECK(t.node[1].mean ==
        Approx(1e-3 + 200e-6 * (2.999 - static_cast<double>(t.node[1].samples - 1) * 0.5e-3)).margin(1e-9));
  CHECK(t.node[1].std == Approx(t.node[1].spread / std::sqrt(12.0)).epsilon(0.01));  // uniform over the ramp
  // A sample back in time starts the window afresh.
  s.t = 5.0;
  for (int c = 0; c < 6; ++c) s.offset[static_cast<size_t>(c)] = 7e-6;
  CHECK(stats.add(s));
  t = stats.snapshot();
  CHECK(t.node[1].samples == 1);
  CHECK(t.node[1].mean == Approx(7e-6));
  CHECK_THROWS_AS(TimingStats({kMaxChannels}, 1.0), std::invalid_argument);
}
