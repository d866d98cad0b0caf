// Log CSV and config parsing: formats, and errors that name the file, line, column or key.
#include "estimation/estimator.hpp"
#include "estimation/orientation.hpp"
#include "io/atomic_file.hpp"
#include "io/config.hpp"
#include "io/config_writer.hpp"
#include "io/log_csv.hpp"

#include <catch2/catch.hpp>

#include <unistd.h>

#include <algorithm>
#include <charconv>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <random>
#include <regex>
#include <sstream>
#include <thread>

using namespace gfimu;
namespace fs = std::filesystem;

namespace {
struct TempDir {
  fs::path dir;
  TempDir() {
    char tmpl[] = "/tmp/gfimu-test-XXXXXX";
    dir = ::mkdtemp(tmpl);
  }
  ~TempDir() { fs::remove_all(dir); }
  std::string write(const std::string& name, const std::string& text) const {
    const auto p = dir / name;
    std::ofstream(p) << text;
    return p.string();
  }
};

std::string sensors_text(int n = 12) {
  std::vector<Sensor> s;
  const double L = 0.05;
  const Vec3 nodes[4] = {{L, 0, 0}, {-L / 2, L * 0.866, 0}, {-L / 2, -L * 0.866, 0}, {0, 0, L}};
  for (int i = 0; i < n; ++i) s.push_back({"S" + std::to_string(i + 1), nodes[(i / 3) % 4], Vec3::Unit(i % 3), 0.05});
  return sensors_yaml(s);
}

std::vector<std::string> names12() {
  std::vector<std::string> v;
  for (int i = 1; i <= 12; ++i) v.push_back("S" + std::to_string(i));
  return v;
}

std::string error_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const std::exception& e) {
    return e.what();
  }
  return "";
}
}  // namespace

TEST_CASE("log CSV: comments, columns in any order, extra columns ignored", "[io][csv]") {
  TempDir d;
  const auto p = d.write("a.csv",
                         "# provenance: test\n# second comment\n"
                         "S12,extra,t,S1,S2,S3,S4,S5,S6,S7,S8,S9,S10,S11\n"
                         "12,99,0.5,1,2,3,4,5,6,7,8,9,10,11\n"
                         "\n"
                         "24, 99 ,1.0,2,4,6,8,10,12,14,16,18,20,22\r\n");
  LogReader r(p, names12());
  REQUIRE_FALSE(r.has_ref());
  LogRow row;
  REQUIRE(r.next(row));
  REQUIRE(row.t == 0.5);
  REQUIRE(row.line == 4);
  for (int i = 0; i < 12; ++i) REQUIRE(row.y[static_cast<size_t>(i)] == i + 1);
  REQUIRE(r.next(row));
  REQUIRE(row.t == 1.0);
  REQUIRE(row.line == 6);
  REQUIRE(row.y[11] == 24);
  REQUIRE_FALSE(r.next(row));
  r.rewind();
  REQUIRE(r.next(row));
  REQUIRE(row.line == 4);
}

TEST_CASE("log CSV numbers read back bit for bit as std::from_chars reads them", "[io][csv]") {
  // The reader's one-pass scanner takes short decimals itself and everything else to
  // from_chars: both must give the correctly rounded value of every field's text. 1 to 17
  // decimals (the SSE2 scan takes up to 15), over several 1 MB blocks (whose refills leave
  // stale bytes past the data), and a last line without its newline.
  TempDir d;
  std::mt19937_64 rng(42);
  std::uniform_real_distribution<double> lg(-12.0, 12.0);
  const auto field = [&](int kind) {
    char buf[64];
    const double v = std::pow(10.0, lg(rng)) * (rng() & 1 ? -1.0 : 1.0);
    switch (kind) {
      case 0: return std::string(buf, std::to_chars(buf, buf + sizeof buf, v).ptr);  // shortest, e-notation too
      case 1: std::snprintf(buf, sizeof buf, "%.*f", static_cast<int>(rng() % 13), v); return std::string(buf);
      case 2: std::snprintf(buf, sizeof buf, "%.22f", v / 1e6); return std::string(buf);  // over 19 digits
      case 3: return " " + std::to_string(static_cast<long long>(rng() % 100000)) + "\t";
      case 4: std::snprintf(buf, sizeof buf, "%.17g", v); return std::string(buf);
      case 6:
        std::snprintf(buf, sizeof buf, "%.*f", 13 + static_cast<int>(rng() % 5), v / 1e4);
        return std::string(buf);
      default:
        std::snprintf(buf, sizeof buf, "%.9f", static_cast<double>(rng() % 9007199254740993ULL) / 1e9);
        return std::string(buf);  // mantissas around 2^53
    }
  };
  std::string text = "t,S1,S2,S3,S4,S5,S6,S7,S8,S9,S10,S11,S12\n";
  std::vector<std::vector<std::string>> rows;
  constexpr int kRows = 30000;
  for (int r = 0; r < kRows; ++r) {
    std::vector<std::string> f;
    for (int c = 0; c < 13; ++c) f.push_back(field(static_cast<int>(rng() % 7)));
    for (int c = 0; c < 13; ++c) text += f[static_cast<size_t>(c)] + (c < 12 ? "," : r % 2 ? "\r\n" : "\n");
    rows.push_back(f);
  }
  while (text.back() == '\n' || text.back() == '\r') text.pop_back();  // no newline after the last line
  REQUIRE(text.size() > 3 * (1u << 20));
  LogReader reader(d.write("numbers.csv", text), names12());
  LogRow row;
  int checked = 0, wrong = 0;
  for (const auto& f : rows) {
    REQUIRE(reader.next(row));
    for (int c = 0; c < 13; ++c) {
      std::string s = f[static_cast<size_t>(c)];
      s.erase(0, s.find_first_not_of(" \t"));
      s.erase(s.find_last_not_of(" \t") + 1);
      double want = 0.0;
      REQUIRE(std::from_chars(s.data(), s.data() + s.size(), want).ec == std::errc());
      const double got = c == 0 ? row.t : row.y[static_cast<size_t>(c - 1)];
      ++checked;
      if (std::memcmp(&got, &want, sizeof got) != 0 && ++wrong <= 5) UNSCOPED_INFO(s << " read as " << got);
    }
  }
  REQUIRE_FALSE(reader.next(row));
  CHECK(checked == kRows * 13);
  CHECK(wrong == 0);
}

