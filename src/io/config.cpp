#include "io/config.hpp"

#include "estimation/aligner.hpp"

#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <set>
#include <sstream>

namespace gfimu {

namespace {

// Largest recording.max_bytes: 1 TiB, far beyond any SBC's card.
constexpr long long kMaxRecordingBytes = 1LL << 40;
// A white noise std outside this range (m/s^2) is a typo: 1e-6 is far below any MEMS
// accelerometer, 1e3 (100 g) hides every motion the filter could see.
constexpr double kMinNoiseStd = 1e-6;
constexpr double kMaxNoiseStd = 1e3;

// Carries the file name and builds "file:line:col: key 'k': reason" messages.
class Ctx {
 public:
  explicit Ctx(std::string file) : file_(std::move(file)) {}

  [[noreturn]] void fail(const YAML::Node& n, const std::string& key, const std::string& why) const {
    std::ostringstream m;
    m << file_;
    if (n.IsDefined() && n.Mark().line >= 0) m << ':' << n.Mark().line + 1 << ':' << n.Mark().column + 1;
    m << ": key '" << key << "': " << why;
    throw ConfigError(m.str());
  }

  void check_keys(const YAML::Node& map, const std::string& where, const std::set<std::string>& allowed) const {
    if (!map.IsMap()) fail(map, where, "must be a mapping");
    for (const auto& kv : map) {
      const auto k = kv.first.as<std::string>();
      if (!allowed.count(k)) {
        std::string list;
        for (const auto& a : allowed) list += (list.empty() ? "" : ", ") + a;
        fail(kv.first, where.empty() ? k : where + "." + k, "unknown key (allowed: " + list + ")");
      }
    }
  }

  double num(const YAML::Node& n, const std::string& key) const {
    if (!n.IsScalar()) fail(n, key, "must be a number");
    double v = 0;
    if (!YAML::convert<double>::decode(n, v) || !std::isfinite(v))
      fail(n, key, "'" + n.Scalar() + "' is not a finite number");
    return v;
  }
  double positive(const YAML::Node& n, const std::string& key) const {
    const double v = num(n, key);
    if (!(v > 0)) fail(n, key, "must be > 0");
    return v;
  }
  double non_negative(const YAML::Node& n, const std::string& key) const {
    const double v = num(n, key);
    if (v < 0) fail(n, key, "must be >= 0");
    return v;
  }
  // An integer lo..hi written as decimal digits (optional sign) or 0x-prefixed hexadecimal.
  // Leading zeros are refused: YAML 1.1 and C read "0100" as octal, YAML 1.2 as decimal.
  long long integer(const YAML::Node& n, const std::string& key, long long lo, long long hi) const {
    if (!n.IsScalar()) fail(n, key, "must be an integer " + std::to_string(lo) + ".." + std::to_string(hi));
    const std::string& v = n.Scalar();
    const std::string range = "an integer " + std::to_string(lo) + ".." + std::to_string(hi);
    std::size_t i = (!v.empty() && (v[0] == '-' || v[0] == '+')) ? 1 : 0;
    const bool hex = v.size() > i + 2 && v[i] == '0' && (v[i + 1] == 'x' || v[i + 1] == 'X');
    const std::string digits = v.substr(hex ? i + 2 : i);
    const auto is_digit = [hex](char ch) {
      return hex ? std::isxdigit(static_cast<unsigned char>(ch)) != 0 : (ch >= '0' && ch <= '9');
    };
    if (digits.empty() || !std::all_of(digits.begin(), digits.end(), is_digit))
      fail(n, key, "'" + v + "' is not " + range);
    if (!hex && digits.size() > 1 && digits[0] == '0') {
      fail(n, key, "'" + v + "' has a leading zero (octal is not read here): write it in decimal or as 0x...");
    }
    errno = 0;
    char* end = nullptr;
    const long long x = std::strtoll(v.c_str(), &end, hex ? 16 : 10);
    if (errno == ERANGE || x < lo || x > hi) fail(n, key, "'" + v + "' is out of range: must be " + range);
    return x;
  }
  template <typename T>
  T integer_as(const YAML::Node& n, const std::string& key, long long lo, long long hi) const {
    return static_cast<T>(integer(n, key, lo, hi));
  }
  bool boolean(const YAML::Node& n, const std::string& key) const {
    bool b = false;
    if (!n.IsScalar() || !YAML::convert<bool>::decode(n, b)) fail(n, key, "must be true or false");
    return b;
  }
  std::string str(const YAML::Node& n, const std::string& key) const {
    if (!n.IsScalar()) fail(n, key, "must be a string");
    return n.Scalar();
  }
  Vec3 vec3(const YAML::Node& n, const std::string& key) const {
    if (!n.IsSequence() || n.size() != 3) fail(n, key, "must be a list of 3 numbers");
    return Vec3(num(n[0], key + "[0]"), num(n[1], key + "[1]"), num(n[2], key + "[2]"));
  }
  // A path from the config: used as given, never expanded or interpreted.
  std::string path(const YAML::Node& n, const std::string& key) const {
    std::string p = str(n, key);
    if (p.empty()) fail(n, key, "must not be empty");
    if (p.find('\0') != std::string::npos || p.find('\n') != std::string::npos)
      fail(n, key, "invalid character in path");
    return p;
  }
  const std::string& file() const { return file_; }

