// The real hal paths against real kernel drivers, run inside the QEMU guest of the kernel
// tier (tests/kernel/): spidev (the gfimu_spi_adxl355 controller module), i2c-dev on
// i2c-stub, libgpiod line events on gpio-sim, SocketCAN on vcan. Device facts come from
// the GFIMU_KT_* environment the guest exports; a missing one is a failure, not a skip.
// The hardware-fault checks ([drdy], [canlink]) build the backends as gfimud does, through
// the daemon's make_backend() on the config/ examples, and take the device away under them.
#include "bounded_next.hpp"
#include "daemon/backend_factory.hpp"
#include "hal/can/can_socket.hpp"
#include "hal/chips/adxl355.hpp"
#include "hal/gpio/data_ready.hpp"
#include "hal/i2cdev/i2c_device.hpp"
#include "hal/spidev/spi_device.hpp"

#include <catch2/catch.hpp>

#include <time.h>

#include <atomic>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <memory>
#include <sstream>
#include <string>
#include <system_error>
#include <thread>
#include <vector>

using namespace hal;

namespace {
std::string env(const char* name) {
  const char* v = std::getenv(name);
  if (!v || !*v) FAIL("the guest did not export " << name);
  return v;
}
std::vector<std::string> words(const std::string& s) {
  std::istringstream in(s);
  std::vector<std::string> out;
  for (std::string w; in >> w;) out.push_back(w);
  return out;
}
std::int64_t clock_ns(clockid_t c) {
  timespec ts;
  ::clock_gettime(c, &ts);
  return static_cast<std::int64_t>(ts.tv_sec) * 1'000'000'000 + ts.tv_nsec;
}
}  // namespace

TEST_CASE("spidev: the ADXL355 behind each chip select probes, configures and streams", "[kernel][spi]") {
  const auto devs = words(env("GFIMU_KT_SPIDEV"));
  REQUIRE(devs.size() == 4);
  for (const auto& path : devs) {
    INFO(path);
    Adxl355Config cfg;
    cfg.range_g = 8;
    cfg.odr_hz = 500;
    auto chip = Adxl355::probe(std::make_unique<SpiDevice>(path, SpiOptions{}), cfg);
    chip->configure();
    REQUIRE_FALSE(chip->verify_and_repair());  // the table reads back through spidev
    // The controller serves TEMP2/TEMP1 = 0x07 0x5D, 1885 LSB: the datasheet's 25 degC.
    double celsius = 0;
    REQUIRE(chip->read_temperature(celsius));
    REQUIRE(celsius == Approx(25.0).margin(0.2));
    // The controller's data (tests/kernel/README.md): raw(c, a, k) = +-((3c + a + 1) 1000 + 7k)
    // LSB, negative on Y, with k advancing once per XDATA burst.
    const int c = path.back() - '0';
    std::array<double, 3> a{}, b{};
    REQUIRE(chip->read_sample(a));
    REQUIRE(chip->read_sample(b));
    const double lsb = chip->scale();
    REQUIRE(lsb == Approx(15.6e-6 * 9.80665));  // +/-8 g
    // Work modulo 2^20: the 20-bit registers wrap once k is large (earlier tests read too).
    const auto raw = [&](double v) { return std::lround(v / lsb); };
    const auto mod20 = [](long v) { return ((v % (1L << 20)) + (1L << 20)) % (1L << 20); };
    const long k7 = mod20(raw(a[0]) - (3 * c + 1) * 1000);
    REQUIRE(k7 % 7 == 0);
    REQUIRE(mod20(-raw(a[1]) - (3 * c + 2) * 1000) == k7);
    REQUIRE(mod20(raw(a[2]) - (3 * c + 3) * 1000) == k7);
    REQUIRE(mod20(raw(b[0]) - raw(a[0])) == 7);
    REQUIRE(mod20(raw(a[1]) - raw(b[1])) == 7);
    REQUIRE(mod20(raw(b[2]) - raw(a[2])) == 7);
    for (int i = 0; i < 3; ++i)
      REQUIRE(std::abs(a[static_cast<size_t>(i)] / lsb - static_cast<double>(raw(a[static_cast<size_t>(i)]))) < 1e-6);
  }
  SECTION("a wrong register protocol fails the probe with the device named") {
    SpiOptions wrong;
    wrong.reg_shift = 0;
    wrong.read_flag = 0x80;  // another chip family's convention
    REQUIRE_THROWS_WITH(Adxl355::probe(std::make_unique<SpiDevice>(devs[0], wrong), Adxl355Config{}),
                        Catch::Contains(devs[0]) && Catch::Contains("not an ADXL355"));
  }
}

