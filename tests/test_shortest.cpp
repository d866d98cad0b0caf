// write_shortest() against std::to_chars, the definition it must reproduce character for
// character: the special values, every power of two and of ten with its neighbours (the
// irregular spacing below a power of two, the changes of notation), short decimals as logs
// and states hold them, and millions of random doubles.
#include <catch2/catch.hpp>

#include <charconv>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <random>
#include <string>

#include "base/shortest.hpp"

namespace {

std::string mine(double v) {
  char buf[40];
  return std::string(buf, gfimu::write_shortest(buf, v));
}
std::string theirs(double v) {
  char buf[40];
  return std::string(buf, std::to_chars(buf, buf + sizeof buf, v).ptr);
}
double from_bits(std::uint64_t b) {
  double v;
  std::memcpy(&v, &b, sizeof v);
  return v;
}

// Counts the mismatches (and shows the first few) so that one failure does not print millions.
struct Compare {
  long checked = 0, wrong = 0;
  void operator()(double v) {
    ++checked;
    const std::string a = mine(v), b = theirs(v);
    if (a != b && ++wrong <= 5) {
      UNSCOPED_INFO(std::to_string(wrong) + ": write_shortest gives " + a + ", to_chars " + b);
    }
  }
};

}  // namespace

TEST_CASE("write_shortest writes what std::to_chars writes", "[io][shortest]") {
  Compare cmp;
  SECTION("special values and the edges of the fast path") {
    constexpr double kInf = std::numeric_limits<double>::infinity();
    for (double v : {0.0,
                     -0.0,
                     kInf,
                     -kInf,
                     std::numeric_limits<double>::quiet_NaN(),
                     std::numeric_limits<double>::denorm_min(),
                     std::numeric_limits<double>::min(),
                     std::numeric_limits<double>::max(),
                     std::numeric_limits<double>::epsilon(),
                     9007199254740992.0,
                     9007199254740991.0,
                     9007199254740993.0,
                     4503599627370495.5,
                     1.0,
                     0.1,
                     0.3,
                     2.0 / 3.0,
                     1e15,
                     1e16,
                     1e17,
                     1e-5,
                     1e-4,
                     123456.0,
                     1e22,
                     5e-324,
                     2.2250738585072009e-308}) {
      cmp(v);
      cmp(-v);
    }
    CHECK(mine(0.1) == "0.1");  // the form itself, not only agreement
    CHECK(mine(-1.5e-7) == "-1.5e-07");
    CHECK(mine(1e6) == "1e+06");
    CHECK(mine(123456.0) == "123456");
    CHECK(mine(0.0001) == "1e-04");  // fixed "0.0001" is one longer
    CHECK(mine(0.001) == "0.001");
    CHECK(mine(-0.0) == "-0");
  }
  SECTION("powers of two and of ten, and their neighbours") {
    for (int e = -1074; e <= 1023; ++e) {
      double v = std::ldexp(1.0, e);
      for (double w : {v, std::nextafter(v, 0.0), std::nextafter(v, 2 * v + 1), 3 * v, 0.75 * v}) {
        cmp(w);
        cmp(-w);
      }
    }
    for (int e = -323; e <= 308; ++e) {
      const double v = std::strtod(("1e" + std::to_string(e)).c_str(), nullptr);  // stod throws below 1e-308
      for (double w : {v, std::nextafter(v, 0.0), std::nextafter(v, 2 * v), 5 * v, 9.999999999999999 * v}) cmp(w);
    }
  }
  SECTION("short decimals, as times and readings hold them") {
    for (int i = 0; i < 200000; ++i) {
      cmp(i * 0.001);
      cmp(i / 1000.0);
      cmp(i * 1e-6 - 0.1);
      cmp(static_cast<double>(i) / 7.0);
      cmp(i * 0.1);
    }
  }
  SECTION("random doubles: every bit pattern, and magnitudes from 1e-20 to 1e16") {
    std::mt19937_64 rng(20261216);
    std::uniform_real_distribution<double> lg(-20.0, 16.0);
    for (int i = 0; i < 2000000; ++i) {
      cmp(from_bits(rng()));
      const double m = std::pow(10.0, lg(rng));
      cmp(i % 2 ? m : -m);
    }
  }
  INFO(cmp.checked << " values compared");
  CHECK(cmp.checked > 0);
  CHECK(cmp.wrong == 0);
}

TEST_CASE("put8_digits writes the 8 digits of every 4-digit half", "[io][shortest]") {
  // Each half (x / 10^4, x % 10^4) goes through its own four lanes with the same
  // constants, so every value of both halves is covered: h with l = h and l = 9999 - h,
  // then random x.
  const auto check = [](std::uint32_t x) {
    char got[8], want[8];
    gfimu::put8_digits(got, x);
    std::uint32_t r = x;
    for (int i = 7; i >= 0; --i, r /= 10) want[i] = static_cast<char>('0' + r % 10);
    return std::memcmp(got, want, 8) == 0;
  };
  int bad = 0;
  for (std::uint32_t h = 0; h < 10000; ++h) {
    bad += check(h * 10000 + h) ? 0 : 1;
    bad += check(h * 10000 + (9999 - h)) ? 0 : 1;
  }
  std::mt19937_64 rng(11);
  std::uniform_int_distribution<std::uint32_t> any(0, 99999999);
  for (int i = 0; i < 200000; ++i) bad += check(any(rng)) ? 0 : 1;
  REQUIRE(bad == 0);
}