TEST_CASE("log CSV: a last line without a newline ends at the end of the file", "[io][csv]") {
  // Over 1 MB of long decimals first, so that the last block's bytes after the data are
  // digits left from earlier ones: the scanner must not read them as part of the field.
  TempDir d;
  std::string text = "t,S1,S2,S3,S4,S5,S6,S7,S8,S9,S10,S11,S12\n";
  const std::string digits = "1.11111111111111";
  while (text.size() < (3u << 19)) {
    text += digits;
    for (int c = 0; c < 12; ++c) text += "," + digits;
    text += "\n";
  }
  // The last line at 17 offsets (a first field of growing length), so that some of them
  // end where a stale digit follows.
  for (int k = 0; k < 17; ++k) {
    const std::string path =
        d.write("last" + std::to_string(k) + ".csv", text + "2.5" + std::string(static_cast<size_t>(k), '0') +
                                                         ",0.25,1.5,1.5,1.5,1.5,1.5,1.5,1.5,1.5,1.5,1.5,3.75");
    LogReader reader(path, names12());
    LogRow row, last;
    while (reader.next(row)) last = row;
    CAPTURE(k);
    REQUIRE(last.t == 2.5);
    REQUIRE(last.y[0] == 0.25);
    REQUIRE(last.y[11] == 3.75);
  }
}

TEST_CASE("log CSV errors name the file, the line and the column", "[io][csv]") {
  TempDir d;
  const std::string header = "t,S1,S2,S3,S4,S5,S6,S7,S8,S9,S10,S11,S12\n";
  const std::string good = "0,1,2,3,4,5,6,7,8,9,10,11,12\n";
  auto read_all = [&](const std::string& path) {
    LogReader r(path, names12());
    LogRow row;
    while (r.next(row)) {
    }
  };
  SECTION("a text field") {
    const auto p = d.write("text.csv", "# c\n" + header + good + "0,1,abc,3,4,5,6,7,8,9,10,11,12\n");
    const auto e = error_of([&] { read_all(p); });
    REQUIRE_THAT(e, Catch::Contains("text.csv:4:") && Catch::Contains("column 'S2'") && Catch::Contains("'abc'"));
  }
  SECTION("NaN and Inf are refused with their line") {
    const auto p = d.write("nan.csv", header + good + good + "0,1,2,nan,4,5,6,7,8,9,10,11,12\n");
    REQUIRE_THAT(error_of([&] { read_all(p); }), Catch::Contains("nan.csv:4:") && Catch::Contains("non-finite"));
    const auto q = d.write("inf.csv", header + "0,1,2,3,4,5,6,7,8,9,10,11,inf\n");
    REQUIRE_THAT(error_of([&] { read_all(q); }), Catch::Contains("inf.csv:2:") && Catch::Contains("column 'S12'"));
  }
  SECTION("a short row") {
    const auto p = d.write("short.csv", header + good + "1,2,3\n");
    REQUIRE_THAT(error_of([&] { read_all(p); }), Catch::Contains("short.csv:3:") && Catch::Contains("got 3"));
  }
  SECTION("an empty field") {
    const auto p = d.write("empty.csv", header + "0,1,2,3,4,5,,7,8,9,10,11,12\n");
    REQUIRE_THAT(error_of([&] { read_all(p); }), Catch::Contains("empty.csv:2:") && Catch::Contains("column 'S6'"));
  }
  SECTION("a sensor missing from the header") {
    const auto p = d.write("miss.csv", "# c\nt,S1,S2,S3,S4,S5,S6,S7,S8,S9,S10,S11\n");
    REQUIRE_THAT(error_of([&] { LogReader r(p, names12()); }),
                 Catch::Contains("miss.csv:2:") && Catch::Contains("column 'S12'"));
  }
  SECTION("a missing file") {
    REQUIRE_THAT(error_of([&] { LogReader r((d.dir / "nope.csv").string(), names12()); }),
                 Catch::Contains("nope.csv") && Catch::Contains("No such file"));
  }
  SECTION("reference columns required for calibration") {
    const auto p = d.write("noref.csv", header + good);
    REQUIRE_THAT(error_of([&] { read_log(p, names12(), true); }),
                 Catch::Contains("noref.csv:1:") && Catch::Contains("ref_ax"));
  }
}

