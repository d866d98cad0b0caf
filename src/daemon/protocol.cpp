#include "daemon/protocol.hpp"

#include "estimation/estimator.hpp"
#include "estimation/orientation.hpp"
#include "io/log_csv.hpp"

#include <algorithm>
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
    if (!eat('{')) return "expected a JSON object such as {\"class\":\"POLL\"}";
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
    while (pos_ < in_.size() && (in_[pos_] == ' ' || in_[pos_] == '\t' || in_[pos_] == '\r' || in_[pos_] == '\n')) ++pos_;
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
        default:
          err_ = "bad escape in a string";
          return false;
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
    // JSON numbers: from_chars accepts a superset minus the leading '+', which JSON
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
    } else {
      return "unknown member \"" + key + "\"";
    }
    return {};
  });
  if (err.empty() && !cls) err = "missing \"class\"";
  if (err.empty()) {
    using K = Request::Kind;
    const bool watch = *cls == "WATCH";
    if ((enable || rate) && !watch) {
      err = "\"enable\" and \"rate\" apply to WATCH only";
    } else if (*cls == "POLL") {
      req.kind = K::kPoll;
    } else if (watch) {
      req.kind = K::kWatch;
      req.enable = enable.value_or(true);
      req.rate = rate.value_or(0.0);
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

void append_json_number(std::string& out, double v) {
  if (!std::isfinite(v)) {
    out += "null";
    return;
  }
  append_number(out, v);
}

namespace {
// The length of the valid UTF-8 sequence at s[i], or 0 when the byte there does not start
// one (RFC 3629: no overlong forms, no surrogates, nothing above U+10FFFF).
std::size_t utf8_length(std::string_view s, std::size_t i) {
  const auto b = [&](std::size_t k) { return static_cast<unsigned char>(s[i + k]); };
  const auto cont = [&](std::size_t k) { return i + k < s.size() && (b(k) & 0xC0u) == 0x80u; };
  const unsigned c = b(0);
  if (c < 0x80u) return 1;
  if (c >= 0xC2u && c <= 0xDFu) return cont(1) ? 2 : 0;
  if (c >= 0xE0u && c <= 0xEFu) {
    if (!cont(1) || !cont(2)) return 0;
    if (c == 0xE0u && b(1) < 0xA0u) return 0;  // overlong
    if (c == 0xEDu && b(1) > 0x9Fu) return 0;  // UTF-16 surrogates
    return 3;
  }
  if (c >= 0xF0u && c <= 0xF4u) {
    if (!cont(1) || !cont(2) || !cont(3)) return 0;
    if (c == 0xF0u && b(1) < 0x90u) return 0;  // overlong
    if (c == 0xF4u && b(1) > 0x8Fu) return 0;  // above U+10FFFF
    return 4;
  }
  return 0;
}
}  // namespace

void append_json_string(std::string& out, std::string_view s, std::size_t max_bytes) {
  out.push_back('"');
  std::size_t i = 0;
  while (i < s.size()) {
    const std::size_t len = utf8_length(s, i);
    if (i + std::max<std::size_t>(len, 1) > max_bytes) {
      out += "\\u2026";  // an ellipsis: the value goes on
      break;
    }
    if (len == 0) {
      out += "\\ufffd";  // the replacement character, for a byte that is not UTF-8
      ++i;
      continue;
    }
    if (len > 1) {
      out.append(s.data() + i, len);
      i += len;
      continue;
    }
    const char c = s[i++];
    switch (c) {
      case '"': out += "\\\""; break;
      case '\\': out += "\\\\"; break;
      case '\n': out += "\\n"; break;
      case '\r': out += "\\r"; break;
      case '\t': out += "\\t"; break;
      default:
        if (static_cast<unsigned char>(c) < 0x20 || c == 0x7f) {
          char buf[8];
          std::snprintf(buf, sizeof buf, "\\u%04x", static_cast<unsigned>(static_cast<unsigned char>(c)));
          out += buf;
        } else {
          out.push_back(c);
        }
    }
  }
  out.push_back('"');
}

void format_version(std::string& out, std::string_view release) {
  out += "{\"class\":\"VERSION\",\"release\":";
  append_json_string(out, release);
  out += ",\"proto_major\":" + std::to_string(kProtoMajor) + ",\"proto_minor\":" + std::to_string(kProtoMinor) + "}\n";
}

void format_error(std::string& out, std::string_view message) {
  out += "{\"class\":\"ERROR\",\"message\":";
  append_json_string(out, message);
  out += "}\n";
}

void format_watch_ack(std::string& out, bool enable, double rate) {
  out += enable ? "{\"class\":\"WATCH\",\"enable\":true,\"rate\":" : "{\"class\":\"WATCH\",\"enable\":false,\"rate\":";
  append_json_number(out, rate);
  out += "}\n";
}

void format_shm(std::string& out, std::uint32_t layout, std::size_t bytes, std::size_t slots) {
  out += "{\"class\":\"SHM\",\"layout\":" + std::to_string(layout) + ",\"bytes\":" + std::to_string(bytes) +
         ",\"slots\":" + std::to_string(slots) + "}\n";
}

namespace {
void append_vec3(std::string& out, const char* key, const std::array<double, 9>& v, int at) {
  out += ",\"";
  out += key;
  out += "\":[";
  for (int i = 0; i < 3; ++i) {
    if (i) out.push_back(',');
    append_json_number(out, v[static_cast<std::size_t>(at + i)]);
  }
  out.push_back(']');
}

// "a", "w", "dw" and their "_std" members of a state in the published order [a, w, dw].
void append_state_vectors(std::string& out, const std::array<double, 9>& x, const std::array<double, 9>& sd) {
  append_vec3(out, "a", x, 0);
  append_vec3(out, "w", x, 3);
  append_vec3(out, "dw", x, 6);
  append_vec3(out, "a_std", sd, 0);
  append_vec3(out, "w_std", sd, 3);
  append_vec3(out, "dw_std", sd, 6);
}
}  // namespace

void append_flag_names(std::string& out, std::uint32_t flags) {
  static constexpr struct {
    std::uint32_t bit;
    const char* name;
  } kNames[] = {{kFlagInitialising, "initialising"}, {kFlagReset, "reset"},     {kFlagRepaired, "repaired"},
                {kFlagTimeFault, "time_fault"},     {kFlagInvalid, "invalid"}, {kFlagSensorFault, "sensor_fault"},
                {kFlagDiverged, "diverged"},        {kFlagLowRate, "low_rate"},  {kFlagDegraded, "degraded"},
                {kFlagStale, "stale"}};
  out.push_back('[');
  bool first = true;
  for (const auto& n : kNames) {
    if (!(flags & n.bit)) continue;
    if (!first) out.push_back(',');
    first = false;
    out.push_back('"');
    out += n.name;
    out.push_back('"');
  }
  out.push_back(']');
}

void format_state(std::string& out, const PublishedState& s) {
  out += "{\"class\":\"STATE\",\"seq\":";
  out += std::to_string(s.seq);
  out += ",\"t\":";
  append_json_number(out, s.t);
  append_state_vectors(out, s.x, s.sd);
  out += ",\"flags\":";
  append_flag_names(out, s.flags);
  out += ",\"flag_bits\":";
  out += std::to_string(s.flags);
  out += ",\"nis\":";
  append_json_number(out, s.nis);
  const auto array = [&out](const char* key, const double* v, int n) {
    out += ",\"";
    out += key;
    out += "\":[";
    for (int i = 0; i < n; ++i) {
      if (i) out.push_back(',');
      append_json_number(out, v[i]);
    }
    out.push_back(']');
  };
  array("sign_conf", s.sign_conf.data(), 3);
  array("q", s.q.data(), 4);
  // Roll, pitch, yaw from q here, on the socket thread (or a shared-memory reader's).
  const Vec3 rpy = rpy_from_q(Eigen::Vector4d(s.q[0], s.q[1], s.q[2], s.q[3]));
  array("rpy", rpy.data(), 3);
  out += ",\"yaw_std\":";
  append_json_number(out, s.yaw_std);
  // Monotonic times (s) of arrival and publication, for latency measurement on the host.
  out += ",\"rx_mono\":";
  append_json_number(out, static_cast<double>(s.rx_ns) * 1e-9);
  out += ",\"pub_mono\":";
  append_json_number(out, static_cast<double>(s.pub_ns) * 1e-9);
  // Last, so that the top-level members come first for simple readers (gfimuctl --csv).
  if (s.smoothing) {
    const PublishedSmoothed& m = s.smoothed;
    if (!m.valid) {
      out += ",\"smoothed\":null";
    } else {
      out += ",\"smoothed\":{\"seq\":";
      out += std::to_string(m.seq);
      out += ",\"t\":";
      append_json_number(out, m.t);
      append_state_vectors(out, m.x, m.sd);
      out.push_back('}');
    }
  }
  out += "}\n";
}

bool state_is_finite(const PublishedState& s) {
  if (!std::isfinite(s.t) || !std::isfinite(s.nis)) return false;
  for (std::size_t i = 0; i < 9; ++i) {
    if (!std::isfinite(s.x[i]) || !std::isfinite(s.sd[i])) return false;
  }
  return true;
}

std::int64_t watch_bucket(double t, double rate) {
  // The 1e-9 s guard keeps t = k/rate (which may be stored as k/rate - 1 ulp) in bucket k.
  return static_cast<std::int64_t>(std::floor((t + 1e-9) * rate));
}

}  // namespace gfimu::daemon
