#include "daemon/protocol.hpp"

#include "base/shortest.hpp"
#include "daemon/engine.hpp"
#include "estimation/estimator.hpp"
#include "estimation/orientation.hpp"

#include <algorithm>
#include <array>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <optional>

namespace gfimu::daemon {

namespace {

// A strict reader for the one shape requests take: a flat JSON object whose values are
// strings, numbers, booleans or null. Nested values are refused rather than skipped, so a
// typo never turns into a silently ignored option.
class FlatJson {
 public:
  struct Value {
    enum class Type { kString, kNumber, kBool, kNull } type = Type::kNull;
    std::string s;
    double d = 0.0;
    bool b = false;
  };

  explicit FlatJson(std::string_view in) : in_(in) {}

  // Calls on_member(key, value) for each member; returns an error text or empty.
  template <typename F>
  std::string parse(F&& on_member) {
    ws();
    if (!eat('{')) return R"(expected a JSON object such as {"class":"POLL"})";
    ws();
    if (eat('}')) return end();
    for (;;) {
      ws();
      std::string key;
      if (!string(key)) return err_.empty() ? "expected a member name" : err_;
      ws();
      if (!eat(':')) return "expected ':' after \"" + key + "\"";
      ws();
      Value v;
      if (!value(v)) return err_.empty() ? "bad value for \"" + key + "\"" : err_;
      if (std::string e = on_member(key, v); !e.empty()) return e;
      ws();
      if (eat(',')) continue;
      if (eat('}')) return end();
      return "expected ',' or '}'";
    }
  }

 private:
  std::string end() {
    ws();
    return pos_ == in_.size() ? std::string() : "trailing characters after the object";
  }
  void ws() {
    while (pos_ < in_.size() && (in_[pos_] == ' ' || in_[pos_] == '\t' || in_[pos_] == '\r' || in_[pos_] == '\n'))
      ++pos_;
  }
  bool eat(char c) {
    if (pos_ < in_.size() && in_[pos_] == c) {
      ++pos_;
      return true;
    }
    return false;
  }
  bool literal(std::string_view w) {
    if (in_.substr(pos_, w.size()) != w) return false;
    pos_ += w.size();
    return true;
  }
  bool string(std::string& out) {
    if (!eat('"')) return false;
    while (pos_ < in_.size()) {
      const char c = in_[pos_++];
      if (c == '"') return true;
      if (static_cast<unsigned char>(c) < 0x20) {
        err_ = "control character in a string";
        return false;
      }
      if (c != '\\') {
        out.push_back(c);
        continue;
      }
      if (pos_ >= in_.size()) break;
      const char e = in_[pos_++];
      switch (e) {
        case '"': out.push_back('"'); break;
        case '\\': out.push_back('\\'); break;
        case '/': out.push_back('/'); break;
        case 'b': out.push_back('\b'); break;
        case 'f': out.push_back('\f'); break;
        case 'n': out.push_back('\n'); break;
        case 'r': out.push_back('\r'); break;
        case 't': out.push_back('\t'); break;
        case 'u': {
          // Request keys and values are ASCII; \u escapes are accepted only for ASCII.
          unsigned code = 0;
          if (pos_ + 4 > in_.size()) break;
          const auto r = std::from_chars(in_.data() + pos_, in_.data() + pos_ + 4, code, 16);
          if (r.ptr != in_.data() + pos_ + 4 || code > 0x7f) {
            err_ = "only ASCII \\u escapes are supported";
            return false;
          }
          pos_ += 4;
          out.push_back(static_cast<char>(code));
          break;
        }
        default: err_ = "bad escape in a string"; return false;
      }
    }
    err_ = "unterminated string";
    return false;
  }
  bool value(Value& v) {
    if (pos_ >= in_.size()) return false;
    const char c = in_[pos_];
    if (c == '"') {
      v.type = Value::Type::kString;
      return string(v.s);
    }
    if (c == '{' || c == '[') {
      err_ = "nested objects and arrays are not accepted in requests";
      return false;
    }
    if (literal("true")) {
      v.type = Value::Type::kBool;
      v.b = true;
      return true;
    }
    if (literal("false")) {
      v.type = Value::Type::kBool;
      v.b = false;
      return true;
    }
    if (literal("null")) {
      v.type = Value::Type::kNull;
      return true;
    }
    // JSON numbers: from_chars accepts a superset minus a leading '+', which JSON
    // forbids as well.
    const char* b = in_.data() + pos_;
    const char* e = in_.data() + in_.size();
    const auto r = std::from_chars(b, e, v.d);
    if (r.ec != std::errc() || r.ptr == b || !std::isfinite(v.d)) return false;
    pos_ += static_cast<std::size_t>(r.ptr - b);
    v.type = Value::Type::kNumber;
    return true;
  }

