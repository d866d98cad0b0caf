#include "daemon/server.hpp"

#include "daemon/pipeline.hpp"  // monotonic_ns
#include "daemon/protocol.hpp"
#include "daemon/shm.hpp"

#include <fcntl.h>
#include <grp.h>
#include <signal.h>
#include <sys/epoll.h>
#include <sys/signalfd.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/timerfd.h>
#include <sys/un.h>
#include <systemd/sd-daemon.h>

#include <algorithm>
#include <climits>
#include <cstring>
#include <stdexcept>
#include <vector>

namespace gfimu::daemon {

namespace {
constexpr auto kDrainTimeoutNs = std::int64_t{1'000'000'000};  // after an ERROR + disconnect
constexpr std::size_t kReadChunk = 8192;

// epoll user data: small tags for the fixed fds, the client fd otherwise.
constexpr std::uint64_t kTagListen = 1ull << 40, kTagSignal = 2ull << 40, kTagNotify = 3ull << 40,
                        kTagTimer = 4ull << 40;

void epoll_add(int ep, int fd, std::uint32_t events, std::uint64_t data) {
  epoll_event ev{};
  ev.events = events;
  ev.data.u64 = data;
  if (::epoll_ctl(ep, EPOLL_CTL_ADD, fd, &ev) != 0) throw_errno("epoll_ctl add");
}
}  // namespace

void block_signals() {
  sigset_t set;
  sigemptyset(&set);
  sigaddset(&set, SIGTERM);
  sigaddset(&set, SIGINT);
  sigaddset(&set, SIGHUP);
  if (pthread_sigmask(SIG_BLOCK, &set, nullptr) != 0) throw_errno("pthread_sigmask");
  // A client that vanishes mid-write must not kill the daemon; send() also uses MSG_NOSIGNAL.
  ::signal(SIGPIPE, SIG_IGN);
}

// ---------------------------------------------------------------------------------------
Listener::Listener(const SocketConfig& cfg) : path_(cfg.path) {
  // Socket activation: systemd passes the listening socket as fd 3.
  const int n = sd_listen_fds(1);
  if (n < 0) throw_errno("sd_listen_fds", -n);
  if (n > 1) throw std::runtime_error("socket activation: expected 1 socket, systemd passed " + std::to_string(n));
  if (n == 1) {
    const int fd = SD_LISTEN_FDS_START;
    if (sd_is_socket_unix(fd, SOCK_STREAM, 1, nullptr, 0) <= 0) {
      throw std::runtime_error("socket activation: fd 3 is not a listening Unix stream socket");
    }
    const int fl = ::fcntl(fd, F_GETFL);
    if (fl < 0 || ::fcntl(fd, F_SETFL, fl | O_NONBLOCK) != 0) throw_errno("socket activation: fcntl");
    ::fcntl(fd, F_SETFD, FD_CLOEXEC);
    fd_.reset(fd);
    activated_ = true;
    return;
  }

  sockaddr_un addr{};
  addr.sun_family = AF_UNIX;
  if (path_.size() >= sizeof addr.sun_path) throw std::runtime_error("socket.path '" + path_ + "': longer than 107 bytes");
  std::memcpy(addr.sun_path, path_.c_str(), path_.size() + 1);
  const int fd = ::socket(AF_UNIX, SOCK_STREAM | SOCK_NONBLOCK | SOCK_CLOEXEC, 0);
  if (fd < 0) throw_errno("socket");
  fd_.reset(fd);

  // A socket file left by a crashed daemon is replaced; a live daemon's is not.
  struct stat st{};
  if (::lstat(path_.c_str(), &st) == 0) {
    if (!S_ISSOCK(st.st_mode)) throw std::runtime_error("socket.path '" + path_ + "': exists and is not a socket");
    Fd probe(::socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0));
    if (probe && ::connect(probe.get(), reinterpret_cast<sockaddr*>(&addr), sizeof addr) == 0) {
      throw std::runtime_error("socket.path '" + path_ + "': another gfimud is already listening there");
    }
    ::unlink(path_.c_str());
  }
  // The umask makes the file appear with no more than the configured mode, so there is
  // no window in which it is wider; chmod then sets exactly that mode.
  const mode_t old = ::umask(static_cast<mode_t>(~cfg.mode & 0777));
  const int rc = ::bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr);
  const int bind_errno = errno;
  ::umask(old);
  if (rc != 0) throw_errno("socket.path '" + path_ + "': bind", bind_errno);
  created_ = true;
  if (::lstat(path_.c_str(), &st) == 0) ino_ = st.st_ino;
  if (::chmod(path_.c_str(), static_cast<mode_t>(cfg.mode)) != 0) throw_errno("socket.path '" + path_ + "': chmod");
  if (!cfg.group.empty()) {
    const group* g = ::getgrnam(cfg.group.c_str());
    if (!g) throw std::runtime_error("socket.group '" + cfg.group + "': no such group");
    if (::chown(path_.c_str(), static_cast<uid_t>(-1), g->gr_gid) != 0) {
      throw_errno("socket.group '" + cfg.group + "': chown " + path_);
    }
  }
  if (::listen(fd, SOMAXCONN) != 0) throw_errno("socket.path '" + path_ + "': listen");
}