TEST_CASE("i2c-dev on i2c-stub: the SMBus fallback probes and configures an ADXL355", "[kernel][i2c]") {
  const std::string bus = env("GFIMU_KT_I2C");
  auto dev = std::make_unique<I2cDevice>(bus, 0x1d);
  REQUIRE(dev->uses_smbus());  // i2c-stub has no plain I2C transfers
  auto chip = Adxl355::probe(std::move(dev), Adxl355Config{});
  chip->configure();
  REQUIRE_FALSE(chip->verify_and_repair());
  // The guest preloads X = 1000, Y = -2000, Z = 3000 LSB at 0x1d (tests/kernel/README.md).
  std::array<double, 3> a{};
  REQUIRE(chip->read_sample(a));
  REQUIRE(a[0] / chip->scale() == Approx(1000).margin(1e-6));
  REQUIRE(a[1] / chip->scale() == Approx(-2000).margin(1e-6));
  REQUIRE(a[2] / chip->scale() == Approx(3000).margin(1e-6));
  SECTION("an address with no chip is an error naming the bus and address") {
    auto none = std::make_unique<I2cDevice>(bus, 0x2a);
    REQUIRE_THROWS_WITH(Adxl355::probe(std::move(none), Adxl355Config{}), Catch::Contains(bus + "@0x2a"));
  }
}

TEST_CASE("gpio-sim: a rising edge on the data-ready line arrives with its kernel timestamp", "[kernel][gpio]") {
  const std::string chip = env("GFIMU_KT_GPIOCHIP");
  const auto line = static_cast<unsigned>(std::stoul(env("GFIMU_KT_GPIO_LINE")));
  const std::string pull = env("GFIMU_KT_GPIO_PULL");
  auto set_pull = [&](const char* v) {
    std::ofstream f(pull);
    f << v;
  };
  set_pull("pull-down");
  DataReady drdy(chip, line, "gfimu-test");
  std::int64_t ts = 0;
  REQUIRE_FALSE(drdy.wait(std::chrono::milliseconds(50), ts));  // no edge yet
  for (int k = 0; k < 3; ++k) {
    const std::int64_t before = clock_ns(CLOCK_MONOTONIC);
    std::thread edge([&] {
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
      set_pull("pull-up");
    });
    REQUIRE(drdy.wait(std::chrono::seconds(2), ts));
    edge.join();
    const std::int64_t after = clock_ns(CLOCK_MONOTONIC);
    REQUIRE(ts > before);  // the kernel's CLOCK_MONOTONIC stamp of the edge
    REQUIRE(ts <= after);
    set_pull("pull-down");  // a falling edge: not requested, never reported
    REQUIRE_FALSE(drdy.wait(std::chrono::milliseconds(50), ts));
  }
}