  std::string_view in_;
  std::size_t pos_ = 0;
  std::string err_;
};

}  // namespace

Request parse_request(std::string_view line) {
  if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
  Request req;
  std::optional<std::string> cls;
  std::optional<bool> enable;
  std::optional<double> rate;
  std::optional<bool> raw;
  FlatJson parser(line);
  std::string err = parser.parse([&](const std::string& key, const FlatJson::Value& v) -> std::string {
    using T = FlatJson::Value::Type;
    if (key == "class") {
      if (v.type != T::kString) return "\"class\" must be a string";
      cls = v.s;
    } else if (key == "enable") {
      if (v.type != T::kBool) return "\"enable\" must be true or false";
      enable = v.b;
    } else if (key == "rate") {
      if (v.type != T::kNumber) return "\"rate\" must be a number (Hz)";
      if (!(v.d >= 0.0) || v.d > kMaxWatchRate) return "\"rate\" must be 0..100000 Hz (0 = every sample)";
      rate = v.d;
    } else if (key == "raw") {
      if (v.type != T::kBool) return "\"raw\" must be true or false";
      raw = v.b;
    } else {
      return "unknown member \"" + key + "\"";
    }
    return {};
  });
  if (err.empty() && !cls) err = "missing \"class\"";
  if (err.empty()) {
    using K = Request::Kind;
    const bool watch = *cls == "WATCH";
    if ((enable || rate || raw) && !watch) {
      err = R"("enable", "rate" and "raw" apply to WATCH only)";
    } else if (*cls == "POLL") {
      req.kind = K::kPoll;
    } else if (watch) {
      req.kind = K::kWatch;
      req.enable = enable.value_or(true);
      req.rate = rate.value_or(0.0);
      req.raw = raw.value_or(false);
    } else if (*cls == "STATUS") {
      req.kind = K::kStatus;
    } else if (*cls == "CONFIG") {
      req.kind = K::kConfig;
    } else if (*cls == "VERSION") {
      req.kind = K::kVersion;
    } else if (*cls == "SHM") {
      req.kind = K::kShm;
    } else {
      err = "unknown class \"" + *cls + "\" (requests: POLL, WATCH, STATUS, CONFIG, VERSION, SHM)";
    }
  }
  if (!err.empty()) {
    req.kind = Request::Kind::kInvalid;
    req.error = std::move(err);
  }
  return req;
}

namespace {

// Writes one JSON value member by member: the separators, keys and nesting are here, every
// number goes through append_json_number (null when not finite) and every text through
// append_json_string (escaped, bounded). Keys given as const char* are the protocol's own
// names and written as they are.
class JsonWriter {
 public:
  explicit JsonWriter(std::string& out) : out_(out) {}

  JsonWriter& object(const char* key = nullptr) { return open(key, '{'); }
  JsonWriter& array(const char* key = nullptr) { return open(key, '['); }
  JsonWriter& end_object() { return close('}'); }
  JsonWriter& end_array() { return close(']'); }
  // The end of a reply: one object, one line.
  void end_line() {
    close('}');
    out_ += '\n';
  }