Listener::~Listener() {
  if (!created_) return;  // systemd owns an activated socket's file
  struct stat st{};
  if (::lstat(path_.c_str(), &st) == 0 && S_ISSOCK(st.st_mode) && st.st_ino == ino_) ::unlink(path_.c_str());
}

// ---------------------------------------------------------------------------------------
struct Server::Client {
  Fd fd;
  std::string in;
  std::string out;
  std::size_t out_off = 0;
  bool watching = false;
  WatchDecimator decimator;
  bool pending_poll = false;
  bool draining = false;      // ERROR sent; discarding input until EOF or the deadline
  bool write_shut = false;
  std::int64_t drain_deadline = 0;
  bool want_out = false;      // EPOLLOUT registered
  double tokens = kRequestBurst;  // request rate limit
  std::int64_t tokens_ns = 0;
  std::size_t pending() const { return out.size() - out_off; }
};

Server::Server(const Listener& listener, int max_clients, const StateRing& ring, int notify_fd, Hooks hooks,
               std::string release, ShmExport shm)
    : listen_fd_(listener.fd()),
      max_clients_(max_clients),
      ring_(ring),
      notify_fd_(notify_fd),
      hooks_(std::move(hooks)),
      release_(std::move(release)),
      shm_(std::move(shm)) {
  epoll_.reset(::epoll_create1(EPOLL_CLOEXEC));
  if (!epoll_) throw_errno("epoll_create1");
  sigset_t set;
  sigemptyset(&set);
  sigaddset(&set, SIGTERM);
  sigaddset(&set, SIGINT);
  sigaddset(&set, SIGHUP);
  signal_fd_.reset(::signalfd(-1, &set, SFD_NONBLOCK | SFD_CLOEXEC));
  if (!signal_fd_) throw_errno("signalfd");
  timer_fd_.reset(::timerfd_create(CLOCK_MONOTONIC, TFD_NONBLOCK | TFD_CLOEXEC));
  if (!timer_fd_) throw_errno("timerfd_create");
  itimerspec its{};
  its.it_interval.tv_nsec = 100'000'000;
  its.it_value.tv_nsec = 100'000'000;
  if (::timerfd_settime(timer_fd_.get(), 0, &its, nullptr) != 0) throw_errno("timerfd_settime");
  epoll_add(epoll_.get(), listen_fd_, EPOLLIN, kTagListen);
  epoll_add(epoll_.get(), signal_fd_.get(), EPOLLIN, kTagSignal);
  epoll_add(epoll_.get(), notify_fd_, EPOLLIN, kTagNotify);
  epoll_add(epoll_.get(), timer_fd_.get(), EPOLLIN, kTagTimer);
  next_index_ = ring_.count();
}