TEST_CASE("log CSV errors quote a bad field cut short, with its non-printable bytes escaped", "[io][csv]") {
  TempDir d;
  const std::string header = "t,S1,S2,S3,S4,S5,S6,S7,S8,S9,S10,S11,S12\n";
  const std::string field = "\xff\xfe" + std::string(300000, '7') + "\x1b[2J";
  const auto p = d.write("huge.csv", header + "0,1," + field + ",3,4,5,6,7,8,9,10,11,12\n");
  const auto e = error_of([&] {
    LogReader r(p, names12());
    LogRow row;
    while (r.next(row)) {
    }
  });
  REQUIRE_THAT(e, Catch::Contains("huge.csv:2:") && Catch::Contains("column 'S2'") &&
                      Catch::Contains("'\\xff\\xfe777") && Catch::Contains("... (300006 bytes)' is not a number"));
  CHECK(e.size() < 300);
  CHECK(std::none_of(e.begin(), e.end(), [](char c) { return static_cast<unsigned char>(c) < 0x20 || c & 0x80; }));
}

TEST_CASE("estimate CSV: contract columns read back exactly, the others to 10 significant digits", "[io][csv]") {
  // The 10 contract columns are shortest round trip; the 22 others (sd, p_sign, q, rpy (from q),
  // yaw_std, nis) come from the fast fixed-digit formatter (log_csv.cpp, put_sd), which
  // must keep the form d.ddddddddde[+-]dd and a relative error below 6e-10 for every sign,
  // zero and magnitude, including the to_chars fallback outside [1e-13, 1e16).
  TempDir d;
  const std::string path = (d.dir / "est.csv").string();
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> mant(-1.0, 1.0);
  std::uniform_int_distribution<int> ex(-16, 18);
  std::vector<double> special = {0.0,    -0.0,     1.0,  -1.0,  9.9999999995,      0.99999999995, 9.99999999949, 1e-13,
                                 -1e-13, 9.99e-14, 1e16, -1e16, 123456789012345.0, 5e-324,        1.7e308};
  // Either side of each power of ten and of each power of two in range: put_sd takes the
  // decimal exponent from the binary one's octave (log_csv.cpp, kSdOctaves).
  for (int k = -13; k <= 15; ++k) {
    special.push_back(std::nextafter(std::pow(10.0, k), 0.0));
    special.push_back(std::pow(10.0, k));
  }
  for (int b = -44; b <= 53; b += 7) {
    special.push_back(std::nextafter(std::ldexp(1.0, b), 0.0));
    special.push_back(-std::ldexp(1.0, b));
  }
  std::vector<State> rows;
  for (int r = 0; r < 400; ++r) {
    State s;
    auto next = [&](int k) {
      return k < static_cast<int>(special.size()) ? special[static_cast<size_t>(k)]
                                                  : mant(rng) * std::pow(10.0, ex(rng));
    };
    int k = r * 32 % 211;  // cycles through the special values, then random ones
    s.t = 0.001 * r + mant(rng) * 1e-7;
    for (int i = 0; i < 9; ++i) s.x(i) = next(k++);
    for (int i = 0; i < 9; ++i) s.std(i) = next(k++);
    s.flags = static_cast<std::uint32_t>(r);
    for (int i = 0; i < 3; ++i) s.sign_conf(i) = next(k++);
    for (int i = 0; i < 4; ++i) s.q(i) = mant(rng);
    s.q = s.q.norm() > 0.1 ? Eigen::Vector4d(s.q.normalized()) : Eigen::Vector4d(1, 0, 0, 0);
    s.yaw_std = next(k++);
    s.nis = next(k++);
    rows.push_back(s);
  }
  {
    EstimateWriter w(path);
    for (const auto& s : rows) w.write(s);
    w.commit();
  }
  std::ifstream in(path);
  std::string line;
  std::getline(in, line);
  REQUIRE(line.rfind("t,ax,ay,az,", 0) == 0);
  const std::regex fixed(R"(-?[0-9]\.[0-9]{9}e[+-][0-9]{2,3})");
  for (const auto& s : rows) {
    REQUIRE(std::getline(in, line));
    std::vector<std::string> f;
    std::stringstream ss(line);
    for (std::string c; std::getline(ss, c, ',');) f.push_back(c);
    REQUIRE(f.size() == 32);
    std::vector<double> want = {s.t};
    for (int i = 0; i < 9; ++i) want.push_back(s.x(i));
    for (size_t i = 0; i < 10; ++i) {
      CAPTURE(line, i);
      REQUIRE(std::strtod(f[i].c_str(), nullptr) == want[i]);  // exact
    }
    REQUIRE(f[19] == std::to_string(s.flags));
    std::vector<double> rest;
    for (int i = 0; i < 9; ++i) rest.push_back(s.std(i));
    for (int i = 0; i < 3; ++i) rest.push_back(s.sign_conf(i));
    for (int i = 0; i < 4; ++i) rest.push_back(s.q(i));
    const gfimu::Vec3 rpy = gfimu::rpy_from_q(s.q);  // the writer derives roll, pitch, yaw from q
    for (int i = 0; i < 3; ++i) rest.push_back(rpy(i));
    rest.push_back(s.yaw_std);
    rest.push_back(s.nis);
    for (size_t i = 0; i < rest.size(); ++i) {
      const std::string& c = f[i < 9 ? 10 + i : 11 + i];
      CAPTURE(line, c, rest[i]);
      REQUIRE(std::regex_match(c, fixed));
      const double v = std::strtod(c.c_str(), nullptr);
      REQUIRE(std::signbit(v) == std::signbit(rest[i]));
      if (rest[i] == 0.0 || std::abs(rest[i]) < 1e-300) {
        REQUIRE(std::abs(v) <= std::abs(rest[i]) * (1 + 1e-9) + 1e-310);
      } else {
        REQUIRE(std::abs(v - rest[i]) <= 6e-10 * std::abs(rest[i]));
      }
    }
  }
}