  JsonWriter& number(const char* key, double v) {
    member(key);
    append_json_number(out_, v);
    return *this;
  }
  JsonWriter& numbers(const char* key, const double* v, int n) {
    array(key);
    for (int i = 0; i < n; ++i) number(nullptr, v[i]);
    return end_array();
  }
  JsonWriter& count(const char* key, std::uint64_t v) {
    member(key);
    char buf[24];
    out_.append(buf, std::to_chars(buf, buf + sizeof buf, v).ptr);
    return *this;
  }
  // A member whose name is data (a backend counter's): escaped like any text.
  JsonWriter& count(std::string_view name, std::uint64_t v) {
    member(nullptr);
    append_json_string(out_, name);
    out_ += ':';
    first_ = true;  // the value follows its key without a separator
    return count(nullptr, v);
  }
  // The value of a member whose name was written as data (text(nullptr, name)).
  JsonWriter& raw_value(double v) {
    out_ += ':';
    append_json_number(out_, v);
    return *this;
  }
  JsonWriter& text(const char* key, std::string_view v, std::size_t max_bytes = SIZE_MAX) {
    member(key);
    append_json_string(out_, v, max_bytes);
    return *this;
  }
  JsonWriter& boolean(const char* key, bool v) {
    member(key);
    out_ += v ? "true" : "false";
    return *this;
  }
  JsonWriter& null(const char* key) {
    member(key);
    out_ += "null";
    return *this;
  }

 private:
  void member(const char* key) {
    if (!first_) out_ += ',';
    first_ = false;
    if (key) {
      out_ += '"';
      out_ += key;
      out_ += "\":";
    }
  }
  JsonWriter& open(const char* key, char c) {
    member(key);
    out_ += c;
    first_ = true;
    return *this;
  }
  JsonWriter& close(char c) {
    out_ += c;
    first_ = false;
    return *this;
  }