TEST_CASE("vcan: raw sockets filter by id and carry kernel receive timestamps", "[kernel][can]") {
  const std::string ifname = env("GFIMU_KT_CAN");
  CanSocket rx(ifname, {{0x181, false}, {0x1ABCDE, true}});
  CanSocket tx(ifname, {});
  CanFrame f;
  f.id = 0x181;
  f.dlc = 3;
  f.data = {1, 2, 3};
  const std::int64_t before = clock_ns(CLOCK_REALTIME);
  tx.send(f);
  CanFrame ignored = f;
  ignored.id = 0x182;
  tx.send(ignored);
  CanFrame ext = f;
  ext.id = 0x1ABCDE;
  ext.extended = true;
  tx.send(ext);
  CanFrame g;
  std::int64_t t = 0;
  REQUIRE(rx.receive(g, t, 1000));
  REQUIRE(g.id == 0x181);
  REQUIRE_FALSE(g.extended);
  REQUIRE(g.dlc == 3);
  REQUIRE(g.data[2] == 3);
  REQUIRE(t >= before);
  REQUIRE(t <= clock_ns(CLOCK_REALTIME));
  REQUIRE(rx.receive(g, t, 1000));
  REQUIRE(g.id == 0x1ABCDE);  // 0x182 was filtered out
  REQUIRE(g.extended);
  REQUIRE_FALSE(rx.receive(g, t, 100));
  REQUIRE_THROWS_WITH(CanSocket("nocan7", {}), Catch::Contains("nocan7") && Catch::Contains("no such CAN interface"));
}

// ---- hardware faults ----

namespace {
std::string read_file(const std::string& path) {
  std::ifstream f(path);
  if (!f) FAIL("cannot read " << path);
  std::ostringstream out;
  out << f.rdbuf();
  return out.str();
}
void replace(std::string& s, const std::string& from, const std::string& to) {
  const auto at = s.find(from);
  if (at == std::string::npos) FAIL("'" << from << "' not in the example config");
  s.replace(at, from.size(), to);
}
void sh(const std::string& cmd) {
  INFO(cmd);
  REQUIRE(std::system(cmd.c_str()) == 0);
}
}  // namespace

TEST_CASE("gpio-sim: a data-ready line that stops is detected within backend.timeout and polled by timer",
          "[kernel][drdy]") {
  const std::string chip = env("GFIMU_KT_GPIOCHIP");
  const std::string line = env("GFIMU_KT_GPIO_LINE");
  const std::string pull = env("GFIMU_KT_GPIO_PULL");
  std::string text = read_file("config/spi-4x-adxl355.yaml");
  replace(text, "data_ready: {chip: /dev/gpiochip0, line: 17}", "data_ready: {chip: " + chip + ", line: " + line + "}");
  replace(text, "rate: 1000 ", "rate: 250 ");
  replace(text, "  type: spi\n", "  type: spi\n  timeout: 0.3\n");
  const gfimu::Config cfg = gfimu::parse_config(text, "spi-4x-adxl355.yaml (kernel tier)");
  auto backend = gfimu::daemon::make_backend(cfg);
  std::atomic<bool> toggling{true};
  std::jthread edges([&](std::stop_token st) {
    while (!st.stop_requested()) {
      if (toggling) {
        std::ofstream(pull) << "pull-up";
        std::ofstream(pull) << "pull-down";
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(4));
    }
  });
  Sample s;
  for (int k = 0; k < 3; ++k) {
    const BoundedNext r = next_bounded(*backend, s, 5.0);
    REQUIRE(r.result == NextResult::kSample);
    REQUIRE((s.status & kSampleNoDataReady) == 0);
  }
  toggling = false;  // the wire comes off
  std::this_thread::sleep_for(std::chrono::milliseconds(20));
  // Edges already queued may still come; then the silence is noticed within the timeout.
  BoundedNext r;
  for (int k = 0; k < 50; ++k) {
    r = next_bounded(*backend, s, 5.0);
    INFO(r.error);
    REQUIRE(r.result == NextResult::kSample);
    if (s.status & kSampleNoDataReady) break;
  }
  REQUIRE((s.status & kSampleNoDataReady) != 0);
  CHECK(r.seconds < 3.0);  // 0.3 s of silence, a re-check and a tick, on an emulated CPU
  CHECK(backend_counter(*backend, "drdy_timeouts") == 1);
  CHECK_THAT(backend->degraded(), Catch::Contains(chip) && Catch::Contains("polling"));
  // Polled by timer meanwhile, at 250 Hz.
  for (int k = 0; k < 5; ++k) {
    REQUIRE(next_bounded(*backend, s, 2.0).result == NextResult::kSample);
    CHECK((s.status & kSampleNoDataReady) != 0);
  }
  toggling = true;  // wired again: back on the line's edges
  bool back = false;
  for (int k = 0; k < 500 && !back; ++k) {
    REQUIRE(next_bounded(*backend, s, 2.0).result == NextResult::kSample);
    back = (s.status & kSampleNoDataReady) == 0;
  }
  CHECK(back);
  CHECK(backend->degraded().empty());
  CHECK(backend_counter(*backend, "drdy_timeouts") == 1);
}