TEST_CASE("config: minimal keys, normalised axes and the calibration block", "[io][config]") {
  const Config c = parse_config(sensors_text(), "unit.yaml");
  REQUIRE(c.sensors.size() == 12);
  REQUIRE_FALSE(c.calibration);
  REQUIRE(c.filter.q_dw == FilterConfig{}.q_dw);
  const Config c2 =
      parse_config("sensors:\n" + sensors_text().substr(9) + "filter:\n  alpha: 0.3\n  process_noise: {dw: 7}\n",
                   "unit.yaml");
  REQUIRE(c2.filter.alpha == 0.3);
  REQUIRE(c2.filter.q_dw == 7.0);
  std::string skew = sensors_text();
  skew.replace(skew.find("axis: [1, 0, 0]"), 15, "axis: [2, 0, 0]");
  REQUIRE(parse_config(skew, "u.yaml").sensors[0].axis == Vec3::UnitX());

  const Model m(parse_config(sensors_text(), "u.yaml").sensors);
  Eigen::VectorXd off = Eigen::VectorXd::LinSpaced(12, 0.1, 1.2);
  const std::string with_cal = replace_calibration(sensors_text(), calibration_yaml(m.A() * 1.01, off));
  const Config c3 = parse_config(with_cal, "cal.yaml");
  REQUIRE(c3.calibration);
  REQUIRE((c3.calibration->A - m.A() * 1.01).cwiseAbs().maxCoeff() == 0.0);  // round trip is exact
  const Model mc = build_model(c3);
  REQUIRE(mc.from_calibration());
  REQUIRE(mc.offset()(11) == 1.2);
  // Replacing again keeps one calibration block.
  const std::string twice = replace_calibration(with_cal, calibration_yaml(m.A(), off));
  REQUIRE(twice.find("calibration:") == twice.rfind("calibration:"));
}

TEST_CASE("config: filter.model selects gfimu's model or the paper's, keys override either", "[io][config]") {
  const auto with = [](const std::string& f) {
    return parse_config("sensors:\n" + sensors_text().substr(9) + "filter:\n" + f, "unit.yaml").filter;
  };
  const FilterConfig g = parse_config(sensors_text(), "unit.yaml").filter;
  using I = FilterConfig::Integration;
  REQUIRE((g.integration == I::kTrapezoid && g.rotating_a && g.adaptive && g.keep_sign && g.linear_accel));
  REQUIRE(g.q_dw == FilterConfig{}.q_dw);
  const FilterConfig p = with("  model: paper\n");
  REQUIRE(p.integration == I::kEuler);
  REQUIRE_FALSE((p.rotating_a || p.adaptive || p.keep_sign || p.linear_accel));
  REQUIRE(p.q_a == 2.0);
  REQUIRE(p.q_dw == 5.0);
  const FilterConfig p2 = with("  model: paper\n  process_noise: {dw: 3000}\n  integration: white_jerk\n");
  REQUIRE(p2.q_dw == 3000.0);
  REQUIRE(p2.integration == I::kWhiteJerk);
  REQUIRE_FALSE(p2.rotating_a);
  const FilterConfig g2 = with("  keep_sign: false\n  adaptive: {tau: 0.1, max: 10}\n");
  REQUIRE_FALSE(g2.keep_sign);
  REQUIRE((g2.adaptive && g2.adapt_tau == 0.1 && g2.adapt_max == 10.0));
  REQUIRE(g2.sign_margin == FilterConfig{}.sign_margin);
  const FilterConfig g3 = with("  keep_sign: {margin: 5}\n");
  REQUIRE((g3.keep_sign && g3.sign_margin == 5.0));
  REQUIRE_FALSE(with("  keep_sign: {enabled: false}\n").keep_sign);
  REQUIRE_THAT(error_of([&] { with("  keep_sign: {margin: -1}\n"); }), Catch::Contains("filter.keep_sign.margin"));
  REQUIRE_THAT(error_of([&] { with("  keep_sign: {margn: 1}\n"); }), Catch::Contains("margn"));
  REQUIRE_FALSE(with("  linear_accel: false\n").linear_accel);
  REQUIRE(p.sign_std_scale == 1.0);
  REQUIRE(with("  model: paper\n  sign_std_scale: 2\n").sign_std_scale == 2.0);
  REQUIRE_THAT(error_of([&] { with("  sign_std_scale: 0\n"); }), Catch::Contains("filter.sign_std_scale"));
  const FilterConfig g4 = with("  linear_accel: {tau: 0.5, std: 2, burst: 0}\n");
  REQUIRE((g4.linear_accel && g4.lin_tau == 0.5 && g4.lin_std == 2.0 && g4.lin_burst == 0.0));
  REQUIRE_THAT(error_of([&] { with("  linear_accel: {burst: -1}\n"); }), Catch::Contains("filter.linear_accel.burst"));
  REQUIRE_FALSE(with("  linear_accel: {enabled: false, tau: 1}\n").linear_accel);
  REQUIRE_THAT(error_of([&] { with("  linear_accel: {tau: 0}\n"); }), Catch::Contains("filter.linear_accel.tau"));
  REQUIRE_THAT(error_of([&] { with("  linear_accel: {std: -1}\n"); }), Catch::Contains("filter.linear_accel.std"));
  REQUIRE_THAT(error_of([&] { with("  linear_accel: {sd: 1}\n"); }), Catch::Contains("sd"));
  REQUIRE_THAT(error_of([&] { with("  integration: simpson\n"); }), Catch::Contains("filter.integration"));
  REQUIRE_THAT(error_of([&] { with("  model: kalman\n"); }), Catch::Contains("filter.model"));
}