 private:
  std::string file_;
};

void parse_sensors(const Ctx& c, const YAML::Node& n, Config& cfg) {
  if (!n.IsDefined()) c.fail(n, "sensors", "missing (a list of {name, position, axis, noise_std})");
  if (!n.IsSequence()) c.fail(n, "sensors", "must be a list");
  // Refused before any sensor is read: each one costs the checks below and a row of A.
  if (n.size() > static_cast<std::size_t>(kMaxSensors)) {
    c.fail(n, "sensors",
           std::to_string(n.size()) + " sensors: at most " + std::to_string(kMaxSensors) + " are supported");
  }
  std::set<std::string> names;
  for (size_t i = 0; i < n.size(); ++i) {
    const auto& s = n[i];
    const std::string where = "sensors[" + std::to_string(i) + "]";
    c.check_keys(s, where, {"name", "position", "axis", "noise_std", "delay"});
    for (const char* k : {"name", "position", "axis", "noise_std"}) {
      if (!s[k]) c.fail(s, where + "." + k, "missing");
    }
    Sensor sensor;
    sensor.name = c.str(s["name"], where + ".name");
    if (sensor.name.empty() || sensor.name == "t" || sensor.name.find(',') != std::string::npos) {
      c.fail(s["name"], where + ".name", "must be non-empty, not 't' and without commas");
    }
    if (!names.insert(sensor.name).second)
      c.fail(s["name"], where + ".name", "duplicate sensor name '" + sensor.name + "'");
    sensor.position = c.vec3(s["position"], where + ".position");
    const Vec3 ax = c.vec3(s["axis"], where + ".axis");
    if (!(ax.norm() > 1e-9)) c.fail(s["axis"], where + ".axis", "must not be the zero vector");
    sensor.axis = ax.normalized();  // normalised on load
    sensor.noise_std = c.positive(s["noise_std"], where + ".noise_std");
    if (sensor.noise_std < kMinNoiseStd || sensor.noise_std > kMaxNoiseStd) {
      std::ostringstream range;
      range << "must be " << kMinNoiseStd << ".." << kMaxNoiseStd << " m/s^2";
      c.fail(s["noise_std"], where + ".noise_std", range.str());
    }
    if (s["delay"]) {
      sensor.delay = c.num(s["delay"], where + ".delay");
      if (!(std::fabs(sensor.delay) <= kMaxDelay)) {
        std::ostringstream range;
        range << "must be within +/-" << kMaxDelay << " s (the instant of its readings after the sample's t)";
        c.fail(s["delay"], where + ".delay", range.str());
      }
    }
    cfg.sensors.push_back(sensor);
  }
}

void parse_calibration(const Ctx& c, const YAML::Node& n, Config& cfg) {
  c.check_keys(n, "calibration", {"A", "offset"});
  const auto& a = n["A"];
  const auto& o = n["offset"];
  if (!a) c.fail(n, "calibration.A", "missing");
  if (!o) c.fail(n, "calibration.offset", "missing");
  const auto rows = static_cast<Eigen::Index>(cfg.sensors.size());
  if (!a.IsSequence() || static_cast<Eigen::Index>(a.size()) != rows) {
    c.fail(a, "calibration.A", "must have one row per sensor (" + std::to_string(rows) + ")");
  }
  CalibrationBlock b;
  b.A.resize(rows, kZDim);
  for (Eigen::Index i = 0; i < rows; ++i) {
    const auto& r = a[static_cast<size_t>(i)];
    const std::string key = "calibration.A[" + std::to_string(i) + "]";
    if (!r.IsSequence() || r.size() != kZDim) c.fail(r, key, "must be a list of 12 numbers");
    for (int j = 0; j < kZDim; ++j) b.A(i, j) = c.num(r[static_cast<size_t>(j)], key + "[" + std::to_string(j) + "]");
  }
  if (!o.IsSequence() || static_cast<Eigen::Index>(o.size()) != rows) {
    c.fail(o, "calibration.offset", "must have one entry per sensor (" + std::to_string(rows) + ")");
  }
  b.offset.resize(rows);
  for (Eigen::Index i = 0; i < rows; ++i) {
    b.offset(i) = c.num(o[static_cast<size_t>(i)], "calibration.offset[" + std::to_string(i) + "]");
  }
  cfg.calibration = std::move(b);
}

// A feature given as `key: true|false` or as a mapping of its parameters with an optional
// `enabled` (default true). Sets `on`; returns the mapping to read the parameters from, or
// an undefined node for the scalar form.
YAML::Node parse_switch(const Ctx& c, const YAML::Node& node, const std::string& key, std::set<std::string> params,
                        bool& on) {
  if (node.IsScalar()) {
    on = c.boolean(node, key);
    return YAML::Node(YAML::NodeType::Undefined);
  }
  params.insert("enabled");
  c.check_keys(node, key, params);
  on = node["enabled"] ? c.boolean(node["enabled"], key + ".enabled") : true;
  return node;
}

void parse_filter(const Ctx& c, const YAML::Node& n, FilterConfig& f) {
  c.check_keys(n, "filter",
               {"model", "alpha", "beta", "kappa", "process_noise", "initial_std", "max_gap", "settle_time",
                "rotating_a", "linear_accel", "integration", "keep_sign", "adaptive", "observability_rate",
                "sign_std_scale", "align", "zero_rate", "offset_tracking", "still"});
  if (n["observability_rate"])
    f.observability_rate = c.non_negative(n["observability_rate"], "filter.observability_rate");
  if (n["model"]) {
    const std::string m = c.str(n["model"], "filter.model");
    if (m == "paper") {
      const double obs = f.observability_rate;
      f = paper_defaults();
      f.observability_rate = obs;
    } else if (m != "gfimu") {
      c.fail(n["model"], "filter.model", "must be paper (eq. 4 as published) or gfimu (the default)");
    }
  }
  if (n["align"]) f.align = c.boolean(n["align"], "filter.align");
  if (n["sign_std_scale"]) f.sign_std_scale = c.positive(n["sign_std_scale"], "filter.sign_std_scale");
  if (n["rotating_a"]) f.rotating_a = c.boolean(n["rotating_a"], "filter.rotating_a");
  if (n["linear_accel"]) {
    const YAML::Node la =
        parse_switch(c, n["linear_accel"], "filter.linear_accel", {"tau", "std", "burst"}, f.linear_accel);
    if (la["tau"]) f.lin_tau = c.positive(la["tau"], "filter.linear_accel.tau");
    if (la["std"]) f.lin_std = c.positive(la["std"], "filter.linear_accel.std");
    if (la["burst"]) f.lin_burst = c.non_negative(la["burst"], "filter.linear_accel.burst");
  }
  if (n["integration"]) {
    const std::string m = c.str(n["integration"], "filter.integration");
    if (m == "euler") {
      f.integration = FilterConfig::Integration::kEuler;
    } else if (m == "trapezoid") {
      f.integration = FilterConfig::Integration::kTrapezoid;
    } else if (m == "white_jerk") {
      f.integration = FilterConfig::Integration::kWhiteJerk;
    } else {
      c.fail(n["integration"], "filter.integration", "must be euler (eq. 4), trapezoid (the default) or white_jerk");
    }
  }
  if (n["keep_sign"]) {
    const YAML::Node ks = parse_switch(c, n["keep_sign"], "filter.keep_sign", {"margin"}, f.keep_sign);
    if (ks["margin"]) f.sign_margin = c.non_negative(ks["margin"], "filter.keep_sign.margin");
  }
  if (n["adaptive"]) {
    const YAML::Node ad = parse_switch(c, n["adaptive"], "filter.adaptive", {"tau", "max", "dw"}, f.adaptive);
    if (ad["dw"]) f.adapt_dw = c.boolean(ad["dw"], "filter.adaptive.dw");
    if (ad["tau"]) f.adapt_tau = c.positive(ad["tau"], "filter.adaptive.tau");
    if (ad["max"]) {
      f.adapt_max = c.num(ad["max"], "filter.adaptive.max");
      if (f.adapt_max < 1) c.fail(ad["max"], "filter.adaptive.max", "must be >= 1");
    }
  }

  if (n["alpha"]) f.alpha = c.positive(n["alpha"], "filter.alpha");
  if (n["beta"]) f.beta = c.non_negative(n["beta"], "filter.beta");
  if (n["kappa"]) f.kappa = c.num(n["kappa"], "filter.kappa");
  const int dim = filter_states(f.linear_accel);
  if (!sigma_spread_positive(f, dim)) {
    c.fail(n, "filter.kappa",
           "alpha^2 (" + std::to_string(dim) + " + kappa) must be > 0 (" + std::to_string(dim) +
               (f.linear_accel ? " states with filter.linear_accel)" : " states)"));
  }
  if (const auto& q = n["process_noise"]) {
    c.check_keys(q, "filter.process_noise", {"a_B", "w", "dw"});
    if (q["a_B"]) f.q_a = c.non_negative(q["a_B"], "filter.process_noise.a_B");
    if (q["w"]) f.q_w = c.non_negative(q["w"], "filter.process_noise.w");
    if (q["dw"]) f.q_dw = c.non_negative(q["dw"], "filter.process_noise.dw");
  }
  if (const auto& s = n["initial_std"]) {
    c.check_keys(s, "filter.initial_std", {"a_B", "w", "dw"});
    if (s["a_B"]) f.init_std_a = c.positive(s["a_B"], "filter.initial_std.a_B");
    if (s["w"]) f.init_std_w = c.positive(s["w"], "filter.initial_std.w");
    if (s["dw"]) f.init_std_dw = c.positive(s["dw"], "filter.initial_std.dw");
  }
  if (n["max_gap"]) f.max_gap = c.positive(n["max_gap"], "filter.max_gap");
  if (n["settle_time"]) f.settle_time = c.non_negative(n["settle_time"], "filter.settle_time");
  if (const auto& st = n["still"]) {
    c.check_keys(st, "filter.still", {"window", "var", "rate", "g", "offset"});
    if (st["window"]) f.still_window = c.positive(st["window"], "filter.still.window");
    if (st["var"]) f.still_var = c.positive(st["var"], "filter.still.var");
    if (st["rate"]) f.still_rate = c.positive(st["rate"], "filter.still.rate");
    if (st["g"]) f.still_g = c.positive(st["g"], "filter.still.g");
    if (st["offset"]) f.still_offset = c.positive(st["offset"], "filter.still.offset");
  }
  if (n["zero_rate"]) {
    const YAML::Node zr = parse_switch(c, n["zero_rate"], "filter.zero_rate", {"std_w", "std_dw"}, f.zero_rate);
    if (zr["std_w"]) f.zero_rate_std_w = c.positive(zr["std_w"], "filter.zero_rate.std_w");
    if (zr["std_dw"]) f.zero_rate_std_dw = c.positive(zr["std_dw"], "filter.zero_rate.std_dw");
  }
  if (n["offset_tracking"]) {
    const YAML::Node ot = parse_switch(c, n["offset_tracking"], "filter.offset_tracking", {"walk"}, f.offset_tracking);
    if (ot["walk"]) f.offset_walk = c.positive(ot["walk"], "filter.offset_tracking.walk");
  }
}

// "S3" or "-S3": a sensor name with an optional sign.
hal::ChannelTarget parse_target(const Ctx& c, const YAML::Node& n, const std::string& key, const Config& cfg) {
  std::string v = c.str(n, key);
  hal::ChannelTarget t;
  if (!v.empty() && (v[0] == '-' || v[0] == '+')) {
    t.sign = v[0] == '-' ? -1.0 : 1.0;
    v = v.substr(1);
  }
  for (size_t i = 0; i < cfg.sensors.size(); ++i) {
    if (cfg.sensors[i].name == v) t.index = static_cast<int>(i);
  }
  if (t.index < 0) c.fail(n, key, "'" + v + "' is not a sensor of 'sensors:'");
  t.sensor = v;
  return t;
}

hal::CanSignalConfig parse_signal(const Ctx& c, const YAML::Node& n, const std::string& key, const Config& cfg,
                                  bool counter) {
  c.check_keys(n, key,
               counter ? std::set<std::string>{"start", "length", "byte_order"}
                       : std::set<std::string>{"sensor", "start", "length", "byte_order", "signed", "scale", "offset"});
  hal::CanSignalConfig s;
  if (!counter) {
    if (!n["sensor"]) c.fail(n, key + ".sensor", "missing");
    s.target = parse_target(c, n["sensor"], key + ".sensor", cfg);
  }
  if (!n["start"]) c.fail(n, key + ".start", "missing");
  s.signal.start = c.integer_as<int>(n["start"], key + ".start", 0, 63);
  if (n["length"]) s.signal.length = c.integer_as<int>(n["length"], key + ".length", 1, 64);
  if (counter) {
    s.signal.length = n["length"] ? s.signal.length : 8;
    s.signal.is_signed = false;
  }
  if (n["byte_order"]) {
    const std::string bo = c.str(n["byte_order"], key + ".byte_order");
    if (bo != "little_endian" && bo != "big_endian")
      c.fail(n["byte_order"], key + ".byte_order", "must be little_endian or big_endian");
    s.signal.little_endian = bo == "little_endian";
  }
  if (n["signed"]) s.signal.is_signed = c.boolean(n["signed"], key + ".signed");
  if (n["scale"]) s.signal.scale = c.num(n["scale"], key + ".scale");
  if (n["offset"]) s.signal.offset = c.num(n["offset"], key + ".offset");
  if (s.signal.scale == 0.0) c.fail(n["scale"], key + ".scale", "must be non-zero");
  return s;
}

void check_coverage(const Ctx& c, const YAML::Node& n, const Config& cfg,
                    const std::vector<const hal::ChannelTarget*>& targets) {
  std::vector<int> seen(cfg.sensors.size(), 0);
  for (const auto* t : targets) {
    if (++seen[static_cast<size_t>(t->index)] > 1) c.fail(n, "backend", "sensor '" + t->sensor + "' is mapped twice");
  }
  for (size_t i = 0; i < seen.size(); ++i) {
    if (!seen[i])
      c.fail(n, "backend", "sensor '" + cfg.sensors[i].name + "' is not mapped to any chip axis or CAN signal");
  }
}

// backend.sync and backend.ext_clk: the ADXL355 SYNC register (datasheet, "External
// synchronization and interpolation", Table 12).
void parse_chip_sync(const Ctx& c, const YAML::Node& n, hal::BackendConfig& b) {
  if (n["ext_clk"]) b.ext_clk = c.boolean(n["ext_clk"], "backend.ext_clk");
  if (!n["sync"]) return;
  const std::string m = c.str(n["sync"], "backend.sync");
  if (m == "internal") {
    b.chip_sync = hal::ChipSync::kInternal;
  } else if (m == "external") {
    b.chip_sync = hal::ChipSync::kExternal;
  } else if (m == "external_interpolated") {
    b.chip_sync = hal::ChipSync::kExternalInterpolated;
  } else {
    c.fail(n["sync"], "backend.sync", "'" + m + "' is not a mode (internal, external, external_interpolated)");
  }
  if (b.chip_sync == hal::ChipSync::kExternal) {
    if (!b.ext_clk) {
      c.fail(n["sync"], "backend.sync",
             "external (EXT_SYNC = 01) needs ext_clk: true: without the external clock the ADXL355 resets its digital "
             "filters on every SYNC pulse (datasheet, Table 12); use external_interpolated without a clock");
    }
    // The clock on INT2 runs the decimation at exactly 256 x ODR: the rate must be an ODR.
    const double k = std::log2(4000.0 / b.rate);
    if (std::abs(k - std::round(k)) > 1e-9 || k < 0 || k > 10) {
      c.fail(n["rate"] ? n["rate"] : n["sync"], "backend.rate",
             "with sync: external the rate must be an ADXL355 ODR, 4000 / 2^k Hz (k = 0..10), the external clock "
             "256 x that");
    }
  }
}

// backend.nodes[i].drdy: the chip's own data-ready line.
void parse_node_drdy(const Ctx& c, const YAML::Node& d, const std::string& key, const hal::BackendConfig& b,
                     hal::ChipNodeConfig& chip) {
  c.check_keys(d, key + ".drdy", {"chip", "line"});
  if (!d["chip"] || !d["line"]) c.fail(d, key + ".drdy", "needs chip and line");
  chip.drdy_chip = c.path(d["chip"], key + ".drdy.chip");
  chip.drdy_line = c.integer_as<unsigned>(d["line"], key + ".drdy.line", 0, 1023);
  // Table 12, note 3: with EXT_CLK and external synchronisation, DRDY is the SYNC input and
  // INT2 the clock input; the chip has no data-ready output.
  if (b.chip_sync != hal::ChipSync::kInternal && b.ext_clk) {
    c.fail(d, key + ".drdy",
           "the ADXL355 has no data-ready output with external synchronisation and ext_clk: true (datasheet, "
           "Table 12: its DRDY pin is the SYNC input and INT2 the clock input)");
  }
  for (const auto& other : b.chips) {
    if (other.drdy_chip == chip.drdy_chip && other.drdy_line == chip.drdy_line)
      c.fail(d, key + ".drdy", "the same line as an earlier node's drdy: each chip has its own");
  }
}

void parse_backend(const Ctx& c, const YAML::Node& n, Config& cfg) {
  hal::BackendConfig& b = cfg.backend;
  if (!n.IsMap()) c.fail(n, "backend", "must be a mapping");
  if (n["type"]) b.type = c.str(n["type"], "backend.type");
  static const std::set<std::string> kTypes{"replay", "spi", "i2c", "can", "candump"};
  if (!kTypes.count(b.type))
    c.fail(n["type"], "backend.type", "'" + b.type + "' is not a backend (replay, spi, i2c, can, candump)");
  std::set<std::string> keys{"type", "timeout"};
  if (b.type == "replay" || b.type == "candump") keys.insert({"file", "speed", "loop"});
  if (b.type == "spi" || b.type == "i2c")
    keys.insert({"rate", "range_g", "fifo", "sync", "ext_clk", "recheck", "data_ready", "nodes"});
  if (b.type == "spi") keys.insert("spi");
  if (b.type == "can" || b.type == "candump") keys.insert({"nodes", "epoch_timeout"});
  if (b.type == "can") keys.insert({"interface", "rate", "sync"});
  c.check_keys(n, "backend", keys);
  if (n["timeout"]) b.timeout = c.positive(n["timeout"], "backend.timeout");
  if (n["file"]) b.file = c.path(n["file"], "backend.file");
  if ((b.type == "replay" || b.type == "candump") && b.file.empty())
    c.fail(n, "backend.file", "missing (the log to replay)");
  if (n["speed"]) b.speed = c.non_negative(n["speed"], "backend.speed");
  if (n["loop"]) b.loop = c.boolean(n["loop"], "backend.loop");
  if (n["rate"]) b.rate = c.positive(n["rate"], "backend.rate");
  if (n["epoch_timeout"]) b.epoch_timeout = c.positive(n["epoch_timeout"], "backend.epoch_timeout");
  std::vector<const hal::ChannelTarget*> targets;
  if (b.type == "spi" || b.type == "i2c") {
    if (n["range_g"]) {
      b.range_g = c.integer_as<int>(n["range_g"], "backend.range_g", 2, 8);
      if (b.range_g != 2 && b.range_g != 4 && b.range_g != 8)
        c.fail(n["range_g"], "backend.range_g", "must be 2, 4 or 8");
    }
    if (b.rate > 4000) c.fail(n["rate"], "backend.rate", "the ADXL355 runs at most at 4000 Hz");
    if (n["fifo"]) b.fifo = c.boolean(n["fifo"], "backend.fifo");
    parse_chip_sync(c, n, b);
    if (n["recheck"]) b.recheck = c.positive(n["recheck"], "backend.recheck");
    if (const auto& d = n["data_ready"]) {
      c.check_keys(d, "backend.data_ready", {"chip", "line"});
      if (!d["chip"] || !d["line"]) c.fail(d, "backend.data_ready", "needs chip and line");
      b.drdy_chip = c.path(d["chip"], "backend.data_ready.chip");
      b.drdy_line = c.integer_as<unsigned>(d["line"], "backend.data_ready.line", 0, 1023);
    }
    if (const auto& sp = n["spi"]) {
      c.check_keys(sp, "backend.spi", {"mode", "speed_hz", "bits"});
      if (sp["mode"]) b.spi_mode = c.integer_as<std::uint8_t>(sp["mode"], "backend.spi.mode", 0, 3);
      if (sp["speed_hz"])
        b.spi_speed_hz = c.integer_as<std::uint32_t>(sp["speed_hz"], "backend.spi.speed_hz", 1, 100000000);
      if (sp["bits"]) b.spi_bits = c.integer_as<std::uint8_t>(sp["bits"], "backend.spi.bits", 0, 32);
    }
    const auto& nodes = n["nodes"];
    if (!nodes || !nodes.IsSequence() || nodes.size() == 0) c.fail(n, "backend.nodes", "missing (a list of chips)");
    for (size_t i = 0; i < nodes.size(); ++i) {
      const auto& nd = nodes[i];
      const std::string key = "backend.nodes[" + std::to_string(i) + "]";
      c.check_keys(nd, key,
                   b.type == "i2c" ? std::set<std::string>{"device", "address", "axes", "drdy"}
                                   : std::set<std::string>{"device", "axes", "drdy"});
      hal::ChipNodeConfig chip;
      if (!nd["device"]) c.fail(nd, key + ".device", "missing");
      chip.device = c.path(nd["device"], key + ".device");
      if (nd["address"]) chip.address = c.integer_as<unsigned>(nd["address"], key + ".address", 0, 0x7F);
      const auto& ax = nd["axes"];
      if (!ax) c.fail(nd, key + ".axes", "missing (e.g. {x: S1, y: S2, z: -S3})");
      c.check_keys(ax, key + ".axes", {"x", "y", "z"});
      const char* names[3] = {"x", "y", "z"};
      for (int a = 0; a < 3; ++a) {
        if (ax[names[a]])
          chip.axes[static_cast<size_t>(a)] = parse_target(c, ax[names[a]], key + ".axes." + names[a], cfg);
      }
      if (const auto& d = nd["drdy"]) parse_node_drdy(c, d, key, b, chip);
      b.chips.push_back(std::move(chip));
    }
    for (const auto& chip : b.chips) {
      for (const auto& t : chip.axes) {
        if (t) targets.push_back(&*t);
      }
    }
    check_coverage(c, n, cfg, targets);
  }
  if (b.type == "can" || b.type == "candump") {
    if (n["interface"]) b.interface = c.str(n["interface"], "backend.interface");
    if (const auto& sy = n["sync"]) {
      c.check_keys(sy, "backend.sync", {"id"});
      b.sync = true;
      if (sy["id"]) b.sync_id = c.integer_as<std::uint32_t>(sy["id"], "backend.sync.id", 0, 0x7FF);
    }
    const auto& nodes = n["nodes"];
    if (!nodes || !nodes.IsSequence() || nodes.size() == 0) c.fail(n, "backend.nodes", "missing (a list of CAN nodes)");
    for (size_t i = 0; i < nodes.size(); ++i) {
      const auto& nd = nodes[i];
      const std::string key = "backend.nodes[" + std::to_string(i) + "]";
      c.check_keys(nd, key, {"id", "extended", "signals", "counter"});
      hal::CanNodeConfig node;
      if (!nd["id"]) c.fail(nd, key + ".id", "missing");
      if (nd["extended"]) node.extended = c.boolean(nd["extended"], key + ".extended");
      node.id = c.integer_as<std::uint32_t>(nd["id"], key + ".id", 0, node.extended ? 0x1FFFFFFF : 0x7FF);
      const auto& sigs = nd["signals"];
      if (!sigs || !sigs.IsSequence() || sigs.size() == 0) c.fail(nd, key + ".signals", "missing (a list of signals)");
      for (size_t k = 0; k < sigs.size(); ++k) {
        node.signals.push_back(parse_signal(c, sigs[k], key + ".signals[" + std::to_string(k) + "]", cfg, false));
      }
      if (nd["counter"]) node.counter = parse_signal(c, nd["counter"], key + ".counter", cfg, true);
      for (const auto& other : b.can_nodes) {
        if (other.id == node.id && other.extended == node.extended) c.fail(nd["id"], key + ".id", "duplicate CAN id");
      }
      b.can_nodes.push_back(std::move(node));
    }
    bool any_counter = false, all_counter = true;
    for (const auto& nd : b.can_nodes) {
      any_counter = any_counter || nd.counter.has_value();
      all_counter = all_counter && nd.counter.has_value();
      for (const auto& s : nd.signals) targets.push_back(&*s.target);
    }
    if (any_counter != all_counter) c.fail(n["nodes"], "backend.nodes", "either every node has a counter or none");
    if (b.sync && !all_counter) c.fail(n["sync"], "backend.sync", "SYNC needs a counter signal in every node");
    check_coverage(c, n, cfg, targets);
  }
}

void parse_socket(const Ctx& c, const YAML::Node& n, SocketConfig& s) {
  c.check_keys(n, "socket", {"path", "mode", "group", "max_clients"});
  if (n["path"]) s.path = c.path(n["path"], "socket.path");
  if (n["mode"]) {
    const std::string m = c.str(n["mode"], "socket.mode");
    size_t used = 0;
    unsigned long v = 0;
    try {
      v = std::stoul(m, &used, 8);
    } catch (const std::exception&) {
      used = 0;
    }
    if (used != m.size() || m.empty() || v > 0777)
      c.fail(n["mode"], "socket.mode", "'" + m + "' is not an octal mode such as \"0660\"");
    s.mode = static_cast<unsigned>(v);
  }
  if (n["group"]) s.group = c.str(n["group"], "socket.group");
  if (n["max_clients"]) {
    s.max_clients = c.integer_as<int>(n["max_clients"], "socket.max_clients", 1, 4096);
  }
}

void parse_realtime(const Ctx& c, const YAML::Node& n, RealtimeConfig& r) {
  c.check_keys(n, "realtime", {"priority", "cpu", "mlockall"});
  if (n["priority"]) {
    r.priority = c.integer_as<int>(n["priority"], "realtime.priority", 0, 99);
  }
  if (n["cpu"]) {
    r.cpu = c.integer_as<int>(n["cpu"], "realtime.cpu", -1, 1023);
  }
  if (n["mlockall"]) r.mlockall = c.boolean(n["mlockall"], "realtime.mlockall");
}

void parse_health(const Ctx& c, const YAML::Node& n, HealthConfig& h) {
  c.check_keys(n, "health",
               {"max_abs", "full_scale", "clip_samples", "stuck_samples", "recover_samples", "nis_window", "nis_limit",
                "offset_limit"});
  const auto count = [&](const char* k, long lo, long hi, int& out) {
    if (!n[k]) return;
    const std::string key = std::string("health.") + k;
    out = c.integer_as<int>(n[k], key, lo, hi);
  };
  if (n["max_abs"]) h.max_abs = c.positive(n["max_abs"], "health.max_abs");
  if (n["full_scale"]) h.full_scale = c.non_negative(n["full_scale"], "health.full_scale");
  count("clip_samples", 1, 1000000, h.clip_samples);
  count("stuck_samples", 0, 1000000, h.stuck_samples);
  count("recover_samples", 1, 1000000, h.recover_samples);
  count("nis_window", 0, 1024, h.nis_window);
  if (n["nis_limit"]) h.nis_limit = c.positive(n["nis_limit"], "health.nis_limit");
  if (n["offset_limit"]) h.offset_limit = c.positive(n["offset_limit"], "health.offset_limit");
}

void parse_recording(const Ctx& c, const YAML::Node& n, RecordingConfig& r) {
  c.check_keys(n, "recording", {"path", "max_bytes", "max_files"});
  if (n["path"]) r.path = c.path(n["path"], "recording.path");
  if (n["max_bytes"]) {
    r.max_bytes = c.integer_as<std::uint64_t>(n["max_bytes"], "recording.max_bytes", 4096, kMaxRecordingBytes);
  }
  if (n["max_files"]) {
    r.max_files = c.integer_as<int>(n["max_files"], "recording.max_files", 1, 1000);
  }
}

void parse_smoothing(const Ctx& c, const YAML::Node& n, SmoothingConfig& sm) {
  c.check_keys(n, "smoothing", {"lag"});
  if (n["lag"]) {
    sm.lag = c.non_negative(n["lag"], "smoothing.lag");
    if (sm.lag > 1.0) c.fail(n["lag"], "smoothing.lag", "must be 0..1 s (0 = off)");
  }
}

// An MQTT topic level (unit) or levels (topic_prefix): no wildcards, no NUL, not empty,
// and a unit no '/' (it is one level: PREFIX/UNIT/state).
std::string topic_part(const Ctx& c, const YAML::Node& n, const std::string& key, bool levels) {
  std::string v = c.str(n, key);
  if (v.empty()) c.fail(n, key, "must not be empty");
  if (v.size() > 256) c.fail(n, key, "longer than 256 bytes");
  for (const char ch : v) {
    if (ch == '+' || ch == '#') c.fail(n, key, "'" + v + "': MQTT wildcards '+' and '#' are not allowed in a topic");
    if (ch == '\0' || ch == '\n') c.fail(n, key, "invalid character");
    if (ch == '/' && !levels) c.fail(n, key, "'" + v + "': one topic level, without '/'");
  }
  if (levels && (v.front() == '/' || v.back() == '/' || v.find("//") != std::string::npos))
    c.fail(n, key, "'" + v + "': no empty topic levels (leading, trailing or double '/')");
  return v;
}

void parse_mqtt(const Ctx& c, const YAML::Node& n, MqttConfig& m) {
  c.check_keys(n, "mqtt",
               {"host", "port", "unit", "topic_prefix", "rate", "qos", "tls", "username", "password_file",
                "keepalive"});
  if (n["host"]) {
    m.host = c.str(n["host"], "mqtt.host");
    if (m.host.empty()) c.fail(n["host"], "mqtt.host", "must not be empty");
  }
  if (n["port"]) m.port = c.integer_as<int>(n["port"], "mqtt.port", 1, 65535);
  if (n["unit"]) m.unit = topic_part(c, n["unit"], "mqtt.unit", false);
  if (n["topic_prefix"]) m.topic_prefix = topic_part(c, n["topic_prefix"], "mqtt.topic_prefix", true);
  if (n["rate"]) {
    m.rate = c.non_negative(n["rate"], "mqtt.rate");
    // The WATCH request's range (docs/protocol.md).
    if (m.rate > 100000) c.fail(n["rate"], "mqtt.rate", "must be 0..100000 Hz (0 = every state)");
  }
  if (n["qos"]) m.qos = c.integer_as<int>(n["qos"], "mqtt.qos", 0, 2);
  if (n["keepalive"]) m.keepalive = c.integer_as<int>(n["keepalive"], "mqtt.keepalive", 5, 65535);
  if (n["username"]) {
    m.username = c.str(n["username"], "mqtt.username");
    if (m.username.empty()) c.fail(n["username"], "mqtt.username", "must not be empty (leave it out for none)");
  }
  if (n["password_file"]) {
    m.password_file = c.path(n["password_file"], "mqtt.password_file");
    if (m.username.empty()) c.fail(n["password_file"], "mqtt.password_file", "needs mqtt.username");
  }
  if (const YAML::Node t = n["tls"]) {
    c.check_keys(t, "mqtt.tls", {"ca", "cert", "key"});
    MqttTlsConfig tls;
    if (!t["ca"]) c.fail(t, "mqtt.tls.ca", "missing (the CA certificate the broker's is checked against)");
    tls.ca = c.path(t["ca"], "mqtt.tls.ca");
    if (t["cert"]) tls.cert = c.path(t["cert"], "mqtt.tls.cert");
    if (t["key"]) tls.key = c.path(t["key"], "mqtt.tls.key");
    if (tls.cert.empty() != tls.key.empty())
      c.fail(t, tls.cert.empty() ? "mqtt.tls.cert" : "mqtt.tls.key", "cert and key go together");
    m.tls = tls;
  }
}

}  // namespace

Config parse_config(const std::string& text, const std::string& name) {
  if (text.size() > kMaxConfigBytes) {
    throw ConfigError(name + ": " + std::to_string(text.size()) + " bytes: a config is at most " +
                      std::to_string(kMaxConfigBytes) + " bytes");
  }
  YAML::Node root;
  try {
    root = YAML::Load(text);
  } catch (const YAML::Exception& e) {
    std::ostringstream m;
    m << name << ':' << e.mark.line + 1 << ':' << e.mark.column + 1 << ": YAML syntax error: " << e.msg;
    throw ConfigError(m.str());
  }
  const Ctx c(name);
  Config cfg;
  cfg.path = name;
  if (!root.IsDefined() || root.IsNull()) throw ConfigError(name + ": empty config (need at least 'sensors:')");
  try {
    c.check_keys(root, "",
                 {"sensors", "calibration", "filter", "backend", "socket", "realtime", "recording", "log_level",
                  "health", "smoothing", "mqtt"});
    parse_sensors(c, root["sensors"], cfg);
    if (root["calibration"]) parse_calibration(c, root["calibration"], cfg);
    if (root["filter"]) parse_filter(c, root["filter"], cfg.filter);
    if (root["health"]) parse_health(c, root["health"], cfg.health);
    if (root["backend"]) parse_backend(c, root["backend"], cfg);
    if (root["socket"]) parse_socket(c, root["socket"], cfg.socket);
    if (root["realtime"]) parse_realtime(c, root["realtime"], cfg.realtime);
    if (root["recording"]) parse_recording(c, root["recording"], cfg.recording);
    if (root["smoothing"]) parse_smoothing(c, root["smoothing"], cfg.smoothing);
    if (root["mqtt"]) parse_mqtt(c, root["mqtt"], cfg.mqtt);
    if (root["log_level"]) {
      cfg.log_level = c.str(root["log_level"], "log_level");
      static const std::set<std::string> kLevels{"trace", "debug", "info", "warn", "error", "critical", "off"};
      if (!kLevels.count(cfg.log_level))
        c.fail(root["log_level"], "log_level", "must be one of trace, debug, info, warn, error, critical, off");
    }
  } catch (const YAML::Exception& e) {
    std::ostringstream m;
    m << name << ':' << e.mark.line + 1 << ':' << e.mark.column + 1 << ": " << e.msg;
    throw ConfigError(m.str());
  }
  if (cfg.sensors.size() < static_cast<size_t>(kZDim)) {
    throw ConfigError(name + ": key 'sensors': at least 12 sensors are needed, got " +
                      std::to_string(cfg.sensors.size()));
  }
  return cfg;
}

Config load_config(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw ConfigError(path + ": cannot open config: " + std::string(std::strerror(errno)));
  // At most one byte more than the limit is read, so a huge file is refused at once.
  std::string text(kMaxConfigBytes + 1, '\0');
  in.read(text.data(), static_cast<std::streamsize>(text.size()));
  if (in.bad()) throw ConfigError(path + ": read error");
  text.resize(static_cast<std::size_t>(in.gcount()));
  return parse_config(text, path);
}

Model build_model(const Config& cfg) {
  try {
    if (cfg.calibration) return Model(cfg.sensors, cfg.calibration->A, cfg.calibration->offset);
    return Model(cfg.sensors);
  } catch (const ModelError& e) {
    throw ConfigError(cfg.path + ": " + (cfg.calibration ? "key 'calibration': " : "key 'sensors': ") + e.what());
  }
}

std::vector<std::string> sensor_names(const Config& cfg) {
  std::vector<std::string> out;
  out.reserve(cfg.sensors.size());
  for (const auto& s : cfg.sensors) out.push_back(s.name);
  return out;
}

}  // namespace gfimu