Server::~Server() = default;

int Server::run() {
  update_wanted(ring_.count());
  std::vector<epoll_event> events(64);
  for (;;) {
    const int n = ::epoll_wait(epoll_.get(), events.data(), static_cast<int>(events.size()), -1);
    if (n < 0) {
      if (errno == EINTR) continue;
      throw_errno("epoll_wait");
    }
    for (int i = 0; i < n; ++i) {
      const std::uint64_t tag = events[static_cast<std::size_t>(i)].data.u64;
      if (tag == kTagSignal) {
        signalfd_siginfo si{};
        while (::read(signal_fd_.get(), &si, sizeof si) == static_cast<ssize_t>(sizeof si)) {
          if (si.ssi_signo == SIGHUP) {
            if (hooks_.reload) hooks_.reload();
          } else {
            return static_cast<int>(si.ssi_signo);
          }
        }
        continue;
      }
      // A WATCH or POLL handled here wants the states from this count on.
      const std::uint64_t before = ring_.count();
      handle_event(tag, events[static_cast<std::size_t>(i)].events);
      update_wanted(before);
    }
  }
}

void Server::handle_event(std::uint64_t tag, std::uint32_t ev) {
  if (tag == kTagListen) {
    accept_clients();
  } else if (tag == kTagNotify) {
    std::uint64_t cnt = 0;
    [[maybe_unused]] const ssize_t r = ::read(notify_fd_, &cnt, sizeof cnt);
    dispatch_states();
  } else if (tag == kTagTimer) {
    std::uint64_t exp = 0;
    [[maybe_unused]] const ssize_t r = ::read(timer_fd_.get(), &exp, sizeof exp);
    on_tick();
  } else {
    const int fd = static_cast<int>(tag);
    auto it = clients_.find(fd);
    if (it == clients_.end()) return;
    Client& c = *it->second;
    if (ev & EPOLLERR) {
      close_client(fd);
      return;
    }
    if (ev & EPOLLOUT) {
      flush(c);
      if (!clients_.count(fd)) return;
    }
    if (ev & (EPOLLIN | EPOLLHUP | EPOLLRDHUP)) on_readable(c);
  }
}

// With no client watching or waiting for a POLL, the estimation thread skips the notify
// eventfd and this thread sleeps through the samples (a daemon with only shared-memory
// watchers, or none, then costs one wake-up a sample less). When a client starts to want
// states, they are dispatched from `from`, the ring's count before its request was
// handled: the flag is set (an RMW that orders against Pipeline::signal_published's) before
// the count is read again, and the eventfd written here covers any publish in between
// that did not see the flag.
void Server::update_wanted(std::uint64_t from) {
  bool want = false;
  for (const auto& [fd, c] : clients_) want = want || c->watching || c->pending_poll;
  if (want == wanted_) return;
  wanted_ = want;
  if (hooks_.want_states) hooks_.want_states(want);
  if (want) {
    next_index_ = from;
    const std::uint64_t one = 1;
    [[maybe_unused]] const ssize_t r = ::write(notify_fd_, &one, sizeof one);
  }
}

void Server::accept_clients() {
  for (;;) {
    const int fd = ::accept4(listen_fd_, nullptr, nullptr, SOCK_NONBLOCK | SOCK_CLOEXEC);
    if (fd < 0) {
      if (errno == EINTR) continue;
      return;  // EAGAIN, or EMFILE and friends: try again on the next event
    }
    if (clients_.size() >= static_cast<std::size_t>(max_clients_)) {
      ++stats_.clients_rejected;
      scratch_.clear();
      format_error(scratch_, "too many clients (socket.max_clients = " + std::to_string(max_clients_) + ")");
      [[maybe_unused]] const ssize_t w = ::send(fd, scratch_.data(), scratch_.size(), MSG_NOSIGNAL | MSG_DONTWAIT);
      ::close(fd);
      continue;
    }
    auto c = std::make_unique<Client>();
    c->fd.reset(fd);
    Client& ref = *c;
    clients_.emplace(fd, std::move(c));
    ++stats_.clients_total;
    stats_.clients = clients_.size();
    try {
      epoll_add(epoll_.get(), fd, EPOLLIN | EPOLLRDHUP, static_cast<std::uint64_t>(fd));
    } catch (const std::exception&) {
      close_client(fd);
      continue;
    }
    scratch_.clear();
    format_version(scratch_, release_);
    if (enqueue(ref, scratch_)) flush(ref);
  }
}

