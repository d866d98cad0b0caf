// The socket thread: one epoll loop over the listening Unix socket, the clients, a
// signalfd (SIGTERM, SIGINT, SIGHUP), the pipeline's publish eventfd and a 100 ms tick.
// It speaks the protocol of protocol.hpp / docs/protocol.md.
//
// Slow clients never slow anyone: every write is non-blocking into a bounded per-client
// buffer; a client whose buffer would overflow loses that message (counted) and is
// disconnected (gpsd's throttled_write policy).
//
// Threading: construct, run() and destroy on one thread; the process must have blocked
// SIGTERM/SIGINT/SIGHUP in every thread before starting any (see block_signals()).
// Errors: the constructor throws std::system_error / std::runtime_error naming the
// socket path; run() handles per-client failures by disconnecting that client.
#pragma once

#include "base/fd.hpp"
#include "daemon/protocol.hpp"
#include "daemon/shm.hpp"
#include "io/config.hpp"

#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <string_view>
#include <unordered_map>
#include <vector>

namespace gfimu::daemon {

// Per-client output limit: about 0.4 s of full-rate 1 kHz STATE lines. It bounds the bytes
// the daemon holds for a client (OutputBuffer's allocation), not only those queued.
inline constexpr std::size_t kClientBufferBytes = 256 * 1024;
// An emptied output buffer larger than this is released.
inline constexpr std::size_t kClientKeepBytes = 16 * 1024;
// Per-client request rate limit (token bucket): a burst of kRequestBurst, then
// kRequestRate lines per second. Every line is charged, empty ones too. A request over the
// limit gets an ERROR, not an answer (an empty line gets nothing), and the client is not
// read again until its bucket holds a token (checked on the 100 ms tick).
inline constexpr double kRequestBurst = 64.0;
inline constexpr double kRequestRate = 200.0;
// A connection that has sent no request line this long after connecting gets an ERROR and
// is closed (checked on the 100 ms tick): connections that never ask for anything cannot
// keep others out of socket.max_clients for long.
inline constexpr std::int64_t kFirstRequestTimeoutNs = 10'000'000'000;
// After accept4() fails for want of file descriptors or memory (EMFILE, ENFILE, ENOBUFS,
// ENOMEM) the listening socket is not polled for this long (re-armed from the tick): the
// pending connection stays in the backlog, so polling it at once again would spin.
inline constexpr std::int64_t kAcceptBackoffNs = 100'000'000;
// File descriptors the daemon needs besides its clients': stdio, the listening socket, epoll,
// signalfd, timerfd, eventfds, the memfd, the backend's devices, the recording, journald.
inline constexpr int kReservedFds = 64;

// How many of socket.max_clients one user (SO_PEERCRED uid) may hold, so that one user's
// connections never lock the others out: max_clients less a quarter (at least one slot
// kept), at least 1. 4 -> 3, 128 -> 96, 4096 -> 3072.
int max_clients_per_user(int max_clients);

// File descriptors a daemon serving max_clients needs: two per client (its connection and,
// after an SHM request, its eventfd) and kReservedFds.
long fds_needed(int max_clients);

// Raises the soft RLIMIT_NOFILE to fds_needed(max_clients), up to the hard limit (never the
// hard limit itself). Throws std::runtime_error naming socket.max_clients and both limits when
// the hard limit is lower; returns the soft limit now in effect. Call once at start.
long raise_fd_limit(int max_clients);

// A client's queued output: a ring of at most `limit` bytes, allocated as it fills (doubling)
// and released when it empties above `keep`, so the memory held never exceeds `limit`
// whatever the pattern of appends and partial sends (a string with a read offset would
// also hold the bytes already sent, and its capacity doubling). Threading: one thread.
class OutputBuffer {
 public:
  OutputBuffer(std::size_t limit, std::size_t keep) : limit_(limit), keep_(keep) {}
  std::size_t size() const { return size_; }
  std::size_t capacity() const { return cap_; }  // bytes allocated
  // Appends all of s, or nothing and returns false when size() + s.size() > limit.
  bool append(std::string_view s);
  // The queued bytes, oldest first, as up to two spans; returns how many (0 when empty).
  int spans(const char* (&data)[2], std::size_t (&len)[2]) const;
  // Drops n <= size() bytes from the front; an emptied buffer over `keep` is released.
  void consume(std::size_t n);

