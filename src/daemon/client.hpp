// The client side of the protocol, for gfimuctl and the tests: connect, send a request
// line, read reply lines, turn STATE lines into CSV rows, and watch the shared-memory ring.
// Threading: one Client per thread. Errors: ClientError with a message meant for the
// user ("cannot connect to PATH: ... (is gfimud running?)").
#pragma once

#include "base/fd.hpp"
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
  explicit Client(std::string socket_path);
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
// ring with SHM, maps it read-only (after checking its seals, shm.hpp) and hands out every
// state published after that, in order, from the ring itself. It waits on its own eventfd,
// which the daemon writes after each publish, through a private epoll that also watches
// the connection. fd() is that epoll, for a caller's own poll loop: when it polls
// readable, call next(state, 0) until it returns false (which also reads the eventfd, so
// that fd() is not readable again until the next publish). try_next() alone never takes
// it. The connection stays open so that the daemon's exit is seen.
//
// A slot that stays mid-write (its writer died or hung in the middle of a store) is not
// waited on for ever: next() and try_next() throw ClientError once the ring has been stuck
// so for kShmStuckMs (and next() sooner if the daemon's connection closes meanwhile).
class ShmWatcher {
 public:
  // How long a slot may stay mid-write before the watcher reports the daemon gone. A
  // publish takes under a microsecond; this covers a daemon descheduled mid-write.
  static constexpr int kShmStuckMs = 1000;

  // rate > 0: decimate to that many states a second on the samples' clock, as the daemon
  // does for WATCH (WatchDecimator); the states skipped do not count as lost.
  ShmWatcher(const std::string& socket_path, int timeout_ms, double rate = 0.0);
  ~ShmWatcher();
  ShmWatcher(const ShmWatcher&) = delete;
  ShmWatcher& operator=(const ShmWatcher&) = delete;

  // The next state; false when none came within timeout_ms (< 0: wait forever). Throws
  // ClientError when gfimud closes the connection or the ring is stuck mid-write.
  bool next(PublishedState& out, int timeout_ms);
  // The next state if one is published already; never waits and makes no system call
  // (but a clock read while a slot is mid-write). Throws ClientError when the ring has
  // been stuck mid-write for kShmStuckMs.
  bool try_next(PublishedState& out);
  // States overwritten before this watcher read them (it fell more than the ring behind).
  std::uint64_t lost() const { return lost_; }
  int fd() const { return epoll_.get(); }

 private:
  enum class Take { kState, kNone, kBusy };
  Take take(PublishedState& out);
  void drain_wakeup() noexcept;

  Client client_;
  std::vector<Fd> fds_;  // the memfd and this watcher's eventfd
  std::unique_ptr<ShmView> view_;
  Fd epoll_;
  WatchDecimator decimator_;
  std::uint64_t next_ = 0;
  std::uint64_t lost_ = 0;
  std::int64_t busy_since_ns_ = 0;  // when next_'s slot was first found mid-write (0: it was not)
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

// CSV for gfimuctl watch --raw --csv: the core log format (io/log_csv.hpp), so that the
// output replays: t, the sensors' readings, delay_<sensor> (Sample::offset), then t_real
// and seq, which the log reader ignores. `names`: the sensors in model order (CONFIG).
std::string sample_csv_header(const std::vector<std::string>& names);
// One row from a SAMPLE line; false when the line is not a SAMPLE of names.size() channels.
// A reading published as null (not finite) is an empty field.
bool sample_csv_row(std::string_view line, std::size_t channels, std::string& out);
// The sensor names of a CONFIG line, in model order (empty when it has none).
std::vector<std::string> config_sensor_names(std::string_view config_line);

}  // namespace gfimu::daemon