void Server::on_readable(Client& c) {
  const int fd = c.fd.get();
  char buf[kReadChunk];
  for (;;) {
    const ssize_t n = ::recv(fd, buf, sizeof buf, 0);
    if (n == 0) {
      close_client(fd);
      return;
    }
    if (n < 0) {
      if (errno == EINTR) continue;
      if (errno == EAGAIN || errno == EWOULDBLOCK) return;
      close_client(fd);
      return;
    }
    if (c.draining) continue;  // discard until EOF (closing with unread data would RST the ERROR away)
    c.in.append(buf, static_cast<std::size_t>(n));
    std::size_t start = 0;
    for (;;) {
      const std::size_t nl = c.in.find('\n', start);
      if (nl == std::string::npos) break;
      if (nl - start > kMaxRequestBytes) {
        c.in.clear();
        start = 0;
        ++stats_.oversized_requests;
        start_drain(c);
        break;
      }
      handle_line(c, std::string_view(c.in).substr(start, nl - start));
      if (!clients_.count(fd)) return;
      start = nl + 1;
      if (c.draining) break;
    }
    if (c.draining) {
      c.in.clear();
      continue;
    }
    c.in.erase(0, start);
    if (c.in.size() > kMaxRequestBytes) {
      c.in.clear();
      ++stats_.oversized_requests;
      start_drain(c);
      if (!clients_.count(fd)) return;
    }
  }
}

void Server::start_drain(Client& c) {
  scratch_.clear();
  format_error(scratch_, "request line longer than " + std::to_string(kMaxRequestBytes) + " bytes; disconnecting");
  c.watching = false;
  c.pending_poll = false;
  c.draining = true;
  c.drain_deadline = monotonic_ns() + kDrainTimeoutNs;
  const int fd = c.fd.get();
  if (enqueue(c, scratch_) && clients_.count(fd)) flush(c);
}

void Server::handle_line(Client& c, std::string_view line) {
  if (line.empty() || (line.size() == 1 && line[0] == '\r')) return;
  const std::int64_t now = monotonic_ns();
  if (c.tokens_ns != 0) {
    c.tokens = std::min(kRequestBurst, c.tokens + static_cast<double>(now - c.tokens_ns) * 1e-9 * kRequestRate);
  }
  c.tokens_ns = now;
  if (c.tokens < 1.0) {
    ++stats_.rate_limited;
    scratch_.clear();
    format_error(scratch_, "request rate limit: at most " + std::to_string(static_cast<int>(kRequestRate)) +
                               " requests/s per client");
    const int fd = c.fd.get();
    if (enqueue(c, scratch_) && clients_.count(fd)) flush(c);
    return;
  }
  c.tokens -= 1.0;
  const Request req = parse_request(line);
  scratch_.clear();
  using K = Request::Kind;
  switch (req.kind) {
    case K::kInvalid:
      ++stats_.bad_requests;
      format_error(scratch_, req.error);
      break;
    case K::kVersion:
      format_version(scratch_, release_);
      break;
    case K::kPoll: {
      PublishedState p;
      if (ring_.latest(p)) {
        format_state(scratch_, p);
      } else {
        c.pending_poll = true;  // answered with the first state
        return;
      }
      break;
    }
    case K::kWatch:
      c.watching = req.enable;
      c.decimator = WatchDecimator(req.rate);
      format_watch_ack(scratch_, req.enable, req.rate);
      break;
    case K::kStatus:
      if (hooks_.status) hooks_.status(scratch_);
      break;
    case K::kConfig:
      if (hooks_.config) hooks_.config(scratch_);
      break;
    case K::kShm:
      send_shm(c);
      return;
  }
  const int fd = c.fd.get();
  if (enqueue(c, scratch_) && clients_.count(fd)) flush(c);
}

