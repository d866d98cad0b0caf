#include "daemon/client.hpp"

#include "io/log_csv.hpp"

#include <poll.h>
#include <sys/socket.h>
#include <sys/un.h>

#include <algorithm>
#include <charconv>
#include <cstring>
#include <ctime>
#include <iterator>

namespace gfimu::daemon {

Client::Client(const std::string& socket_path) : path_(socket_path) {
  sockaddr_un addr{};
  addr.sun_family = AF_UNIX;
  if (path_.size() >= sizeof addr.sun_path) throw ClientError("socket path '" + path_ + "' is too long");
  std::memcpy(addr.sun_path, path_.c_str(), path_.size() + 1);
  fd_.reset(::socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0));
  if (!fd_) throw ClientError(std::string("socket: ") + std::strerror(errno));
  if (::connect(fd_.get(), reinterpret_cast<sockaddr*>(&addr), sizeof addr) != 0) {
    const int e = errno;
    std::string hint = (e == ENOENT || e == ECONNREFUSED) ? " (is gfimud running?)"
                       : e == EACCES                     ? " (is this user in the socket's group?)"
                                                         : "";
    throw ClientError("cannot connect to " + path_ + ": " + std::strerror(e) + hint);
  }
}

void Client::send_line(std::string_view line) {
  std::string msg(line);
  msg.push_back('\n');
  std::size_t off = 0;
  while (off < msg.size()) {
    const ssize_t n = ::send(fd_.get(), msg.data() + off, msg.size() - off, MSG_NOSIGNAL);
    if (n < 0) {
      if (errno == EINTR) continue;
      throw ClientError("send to " + path_ + ": " + std::strerror(errno));
    }
    off += static_cast<std::size_t>(n);
  }
}

std::optional<std::string> Client::read_line(int timeout_ms) {
  timespec start{};
  clock_gettime(CLOCK_MONOTONIC, &start);
  for (;;) {
    if (const auto nl = buf_.find('\n'); nl != std::string::npos) {
      std::string line = buf_.substr(0, nl);
      buf_.erase(0, nl + 1);
      return line;
    }
    int wait = -1;
    if (timeout_ms >= 0) {
      timespec now{};
      clock_gettime(CLOCK_MONOTONIC, &now);
      const long elapsed = (now.tv_sec - start.tv_sec) * 1000 + (now.tv_nsec - start.tv_nsec) / 1'000'000;
      if (elapsed >= timeout_ms) return std::nullopt;
      wait = timeout_ms - static_cast<int>(elapsed);
    }
    pollfd p{fd_.get(), POLLIN, 0};
    const int r = ::poll(&p, 1, wait);
    if (r < 0) {
      if (errno == EINTR) continue;
      throw ClientError(std::string("poll: ") + std::strerror(errno));
    }
    if (r == 0) return std::nullopt;
    char chunk[65536];
    const ssize_t n = ::recv(fd_.get(), chunk, sizeof chunk, 0);
    if (n < 0) {
      if (errno == EINTR) continue;
      throw ClientError("read from " + path_ + ": " + std::strerror(errno));
    }
    if (n == 0) throw ClientError("gfimud closed the connection on " + path_);
    buf_.append(chunk, static_cast<std::size_t>(n));
  }
}

std::string string_member(std::string_view line, std::string_view key) {
  const std::string pat = "\"" + std::string(key) + "\":\"";
  const auto p = line.find(pat);
  if (p == std::string_view::npos) return {};
  std::string out;
  for (std::size_t i = p + pat.size(); i < line.size(); ++i) {
    const char c = line[i];
    if (c == '"') break;
    if (c == '\\' && i + 1 < line.size()) {
      const char e = line[++i];
      out.push_back(e == 'n' ? '\n' : e == 't' ? '\t' : e);
      continue;
    }
    out.push_back(c);
  }
  return out;
}

std::string message_class(std::string_view line) { return string_member(line, "class"); }

namespace {
// The raw text of a number or number array member, for copying into CSV unchanged (the
// server already wrote shortest round-trip numbers).
std::string_view raw_member(std::string_view line, std::string_view key) {
  const std::string pat = "\"" + std::string(key) + "\":";
  const auto p = line.find(pat);
  if (p == std::string_view::npos) return {};
  std::size_t b = p + pat.size();
  std::size_t e = b;
  if (b < line.size() && line[b] == '[') {
    e = line.find(']', b);
    if (e == std::string_view::npos) return {};
    return line.substr(b + 1, e - b - 1);
  }
  while (e < line.size() && line[e] != ',' && line[e] != '}') ++e;
  return line.substr(b, e - b);
}
}  // namespace

namespace {
constexpr const char* kStateKeys[] = {"t", "seq", "a", "w", "dw", "a_std", "w_std", "dw_std", "flag_bits",
                                      "sign_conf", "q", "rpy", "yaw_std", "nis"};
constexpr const char* kSmoothedKeys[] = {"seq", "t", "a", "w", "dw", "a_std", "w_std", "dw_std"};
// The smoothed columns: s_seq, then s_ before each of the estimate's t..sd_dwz.
const std::size_t kSmoothedFields =
    2 + static_cast<std::size_t>(std::count(kEstimateStateColumns.begin(), kEstimateStateColumns.end(), ','));

// The "smoothed" object of a STATE line ("" when it is null or absent). It is the last
// member, so everything from its opening brace on belongs to it.
std::string_view smoothed_member(std::string_view line) {
  constexpr std::string_view pat = "\"smoothed\":";
  const auto p = line.find(pat);
  if (p == std::string_view::npos || p + pat.size() >= line.size() || line[p + pat.size()] != '{') return {};
  return line.substr(p + pat.size());
}

bool append_members(std::string_view obj, const char* const* keys, std::size_t n, std::string& row) {
  for (std::size_t i = 0; i < n; ++i) {
    const std::string_view v = raw_member(obj, keys[i]);
    if (v.empty()) return false;
    if (!row.empty()) row.push_back(',');
    row.append(v);
  }
  return true;
}
}  // namespace

std::string state_csv_header(bool smoothed) {
  // gfimu-replay's columns with seq after t (kEstimateColumns starts "t,").
  std::string h = "t,seq";
  h += kEstimateColumns.substr(1);
  if (smoothed) {
    h += ",s_seq";
    for (std::size_t b = 0; b < kEstimateStateColumns.size();) {
      const std::size_t e = std::min(kEstimateStateColumns.find(',', b), kEstimateStateColumns.size());
      h += ",s_";
      h += kEstimateStateColumns.substr(b, e - b);
      b = e + 1;
    }
  }
  h.push_back('\n');
  return h;
}

bool state_has_smoothed(std::string_view line) { return line.find("\"smoothed\":") != std::string_view::npos; }

bool state_csv_row(std::string_view line, std::string& out, bool smoothed) {
  if (message_class(line) != "STATE") return false;
  std::string row;
  // The top-level members all come before "smoothed", so the first match is theirs.
  if (!append_members(line, kStateKeys, std::size(kStateKeys), row)) return false;
  if (smoothed) {
    const std::string_view sm = smoothed_member(line);
    if (sm.empty()) {
      row.append(kSmoothedFields, ',');  // null or absent: empty fields
    } else {
      std::string s;
      if (!append_members(sm, kSmoothedKeys, std::size(kSmoothedKeys), s)) return false;
      row.push_back(',');
      row += s;
    }
  }
  out += row;
  out.push_back('\n');
  return true;
}

}  // namespace gfimu::daemon
