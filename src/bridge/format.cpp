#include "bridge/format.hpp"

#include "daemon/client.hpp"
#include "daemon/protocol.hpp"

#include <sys/stat.h>

#include <algorithm>
#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <limits>

namespace gfimu::bridge {

Topics make_topics(std::string_view prefix, std::string_view unit) {
  std::string base(prefix);
  base += '/';
  base += unit;
  base += '/';
  return {base + "state", base + "imu", base + "status"};
}

namespace {
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// Where the value of top-level member `key` starts, or npos. STATE's nested "smoothed"
// object is its last member, so the first match of a key is the top-level one.
std::size_t member(std::string_view line, std::string_view key) {
  std::string pat;
  pat.reserve(key.size() + 3);
  pat += '"';
  pat += key;
  pat += "\":";
  const std::size_t p = line.find(pat);
  return p == std::string_view::npos ? p : p + pat.size();
}

// One number at line[pos...], advancing pos; null (a non-finite number) reads as NaN.
bool number_at(std::string_view line, std::size_t& pos, double& out) {
  if (line.substr(pos, 4) == "null") {
    out = kNaN;
    pos += 4;
    return true;
  }
  const char* b = line.data() + pos;
  const auto r = std::from_chars(b, line.data() + line.size(), out);
  if (r.ec != std::errc()) return false;
  pos += static_cast<std::size_t>(r.ptr - b);
  return true;
}

bool scalar(std::string_view line, std::string_view key, double& out) {
  std::size_t p = member(line, key);
  return p != std::string_view::npos && number_at(line, p, out);
}

template <std::size_t N>
bool array(std::string_view line, std::string_view key, std::array<double, N>& out) {
  std::size_t p = member(line, key);
  if (p == std::string_view::npos || p >= line.size() || line[p] != '[') return false;
  ++p;
  for (std::size_t i = 0; i < N; ++i) {
    if (i > 0) {
      if (p >= line.size() || line[p] != ',') return false;
      ++p;
    }
    if (!number_at(line, p, out[i])) return false;
  }
  return p < line.size() && line[p] == ']';
}

bool finite(const double* v, std::size_t n) {
  return std::all_of(v, v + n, [](double x) { return std::isfinite(x); });
}

void vector3(std::string& out, const char* key, const std::array<double, 3>& v) {
  out += '"';
  out += key;
  out += R"(":{"x":)";
  daemon::append_json_number(out, v[0]);
  out += ",\"y\":";
  daemon::append_json_number(out, v[1]);
  out += ",\"z\":";
  daemon::append_json_number(out, v[2]);
  out += '}';
}

// A row-major 3x3 covariance with `var` on the diagonal, or ROS's "no estimate" (-1 in
// element 0, the rest 0) when `known` is false or a variance is not finite.
void covariance(std::string& out, const char* key, const std::array<double, 3>& var, bool known) {
  known = known && finite(var.data(), 3);
  out += '"';
  out += key;
  out += "\":[";
  for (int i = 0; i < 9; ++i) {
    if (i > 0) out += ',';
    if (!known) {
      out += i == 0 ? "-1" : "0";
    } else if (i % 4 == 0) {
      daemon::append_json_number(out, var[static_cast<std::size_t>(i / 4)]);
    } else {
      out += '0';
    }
  }
  out += ']';
}

std::array<double, 3> squares(const std::array<double, 3>& sd) { return {sd[0] * sd[0], sd[1] * sd[1], sd[2] * sd[2]}; }
}  // namespace

bool parse_state(std::string_view line, StateFields& out) {
  if (daemon::message_class(line) != "STATE") return false;
  StateFields s;
  double bits = 0;
  if (!scalar(line, "t", s.t) || !array(line, "a", s.a) || !array(line, "w", s.w) || !scalar(line, "flag_bits", bits) ||
      !(bits >= 0 && bits < 4294967296.0)) {
    return false;
  }
  s.flag_bits = static_cast<std::uint32_t>(bits);
  // Optional members: absent or null, and that block of the imu has no estimate.
  if (!array(line, "a_std", s.a_std)) s.a_std.fill(kNaN);
  if (!array(line, "w_std", s.w_std)) s.w_std.fill(kNaN);
  if (!array(line, "q", s.q)) s.q.fill(kNaN);
  if (!scalar(line, "yaw_std", s.yaw_std)) s.yaw_std = kNaN;
  out = s;
  return true;
}

bool imu_json(const StateFields& s, std::string_view frame_id, std::string& out) {
  if ((s.flag_bits & kImuSkipBits) != 0 || !std::isfinite(s.t) || !finite(s.a.data(), 3) || !finite(s.w.data(), 3)) {
    return false;
  }
  // ROS builtin_interfaces/Time: whole seconds and 0..999999999 ns, also for t < 0.
  auto sec = static_cast<std::int64_t>(std::floor(s.t));
  auto nsec = static_cast<std::int64_t>(std::llround((s.t - static_cast<double>(sec)) * 1e9));
  if (nsec >= 1'000'000'000) {
    ++sec;
    nsec -= 1'000'000'000;
  }
  const bool have_q = finite(s.q.data(), 4);
  out += R"({"header":{"stamp":{"sec":)";
  out += std::to_string(sec);
  out += ",\"nanosec\":";
  out += std::to_string(nsec);
  out += "},\"frame_id\":";
  daemon::append_json_string(out, frame_id);
  out += "},\"orientation\":{";
  if (have_q) {
    // sensor_msgs/Imu orders x, y, z, w; STATE's q is [w, x, y, z].
    out += "\"x\":";
    daemon::append_json_number(out, s.q[1]);
    out += ",\"y\":";
    daemon::append_json_number(out, s.q[2]);
    out += ",\"z\":";
    daemon::append_json_number(out, s.q[3]);
    out += ",\"w\":";
    daemon::append_json_number(out, s.q[0]);
  } else {
    out += R"("x":0,"y":0,"z":0,"w":1)";
  }
  out += "},";
  covariance(out, "orientation_covariance", {0.0, 0.0, s.yaw_std * s.yaw_std}, have_q);
  out += ',';
  vector3(out, "angular_velocity", s.w);
  out += ',';
  covariance(out, "angular_velocity_covariance", squares(s.w_std), true);
  out += ',';
  vector3(out, "linear_acceleration", s.a);
  out += ',';
  covariance(out, "linear_acceleration_covariance", squares(s.a_std), true);
  out += '}';
  return true;
}

std::string watch_request(double rate) {
  std::string out = R"({"class":"WATCH","enable":true,"rate":)";
  daemon::append_json_number(out, rate > 0 && std::isfinite(rate) ? rate : 0.0);
  out += '}';
  return out;
}

double Backoff::next(double u) {
  // 2^attempt saturates long before the cap would: no overflow for any attempt count.
  const double d = std::min(cap_, base_ * std::ldexp(1.0, std::min(attempt_, 30)));
  if (attempt_ < 1000) ++attempt_;
  return d * (1.0 - jitter_ * std::clamp(u, 0.0, 1.0));
}

std::string read_password_file(const std::string& path) {
  struct stat st {};
  if (::stat(path.c_str(), &st) != 0) {
    throw BridgeError("mqtt.password_file " + path + ": " + std::strerror(errno));
  }
  if (!S_ISREG(st.st_mode)) throw BridgeError("mqtt.password_file " + path + ": not a regular file");
  if ((st.st_mode & (S_IROTH | S_IWOTH)) != 0) {
    char mode[8];
    std::snprintf(mode, sizeof mode, "%04o", static_cast<unsigned>(st.st_mode & 07777));
    throw BridgeError("mqtt.password_file " + path + ": readable or writable by others (mode " + mode +
                      "): chmod o-rw it (0600, or 0640 for the bridge's group)");
  }
  std::ifstream in(path, std::ios::binary);
  if (!in) throw BridgeError("mqtt.password_file " + path + ": cannot open: " + std::strerror(errno));
  std::string text(4097, '\0');
  in.read(text.data(), static_cast<std::streamsize>(text.size()));
  text.resize(static_cast<std::size_t>(in.gcount()));
  if (text.size() > 4096) throw BridgeError("mqtt.password_file " + path + ": over 4096 bytes");
  const std::size_t nl = text.find('\n');
  if (nl != std::string::npos) text.resize(nl);
  if (!text.empty() && text.back() == '\r') text.pop_back();
  if (text.empty()) throw BridgeError("mqtt.password_file " + path + ": empty (the password is its first line)");
  return text;
}

}  // namespace gfimu::bridge