TEST_CASE("vcan: an interface set down or deleted under the CAN backend is re-opened, not fatal", "[kernel][canlink]") {
  const std::string ifname = env("GFIMU_KT_CAN");
  // Whatever happens here, the interface is there and up afterwards for the tests after us.
  struct Restore {
    std::string ifname;
    ~Restore() {
      const std::string cmd = "ip link show " + ifname + " >/dev/null 2>&1 || ip link add dev " + ifname +
                              " type vcan; ip link set " + ifname + " up";
      [[maybe_unused]] const int rc = std::system(cmd.c_str());
    }
  } restore{ifname};
  std::string text = read_file("config/can-4-nodes.yaml");
  replace(text, "interface: can0", "interface: " + ifname);
  replace(text, "  sync: {id: 0x080}\n", "");
  const gfimu::Config cfg = gfimu::parse_config(text, "can-4-nodes.yaml (kernel tier)");
  auto backend = gfimu::daemon::make_backend(cfg);
  // The four nodes: one frame each per epoch, counter in byte 6; their own socket is
  // re-opened too when the interface goes away under it.
  std::jthread nodes([&](std::stop_token st) {
    std::unique_ptr<CanSocket> tx;
    for (int k = 1; !st.stop_requested(); k = k % 240 + 1) {
      try {
        if (!tx) tx = std::make_unique<CanSocket>(ifname, std::vector<CanFilterId>{});
        for (std::uint32_t n = 0; n < 4; ++n) {
          CanFrame f;
          f.id = 0x181 + n;
          f.dlc = 8;
          f.data = {static_cast<std::uint8_t>(k), 0, 0, 0, 0, 0, static_cast<std::uint8_t>(k), 0};
          tx->send(f);
        }
      } catch (const std::system_error&) {
        tx.reset();
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(4));
    }
  });
  Sample s;
  REQUIRE(next_bounded(*backend, s, 5.0).result == NextResult::kSample);

  sh("ip link set " + ifname + " down");
  BoundedNext r = next_bounded(*backend, s, 1.0);
  INFO(r.error);
  CHECK(r.error.empty());
  CHECK(backend_counter(*backend, "link_errors") >= 1);
  CHECK_THAT(backend->degraded(), Catch::Contains(ifname + " down"));
  sh("ip link set " + ifname + " up");
  r = next_bounded(*backend, s, 10.0);
  INFO(r.error);
  REQUIRE(r.result == NextResult::kSample);
  CHECK(backend->degraded().empty());

  sh("ip link del " + ifname);  // the adapter unplugged
  r = next_bounded(*backend, s, 1.0);
  CHECK(r.error.empty());
  CHECK_THAT(backend->degraded(), Catch::Contains(ifname + " gone"));
  sh("ip link add dev " + ifname + " type vcan && ip link set " + ifname + " up");
  r = next_bounded(*backend, s, 10.0);
  INFO(r.error);
  REQUIRE(r.result == NextResult::kSample);
  CHECK(backend->degraded().empty());
  CHECK(backend_counter(*backend, "reopens") >= 2);
}

// ---- timing: the chips of an epoch are read one after another ----

