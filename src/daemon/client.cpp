#include "daemon/client.hpp"

#include "io/log_csv.hpp"

#include <fcntl.h>
#include <poll.h>
#include <sys/epoll.h>
#include <sys/socket.h>
#include <sys/un.h>

#include <algorithm>
#include <charconv>
#include <cstring>
#include <ctime>
#include <iterator>
#include <utility>

namespace gfimu::daemon {

Client::Client(std::string socket_path) : path_(std::move(socket_path)) {
  sockaddr_un addr{};
  addr.sun_family = AF_UNIX;
  if (path_.size() >= sizeof addr.sun_path) throw ClientError("socket path '" + path_ + "' is too long");
  std::memcpy(addr.sun_path, path_.c_str(), path_.size() + 1);
  fd_.reset(::socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0));
  if (!fd_) throw ClientError(std::string("socket: ") + std::strerror(errno));
  if (::connect(fd_.get(), reinterpret_cast<sockaddr*>(&addr), sizeof addr) != 0) {
    const int e = errno;
    std::string hint = (e == ENOENT || e == ECONNREFUSED) ? " (is gfimud running?)"
                       : e == EACCES                      ? " (is this user in the socket's group?)"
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

namespace {
std::int64_t now_ms() {
  timespec ts{};
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return static_cast<std::int64_t>(ts.tv_sec) * 1000 + ts.tv_nsec / 1'000'000;
}
// What is left of timeout_ms since start_ms (>= 0), or -1 (wait forever) for timeout_ms < 0.
int remaining_ms(std::int64_t start_ms, int timeout_ms) {
  if (timeout_ms < 0) return -1;
  return static_cast<int>(std::max<std::int64_t>(0, timeout_ms - (now_ms() - start_ms)));
}
}  // namespace

std::optional<std::string> Client::read_line(int timeout_ms) {
  const std::int64_t start = now_ms();
  for (;;) {
    if (const auto nl = buf_.find('\n'); nl != std::string::npos) {
      std::string line = buf_.substr(0, nl);
      buf_.erase(0, nl + 1);
      return line;
    }
    const int wait = remaining_ms(start, timeout_ms);
    if (wait == 0) return std::nullopt;
    pollfd p{fd_.get(), POLLIN, 0};
    const int r = ::poll(&p, 1, wait);
    if (r < 0) {
      if (errno == EINTR) continue;
      throw ClientError(std::string("poll: ") + std::strerror(errno));
    }
    if (r == 0) return std::nullopt;
    char chunk[65536];
    // recvmsg, so that fds sent with a reply (SHM) are kept rather than discarded.
    iovec iov{chunk, sizeof chunk};
    alignas(cmsghdr) char control[CMSG_SPACE(4 * sizeof(int))];
    msghdr msg{};
    msg.msg_iov = &iov;
    msg.msg_iovlen = 1;
    msg.msg_control = control;
    msg.msg_controllen = sizeof control;
    const ssize_t n = ::recvmsg(fd_.get(), &msg, MSG_CMSG_CLOEXEC);
    if (n >= 0) {
      for (cmsghdr* cm = CMSG_FIRSTHDR(&msg); cm; cm = CMSG_NXTHDR(&msg, cm)) {
        if (cm->cmsg_level != SOL_SOCKET || cm->cmsg_type != SCM_RIGHTS) continue;
        const std::size_t k = (cm->cmsg_len - CMSG_LEN(0)) / sizeof(int);
        for (std::size_t i = 0; i < k; ++i) {
          int f;
          std::memcpy(&f, CMSG_DATA(cm) + i * sizeof(int), sizeof f);
          fds_.emplace_back(f);
        }
      }
    }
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
constexpr const char* kStateKeys[] = {"t",      "seq",       "a",         "w", "dw",  "a_std",   "w_std",
                                      "dw_std", "flag_bits", "sign_conf", "q", "rpy", "yaw_std", "nis"};
constexpr const char* kSmoothedKeys[] = {"seq", "t", "a", "w", "dw", "a_std", "w_std", "dw_std"};
// The smoothed columns: s_seq, then s_ before each of the estimate's t..sd_dwz.
const std::size_t kSmoothedFields =
    2 + static_cast<std::size_t>(std::count(kEstimateStateColumns.begin(), kEstimateStateColumns.end(), ','));

// The "smoothed" object of a STATE line ("" when it is null or absent). It is the last
// member, so everything from its opening brace on belongs to it.
std::string_view smoothed_member(std::string_view line) {
  constexpr std::string_view kMember = "\"smoothed\":";
  const auto p = line.find(kMember);
  if (p == std::string_view::npos || p + kMember.size() >= line.size() || line[p + kMember.size()] != '{') return {};
  return line.substr(p + kMember.size());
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

std::string sample_csv_header(const std::vector<std::string>& names) {
  std::string h = "t";
  for (const auto& n : names) h += "," + n;
  for (const auto& n : names) h += "," + std::string(kDelayPrefix) + n;
  h += ",t_real,seq\n";
  return h;
}

bool sample_csv_row(std::string_view line, std::size_t channels, std::string& out) {
  if (message_class(line) != "SAMPLE") return false;
  const std::string_view t = raw_member(line, "t"), t_real = raw_member(line, "t_real"), seq = raw_member(line, "seq");
  const std::string_view y = raw_member(line, "y"), delay = raw_member(line, "delay");
  if (t.empty() || t_real.empty() || seq.empty()) return false;
  // Each array as its fields: exactly `channels` of them; null (not finite) left empty.
  const auto fields = [channels](std::string_view a, std::string& row) {
    std::size_t count = 0;
    for (std::size_t b = 0; !a.empty() && b <= a.size(); ++count) {
      const std::size_t e = std::min(a.find(',', b), a.size());
      const std::string_view f = a.substr(b, e - b);
      row.push_back(',');
      if (f != "null") row.append(f);
      b = e + 1;
    }
    return count == channels;
  };
  std::string row(t);
  if (!fields(y, row) || !fields(delay, row)) return false;
  row.push_back(',');
  row.append(t_real);
  row.push_back(',');
  row.append(seq);
  row.push_back('\n');
  out += row;
  return true;
}

std::vector<std::string> config_sensor_names(std::string_view line) {
  std::vector<std::string> names;
  const auto at = line.find("\"sensors\":[");
  if (at == std::string_view::npos) return names;
  const auto end = line.find("}],", at);  // the sensor objects hold no arrays of objects
  std::string_view sensors = line.substr(at, end == std::string_view::npos ? std::string_view::npos : end - at + 1);
  for (std::size_t p; (p = sensors.find("{\"name\":")) != std::string_view::npos;) {
    sensors.remove_prefix(p + 1);
    names.push_back(string_member(sensors, "name"));
  }
  return names;
}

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

ShmWatcher::ShmWatcher(const std::string& socket_path, int timeout_ms, double rate)
    : client_(socket_path), decimator_(rate) {
  client_.send_line(R"({"class":"SHM"})");
  for (;;) {
    const auto line = client_.read_line(timeout_ms);
    if (!line) throw ClientError("no SHM reply from gfimud on " + socket_path);
    const std::string cls = message_class(*line);
    if (cls == "ERROR") throw ClientError("gfimud: " + string_member(*line, "message"));
    if (cls == "SHM") break;
  }
  fds_ = client_.take_fds();
  if (fds_.size() != 2) {
    throw ClientError("SHM reply from " + socket_path + " carried " + std::to_string(fds_.size()) +
                      " file descriptors, not 2 (the memfd and the eventfd)");
  }
  try {
    view_ = std::make_unique<ShmView>(fds_[0].get(), "shared memory from " + socket_path);
  } catch (const ShmError& e) {
    throw ClientError(e.what());
  }
  // The eventfd is this watcher's own: it may read it (and must not block on it).
  const int fl = ::fcntl(fds_[1].get(), F_GETFL);
  if (fl < 0 || ::fcntl(fds_[1].get(), F_SETFL, fl | O_NONBLOCK) != 0) {
    throw ClientError(std::string("the SHM eventfd: fcntl: ") + std::strerror(errno));
  }
  epoll_.reset(::epoll_create1(EPOLL_CLOEXEC));
  if (!epoll_) throw ClientError(std::string("epoll_create1: ") + std::strerror(errno));
  epoll_event ev{};
  ev.events = EPOLLIN;  // level-triggered: readable until next() reads the counter
  ev.data.u32 = 1;
  if (::epoll_ctl(epoll_.get(), EPOLL_CTL_ADD, fds_[1].get(), &ev) != 0) {
    throw ClientError(std::string("epoll_ctl on the SHM eventfd: ") + std::strerror(errno));
  }
  ev.events = EPOLLIN | EPOLLRDHUP;
  ev.data.u32 = 2;
  if (::epoll_ctl(epoll_.get(), EPOLL_CTL_ADD, client_.fd(), &ev) != 0) {
    throw ClientError(std::string("epoll_ctl on the socket: ") + std::strerror(errno));
  }
  next_ = view_->ring().count();  // like WATCH: the states from now on
}

ShmWatcher::~ShmWatcher() = default;

namespace {
// Attempts at one slot before it counts as mid-write for now (SeqLock::try_load): each is
// a pause and a read of the slot, well over the time a live writer's store takes.
constexpr unsigned kShmReadTries = 256;
std::int64_t mono_ns() {
  timespec ts{};
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return static_cast<std::int64_t>(ts.tv_sec) * 1'000'000'000 + ts.tv_nsec;
}
}  // namespace

ShmWatcher::Take ShmWatcher::take(PublishedState& out) {
  const StateRing& ring = view_->ring();
  for (;;) {
    const std::uint64_t c = ring.count();
    if (next_ >= c) return Take::kNone;
    if (c - next_ > StateRing::capacity()) {  // fell behind by more than the ring
      lost_ += c - StateRing::capacity() - next_;
      next_ = c - StateRing::capacity();
    }
    switch (ring.try_read(next_, out, kShmReadTries)) {
      case StateRing::Read::kBusy: {
        // Mid-write: a live daemon finishes within microseconds; one that died or hung in
        // the middle of the store never does, and the slot would hold a reader for ever.
        const std::int64_t now = mono_ns();
        if (busy_since_ns_ == 0) busy_since_ns_ = now;
        if (now - busy_since_ns_ > std::int64_t{kShmStuckMs} * 1'000'000) {
          throw ClientError("the state ring from " + client_.path() + " has been stuck in the middle of a write for " +
                            std::to_string((now - busy_since_ns_) / 1'000'000) + " ms (state " + std::to_string(next_) +
                            "): gfimud died or hung while publishing");
        }
        return Take::kBusy;
      }
      case StateRing::Read::kMissing:
        busy_since_ns_ = 0;
        ++next_;
        ++lost_;  // overwritten between count() and the read
        break;
      case StateRing::Read::kOk:
        busy_since_ns_ = 0;
        ++next_;
        if (decimator_.pass(out.t)) return Take::kState;
        break;
    }
  }
}

bool ShmWatcher::try_next(PublishedState& out) { return take(out) == Take::kState; }

void ShmWatcher::drain_wakeup() noexcept {
  std::uint64_t n = 0;
  [[maybe_unused]] const ssize_t r = ::read(fds_[1].get(), &n, sizeof n);  // EAGAIN: nothing pending
}

bool ShmWatcher::next(PublishedState& out, int timeout_ms) {
  const std::int64_t start = now_ms();
  for (;;) {
    const Take t = take(out);
    if (t == Take::kState) return true;
    // Nothing new: wait for the next publish. The eventfd is read before the ring is looked
    // at again, so a publish after that read leaves it readable: no wake-up is lost. With
    // the time used up, the wait is 0, which still takes the pending wake-up (fd() stops
    // being readable). A slot mid-write is retried every millisecond until take() gives up.
    int wait = remaining_ms(start, timeout_ms);
    if (t == Take::kBusy && (wait < 0 || wait > 1)) wait = 1;
    epoll_event evs[2];
    const int n = ::epoll_wait(epoll_.get(), evs, 2, wait);
    if (n < 0) {
      if (errno == EINTR) continue;
      throw ClientError(std::string("epoll_wait: ") + std::strerror(errno));
    }
    if (n == 0) {
      if (t == Take::kBusy && remaining_ms(start, timeout_ms) != 0) continue;
      return false;
    }
    for (int i = 0; i < n; ++i) {
      if (evs[i].data.u32 == 1) {
        drain_wakeup();
        continue;
      }
      char buf[4096];
      const ssize_t r = ::recv(client_.fd(), buf, sizeof buf, MSG_DONTWAIT);
      if (r == 0 || (r < 0 && errno != EAGAIN && errno != EWOULDBLOCK && errno != EINTR)) {
        throw ClientError("gfimud closed the connection on " + client_.path());
      }
    }
  }
}

}  // namespace gfimu::daemon