TEST_CASE("config: smoothing.lag is seconds, 0 or absent is off; bad values and keys are named", "[io][config]") {
  const auto lag = [](const std::string& text) { return parse_config(sensors_text() + text, "u.yaml").smoothing.lag; };
  REQUIRE(lag("") == 0.0);
  REQUIRE(lag("smoothing:\n  lag: 0.02\n") == 0.02);
  REQUIRE(lag("smoothing: {lag: 0}\n") == 0.0);
  REQUIRE(lag("smoothing: {}\n") == 0.0);
  REQUIRE_THAT(error_of([&] { lag("smoothing:\n  lag: -0.1\n"); }),
               Catch::Contains("u.yaml:51:") && Catch::Contains("key 'smoothing.lag'") && Catch::Contains(">= 0"));
  REQUIRE_THAT(error_of([&] { lag("smoothing:\n  lag: 2\n"); }),
               Catch::Contains("key 'smoothing.lag'") && Catch::Contains("0..1 s"));
  REQUIRE_THAT(error_of([&] { lag("smoothing:\n  lag: soon\n"); }),
               Catch::Contains("key 'smoothing.lag'") && Catch::Contains("not a finite number"));
  REQUIRE_THAT(error_of([&] { lag("smoothing:\n  lags: 0.1\n"); }),
               Catch::Contains("key 'smoothing.lags'") && Catch::Contains("unknown key (allowed: lag)"));
  REQUIRE_THAT(error_of([&] { lag("smoothing: 0.1\n"); }),
               Catch::Contains("key 'smoothing'") && Catch::Contains("mapping"));
}

TEST_CASE("config: a sensor's delay is seconds within +/-0.01 s, written back when not 0, and filter.align",
          "[io][config]") {
  // sensors_text(): "sensors:", then 4 lines per sensor; sensor 2's noise_std is line 13.
  const auto with_delay = [](const std::string& v) {
    std::string t = sensors_text();
    std::size_t pos = 0;
    for (int i = 0; i <= 2; ++i) pos = t.find("noise_std: ", pos) + 11;
    t.insert(t.find('\n', pos) + 1, "    delay: " + v + "\n");
    return t;
  };
  const Config c = parse_config(with_delay("0.0005"), "u.yaml");
  REQUIRE(c.sensors[2].delay == 0.0005);
  REQUIRE(c.sensors[0].delay == 0.0);
  REQUIRE(parse_config(with_delay("-0.01"), "u.yaml").sensors[2].delay == -0.01);
  REQUIRE_THAT(error_of([&] { parse_config(with_delay("0.02"), "u.yaml"); }),
               Catch::Contains("u.yaml:14:12:") && Catch::Contains("key 'sensors[2].delay'") &&
                   Catch::Contains("+/-0.01 s"));
  REQUIRE_THAT(error_of([&] { parse_config(with_delay("soon"), "u.yaml"); }),
               Catch::Contains("u.yaml:14:") && Catch::Contains("key 'sensors[2].delay'") &&
                   Catch::Contains("not a finite number"));
  // Written back (gfimu-sim's configs, which gfimu-calibrate copies): only where not 0, exactly.
  REQUIRE(sensors_text().find("delay") == std::string::npos);
  const std::string again = sensors_yaml(c.sensors);
  REQUIRE(again.find("delay: 5e-04") != std::string::npos);
  const Config c2 = parse_config(again, "again.yaml");
  for (std::size_t i = 0; i < 12; ++i) REQUIRE(c2.sensors[i].delay == c.sensors[i].delay);
  // filter.align: on unless switched off, with either model.
  REQUIRE(c.filter.align);
  REQUIRE_FALSE(parse_config(sensors_text() + "filter:\n  align: false\n", "u.yaml").filter.align);
  REQUIRE_FALSE(parse_config(sensors_text() + "filter:\n  model: paper\n  align: false\n", "u.yaml").filter.align);
  REQUIRE(parse_config(sensors_text() + "filter:\n  model: paper\n", "u.yaml").filter.align);
  REQUIRE_THAT(error_of([] { parse_config(sensors_text() + "filter:\n  align: sometimes\n", "u.yaml"); }),
               Catch::Contains("u.yaml:51:") && Catch::Contains("key 'filter.align'") &&
                   Catch::Contains("true or false"));
}