  std::string& out_;
  bool first_ = true;  // no member yet in the innermost object or array
};

// "a", "w", "dw" and their "_std" members of a state in the published order [a, w, dw].
void state_vectors(JsonWriter& w, const std::array<double, 9>& x, const std::array<double, 9>& sd) {
  w.numbers("a", x.data(), 3).numbers("w", x.data() + 3, 3).numbers("dw", x.data() + 6, 3);
  w.numbers("a_std", sd.data(), 3).numbers("w_std", sd.data() + 3, 3).numbers("dw_std", sd.data() + 6, 3);
}

// Names of the set bits of flags ("initialising", "reset", "repaired", "time_fault", ...).
void flag_names(JsonWriter& w, std::uint32_t flags) {
  static constexpr struct {
    std::uint32_t bit;
    const char* name;
  } kNames[] = {{kFlagInitialising, "initialising"},
                {kFlagReset, "reset"},
                {kFlagRepaired, "repaired"},
                {kFlagTimeFault, "time_fault"},
                {kFlagInvalid, "invalid"},
                {kFlagSensorFault, "sensor_fault"},
                {kFlagDiverged, "diverged"},
                {kFlagLowRate, "low_rate"},
                {kFlagDegraded, "degraded"},
                {kFlagStale, "stale"},
                {kFlagStill, "still"}};
  w.array("flags");
  for (const auto& n : kNames) {
    if (flags & n.bit) w.text(nullptr, n.name);
  }
  w.end_array();
}

// The names of the sensors whose bit is set in mask, as a JSON array (each bounded to tm).
void sensor_names(JsonWriter& w, const char* key, const std::vector<std::string>& names, std::uint64_t mask,
                  std::size_t tm) {
  w.array(key);
  for (std::size_t i = 0; i < names.size() && i < 64; ++i) {
    if ((mask >> i) & 1u) w.text(nullptr, names[i], tm);
  }
  w.end_array();
}

const char* recording_state_name(RecorderStatus::State s) {
  switch (s) {
    case RecorderStatus::State::kRecording: return "recording";
    case RecorderStatus::State::kDiskFull: return "disk_full";
    case RecorderStatus::State::kError: return "error";
    case RecorderStatus::State::kStopped: break;
  }
  return "stopped";
}

// "timing_window" and "timing": per node, when its readings were taken after the sample's
// t (Sample::offset) over the last window: mean, standard deviation, spread (max - min).
void timing_members(JsonWriter& w, const StatusReport& r, std::size_t tm) {
  const auto n = std::min<std::size_t>(r.nodes.size(), static_cast<std::size_t>(std::max(r.timing.nodes, 0)));
  w.number("timing_window", r.timing.window).array("timing");
  for (std::size_t k = 0; k < n; ++k) {
    const hal::NodeInfo& node = r.nodes[k];
    const hal::NodeTiming& t = r.timing.node[k];
    w.object().text("node", node.name, tm).array("channels");
    for (const int c : node.channels) {
      const auto i = static_cast<std::size_t>(c);
      if (c >= 0 && i < r.sensors.size()) {
        w.text(nullptr, r.sensors[i], tm);
      } else {
        w.text(nullptr, std::to_string(c));
      }
    }
    w.end_array().count("samples", t.samples);
    if (t.samples == 0) {
      w.null("offset_mean").null("offset_std").null("offset_spread");
    } else {
      w.number("offset_mean", t.mean).number("offset_std", t.std).number("offset_spread", t.spread);
    }
    w.end_object();
  }
  w.end_array();
}

// tm: the bound of each echoed text; with_events: the events list (else only its count).
void status_body(std::string& out, const StatusReport& r, std::size_t tm, bool with_events) {
  const EstimatorHealth& h = r.health.filter;
  JsonWriter w(out);
  w.object().text("class", "STATUS").text("release", r.release).number("uptime", r.uptime);
  w.count("samples", h.samples).count("dropped", r.dropped);
  w.text("backend", r.backend, tm).text("backend_state", r.backend_state);
  // degraded: states are not live (backend stalled or failed), a sensor is faulty, or the
  // backend runs in a fallback mode (data-ready line silent, CAN link lost) and says why.
  std::string why;
  if (r.backend_down) why += "backend " + r.backend_state;
  if (h.faulty_mask)
    why += (why.empty() ? "" : "; ") + std::string("faulty sensors ") + sensor_list(r.sensors, h.faulty_mask);
  if (!r.backend_degraded.empty()) why += (why.empty() ? "" : "; ") + r.backend_degraded;
  w.text("health", !r.ready ? "starting" : why.empty() ? "ok" : "degraded", tm);
  if (!why.empty()) w.text("health_reason", why, tm);
  w.text("backend_source", r.backend_source, tm).count("backend_delivered", r.backend_delivered);
  if (!r.backend_error.empty()) w.text("backend_error", r.backend_error, tm);
  // Backend counters: dropped epochs, reconfigured chips, CAN error frames and bus-off ...
  w.object("backend_counters");
  for (const auto& [name, value] : r.backend_counters) w.count(std::string_view(name), value);
  w.end_object();
  timing_members(w, r, tm);
  // Each chip's die temperature (degC; null until read), where the backend measures them.
  w.array("chips");
  for (std::size_t k = 0; k < r.temperatures.size() && k < r.nodes.size(); ++k) {
    w.object().text("name", r.nodes[k].name, tm).number("temperature", r.temperatures[k]).end_object();
  }
  w.end_array();

  w.object("filter").count("resets", h.resets).count("cholesky_recoveries", h.cholesky_recoveries);
  w.count("time_faults", h.time_faults).count("gaps", h.gaps).count("invalid_samples", h.invalid_samples);
  w.count("out_of_range", h.out_of_range).count("divergences", h.divergences);
  w.count("sensor_faults", h.sensor_faults).count("sensor_recoveries", h.sensor_recoveries);
  w.count("align_clamped", h.align_clamped);
  w.count("stale_published", r.health.stale_published).count("nonfinite_suppressed", r.health.nonfinite_suppressed);
  // Still periods: the last still sample's t (the samples' clock), and each sensor's offset
  // change since the calibration, in model order (filter.offset_tracking; 0 while off).
  w.count("still_samples", h.still_samples);
  if (h.has_still) {
    w.number("last_still", h.last_still);
  } else {
    w.null("last_still");
  }
  w.array("offset_change");
  for (std::size_t i = 0; i < r.sensors.size() && i < h.offset_change.size(); ++i)
    w.number(nullptr, static_cast<double>(h.offset_change[i]));
  w.end_array();
  sensor_names(w, "offset_faulty_sensors", r.sensors, h.offset_fault_mask, tm);
  sensor_names(w, "faulty_sensors", r.sensors, h.faulty_mask, tm);
  sensor_names(w, "excluded_sensors", r.sensors, h.excluded_mask, tm);
  w.end_object();

  w.count("events_total", r.events_total).array("events");
  for (std::size_t i = 0; with_events && i < r.events.size(); ++i) {
    w.object().number("uptime", r.events[i].uptime).text("event", r.events[i].what, tm).end_object();
  }
  w.end_array();

  w.object("calibration").text("file", r.calibration_file, tm).text("hash", r.calibration_hash, tm);
  w.text("source", r.from_calibration ? "calibration" : "geometry", tm).count("generation", r.generation);
  w.count("reloads", r.reloads).count("reload_errors", r.reload_errors);
  if (!r.last_reload_error.empty()) w.text("last_reload_error", r.last_reload_error, tm);
  // What the last applied reload changed in the file but could not apply (a restart does).
  w.array("not_applied");
  for (std::size_t i = 0; i < r.not_applied.size() && i < kMaxNotApplied; ++i) w.text(nullptr, r.not_applied[i], tm);
  if (r.not_applied.size() > kMaxNotApplied) {
    w.text(nullptr, "... " + std::to_string(r.not_applied.size() - kMaxNotApplied) + " more");
  }
  w.end_array().end_object();

  const ServerStats& c = r.clients;
  w.count("clients", c.clients);
  w.object("client_stats").count("total", c.clients_total).count("rejected", c.clients_rejected);
  w.count("idle_closed", c.clients_idle_closed).count("accept_backoffs", c.accept_backoffs);
  w.count("overflowed", c.clients_overflowed).count("messages_dropped", c.messages_dropped);
  w.count("bad_requests", c.bad_requests).count("oversized_requests", c.oversized_requests);
  w.count("states_skipped", c.states_skipped).count("rate_limited", c.rate_limited).count("shm_handed", c.shm_handed);
  w.count("samples_skipped", c.samples_skipped);
  w.end_object();

  w.object("recording");
  if (!r.recording) {
    w.text("state", "off");
  } else {
    const RecorderStatus& rs = *r.recording;
    w.text("state", recording_state_name(rs.state)).text("path", rs.path, tm);
    w.count("samples", rs.samples).count("bytes", rs.bytes).count("rotations", rs.rotations);
    w.count("dropped", rs.dropped).count("disk_full_dropped", rs.disk_full_dropped);
    w.count("disk_full_events", rs.disk_full_events);
    if (!rs.error.empty()) w.text("error", rs.error, tm);
  }
  w.end_object();
  w.boolean("ready", r.ready).end_line();
}

}  // namespace

void format_version(std::string& out, std::string_view release) {
  JsonWriter(out)
      .object()
      .text("class", "VERSION")
      .text("release", release)
      .count("proto_major", kProtoMajor)
      .count("proto_minor", kProtoMinor)
      .end_line();
}

void format_error(std::string& out, std::string_view message) {
  JsonWriter(out).object().text("class", "ERROR").text("message", message).end_line();
}

void format_watch_ack(std::string& out, bool enable, double rate, bool raw) {
  JsonWriter(out)
      .object()
      .text("class", "WATCH")
      .boolean("enable", enable)
      .number("rate", rate)
      .boolean("raw", raw)
      .end_line();
}

void format_shm(std::string& out, std::uint32_t layout, std::size_t bytes, std::size_t slots) {
  JsonWriter(out)
      .object()
      .text("class", "SHM")
      .count("layout", layout)
      .count("bytes", bytes)
      .count("slots", slots)
      .end_line();
}

void format_state(std::string& out, const PublishedState& s) {
  JsonWriter w(out);
  w.object().text("class", "STATE").count("seq", s.seq).number("t", s.t);
  state_vectors(w, s.x, s.sd);
  flag_names(w, s.flags);
  w.count("flag_bits", s.flags).number("nis", s.nis);
  w.numbers("sign_conf", s.sign_conf.data(), 3).numbers("q", s.q.data(), 4);
  // Roll, pitch, yaw from q here, on the socket thread (or a shared-memory reader's).
  const Vec3 rpy = rpy_from_q(Eigen::Vector4d(s.q[0], s.q[1], s.q[2], s.q[3]));
  w.numbers("rpy", rpy.data(), 3).number("yaw_std", s.yaw_std);
  // Monotonic times (s) of arrival and publication, for latency measurement on the host.
  w.number("rx_mono", static_cast<double>(s.rx_ns) * 1e-9).number("pub_mono", static_cast<double>(s.pub_ns) * 1e-9);
  // The sample's instant on CLOCK_REALTIME (docs/protocol.md, "Clocks").
  w.number("t_real", s.t_real);
  // Last, so that the top-level members come first for simple readers (gfimuctl --csv).
  if (s.smoothing) {
    const PublishedSmoothed& m = s.smoothed;
    if (!m.valid) {
      w.null("smoothed");
    } else {
      w.object("smoothed").count("seq", m.seq).number("t", m.t);
      state_vectors(w, m.x, m.sd);
      w.end_object();
    }
  }
  w.end_line();
}

void format_sample(std::string& out, const PublishedSample& s, const std::vector<std::string>& nodes) {
  JsonWriter w(out);
  w.object().text("class", "SAMPLE").count("seq", s.seq).number("t", s.t).number("t_real", s.t_real);
  const int n = std::clamp(s.n, 0, hal::kMaxChannels);
  w.numbers("y", s.y.data(), n).numbers("delay", s.offset.data(), n).array("fault");
  for (int i = 0; i < n; ++i) w.boolean(nullptr, i < 64 && ((s.fault_mask >> i) & 1u) != 0);
  w.end_array().object("temperature");
  for (std::size_t k = 0; k < nodes.size() && k < s.temperature.size(); ++k) {
    if (std::isfinite(s.temperature[k])) {
      w.text(nullptr, nodes[k], kMaxEchoBytes);
      w.raw_value(static_cast<double>(s.temperature[k]));
    }
  }
  w.end_object().end_line();
}

std::string sensor_list(const std::vector<std::string>& names, std::uint64_t mask) {
  std::string out;
  for (std::size_t i = 0; i < names.size() && i < 64; ++i) {
    if (!((mask >> i) & 1u)) continue;
    if (!out.empty()) out += ',';
    out += names[i];
  }
  return out;
}

namespace {
// A reader for the one shape format_status writes "timing" in: an array of flat objects
// whose values are strings, numbers, null or arrays of strings.
class TimingReader {
 public:
  explicit TimingReader(std::string_view s) : s_(s) {}
  bool eat(char c) {
    skip();
    if (i_ < s_.size() && s_[i_] == c) {
      ++i_;
      return true;
    }
    return false;
  }
  bool peek(char c) {
    skip();
    return i_ < s_.size() && s_[i_] == c;
  }
  std::optional<std::string> str() {
    if (!eat('"')) return std::nullopt;
    std::string out;
    while (i_ < s_.size() && s_[i_] != '"') {
      char c = s_[i_++];
      if (c == '\\' && i_ < s_.size()) {
        const char e = s_[i_++];
        switch (e) {
          case 'n': c = '\n'; break;
          case 't': c = '\t'; break;
          case 'u':  // kept as written: only names are read here, for display
            out += "\\u";
            continue;
          default: c = e;
        }
      }
      out += c;
    }
    if (!eat('"')) return std::nullopt;
    return out;
  }
  // A number or null (nullopt in *v); false when neither.
  bool number(std::optional<double>* v) {
    skip();
    if (s_.substr(i_, 4) == "null") {
      i_ += 4;
      v->reset();
      return true;
    }
    double d = 0;
    const auto [p, ec] = std::from_chars(s_.data() + i_, s_.data() + s_.size(), d);
    if (ec != std::errc()) return false;
    i_ = static_cast<std::size_t>(p - s_.data());
    *v = d;
    return true;
  }