void Server::send_shm(Client& c) {
  const int fd = c.fd.get();
  scratch_.clear();
  if (!shm_.shm) {
    format_error(scratch_, "shared memory is not available from this daemon");
  } else {
    // The fds travel with the reply's bytes, so the reply cannot wait behind queued output.
    flush(c);
    if (!clients_.count(fd)) return;
    if (c.pending() > 0) format_error(scratch_, "SHM: output backlog; ask again when the connection has drained");
  }
  if (!scratch_.empty()) {
    if (enqueue(c, scratch_) && clients_.count(fd)) flush(c);
    return;
  }
  if (shm_.arm) shm_.arm();
  format_shm(scratch_, kShmLayout, shm_.shm->size(), StateRing::capacity());
  // unix(7), SCM_RIGHTS: the memfd and the eventfd, in that order.
  const int fds[2] = {shm_.shm->fd(), shm_.notify_fd};
  alignas(cmsghdr) char control[CMSG_SPACE(sizeof fds)] = {};
  iovec iov{scratch_.data(), scratch_.size()};
  msghdr msg{};
  msg.msg_iov = &iov;
  msg.msg_iovlen = 1;
  msg.msg_control = control;
  msg.msg_controllen = sizeof control;
  cmsghdr* cm = CMSG_FIRSTHDR(&msg);
  cm->cmsg_level = SOL_SOCKET;
  cm->cmsg_type = SCM_RIGHTS;
  cm->cmsg_len = CMSG_LEN(sizeof fds);
  std::memcpy(CMSG_DATA(cm), fds, sizeof fds);
  ssize_t n;
  do {
    n = ::sendmsg(fd, &msg, MSG_NOSIGNAL | MSG_DONTWAIT);
  } while (n < 0 && errno == EINTR);
  if (n < 0) {
    if (errno == EAGAIN || errno == EWOULDBLOCK) {  // the client's receive buffer is full
      scratch_.clear();
      format_error(scratch_, "SHM: the connection's socket buffer is full; ask again when it has drained");
      if (enqueue(c, scratch_) && clients_.count(fd)) flush(c);
    } else {
      close_client(fd);  // the connection failed
    }
    return;
  }
  ++stats_.shm_handed;
  if (static_cast<std::size_t>(n) < scratch_.size()) {  // the rest of the line, without the fds
    if (enqueue(c, std::string_view(scratch_).substr(static_cast<std::size_t>(n))) && clients_.count(fd)) flush(c);
  }
}

bool Server::enqueue(Client& c, std::string_view msg) {
  if (c.write_shut) return true;
  if (c.pending() + msg.size() > kClientBufferBytes) {
    // The client is not reading: losing it is better than stalling everyone else.
    ++stats_.messages_dropped;
    ++stats_.clients_overflowed;
    close_client(c.fd.get());
    return false;
  }
  if (c.out_off > 0 && c.out_off >= c.out.size() / 2) {
    c.out.erase(0, c.out_off);
    c.out_off = 0;
  }
  c.out.append(msg);
  return true;
}

void Server::flush(Client& c) {
  const int fd = c.fd.get();
  while (c.pending() > 0) {
    const ssize_t n = ::send(fd, c.out.data() + c.out_off, c.pending(), MSG_NOSIGNAL | MSG_DONTWAIT);
    if (n < 0) {
      if (errno == EINTR) continue;
      if (errno == EAGAIN || errno == EWOULDBLOCK) break;
      close_client(fd);
      return;
    }
    c.out_off += static_cast<std::size_t>(n);
  }
  if (c.pending() == 0) {
    c.out.clear();
    c.out_off = 0;
    // A burst (a client that fell behind) leaves a large buffer: give it back, so memory
    // follows the clients' current backlog, not their worst one (soak: RSS stays flat).
    if (c.out.capacity() > kClientKeepBytes) std::string().swap(c.out);
    if (c.draining && !c.write_shut) {
      ::shutdown(fd, SHUT_WR);  // the ERROR is out; the client sees EOF after it
      c.write_shut = true;
    }
  }
  update_events(c);
}