TEST_CASE("log CSV: delay_ columns hold the measured offsets, and bad ones name the line and the column", "[io][csv]") {
  TempDir d;
  const std::string header = "t,S1,S2,S3,S4,S5,S6,S7,S8,S9,S10,S11,S12";
  const std::string values = "1,2,3,4,5,6,7,8,9,10,11,12";
  SECTION("read where present, 0 where not") {
    const auto p =
        d.write("d.csv", header + ",delay_S3,delay_S1\n0," + values + ",0.00025,-1e-4\n0.01," + values + ",0,0.01\n");
    LogReader r(p, names12());
    REQUIRE(r.has_delays());
    LogRow row;
    REQUIRE(r.next(row));
    REQUIRE(row.offset.size() == 12);
    REQUIRE(row.offset[2] == 0.00025);
    REQUIRE(row.offset[0] == -1e-4);
    REQUIRE(row.offset[1] == 0.0);
    REQUIRE(r.next(row));
    REQUIRE(row.offset[2] == 0.0);
    REQUIRE(row.offset[0] == 0.01);
    LogReader plain(d.write("p.csv", header + "\n0," + values + "\n"), names12());
    REQUIRE_FALSE(plain.has_delays());
    REQUIRE(plain.next(row));
    REQUIRE(row.offset == std::vector<double>(12, 0.0));
  }
  const auto read_all = [&](const std::string& path) {
    LogReader r(path, names12());
    LogRow row;
    while (r.next(row)) {
    }
  };
  SECTION("beyond 0.01 s, not finite, not a number") {
    const auto big = d.write("big.csv", header + ",delay_S3\n0," + values + ",0\n0.01," + values + ",0.02\n");
    REQUIRE_THAT(error_of([&] { read_all(big); }),
                 Catch::Contains("big.csv:3:") && Catch::Contains("column 'delay_S3'") && Catch::Contains("0.02 s"));
    const auto neg = d.write("neg.csv", header + ",delay_S12\n0," + values + ",-0.0101\n");
    REQUIRE_THAT(error_of([&] { read_all(neg); }),
                 Catch::Contains("neg.csv:2:") && Catch::Contains("column 'delay_S12'") && Catch::Contains("beyond"));
    const auto nan = d.write("nan.csv", header + ",delay_S1\n0," + values + ",nan\n");
    REQUIRE_THAT(error_of([&] { read_all(nan); }), Catch::Contains("nan.csv:2:") &&
                                                       Catch::Contains("column 'delay_S1'") &&
                                                       Catch::Contains("non-finite"));
    const auto txt = d.write("txt.csv", header + ",delay_S1\n0," + values + ",late\n");
    REQUIRE_THAT(error_of([&] { read_all(txt); }),
                 Catch::Contains("txt.csv:2:") && Catch::Contains("column 'delay_S1'") && Catch::Contains("'late'"));
    const auto twice = d.write("twice.csv", header + ",delay_S1,delay_S1\n");
    REQUIRE_THAT(error_of([&] { read_all(twice); }),
                 Catch::Contains("twice.csv:1:") && Catch::Contains("'delay_S1' appears twice"));
  }
  SECTION("LogWriter writes them exactly") {
    const std::string p = (d.dir / "w.csv").string();
    {
      LogWriter w(p, names12(), false, {"test"}, 6, true);
      std::vector<double> y(12, 1.5), off(12, 0.0);
      off[4] = 1.0 / 3.0 * 1e-3;
      w.row(0.5, y.data(), nullptr, off.data());
      w.commit();
    }
    LogReader r(p, names12());
    REQUIRE(r.has_delays());
    LogRow row;
    REQUIRE(r.next(row));
    REQUIRE(row.offset[4] == 1.0 / 3.0 * 1e-3);
    REQUIRE(row.y[4] == 1.5);
  }
}

TEST_CASE("config errors name the file, the line and the key", "[io][config]") {
  SECTION("unknown top-level key") {
    REQUIRE_THAT(error_of([] { parse_config(sensors_text() + "filtr:\n  alpha: 1\n", "u.yaml"); }),
                 Catch::Contains("u.yaml:50:1:") && Catch::Contains("key 'filtr'") && Catch::Contains("unknown key"));
  }
  SECTION("unknown nested key") {
    REQUIRE_THAT(error_of([] { parse_config(sensors_text() + "filter:\n  alpah: 1\n", "u.yaml"); }),
                 Catch::Contains("key 'filter.alpah'"));
  }
  SECTION("bad number") {
    std::string t = sensors_text();
    t.replace(t.find("noise_std: 0.05"), 15, "noise_std: lots");
    REQUIRE_THAT(error_of([&] { parse_config(t, "u.yaml"); }),
                 Catch::Contains("u.yaml:5:") && Catch::Contains("sensors[0].noise_std"));
  }
  SECTION("YAML syntax error names the file") {
    REQUIRE_THAT(error_of([] { parse_config("sensors:\n  - name: S1\n    position: [0, 0\n", "broken.yaml"); }),
                 Catch::Contains("broken.yaml:") && Catch::Contains("syntax"));
  }
  SECTION("too few sensors") {
    REQUIRE_THAT(error_of([] { parse_config(sensors_text(11), "u.yaml"); }), Catch::Contains("at least 12"));
  }
  SECTION("a calibration block of the wrong shape") {
    REQUIRE_THAT(error_of([] {
                   parse_config(sensors_text() + "calibration:\n  A: [[1, 2]]\n  offset: [0]\n", "u.yaml");
                 }),
                 Catch::Contains("key 'calibration.A'") && Catch::Contains("one row per sensor"));
  }
  SECTION("a degenerate placement names the file") {
    std::string t = sensors_text();
    size_t pos = 0;
    while ((pos = t.find("0.05]", pos)) != std::string::npos) t.replace(pos, 5, "0]");  // node 4 into z = 0
    REQUIRE_THAT(error_of([&] { build_model(parse_config(t, "flat.yaml")); }),
                 Catch::Contains("flat.yaml") && Catch::Contains("coplanar"));
  }
  SECTION("a missing file") {
    REQUIRE_THAT(error_of([] { load_config("/nonexistent/gfimu.yaml"); }), Catch::Contains("/nonexistent/gfimu.yaml"));
  }
  SECTION("kappa against the filter's own number of states") {
    // 12 states (the default, filter.linear_accel): -12 < kappa is enough; 9 states: -9 < kappa.
    REQUIRE(parse_config(sensors_text() + "filter:\n  kappa: -10\n", "u.yaml").filter.kappa == -10.0);
    REQUIRE_THAT(error_of([] { parse_config(sensors_text() + "filter:\n  kappa: -12\n", "u.yaml"); }),
                 Catch::Contains("key 'filter.kappa'") && Catch::Contains("alpha^2 (12 + kappa) must be > 0"));
    REQUIRE_THAT(error_of([] {
                   parse_config(sensors_text() + "filter:\n  linear_accel: false\n  kappa: -10\n", "u.yaml");
                 }),
                 Catch::Contains("key 'filter.kappa'") && Catch::Contains("alpha^2 (9 + kappa) must be > 0"));
  }
}

