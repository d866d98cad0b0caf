// The real hal paths against real kernel drivers, run inside the QEMU guest of the kernel
// tier (tests/kernel/): spidev (the gfimu_spi_adxl355 controller module), i2c-dev on
// i2c-stub, libgpiod line events on gpio-sim, SocketCAN on vcan. Device facts come from
// the GFIMU_KT_* environment the guest exports; a missing one is a failure, not a skip.
#include "hal/can/can_socket.hpp"
#include "hal/chips/adxl355.hpp"
#include "hal/gpio/data_ready.hpp"
#include "hal/i2cdev/i2c_device.hpp"
#include "hal/spidev/spi_device.hpp"

#include <catch2/catch.hpp>

#include <time.h>

#include <cstdlib>
#include <fstream>
#include <sstream>
#include <thread>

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
    for (int i = 0; i < 3; ++i) REQUIRE(std::abs(a[static_cast<size_t>(i)] / lsb - static_cast<double>(raw(a[static_cast<size_t>(i)]))) < 1e-6);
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
