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

#include "daemon/fd.hpp"
#include "daemon/shm.hpp"
#include "io/config.hpp"

#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <unordered_map>
#include <vector>

namespace gfimu::daemon {

// Per-client output limit: about 0.4 s of full-rate 1 kHz STATE lines.
inline constexpr std::size_t kClientBufferBytes = 256 * 1024;
// An emptied output buffer larger than this is released.
inline constexpr std::size_t kClientKeepBytes = 16 * 1024;
// Per-client request rate limit (token bucket): a burst of kRequestBurst, then
// kRequestRate requests per second. A request over the limit gets an ERROR, not an answer.
inline constexpr double kRequestBurst = 64.0;
inline constexpr double kRequestRate = 200.0;

// Blocks the signals the server reads through its signalfd, and ignores SIGPIPE.
// Call before starting any thread so every thread inherits the mask.
void block_signals();

// The listening socket: adopted from systemd (socket activation) or created at the
// configured path with the configured mode and group, and unlinked again on destruction.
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

struct ServerStats {
  std::size_t clients = 0;              // connected now
  std::uint64_t clients_total = 0;      // accepted since start
  std::uint64_t clients_rejected = 0;   // refused: max_clients reached
  std::uint64_t clients_overflowed = 0; // disconnected because they did not read
  std::uint64_t messages_dropped = 0;   // messages lost to full client buffers
  std::uint64_t bad_requests = 0;       // answered with ERROR
  std::uint64_t oversized_requests = 0; // over kMaxRequestBytes: ERROR and disconnect
  std::uint64_t states_skipped = 0;     // states the socket thread fell too far behind for
  std::uint64_t rate_limited = 0;       // requests refused: over the per-client rate
  std::uint64_t shm_handed = 0;         // SHM replies sent (shared-memory watchers attached)
};

// What an SHM reply hands out (Pipeline::shm() and friends); shm == nullptr: no SHM.
struct ShmExport {
  const StateShm* shm = nullptr;
  int notify_fd = -1;
  std::function<void()> arm;  // called before each SHM reply (idempotent)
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
  };

  Server(const Listener& listener, int max_clients, const StateRing& ring, int notify_fd, Hooks hooks,
         std::string release, ShmExport shm = {});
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
  void handle_line(Client& c, std::string_view line);
  void dispatch_states();
  void send_shm(Client& c);
  bool enqueue(Client& c, std::string_view msg);  // false: client dropped
  void send_now(Client& c, std::string_view msg);  // nothing queued: send, queue the rest
  void flush(Client& c);
  void start_drain(Client& c);
  void update_events(Client& c);
  void close_client(int fd);
  void on_tick();
  void handle_event(std::uint64_t tag, std::uint32_t ev);
  void update_wanted(std::uint64_t from);

  int listen_fd_;
  int max_clients_;
  const StateRing& ring_;
  int notify_fd_;
  Hooks hooks_;
  std::string release_;
  ShmExport shm_;
  Fd epoll_, signal_fd_, timer_fd_;
  std::unordered_map<int, std::unique_ptr<Client>> clients_;
  std::uint64_t next_index_ = 0;  // next ring index to dispatch
  bool wanted_ = true;             // some client watches or waits for a POLL (want_states)
  ServerStats stats_;
  std::string scratch_;
  std::string state_line_;  // dispatch_states' STATE line and ready list, kept between calls
  std::vector<int> ready_;
};

}  // namespace gfimu::daemon