 private:
  std::unique_ptr<char[]> buf_;
  std::size_t limit_, keep_, cap_ = 0, head_ = 0, size_ = 0;
};

// Blocks the signals the server reads through its signalfd, and ignores SIGPIPE.
// Call before starting any thread so every thread inherits the mask.
void block_signals();

// The listening socket: adopted from systemd (socket activation) or created at the
// configured path with the configured mode and group, and unlinked again on destruction.
// It is bound and set listening under a temporary name in the same folder and then renamed
// into place, so nobody ever finds the path bound but not listening (where a connect is
// refused as from a stale file). A socket file already at the path is replaced only when a
// connect to it is refused (ECONNREFUSED: nobody listens); any other answer (EACCES from
// another user's daemon, EAGAIN from a live one with a full backlog) leaves it and throws.
class Listener {
 public:
  explicit Listener(const SocketConfig& cfg);
  ~Listener();
  Listener(const Listener&) = delete;
  Listener& operator=(const Listener&) = delete;
  int fd() const { return fd_.get(); }
  bool activated() const { return activated_; }
  const std::string& path() const { return path_; }

 private:
  Fd fd_;
  std::string path_;
  bool activated_ = false;
  bool created_ = false;
  unsigned long long ino_ = 0;  // our socket file, so we never unlink someone else's
};

// What an SHM reply hands out (Pipeline::shm() and shm_wakeups()); shm == nullptr: no SHM.
// Each connection that asks gets an eventfd of its own from `wakeups`, kept until it closes.
struct ShmExport {
  const StateShm* shm = nullptr;
  ShmWakeups* wakeups = nullptr;
};

// What WATCH raw reads (Pipeline::samples()) and the names of the nodes of its temperatures
// (hal::Backend::nodes()); ring == nullptr: no raw samples.
struct RawExport {
  const SampleRing* ring = nullptr;
  std::vector<std::string> nodes;
};

class Server {
 public:
  struct Hooks {
    std::function<void(std::string&)> status;  // append one STATUS line
    std::function<void(std::string&)> config;  // append one CONFIG line
    std::function<void()> reload;              // SIGHUP
    std::function<void()> tick;                // every 100 ms
    // Called with false when no client watches or waits for a POLL, and with true when one
    // starts to: the pipeline then skips the notify eventfd (Pipeline::want_socket_states).
    std::function<void(bool)> want_states;
    // Called with true when a client starts to watch raw samples and false when none does:
    // the pipeline publishes them only meanwhile (Pipeline::want_samples).
    std::function<void(bool)> want_samples;
  };

  Server(const Listener& listener, int max_clients, const StateRing& ring, int notify_fd, Hooks hooks,
         std::string release, ShmExport shm = {}, RawExport raw = {});
  ~Server();
  Server(const Server&) = delete;
  Server& operator=(const Server&) = delete;

  // Serves until SIGTERM or SIGINT; returns the signal number.
  int run();
  const ServerStats& stats() const { return stats_; }

 private:
  struct Client;
  void accept_clients();
  void on_readable(Client& c);
  void handle_line(Client& c, std::string_view line, std::int64_t now);
  void dispatch_states();
  void send_shm(Client& c);
  bool enqueue(Client& c, std::string_view msg);   // false: client dropped
  void send_now(Client& c, std::string_view msg);  // nothing queued: send, queue the rest
  void flush(Client& c);
  void start_drain(Client& c);
  void update_events(Client& c);
  void close_client(int fd);
  void on_tick();
  bool take_token(Client& c, std::int64_t now);  // false: over the rate
  void pause_accept(int err);
  void handle_event(std::uint64_t tag, std::uint32_t ev);
  void update_wanted(std::uint64_t from);

  int listen_fd_;
  int max_clients_;
  int max_per_user_;
  std::unordered_map<unsigned, int> per_user_;  // connections by SO_PEERCRED uid
  bool accept_paused_ = false;                  // listening fd out of the epoll set
  std::int64_t accept_resume_ns_ = 0;
  std::int64_t accept_warned_ns_ = 0;  // last EMFILE warning (at most one a minute)
  const StateRing& ring_;
  int notify_fd_;
  Hooks hooks_;
  std::string release_;
  ShmExport shm_;
  RawExport raw_;
  bool raw_wanted_ = false;  // some client watches raw samples (want_samples)
  Fd epoll_, signal_fd_, timer_fd_;
  std::unordered_map<int, std::unique_ptr<Client>> clients_;
  std::uint64_t next_index_ = 0;  // next ring index to dispatch
  bool wanted_ = true;            // some client watches or waits for a POLL (want_states)
  ServerStats stats_;
  std::string scratch_;
  std::string rate_error_;  // the ERROR for a request over the rate, formatted once
  std::string state_line_;  // dispatch_states' STATE line and ready list, kept between calls
  std::string sample_line_;
  std::vector<int> ready_;
};

}  // namespace gfimu::daemon
