// The client side of the protocol, for gfimuctl and the tests: connect, send a request
// line, read reply lines, turn STATE lines into CSV rows, and watch the shared-memory ring.
// Threading: one Client per thread. Errors: ClientError with a message meant for the
// user ("cannot connect to PATH: ... (is gfimud running?)").
#pragma once

#include "daemon/fd.hpp"
#include "daemon/protocol.hpp"
#include "daemon/published.hpp"
#include "daemon/shm.hpp"

#include <array>
#include <cstdint>
#include <memory>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

namespace gfimu::daemon {

class ClientError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

class Client {
 public:
  explicit Client(const std::string& socket_path);
  void send_line(std::string_view line);
  // The next line without its newline; nullopt on timeout (timeout_ms < 0: wait forever).
  // Throws ClientError when the daemon closes the connection.
  std::optional<std::string> read_line(int timeout_ms);
  // File descriptors that arrived with the bytes read so far (SCM_RIGHTS), in order.
  std::vector<Fd> take_fds() { return std::move(fds_); }
  int fd() const { return fd_.get(); }
  const std::string& path() const { return path_; }

 private:
  Fd fd_;
  std::string path_;
  std::string buf_;
  std::vector<Fd> fds_;
};

// A shared-memory watcher (docs/protocol.md, "Shared memory"): asks gfimud for its state
// ring with SHM, maps it read-only and hands out every state published after that, in
// order, from the ring itself. It waits on the daemon's eventfd edge-triggered, through
// a private epoll, and never reads it (a read would take the wake-up from the other
// watchers). fd() is that epoll, for a caller's own poll loop: when it polls readable,
// call next(state, 0) until it returns false (which also takes the wake-up, so that fd()
// is not readable again until the next publish). try_next() alone never takes it. The
// connection stays open so that the daemon's exit is seen.
class ShmWatcher {
 public:
  // rate > 0: decimate to that many states a second on the samples' clock, as the daemon
  // does for WATCH (WatchDecimator); the states skipped do not count as lost.
  ShmWatcher(const std::string& socket_path, int timeout_ms, double rate = 0.0);
  ~ShmWatcher();
  ShmWatcher(const ShmWatcher&) = delete;
  ShmWatcher& operator=(const ShmWatcher&) = delete;

  // The next state; false when none came within timeout_ms (< 0: wait forever). Throws
  // ClientError when gfimud closes the connection.
  bool next(PublishedState& out, int timeout_ms);
  // The next state if one is published already; never waits and makes no system call.
  bool try_next(PublishedState& out);
  // States overwritten before this watcher read them (it fell more than the ring behind).
  std::uint64_t lost() const { return lost_; }
  int fd() const { return epoll_.get(); }

 private:
  Client client_;
  std::vector<Fd> fds_;  // the memfd and the eventfd
  std::unique_ptr<ShmView> view_;
  Fd epoll_;
  WatchDecimator decimator_;
  std::uint64_t next_ = 0;
  std::uint64_t lost_ = 0;
};

// The "class" of a protocol line ("" when there is none).
std::string message_class(std::string_view line);
// A string member of a protocol line (for ERROR's "message"), unescaped only for \" and \\.
std::string string_member(std::string_view line, std::string_view key);

// CSV for gfimuctl watch --csv: the columns of gfimu-replay's estimate CSV with the
// sample counter after t (t,seq,ax,...,sd_dwz,flags,p_sign_w*,q*,roll,pitch,yaw,yaw_std,nis),
// then, with `smoothed`, the fixed-lag smoothed state as s_seq,s_t,s_ax,...,s_sd_dwz.
std::string state_csv_header(bool smoothed);
// Whether a STATE line carries the "smoothed" member (the daemon runs smoothing.lag > 0).
bool state_has_smoothed(std::string_view line);
// One CSV row from a STATE line; false if the line is not a well-formed STATE. With
// `smoothed`, a STATE whose "smoothed" is null or absent gets empty smoothed fields.
bool state_csv_row(std::string_view line, std::string& out, bool smoothed = false);

}  // namespace gfimu::daemon
