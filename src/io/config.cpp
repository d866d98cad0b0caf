#include "io/config.hpp"

#include <yaml-cpp/yaml.h>

#include <cerrno>
#include <cmath>
#include <cstring>
#include <fstream>
#include <set>
#include <sstream>

namespace gfimu {

namespace {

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
    if (!YAML::convert<double>::decode(n, v) || !std::isfinite(v)) fail(n, key, "'" + n.Scalar() + "' is not a finite number");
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
  long integer(const YAML::Node& n, const std::string& key) const {
    const double v = num(n, key);
    if (v != std::floor(v)) fail(n, key, "must be an integer");
    return static_cast<long>(v);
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
    if (p.find('\0') != std::string::npos || p.find('\n') != std::string::npos) fail(n, key, "invalid character in path");
    return p;
  }
  const std::string& file() const { return file_; }

 private:
  std::string file_;
};

void parse_sensors(const Ctx& c, const YAML::Node& n, Config& cfg) {
  if (!n.IsDefined()) c.fail(n, "sensors", "missing (a list of {name, position, axis, noise_std})");
  if (!n.IsSequence()) c.fail(n, "sensors", "must be a list");
  std::set<std::string> names;
  for (size_t i = 0; i < n.size(); ++i) {
    const auto& s = n[i];
    const std::string where = "sensors[" + std::to_string(i) + "]";
    c.check_keys(s, where, {"name", "position", "axis", "noise_std"});
    for (const char* k : {"name", "position", "axis", "noise_std"}) {
      if (!s[k]) c.fail(s, where + "." + k, "missing");
    }
    Sensor sensor;
    sensor.name = c.str(s["name"], where + ".name");
    if (sensor.name.empty() || sensor.name == "t" || sensor.name.find(',') != std::string::npos) {
      c.fail(s["name"], where + ".name", "must be non-empty, not 't' and without commas");
    }
    if (!names.insert(sensor.name).second) c.fail(s["name"], where + ".name", "duplicate sensor name '" + sensor.name + "'");
    sensor.position = c.vec3(s["position"], where + ".position");
    const Vec3 ax = c.vec3(s["axis"], where + ".axis");
    if (!(ax.norm() > 1e-9)) c.fail(s["axis"], where + ".axis", "must not be the zero vector");
    sensor.axis = ax.normalized();  // normalised on load
    sensor.noise_std = c.positive(s["noise_std"], where + ".noise_std");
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

void parse_filter(const Ctx& c, const YAML::Node& n, FilterConfig& f) {
  c.check_keys(n, "filter", {"alpha", "beta", "kappa", "process_noise", "initial_std", "max_gap", "settle_time"});
  if (n["alpha"]) f.alpha = c.positive(n["alpha"], "filter.alpha");
  if (n["beta"]) f.beta = c.non_negative(n["beta"], "filter.beta");
  if (n["kappa"]) f.kappa = c.num(n["kappa"], "filter.kappa");
  if (f.alpha * f.alpha * (9.0 + f.kappa) <= 0.0) c.fail(n, "filter.kappa", "alpha^2 (9 + kappa) must be > 0");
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
}

void parse_backend(const Ctx& c, const YAML::Node& n, BackendConfig& b) {
  c.check_keys(n, "backend", {"type", "file", "speed", "loop", "timeout"});
  if (n["type"]) b.type = c.str(n["type"], "backend.type");
  if (b.type != "replay") c.fail(n["type"], "backend.type", "'" + b.type + "' is not a known backend (replay)");
  if (n["file"]) b.file = c.path(n["file"], "backend.file");
  if (b.type == "replay" && b.file.empty()) c.fail(n, "backend.file", "missing (the log CSV to replay)");
  if (n["speed"]) b.speed = c.non_negative(n["speed"], "backend.speed");
  if (n["loop"]) b.loop = c.boolean(n["loop"], "backend.loop");
  if (n["timeout"]) b.timeout = c.positive(n["timeout"], "backend.timeout");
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
    if (used != m.size() || m.empty() || v > 0777) c.fail(n["mode"], "socket.mode", "'" + m + "' is not an octal mode such as \"0660\"");
    s.mode = static_cast<unsigned>(v);
  }
  if (n["group"]) s.group = c.str(n["group"], "socket.group");
  if (n["max_clients"]) {
    const long v = c.integer(n["max_clients"], "socket.max_clients");
    if (v < 1 || v > 4096) c.fail(n["max_clients"], "socket.max_clients", "must be 1..4096");
    s.max_clients = static_cast<int>(v);
  }
}

void parse_realtime(const Ctx& c, const YAML::Node& n, RealtimeConfig& r) {
  c.check_keys(n, "realtime", {"priority", "cpu", "mlockall"});
  if (n["priority"]) {
    const long v = c.integer(n["priority"], "realtime.priority");
    if (v < 0 || v > 99) c.fail(n["priority"], "realtime.priority", "must be 0..99");
    r.priority = static_cast<int>(v);
  }
  if (n["cpu"]) {
    const long v = c.integer(n["cpu"], "realtime.cpu");
    if (v < -1 || v > 1023) c.fail(n["cpu"], "realtime.cpu", "must be -1..1023");
    r.cpu = static_cast<int>(v);
  }
  if (n["mlockall"]) r.mlockall = c.boolean(n["mlockall"], "realtime.mlockall");
}

void parse_recording(const Ctx& c, const YAML::Node& n, RecordingConfig& r) {
  c.check_keys(n, "recording", {"path", "max_bytes", "max_files"});
  if (n["path"]) r.path = c.path(n["path"], "recording.path");
  if (n["max_bytes"]) {
    const long v = c.integer(n["max_bytes"], "recording.max_bytes");
    if (v < 4096) c.fail(n["max_bytes"], "recording.max_bytes", "must be >= 4096");
    r.max_bytes = static_cast<std::uint64_t>(v);
  }
  if (n["max_files"]) {
    const long v = c.integer(n["max_files"], "recording.max_files");
    if (v < 1 || v > 1000) c.fail(n["max_files"], "recording.max_files", "must be 1..1000");
    r.max_files = static_cast<int>(v);
  }
}

}  // namespace

Config parse_config(const std::string& text, const std::string& name) {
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
    c.check_keys(root, "", {"sensors", "calibration", "filter", "backend", "socket", "realtime", "recording", "log_level"});
    parse_sensors(c, root["sensors"], cfg);
    if (root["calibration"]) parse_calibration(c, root["calibration"], cfg);
    if (root["filter"]) parse_filter(c, root["filter"], cfg.filter);
    if (root["backend"]) parse_backend(c, root["backend"], cfg.backend);
    if (root["socket"]) parse_socket(c, root["socket"], cfg.socket);
    if (root["realtime"]) parse_realtime(c, root["realtime"], cfg.realtime);
    if (root["recording"]) parse_recording(c, root["recording"], cfg.recording);
    if (root["log_level"]) {
      cfg.log_level = c.str(root["log_level"], "log_level");
      static const std::set<std::string> levels{"trace", "debug", "info", "warn", "error", "critical", "off"};
      if (!levels.count(cfg.log_level)) c.fail(root["log_level"], "log_level", "must be one of trace, debug, info, warn, error, critical, off");
    }
  } catch (const YAML::Exception& e) {
    std::ostringstream m;
    m << name << ':' << e.mark.line + 1 << ':' << e.mark.column + 1 << ": " << e.msg;
    throw ConfigError(m.str());
  }
  if (cfg.sensors.size() < static_cast<size_t>(kZDim)) {
    throw ConfigError(name + ": key 'sensors': at least 12 sensors are needed, got " + std::to_string(cfg.sensors.size()));
  }
  if (cfg.sensors.size() > 64) throw ConfigError(name + ": key 'sensors': at most 64 sensors are supported");
  return cfg;
}

Config load_config(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw ConfigError(path + ": cannot open config: " + std::string(std::strerror(errno)));
  std::stringstream ss;
  ss << in.rdbuf();
  if (in.bad()) throw ConfigError(path + ": read error");
  return parse_config(ss.str(), path);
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