void Server::update_events(Client& c) {
  const bool want = c.pending() > 0;
  if (want == c.want_out) return;
  epoll_event ev{};
  ev.events = EPOLLIN | EPOLLRDHUP | (want ? EPOLLOUT : 0u);
  ev.data.u64 = static_cast<std::uint64_t>(c.fd.get());
  ::epoll_ctl(epoll_.get(), EPOLL_CTL_MOD, c.fd.get(), &ev);
  c.want_out = want;
}

void Server::close_client(int fd) {
  auto it = clients_.find(fd);
  if (it == clients_.end()) return;
  ::epoll_ctl(epoll_.get(), EPOLL_CTL_DEL, fd, nullptr);
  clients_.erase(it);  // Fd closes it
  stats_.clients = clients_.size();
}

void Server::dispatch_states() {
  if (!wanted_) return;  // a publish that raced want_states(false): nobody to send it to
  const std::uint64_t count = ring_.count();
  if (next_index_ + StateRing::capacity() / 2 < count) {
    // Fell more than half the ring behind (the thread was descheduled): skip ahead
    // rather than race the writer for slots it is about to reuse.
    stats_.states_skipped += count - StateRing::capacity() / 2 - next_index_;
    next_index_ = count - StateRing::capacity() / 2;
  }
  // The usual wake-up brings one state: a client with nothing queued gets it by one send()
  // straight from the formatted line, and only what the socket did not take is queued.
  const bool single = count - next_index_ == 1;
  PublishedState p;
  for (; next_index_ < count; ++next_index_) {
    if (!ring_.read(next_index_, p)) {
      ++stats_.states_skipped;
      continue;
    }
    state_line_.clear();
    for (auto it = clients_.begin(); it != clients_.end();) {
      Client& c = *it->second;
      ++it;  // enqueue and send_now may erase the current client
      bool send = c.pending_poll && next_index_ + 1 == count;
      if (c.watching && c.decimator.pass(p.t)) send = true;
      if (!send) continue;
      if (c.pending_poll && next_index_ + 1 == count) c.pending_poll = false;
      if (state_line_.empty()) format_state(state_line_, p);
      if (single && c.pending() == 0 && !c.write_shut) {
        send_now(c, state_line_);
      } else {
        enqueue(c, state_line_);
      }
    }
  }
  // One send() per client per wake-up, however many states it got.
  ready_.clear();
  for (const auto& [fd, c] : clients_) {
    if (c->pending() > 0 && !c->want_out) ready_.push_back(fd);
  }
  for (const int fd : ready_) {
    auto it = clients_.find(fd);
    if (it != clients_.end()) flush(*it->second);
  }
}

void Server::send_now(Client& c, std::string_view msg) {
  const ssize_t n = ::send(c.fd.get(), msg.data(), msg.size(), MSG_NOSIGNAL | MSG_DONTWAIT);
  if (n == static_cast<ssize_t>(msg.size())) return;
  if (n < 0 && errno != EAGAIN && errno != EWOULDBLOCK && errno != EINTR) {
    close_client(c.fd.get());
    return;
  }
  enqueue(c, msg.substr(n > 0 ? static_cast<std::size_t>(n) : 0));  // flushed below, or on EPOLLOUT
}

void Server::on_tick() {
  const std::int64_t now = monotonic_ns();
  std::vector<int> expired;
  for (const auto& [fd, c] : clients_) {
    if (c->draining && now > c->drain_deadline) expired.push_back(fd);
  }
  for (const int fd : expired) close_client(fd);
  if (hooks_.tick) hooks_.tick();
}

}  // namespace gfimu::daemon
