#include "daemon/server.hpp"

#include "daemon/pipeline.hpp"  // monotonic_ns
#include "daemon/protocol.hpp"
#include "daemon/shm.hpp"

#include <fcntl.h>
#include <grp.h>
#include <signal.h>
#include <spdlog/spdlog.h>
#include <sys/epoll.h>
#include <sys/resource.h>
#include <sys/signalfd.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/timerfd.h>
#include <sys/uio.h>
#include <sys/un.h>
#include <systemd/sd-daemon.h>
#include <unistd.h>

#include <algorithm>
#include <climits>
#include <cstdio>
#include <cstring>
#include <stdexcept>
#include <vector>

namespace gfimu::daemon {

namespace {
constexpr auto kDrainTimeoutNs = std::int64_t{1'000'000'000};  // after an ERROR + disconnect
constexpr std::size_t kReadChunk = 8192;
// At most this much is read from one client per wake-up; the rest waits for the next
// round of epoll_wait (level-triggered), behind the other clients and the states.
constexpr std::size_t kReadBudget = 8 * kReadChunk;
constexpr std::int64_t kAcceptWarnIntervalNs = 60'000'000'000;

// epoll user data: small tags for the fixed fds, the client fd otherwise.
constexpr std::uint64_t kTagListen = 1ull << 40, kTagSignal = 2ull << 40, kTagNotify = 3ull << 40,
                        kTagTimer = 4ull << 40;

void epoll_add(int ep, int fd, std::uint32_t events, std::uint64_t data) {
  epoll_event ev{};
  ev.events = events;
  ev.data.u64 = data;
  if (::epoll_ctl(ep, EPOLL_CTL_ADD, fd, &ev) != 0) throw_errno("epoll_ctl add");
}

// 0 when something listens at addr, else connect()'s errno. Non-blocking, so a live daemon
// with a full backlog answers EAGAIN at once instead of holding the start up.
int probe_listener(const sockaddr_un& addr) {
  Fd probe(::socket(AF_UNIX, SOCK_STREAM | SOCK_NONBLOCK | SOCK_CLOEXEC, 0));
  if (!probe) return errno;
  if (::connect(probe.get(), reinterpret_cast<const sockaddr*>(&addr), sizeof addr) == 0) return 0;
  return errno == EINPROGRESS ? 0 : errno;
}

sockaddr_un unix_address(const std::string& path) {
  sockaddr_un addr{};
  addr.sun_family = AF_UNIX;
  if (path.size() >= sizeof addr.sun_path) {
    throw std::runtime_error("socket.path '" + path + "': longer than " + std::to_string(sizeof addr.sun_path - 1) +
                             " bytes");
  }
  std::memcpy(addr.sun_path, path.c_str(), path.size() + 1);
  return addr;
}

// Removes the socket file at `path` when nothing listens there (a crashed daemon's), and
// throws when something does or may: only ECONNREFUSED proves a socket file stale.
void remove_stale_socket(const std::string& path, const sockaddr_un& addr) {
  struct stat st {};
  if (::lstat(path.c_str(), &st) != 0) return;
  if (!S_ISSOCK(st.st_mode)) throw std::runtime_error("socket.path '" + path + "': exists and is not a socket");
  const int err = probe_listener(addr);
  if (err == 0) throw std::runtime_error("socket.path '" + path + "': another gfimud is already listening there");
  if (err == ENOENT) return;  // removed since the lstat
  if (err != ECONNREFUSED) {
    throw std::runtime_error("socket.path '" + path + "': exists and connecting to it fails (" + std::strerror(err) +
                             "): something may be listening there (a gfimud of another user?); not replacing it");
  }
  if (::unlink(path.c_str()) != 0 && errno != ENOENT) throw_errno("socket.path '" + path + "': unlink stale socket");
}
}  // namespace

int max_clients_per_user(int max_clients) { return std::max(1, max_clients - std::max(1, max_clients / 4)); }

long fds_needed(int max_clients) { return 2L * max_clients + kReservedFds; }

long raise_fd_limit(int max_clients) {
  // prlimit(), not setrlimit(): the unit's SystemCallFilter=~@resources denies the
  // setrlimit syscall, and @system-service allows prlimit64.
  rlimit lim{};
  if (::prlimit(0, RLIMIT_NOFILE, nullptr, &lim) != 0) throw_errno("getrlimit RLIMIT_NOFILE");
  const auto need = static_cast<rlim_t>(fds_needed(max_clients));
  if (lim.rlim_cur == RLIM_INFINITY || lim.rlim_cur >= need) {
    return lim.rlim_cur == RLIM_INFINITY ? LONG_MAX : static_cast<long>(lim.rlim_cur);
  }
  if (lim.rlim_max != RLIM_INFINITY && lim.rlim_max < need) {
    throw std::runtime_error("socket.max_clients = " + std::to_string(max_clients) + " needs " + std::to_string(need) +
                             " file descriptors (2 per client and " + std::to_string(kReservedFds) +
                             "), but RLIMIT_NOFILE is " + std::to_string(lim.rlim_cur) + " (soft) / " +
                             std::to_string(lim.rlim_max) + " (hard): lower socket.max_clients to at most " +
                             std::to_string(std::max<long>(0, (static_cast<long>(lim.rlim_max) - kReservedFds) / 2)) +
                             " or raise the hard limit (LimitNOFILE= in the unit, ulimit -Hn)");
  }
  const rlimit want{need, lim.rlim_max};
  if (::prlimit(0, RLIMIT_NOFILE, &want, nullptr) != 0) {
    throw_errno("socket.max_clients = " + std::to_string(max_clients) + ": raising RLIMIT_NOFILE from " +
                std::to_string(lim.rlim_cur) + " to " + std::to_string(need));
  }
  return static_cast<long>(need);
}

// ---------------------------------------------------------------------------------------
bool OutputBuffer::append(std::string_view s) {
  if (s.size() > limit_ - size_) return false;
  if (s.empty()) return true;
  if (size_ + s.size() > cap_) {
    // Grow (doubling, at most to the limit) and unwrap the ring into the new block.
    const std::size_t cap = std::min(limit_, std::max({cap_ * 2, size_ + s.size(), std::size_t{4096}}));
    std::unique_ptr<char[]> buf(new char[cap]);
    const char* d[2];
    std::size_t n[2];
    const int k = spans(d, n);
    std::size_t at = 0;
    for (int i = 0; i < k; ++i) {
      std::memcpy(buf.get() + at, d[i], n[i]);
      at += n[i];
    }
    buf_ = std::move(buf);
    cap_ = cap;
    head_ = 0;
  }
  // Copy into the free space after the data, wrapping at the end of the block.
  std::size_t tail = (head_ + size_) % cap_;
  const std::size_t first = std::min(s.size(), cap_ - tail);
  std::memcpy(buf_.get() + tail, s.data(), first);
  std::memcpy(buf_.get(), s.data() + first, s.size() - first);
  size_ += s.size();
  return true;
}

int OutputBuffer::spans(const char* (&data)[2], std::size_t (&len)[2]) const {
  if (size_ == 0) return 0;
  const std::size_t first = std::min(size_, cap_ - head_);
  data[0] = buf_.get() + head_;
  len[0] = first;
  if (first == size_) return 1;
  data[1] = buf_.get();
  len[1] = size_ - first;
  return 2;
}

void OutputBuffer::consume(std::size_t n) {
  n = std::min(n, size_);
  size_ -= n;
  head_ = size_ == 0 ? 0 : (head_ + n) % cap_;
  // A burst (a client that fell behind) leaves a large block: give it back, so memory
  // follows the clients' current backlog, not their worst one (soak: RSS stays flat).
  if (size_ == 0 && cap_ > keep_) {
    buf_.reset();
    cap_ = 0;
  }
}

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