// A sensors_text() line "noise_std: 0.05" of sensor k (0-based) set to v.
std::string with_noise(std::string t, int k, const std::string& v) {
  std::size_t pos = 0;
  for (int i = 0; i <= k; ++i) pos = t.find("noise_std: ", pos) + 11;
  t.replace(pos, t.find('\n', pos) - pos, v);
  return t;
}

// A CAN config over sensors_text(): one node that carries all 12 sensors, with `key: value`
// set in the node (e.g. "id: 0100") or in a signal (e.g. "start: 4294967296").
std::string can_text(const std::string& node_key, const std::string& signal_key) {
  std::string t =
      sensors_text() + "backend:\n  type: candump\n  file: x.log\n  nodes:\n    - " + node_key + "\n      signals:\n";
  for (int i = 1; i <= 12; ++i) {
    t += "        - {sensor: S" + std::to_string(i) + ", start: " + (i == 1 ? signal_key : std::to_string(0)) + "}\n";
  }
  return t;
}

TEST_CASE("config: what the filter needs is checked at load, naming the file, the key and the sensors",
          "[io][config]") {
  SECTION("one sensor whose noise hides what only it observes") {
    // Sensor 5 of 12 is the only one to see its direction of z: with noise_std 1e3 m/s^2
    // against 1e-3 for the others (each within the key's range) the whitened A has a
    // condition number of about 4e7.
    std::string t = sensors_text();
    for (std::size_t p = 0; (p = t.find("noise_std: 0.05", p)) != std::string::npos;)
      t.replace(p, 15, "noise_std: 0.001");
    t = with_noise(t, 4, "1000");
    const std::string e = error_of([&] { build_model(parse_config(t, "noisy.yaml")); });
    REQUIRE_THAT(e, Catch::Contains("noisy.yaml") && Catch::Contains("key 'sensors'") && Catch::Contains("'S5'") &&
                        Catch::Contains("noise_std"));
  }
  SECTION("every model build_model accepts, the filter accepts") {
    for (const char* v : {"0.5", "5", "50"}) {
      const Config cfg = parse_config(with_noise(sensors_text(), 4, v), "u.yaml");
      const Model m = build_model(cfg);
      REQUIRE(m.condition_number() <= Model::kMaxCondition);
      REQUIRE_NOTHROW(make_estimator(m, cfg.filter));
    }
  }
  SECTION("noise_std out of its range is refused with the key") {
    REQUIRE_THAT(error_of([] { parse_config(with_noise(sensors_text(), 4, "1e7"), "u.yaml"); }),
                 Catch::Contains("u.yaml:") && Catch::Contains("key 'sensors[4].noise_std'") &&
                     Catch::Contains("1e-06..1000"));
    REQUIRE_THAT(error_of([] { parse_config(with_noise(sensors_text(), 0, "1e-300"), "u.yaml"); }),
                 Catch::Contains("key 'sensors[0].noise_std'"));
  }
}

TEST_CASE("config: integers are decimal or 0x hex, in range, never wrapped, rounded or octal", "[io][config]") {
  const auto err = [](const std::string& text) { return error_of([&] { parse_config(text, "i.yaml"); }); };
  SECTION("a CAN signal start beyond 32 bits does not wrap to 0") {
    REQUIRE_THAT(err(can_text("id: 0x100", "4294967296")),
                 Catch::Contains("key 'backend.nodes[0].signals[0].start'") && Catch::Contains("0..63"));
    REQUIRE(parse_config(can_text("id: 0x100", "8"), "i.yaml").backend.can_nodes[0].signals[0].signal.start == 8);
  }
  SECTION("a leading zero is refused, not read as octal") {
    REQUIRE_THAT(err(can_text("id: 0100", "0")),
                 Catch::Contains("key 'backend.nodes[0].id'") && Catch::Contains("leading zero"));
    REQUIRE(parse_config(can_text("id: 100", "0"), "i.yaml").backend.can_nodes[0].id == 100u);
    REQUIRE(parse_config(can_text("id: 0x100", "0"), "i.yaml").backend.can_nodes[0].id == 0x100u);
  }
  SECTION("floats and huge values are not cast") {
    REQUIRE_THAT(err(sensors_text() + "socket:\n  max_clients: 1e300\n"),
                 Catch::Contains("key 'socket.max_clients'") && Catch::Contains("1..4096"));
    REQUIRE_THAT(err(sensors_text() + "socket:\n  max_clients: 12.0\n"), Catch::Contains("key 'socket.max_clients'"));
    REQUIRE_THAT(err(sensors_text() + "socket:\n  max_clients: 99999999999999999999999\n"),
                 Catch::Contains("out of range"));
    REQUIRE_THAT(err(sensors_text() + "realtime:\n  priority: -0x1\n"), Catch::Contains("key 'realtime.priority'"));
    REQUIRE_THAT(err(sensors_text() + "recording:\n  path: /tmp/r\n  max_files: 1.5\n"),
                 Catch::Contains("key 'recording.max_files'"));
    REQUIRE_THAT(err(sensors_text() + "health:\n  nis_window: 1e3\n"), Catch::Contains("key 'health.nis_window'"));
    REQUIRE(parse_config(sensors_text() + "realtime:\n  cpu: -1\n  priority: +10\n", "i.yaml").realtime.priority == 10);
  }
}