namespace {
// Runs `n` samples and returns each node's mean offset (s); every sample must have the
// nodes in order (each read after the one before) and within one period of t.
std::vector<double> mean_offsets(Backend& b, int n, double period, const std::string& what) {
  const auto nodes = b.nodes();
  std::vector<double> sum(nodes.size(), 0.0);
  int within = 0;
  Sample s;
  for (int k = 0; k < n; ++k) {
    const BoundedNext r = next_bounded(b, s, 5.0);
    INFO(what << " sample " << k << ": " << r.error);
    REQUIRE(r.result == NextResult::kSample);
    bool ok = true;
    for (std::size_t i = 0; i < nodes.size(); ++i) {
      const double o = s.offset[static_cast<std::size_t>(nodes[i].channels.front())];
      for (const int c : nodes[i].channels) REQUIRE(s.offset[static_cast<std::size_t>(c)] == o);
      if (i > 0) REQUIRE(o > s.offset[static_cast<std::size_t>(nodes[i - 1].channels.front())]);
      REQUIRE(o >= 0.0);
      ok = ok && o < period;
      sum[i] += o;
    }
    within += ok ? 1 : 0;
  }
  for (auto& v : sum) v /= n;
  std::string line = "KTIMING " + what + " mean offset per chip (us):";
  for (std::size_t i = 0; i < nodes.size(); ++i) {
    char b2[64];
    std::snprintf(b2, sizeof b2, " %s %.1f", nodes[i].name.c_str(), sum[i] * 1e6);
    line += b2;
  }
  std::printf("%s; %d of %d samples within one period (%.0f us)\n", line.c_str(), within, n, period * 1e6);
  // The emulated CPU may wake the timer late now and then; the reads stay in order.
  CHECK(within >= n * 9 / 10);
  for (const double m : sum) CHECK(m < period);
  return sum;
}
}  // namespace

TEST_CASE("spidev and i2c-dev: each chip's readings are timed by its own transfer, in read order", "[kernel][timing]") {
  SECTION("spidev, four chips polled at 250 Hz") {
    std::string text = read_file("config/spi-4x-adxl355.yaml");
    replace(text, "  data_ready: {chip: /dev/gpiochip0, line: 17}\n", "");
    replace(text, "rate: 1000 ", "rate: 250 ");
    const gfimu::Config cfg = gfimu::parse_config(text, "spi-4x-adxl355.yaml (kernel tier)");
    auto backend = gfimu::daemon::make_backend(cfg);
    const auto m = mean_offsets(*backend, 500, 1.0 / 250, "spi");
    CHECK(m[3] > m[0]);
  }
  SECTION("i2c-dev on i2c-stub, four chips on one bus polled at 100 Hz") {
    const std::string bus = env("GFIMU_KT_I2C");
    const auto addrs = words(env("GFIMU_KT_I2C_ADDRS"));
    REQUIRE(addrs.size() == 4);
    std::string text = read_file("config/i2c-4x-adxl355.yaml");
    const std::string nodes_at = "  nodes:\n";
    const auto at = text.find(nodes_at);
    const auto end = text.find("socket:", at);
    REQUIRE(at != std::string::npos);
    std::string nodes = nodes_at;
    for (int c = 0; c < 4; ++c) {
      const std::string s = std::to_string(3 * c + 1);
      nodes += "    - {device: " + bus + ", address: " + addrs[static_cast<std::size_t>(c)] + ", axes: {x: S" + s +
               ", y: S" + std::to_string(3 * c + 2) + ", z: S" + std::to_string(3 * c + 3) + "}}\n";
    }
    text.replace(at, end - at, nodes);
    replace(text, "rate: 500", "rate: 100");
    const gfimu::Config cfg = gfimu::parse_config(text, "i2c-4x-adxl355.yaml (kernel tier)");
    auto backend = gfimu::daemon::make_backend(cfg);
    const auto m = mean_offsets(*backend, 200, 1.0 / 100, "i2c");
    CHECK(m[3] > m[0]);
  }
}