  const sockaddr_un addr = unix_address(path_);
  // The temporary name: in the same folder (rename(2) stays in one file system), hidden,
  // and this process's own.
  const std::size_t slash = path_.rfind('/');
  const std::string dir = slash == std::string::npos ? std::string() : path_.substr(0, slash + 1);
  const std::string tmp = dir + ".gfimud-" + std::to_string(::getpid()) + ".sock";
  if (tmp.size() >= sizeof addr.sun_path) {
    throw std::runtime_error("socket.path '" + path_ + "': its folder's name leaves no room for the temporary name '" +
                             tmp + "' (at most " + std::to_string(sizeof addr.sun_path - 1) + " bytes)");
  }
  const sockaddr_un tmp_addr = unix_address(tmp);
  const int fd = ::socket(AF_UNIX, SOCK_STREAM | SOCK_NONBLOCK | SOCK_CLOEXEC, 0);
  if (fd < 0) throw_errno("socket");
  fd_.reset(fd);

  // A socket file left by a crashed daemon is replaced; a live daemon's, or one we cannot
  // tell, is not.
  remove_stale_socket(path_, addr);
  ::unlink(tmp.c_str());  // a previous process of this pid's (before a reboot)
  struct TmpFile {        // removed again unless it was renamed into place
    const std::string& name;
    bool armed = true;
    ~TmpFile() {
      if (armed) ::unlink(name.c_str());
    }
  } tmp_file{tmp};
  // The umask makes the file appear with no more than the configured mode, so there is
  // no window in which it is wider; chmod then sets exactly that mode.
  const mode_t old = ::umask(static_cast<mode_t>(~cfg.mode & 0777));
  const int rc = ::bind(fd, reinterpret_cast<const sockaddr*>(&tmp_addr), sizeof tmp_addr);
  const int bind_errno = errno;
  ::umask(old);
  if (rc != 0) throw_errno("socket.path '" + path_ + "': bind " + tmp, bind_errno);
  if (::chmod(tmp.c_str(), static_cast<mode_t>(cfg.mode)) != 0)
    throw_errno("socket.path '" + path_ + "': chmod " + tmp);
  if (!cfg.group.empty()) {
    const group* g = ::getgrnam(cfg.group.c_str());
    if (!g) throw std::runtime_error("socket.group '" + cfg.group + "': no such group");
    if (::chown(tmp.c_str(), static_cast<uid_t>(-1), g->gr_gid) != 0) {
      throw_errno("socket.group '" + cfg.group + "': chown " + tmp);
    }
  }
  if (::listen(fd, SOMAXCONN) != 0) throw_errno("socket.path '" + path_ + "': listen");
  // Into place, never over a file that appeared since the probe (another daemon's): that
  // one is probed again and replaced only if stale.
  for (int attempt = 0;; ++attempt) {
    if (::renameat2(AT_FDCWD, tmp.c_str(), AT_FDCWD, path_.c_str(), RENAME_NOREPLACE) == 0) break;
    int err = errno;
    if (err == EINVAL || err == ENOSYS) {  // a file system without RENAME_NOREPLACE
      err = ::link(tmp.c_str(), path_.c_str()) == 0 ? 0 : errno;
      if (err == 0) {
        ::unlink(tmp.c_str());
        break;
      }
    }
    if (err != EEXIST || attempt == 3) throw_errno("socket.path '" + path_ + "': rename " + tmp, err);
    remove_stale_socket(path_, addr);
  }
  tmp_file.armed = false;
  created_ = true;
  struct stat st {};
  if (::lstat(path_.c_str(), &st) == 0) ino_ = st.st_ino;
}

Listener::~Listener() {
  if (!created_) return;  // systemd owns an activated socket's file
  struct stat st {};
  if (::lstat(path_.c_str(), &st) == 0 && S_ISSOCK(st.st_mode) && st.st_ino == ino_) ::unlink(path_.c_str());
}

// ---------------------------------------------------------------------------------------
struct Server::Client {
  Fd fd;
  std::string in;
  OutputBuffer out{kClientBufferBytes, kClientKeepBytes};
  unsigned uid = 0;  // SO_PEERCRED, for the per-user share of max_clients
  std::int64_t connected_ns = 0;
  bool requested = false;    // has sent a request line (kFirstRequestTimeoutNs)
  bool read_paused = false;  // over the request rate: not read until a token is back
  bool watching = false;
  bool raw = false;          // WATCH raw: a SAMPLE before each STATE
  bool raw_started = false;  // the raw watch has sent its first SAMPLE
  WatchDecimator decimator;
  bool pending_poll = false;
  bool draining = false;  // ERROR sent; discarding input until EOF or the deadline
  bool write_shut = false;
  std::int64_t drain_deadline = 0;
  bool want_out = false;          // EPOLLOUT registered
  bool want_in = true;            // EPOLLIN | EPOLLRDHUP registered
  double tokens = kRequestBurst;  // request rate limit
  std::int64_t tokens_ns = 0;
  std::unique_ptr<ShmWakeup> shm_wakeup;  // its own shared-memory eventfd, after an SHM
  std::size_t pending() const { return out.size(); }
};

Server::Server(const Listener& listener, int max_clients, const StateRing& ring, int notify_fd, Hooks hooks,
               std::string release, ShmExport shm, RawExport raw)
    : listen_fd_(listener.fd()),
      max_clients_(max_clients),
      max_per_user_(max_clients_per_user(max_clients)),
      ring_(ring),
      notify_fd_(notify_fd),
      hooks_(std::move(hooks)),
      release_(std::move(release)),
      shm_(std::move(shm)),
      raw_(std::move(raw)) {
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
    if (c.read_paused) {
      // Not read while over the rate; a peer gone altogether (EPOLLHUP, always reported)
      // is closed, or it would be reported again at once.
      if (ev & EPOLLHUP) close_client(fd);
      return;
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
  bool want = false, raw = false;
  for (const auto& [fd, c] : clients_) {
    want = want || c->watching || c->pending_poll;
    raw = raw || (c->watching && c->raw);
  }
  if (raw != raw_wanted_) {
    raw_wanted_ = raw;
    if (hooks_.want_samples) hooks_.want_samples(raw);
  }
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
      if (errno == EINTR || errno == ECONNABORTED) continue;
      if (errno == EAGAIN || errno == EWOULDBLOCK) return;
      pause_accept(errno);  // EMFILE, ENFILE, ENOBUFS, ENOMEM: the connection stays queued
      return;
    }
    ucred cred{};
    socklen_t cred_len = sizeof cred;
    const unsigned uid =
        ::getsockopt(fd, SOL_SOCKET, SO_PEERCRED, &cred, &cred_len) == 0 ? static_cast<unsigned>(cred.uid) : UINT_MAX;
    const auto user = per_user_.find(uid);
    std::string why;
    if (clients_.size() >= static_cast<std::size_t>(max_clients_)) {
      why = "too many clients (socket.max_clients = " + std::to_string(max_clients_) + ")";
    } else if (user != per_user_.end() && user->second >= max_per_user_) {
      why = "too many clients of uid " + std::to_string(uid) + " (one user may hold " + std::to_string(max_per_user_) +
            " of socket.max_clients = " + std::to_string(max_clients_) + ")";
    }
    if (!why.empty()) {
      ++stats_.clients_rejected;
      scratch_.clear();
      format_error(scratch_, why);
      [[maybe_unused]] const ssize_t w = ::send(fd, scratch_.data(), scratch_.size(), MSG_NOSIGNAL | MSG_DONTWAIT);
      ::close(fd);
      continue;
    }
    auto c = std::make_unique<Client>();
    c->fd.reset(fd);
    c->uid = uid;
    c->connected_ns = monotonic_ns();
    Client& ref = *c;
    clients_.emplace(fd, std::move(c));
    ++per_user_[uid];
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

// The pending connection stays in the backlog, so a level-triggered listening fd would be
// reported again at once: take it out of the epoll set and let the tick put it back.
void Server::pause_accept(int err) {
  ++stats_.accept_backoffs;
  const std::int64_t now = monotonic_ns();
  if (!accept_paused_) {
    ::epoll_ctl(epoll_.get(), EPOLL_CTL_DEL, listen_fd_, nullptr);
    accept_paused_ = true;
  }
  accept_resume_ns_ = now + kAcceptBackoffNs;
  if (accept_warned_ns_ == 0 || now - accept_warned_ns_ >= kAcceptWarnIntervalNs) {
    accept_warned_ns_ = now;
    rlimit lim{};
    ::prlimit(0, RLIMIT_NOFILE, nullptr, &lim);
    spdlog::warn(
        "socket: accept: {}; not accepting connections for {} ms at a time ({} clients, socket.max_clients "
        "{}, RLIMIT_NOFILE {}); warning again in a minute at most",
        std::strerror(err), kAcceptBackoffNs / 1'000'000, clients_.size(), max_clients_,
        static_cast<unsigned long long>(lim.rlim_cur));
  }
}

void Server::on_readable(Client& c) {
  const int fd = c.fd.get();
  char buf[kReadChunk];
  // Bounded per wake-up: a client that writes as fast as it can must not keep this thread
  // from the states and the other clients (level-triggered epoll brings it back).
  for (std::size_t budget = kReadBudget; budget > 0 && !c.read_paused;) {
    const ssize_t n = ::recv(fd, buf, std::min(sizeof buf, budget), 0);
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
    budget -= static_cast<std::size_t>(n);
    if (c.draining) continue;  // discard until EOF (closing with unread data would RST the ERROR away)
    c.in.append(buf, static_cast<std::size_t>(n));
    const std::int64_t now = monotonic_ns();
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
      handle_line(c, std::string_view(c.in).substr(start, nl - start), now);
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
    // The refusals of a flood, queued line by line, go out in one send.
    if (c.pending() > 0 && !c.want_out) {
      flush(c);
      if (!clients_.count(fd)) return;
    }
  }
  if (c.in.empty() && c.in.capacity() > kClientKeepBytes) std::string().swap(c.in);
  if (c.read_paused) update_events(c);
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

// Every line takes a token, an empty one too (else a newline flood costs the daemon
// without limit). Over the rate the client is not read again until a token is back.
bool Server::take_token(Client& c, std::int64_t now) {
  if (c.tokens_ns != 0) {
    c.tokens = std::min(kRequestBurst, c.tokens + static_cast<double>(now - c.tokens_ns) * 1e-9 * kRequestRate);
  }
  c.tokens_ns = now;
  if (c.tokens < 1.0) {
    ++stats_.rate_limited;
    c.read_paused = true;
    return false;
  }
  c.tokens -= 1.0;
  return true;
}

void Server::handle_line(Client& c, std::string_view line, std::int64_t now) {
  const bool empty = line.empty() || (line.size() == 1 && line[0] == '\r');
  if (!take_token(c, now)) {
    if (empty) return;  // nothing was asked, so there is nothing to refuse
    if (rate_error_.empty()) {
      format_error(rate_error_, "request rate limit: at most " + std::to_string(static_cast<int>(kRequestRate)) +
                                    " requests/s per client");
    }
    enqueue(c, rate_error_);  // sent when the chunk is done (on_readable)
    return;
  }
  if (empty) return;
  c.requested = true;
  const Request req = parse_request(line);
  scratch_.clear();
  using K = Request::Kind;
  switch (req.kind) {
    case K::kInvalid:
      ++stats_.bad_requests;
      format_error(scratch_, req.error);
      break;
    case K::kVersion: format_version(scratch_, release_); break;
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
      c.raw = req.enable && req.raw && raw_.ring != nullptr;
      c.raw_started = false;
      c.decimator = WatchDecimator(req.rate);
      if (req.raw && !raw_.ring) {
        format_error(scratch_, "raw samples are not available from this daemon");
        break;
      }
      format_watch_ack(scratch_, req.enable, req.rate, c.raw);
      break;
    case K::kStatus:
      if (hooks_.status) hooks_.status(scratch_);
      break;
    case K::kConfig:
      if (hooks_.config) hooks_.config(scratch_);
      break;
    case K::kShm: send_shm(c); return;
  }
  const int fd = c.fd.get();
  if (enqueue(c, scratch_) && clients_.count(fd)) flush(c);
}

void Server::send_shm(Client& c) {
  const int fd = c.fd.get();
  scratch_.clear();
  if (!shm_.shm || !shm_.wakeups) {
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
  // This connection's own eventfd (the same one again for a repeated SHM), written after
  // each publish until the connection closes: no other client can read or fill it.
  if (!c.shm_wakeup) {
    try {
      c.shm_wakeup = std::make_unique<ShmWakeup>(*shm_.wakeups);
    } catch (const std::system_error& e) {
      format_error(scratch_, std::string("SHM: ") + e.what());
      if (enqueue(c, scratch_) && clients_.count(fd)) flush(c);
      return;
    }
  }
  format_shm(scratch_, kShmLayout, shm_.shm->size(), StateRing::capacity());
  const ssize_t n = send_shm_reply(fd, scratch_, shm_.shm->fd(), c.shm_wakeup->fd());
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
  if (!c.out.append(msg)) {
    // Over kClientBufferBytes: the client is not reading, and losing it is better than
    // stalling everyone else.
    ++stats_.messages_dropped;
    ++stats_.clients_overflowed;
    close_client(c.fd.get());
    return false;
  }
  return true;
}

void Server::flush(Client& c) {
  const int fd = c.fd.get();
  while (c.pending() > 0) {
    const char* data[2];
    std::size_t len[2];
    iovec iov[2];
    const int k = c.out.spans(data, len);
    for (int i = 0; i < k; ++i) iov[i] = {const_cast<char*>(data[i]), len[i]};
    msghdr msg{};
    msg.msg_iov = iov;
    msg.msg_iovlen = static_cast<std::size_t>(k);
    const ssize_t n = ::sendmsg(fd, &msg, MSG_NOSIGNAL | MSG_DONTWAIT);
    if (n < 0) {
      if (errno == EINTR) continue;
      if (errno == EAGAIN || errno == EWOULDBLOCK) break;
      close_client(fd);
      return;
    }
    c.out.consume(static_cast<std::size_t>(n));  // an emptied large buffer is released
  }
  if (c.pending() == 0 && c.draining && !c.write_shut) {
    ::shutdown(fd, SHUT_WR);  // the ERROR is out; the client sees EOF after it
    c.write_shut = true;
  }
  update_events(c);
}

void Server::update_events(Client& c) {
  const bool out = c.pending() > 0;
  const bool in = !c.read_paused;
  if (out == c.want_out && in == c.want_in) return;
  epoll_event ev{};
  ev.events = (in ? EPOLLIN | EPOLLRDHUP : 0u) | (out ? EPOLLOUT : 0u);
  ev.data.u64 = static_cast<std::uint64_t>(c.fd.get());
  ::epoll_ctl(epoll_.get(), EPOLL_CTL_MOD, c.fd.get(), &ev);
  c.want_out = out;
  c.want_in = in;
}

void Server::close_client(int fd) {
  auto it = clients_.find(fd);
  if (it == clients_.end()) return;
  ::epoll_ctl(epoll_.get(), EPOLL_CTL_DEL, fd, nullptr);
  if (auto u = per_user_.find(it->second->uid); u != per_user_.end() && --u->second <= 0) per_user_.erase(u);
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
    sample_line_.clear();
    bool sample_read = false;     // looked up in the sample ring (at most once per state)
    bool sample_missing = false;  // counted in samples_skipped (once per state)
    for (auto it = clients_.begin(); it != clients_.end();) {
      Client& c = *it->second;
      ++it;  // enqueue and send_now may erase the current client
      const bool polled = c.pending_poll && next_index_ + 1 == count;
      const bool watched = c.watching && c.decimator.pass(p.t);
      if (!polled && !watched) continue;
      if (polled) c.pending_poll = false;
      if (state_line_.empty()) format_state(state_line_, p);
      if (watched && c.raw) {
        // The sample behind the state, before it: the same decimation, the same order.
        if (!sample_read) {
          sample_read = true;
          PublishedSample ps;
          if (raw_.ring && raw_.ring->read(next_index_, ps)) format_sample(sample_line_, ps, raw_.nodes);
        }
        if (sample_line_.empty()) {
          // A raw watch starts with the first state that has its sample: the pipeline
          // publishes samples only from shortly after the WATCH. Later, a state without one
          // (a stale republish, or a sample overwritten before it was read) goes alone.
          if (!c.raw_started && !polled) continue;
          if (!sample_missing) ++stats_.samples_skipped;
          sample_missing = true;
          enqueue(c, state_line_);
          continue;
        }
        c.raw_started = true;
        const int fd = c.fd.get();
        if (!enqueue(c, sample_line_) || !clients_.count(fd)) continue;
        enqueue(c, state_line_);
        continue;
      }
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
  std::vector<int> expired, idle;
  for (const auto& [fd, c] : clients_) {
    if (c->draining && now > c->drain_deadline) expired.push_back(fd);
    if (!c->requested && !c->draining && now - c->connected_ns > kFirstRequestTimeoutNs) idle.push_back(fd);
    if (c->read_paused &&
        c->tokens + static_cast<double>(now - c->tokens_ns) * 1e-9 * kRequestRate >= 1.0) {  // a token is back
      c->read_paused = false;
      update_events(*c);
    }
  }
  for (const int fd : expired) close_client(fd);
  for (const int fd : idle) {
    ++stats_.clients_idle_closed;
    Client& c = *clients_.at(fd);
    scratch_.clear();
    format_error(scratch_, "no request within " + std::to_string(kFirstRequestTimeoutNs / 1'000'000'000) +
                               " s of connecting; disconnecting");
    if (enqueue(c, scratch_)) flush(c);
    close_client(fd);
  }
  if (accept_paused_ && now >= accept_resume_ns_) {
    epoll_event ev{};
    ev.events = EPOLLIN;
    ev.data.u64 = kTagListen;
    if (::epoll_ctl(epoll_.get(), EPOLL_CTL_ADD, listen_fd_, &ev) == 0) accept_paused_ = false;
  }
  if (hooks_.tick) hooks_.tick();
}

}  // namespace gfimu::daemon