 private:
  void skip() {
    while (i_ < s_.size() && (s_[i_] == ' ' || s_[i_] == '\t' || s_[i_] == '\n' || s_[i_] == '\r')) ++i_;
  }
  std::string_view s_;
  std::size_t i_ = 0;
};

std::optional<TimingRow> timing_row(TimingReader& in) {
  if (!in.eat('{')) return std::nullopt;
  TimingRow row;
  if (in.eat('}')) return row;
  do {
    const auto key = in.str();
    if (!key || !in.eat(':')) return std::nullopt;
    if (*key == "node") {
      const auto v = in.str();
      if (!v) return std::nullopt;
      row.node = *v;
    } else if (*key == "channels") {
      if (!in.eat('[')) return std::nullopt;
      if (!in.eat(']')) {
        do {
          const auto v = in.str();
          if (!v) return std::nullopt;
          row.channels.push_back(*v);
        } while (in.eat(','));
        if (!in.eat(']')) return std::nullopt;
      }
    } else {
      std::optional<double> v;
      if (!in.number(&v)) return std::nullopt;
      if (*key == "samples") row.samples = v ? static_cast<std::uint64_t>(std::max(0.0, *v)) : 0;
      if (*key == "offset_mean") row.mean = v;
      if (*key == "offset_std") row.std = v;
      if (*key == "offset_spread") row.spread = v;
    }
  } while (in.eat(','));
  if (!in.eat('}')) return std::nullopt;
  return row;
}
}  // namespace

std::optional<std::vector<TimingRow>> parse_status_timing(std::string_view status, double* window) {
  if (window) {
    *window = 0.0;
    constexpr std::string_view kWindow = "\"timing_window\":";
    if (const auto at = status.find(kWindow); at != std::string_view::npos) {
      TimingReader w(status.substr(at + kWindow.size()));
      std::optional<double> v;
      if (w.number(&v) && v) *window = *v;
    }
  }
  constexpr std::string_view kKey = "\"timing\":";
  const auto at = status.find(kKey);
  if (at == std::string_view::npos) return std::nullopt;
  TimingReader in(status.substr(at + kKey.size()));
  if (!in.eat('[')) return std::nullopt;
  std::vector<TimingRow> rows;
  if (in.eat(']')) return rows;
  do {
    auto row = timing_row(in);
    if (!row) return std::nullopt;
    rows.push_back(std::move(*row));
  } while (in.eat(','));
  if (!in.eat(']')) return std::nullopt;
  return rows;
}

std::string format_timing_table(const std::vector<TimingRow>& rows, double window) {
  std::vector<std::array<std::string, 6>> cells;
  cells.push_back({"node", "channels", "samples", "mean [us]", "std [us]", "spread [us]"});
  const auto us = [](const std::optional<double>& v) {
    if (!v) return std::string("-");
    char b[32];
    std::snprintf(b, sizeof b, "%.1f", *v * 1e6);
    return std::string(b);
  };
  for (const auto& r : rows) {
    std::string c;
    for (const auto& ch : r.channels) c += (c.empty() ? "" : ",") + ch;
    cells.push_back({r.node, c, std::to_string(r.samples), us(r.mean), us(r.std), us(r.spread)});
  }
  std::array<std::size_t, 6> width{};
  for (const auto& row : cells) {
    for (std::size_t i = 0; i < row.size(); ++i) width[i] = std::max(width[i], row[i].size());
  }
  std::string out;
  for (const auto& row : cells) {
    for (std::size_t i = 0; i < row.size(); ++i) {
      const std::string pad(width[i] - row[i].size(), ' ');
      if (i > 0) out += "  ";
      out += i < 2 ? row[i] + pad : pad + row[i];  // text left, numbers right
    }
    while (!out.empty() && out.back() == ' ') out.pop_back();
    out += '\n';
  }
  char line[160];
  std::snprintf(line, sizeof line,
                "(when each node's readings were taken after the sample's t, over the last %.1f s)\n", window);
  out += line;
  return out;
}

std::optional<std::vector<ChipRow>> parse_status_chips(std::string_view status) {
  constexpr std::string_view kKey = "\"chips\":";
  const auto at = status.find(kKey);
  if (at == std::string_view::npos) return std::nullopt;
  TimingReader in(status.substr(at + kKey.size()));
  if (!in.eat('[')) return std::nullopt;
  std::vector<ChipRow> rows;
  if (in.eat(']')) return rows;
  do {
    if (!in.eat('{')) return std::nullopt;
    ChipRow row;
    if (!in.peek('}')) {
      do {
        const auto key = in.str();
        if (!key || !in.eat(':')) return std::nullopt;
        if (*key == "name") {
          const auto v = in.str();
          if (!v) return std::nullopt;
          row.name = *v;
        } else {
          std::optional<double> v;
          if (!in.number(&v)) return std::nullopt;
          if (*key == "temperature") row.temperature = v;
        }
      } while (in.eat(','));
    }
    if (!in.eat('}')) return std::nullopt;
    rows.push_back(std::move(row));
  } while (in.eat(','));
  if (!in.eat(']')) return std::nullopt;
  return rows;
}

void format_status(std::string& out, const StatusReport& r) {
  const std::size_t start = out.size();
  status_body(out, r, kMaxEchoBytes, true);
  if (out.size() - start <= kMaxStatusBytes) return;
  out.resize(start);
  status_body(out, r, 32, false);
  if (out.size() - start <= kMaxStatusBytes) return;
  out.resize(start);
  JsonWriter w(out);
  w.object().text("class", "STATUS").text("release", r.release).count("samples", r.health.filter.samples);
  w.count("dropped", r.dropped).text("backend_state", r.backend_state).boolean("shortened", true);
  w.boolean("ready", r.ready).end_line();
}

void format_config(std::string& out, const Engine& e, const hal::BackendConfig& backend) {
  const Model& m = e.model;
  JsonWriter w(out);
  w.object().text("class", "CONFIG").text("file", e.file).count("n", static_cast<std::uint64_t>(m.size()));
  w.array("sensors");
  for (std::size_t i = 0; i < m.sensors().size(); ++i) {
    const Sensor& s = m.sensors()[i];
    w.object().text("name", s.name).numbers("position", s.position.data(), 3).numbers("axis", s.axis.data(), 3);
    w.number("noise_std", s.noise_std).number("offset", m.offset()(static_cast<Eigen::Index>(i)));
    w.number("delay", s.delay).end_object();
  }
  w.end_array();
  w.object("calibration").text("source", m.from_calibration() ? "calibration" : "geometry").text("hash", e.hash);
  w.number("condition_number", m.condition_number()).count("generation", e.generation).array("A");
  for (Eigen::Index i = 0; i < m.A().rows(); ++i) {
    w.array();
    for (Eigen::Index j = 0; j < m.A().cols(); ++j) w.number(nullptr, m.A()(i, j));
    w.end_array();
  }
  w.end_array().end_object();
  const FilterConfig& f = e.filter;
  w.object("filter").number("alpha", f.alpha).number("beta", f.beta).number("kappa", f.kappa);
  w.number("q_a_B", f.q_a).number("q_w", f.q_w).number("q_dw", f.q_dw);
  w.number("max_gap", f.max_gap).number("settle_time", f.settle_time).boolean("align", f.align).end_object();
  w.object("smoothing").number("lag", e.smoothing_lag).end_object();
  w.object("backend").text("type", backend.type).text("file", backend.file).number("speed", backend.speed);
  w.boolean("loop", backend.loop);
  if (backend.type == "spi" || backend.type == "i2c") {
    const char* sync = backend.chip_sync == hal::ChipSync::kInternal   ? "internal"
                       : backend.chip_sync == hal::ChipSync::kExternal ? "external"
                                                                       : "external_interpolated";
    w.text("sync", sync).boolean("ext_clk", backend.ext_clk);
  }
  w.end_object();
  w.end_line();
}

bool state_is_finite(const PublishedState& s) {
  if (!std::isfinite(s.t) || !std::isfinite(s.nis)) return false;
  for (std::size_t i = 0; i < 9; ++i) {
    if (!std::isfinite(s.x[i]) || !std::isfinite(s.sd[i])) return false;
  }
  return true;
}

}  // namespace gfimu::daemon