TEST_CASE("config: a unit over the sensor limit is refused before its sensors are read", "[io][config]") {
  SECTION("65 sensors: the count is named") {
    REQUIRE_THAT(error_of([] { parse_config(sensors_text(kMaxSensors + 1), "big.yaml"); }),
                 Catch::Contains("big.yaml:") && Catch::Contains("key 'sensors'") && Catch::Contains("65 sensors") &&
                     Catch::Contains("at most 64"));
    REQUIRE(parse_config(sensors_text(kMaxSensors), "u.yaml").sensors.size() == static_cast<std::size_t>(kMaxSensors));
  }
  SECTION("20000 sensors in flow style: refused by the count, whatever their content") {
    // An invalid sensor entry: read one by one, it would be named instead of the count.
    std::string t = "sensors: [";
    for (int i = 0; i < 20000; ++i) t += "{bad: 1},";
    t += "]\n";
    REQUIRE(t.size() < kMaxConfigBytes);
    REQUIRE_THAT(error_of([&] { parse_config(t, "big.yaml"); }), Catch::Contains("20000 sensors"));
  }
  SECTION("a file over the size limit is refused unparsed") {
    TempDir d;
    const std::string p = d.write("huge.yaml", sensors_text() + "# " + std::string(kMaxConfigBytes, 'x') + "\n");
    REQUIRE_THAT(error_of([&] { load_config(p); }),
                 Catch::Contains("huge.yaml") && Catch::Contains("at most 262144 bytes"));
  }
}

TEST_CASE("atomic output: nothing appears until commit, and a failed run keeps the old file", "[io][atomic]") {
  TempDir d;
  const auto p = d.write("out.csv", "keep\n");
  {
    AtomicFile f(p);
    f.write("partial");
  }  // destroyed without commit
  std::ifstream in(p);
  std::string line;
  std::getline(in, line);
  REQUIRE(line == "keep");
  size_t entries = 0;
  for (const auto& e : fs::directory_iterator(d.dir)) entries += e.is_regular_file() ? 1 : 0;
  REQUIRE(entries == 1);  // no temporary left behind
  {
    AtomicFile f(p);
    f.write("new\n");
    f.commit();
  }
  std::ifstream in2(p);
  std::getline(in2, line);
  REQUIRE(line == "new");
}

TEST_CASE("atomic output: commit fsyncs the folder after the rename, so the new file survives a power loss",
          "[io][atomic]") {
  TempDir d;
  const auto p = d.write("out.csv", "keep\n");
  SECTION("a path with a folder") {
    AtomicFile f(p);
    f.write("new\n");
    REQUIRE_FALSE(f.folder_synced());
    f.commit();
    REQUIRE(f.folder_synced());
  }
  SECTION("a bare name, in the working directory") {
    const auto cwd = fs::current_path();
    fs::current_path(d.dir);
    {
      AtomicFile f("out.csv");
      f.write("new\n");
      f.commit();
      REQUIRE(f.folder_synced());
    }
    fs::current_path(cwd);
  }
  SECTION("an abandoned file syncs nothing") {
    AtomicFile f(p);
    f.write("partial");
    REQUIRE_FALSE(f.folder_synced());
  }
}

TEST_CASE("atomic output: a large file is made durable in the background while it is written", "[io][atomic]") {
  TempDir d;
  const auto p = d.write("out.csv", "keep\n");
  // Three sync steps and a bit, in rows like a replay's, so every step ends mid-row.
  std::string expect;
  for (long long k = 0; static_cast<long long>(expect.size()) < 3 * AtomicFile::kSyncStepBytes + 123; ++k) {
    expect += "row " + std::to_string(k * 7919 % 1000003) + ",0.123456789e-01\n";
  }
  const auto count_entries = [&] {
    size_t n = 0;
    for (const auto& e : fs::directory_iterator(d.dir)) n += e.is_regular_file() ? 1 : 0;
    return n;
  };
  const auto write_all = [&](AtomicFile& f) {
    for (size_t at = 0; at < expect.size(); at += 4093) f.write(std::string_view(expect).substr(at, 4093));
  };
  const auto wait_for_sync = [](const AtomicFile& f) {
    for (int i = 0; i < 2000 && f.background_syncs() == 0; ++i)
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    return f.background_syncs();
  };
  SECTION("a small file has no background thread") {
    AtomicFile f(p);
    f.write(std::string_view(expect).substr(0, 1 << 20));
    f.commit();
    REQUIRE(f.background_syncs() == 0);
  }
  SECTION("the whole content arrives, synced on the way") {
    AtomicFile f(p);
    write_all(f);
    REQUIRE(wait_for_sync(f) >= 1);
    f.commit();
    std::ifstream in(p, std::ios::binary);
    const std::string got((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    REQUIRE(got.size() == expect.size());
    REQUIRE(got == expect);
    REQUIRE(count_entries() == 1);
  }
  SECTION("abandoned while the background thread runs: the old file stays, no temporary") {
    {
      AtomicFile f(p);
      write_all(f);
      REQUIRE(wait_for_sync(f) >= 1);
    }
    std::ifstream in(p);
    std::string line;
    std::getline(in, line);
    REQUIRE(line == "keep");
    REQUIRE(count_entries() == 1);
  }
}
