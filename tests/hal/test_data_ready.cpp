// DataReady (hal/gpio/) without a GPIO chip: whichever libgpiod API it is built on (1.6 or
// 2.x), a chip that is not there or not a GPIO chip is refused with the chip and line
// named. Edges on a real line: tests/hal/kernel_checks.cpp, on gpio-sim.
#include "hal/gpio/data_ready.hpp"

#include <catch2/catch.hpp>

#include <string>

using namespace hal;

namespace {
std::string error_of(const std::string& chip, unsigned line) {
  try {
    DataReady d(chip, line, "gfimu-test");
  } catch (const std::exception& e) {
    return e.what();
  }
  return "";
}
}  // namespace

TEST_CASE("DataReady: a missing or wrong chip is refused naming chip and line", "[hal][drdy][gpio]") {
  SECTION("a path that does not exist") {
    const auto e = error_of("/nonexistent/gpiochip7", 17);
    CHECK_THAT(e, Catch::StartsWith("/nonexistent/gpiochip7 line 17: cannot request the data-ready line"));
  }
  SECTION("a name that is no chip's name, number or label") {
    const auto e = error_of("gfimu-no-such-chip", 3);
    CHECK_THAT(e, Catch::StartsWith("gfimu-no-such-chip line 3: cannot request the data-ready line"));
  }
  SECTION("a device that is not a GPIO chip") {
    const auto e = error_of("/dev/null", 0);
    CHECK_THAT(e, Catch::StartsWith("/dev/null line 0: cannot request the data-ready line"));
  }
}
