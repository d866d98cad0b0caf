// The client protocol (docs/protocol.md): newline-delimited JSON, one object per line,
// every object with a "class". This file parses requests and formats every reply from
// plain inputs (STATUS from a StatusReport the daemon gathers); it knows nothing about
// sockets.
// Threading: pure functions, reentrant. Errors: parse_request() never throws (a bad
// request is a Request with kind kInvalid and a message); formatters append to a
// caller-owned string and never emit NaN or Inf (non-finite numbers become null).
#pragma once

#include "daemon/json.hpp"
#include "daemon/published.hpp"
#include "daemon/recorder.hpp"
#include "hal/backend.hpp"
#include "hal/config.hpp"
#include "hal/timing/timing_stats.hpp"

#include <climits>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <deque>
#include <optional>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

namespace gfimu::daemon {

inline constexpr int kProtoMajor = 1;
// 1.1: STATE "smoothed", CONFIG "smoothing"; 1.2: SHM; 1.3: STATUS "timing"; 1.4: WATCH "raw"
// and SAMPLE, STATE "t_real", STATUS "chips" (temperatures).
inline constexpr int kProtoMinor = 4;
// A request line longer than this (excluding the newline) is refused and the client
// disconnected.
inline constexpr std::size_t kMaxRequestBytes = 4096;
// Highest watch rate a client may ask for (Hz); the sample rate caps it anyway.
inline constexpr double kMaxWatchRate = 100000.0;

struct Request {
  enum class Kind { kInvalid, kPoll, kWatch, kStatus, kConfig, kVersion, kShm };
  Kind kind = Kind::kInvalid;
  bool enable = true;  // WATCH
  double rate = 0.0;   // WATCH: Hz; 0 = every sample
  bool raw = false;    // WATCH: SAMPLEs as well
  std::string error;   // kInvalid: why
};

// One request line (without the newline; a trailing '\r' is ignored).
Request parse_request(std::string_view line);

// The bound for text STATUS echoes from its inputs (error messages quoting a log or a
// config, paths, device and sensor names): one long or binary input field never makes
// STATUS large or invalid.
inline constexpr std::size_t kMaxEchoBytes = 256;
// STATUS is at most this long (the daemon drops its events and shortens its texts first).
inline constexpr std::size_t kMaxStatusBytes = 64 * 1024;

void format_version(std::string& out, std::string_view release);
void format_error(std::string& out, std::string_view message);
void format_watch_ack(std::string& out, bool enable, double rate, bool raw = false);
// The SHM reply; the server sends it with the ring's memfd and the shared-memory
// eventfd attached (SCM_RIGHTS), in that order.
void format_shm(std::string& out, std::uint32_t layout, std::size_t bytes, std::size_t slots);
void format_state(std::string& out, const PublishedState& s);
// SAMPLE: the raw sample behind a state; nodes names node k of s.temperature (hal::Backend::
// nodes()), and only the nodes whose temperature is known are listed.
void format_sample(std::string& out, const PublishedSample& s, const std::vector<std::string>& nodes);

// The socket server's counters (STATUS client_stats).
struct ServerStats {
  std::size_t clients = 0;                // connected now
  std::uint64_t clients_total = 0;        // accepted since start
  std::uint64_t clients_rejected = 0;     // refused: max_clients or the per-user share reached
  std::uint64_t clients_idle_closed = 0;  // closed: no request within kFirstRequestTimeoutNs
  std::uint64_t accept_backoffs = 0;      // accept4 out of fds or memory: listening paused
  std::uint64_t clients_overflowed = 0;   // disconnected because they did not read
  std::uint64_t messages_dropped = 0;     // messages lost to full client buffers
  std::uint64_t bad_requests = 0;         // answered with ERROR
  std::uint64_t oversized_requests = 0;   // over kMaxRequestBytes: ERROR and disconnect
  std::uint64_t states_skipped = 0;       // states the socket thread fell too far behind for
  std::uint64_t samples_skipped = 0;      // states sent to raw watchers without a SAMPLE (none, or overwritten)
  std::uint64_t rate_limited = 0;         // requests refused: over the per-client rate
  std::uint64_t shm_handed = 0;           // SHM replies sent (shared-memory watchers attached)
};

struct StatusEvent {
  double uptime = 0.0;  // s since the daemon started
  std::string what;
};

// What STATUS reports, gathered by the daemon on its control thread.
struct StatusReport {
  std::string release;
  double uptime = 0.0;  // s since start
  bool ready = false;   // the backend has delivered a sample
  HealthSnapshot health;
  std::uint64_t dropped = 0;  // samples lost to a full queue
  std::string backend, backend_state, backend_source;
  bool backend_down = false;     // stalled or failed: the states are not live
  std::string backend_degraded;  // hal::Backend::degraded(): why it runs in a fallback mode
  std::string backend_error;     // after a failure
  std::uint64_t backend_delivered = 0;
  std::vector<std::pair<std::string, std::uint64_t>> backend_counters;  // hal::Backend::counters()
  std::vector<hal::NodeInfo> nodes;                                     // hal::Backend::nodes(), for "timing"
  hal::TimingSnapshot timing;                                           // Pipeline::timing(), node k = nodes[k]
  std::vector<double> temperatures;  // hal::Backend::temperatures(), node k = nodes[k]; empty: none
  std::vector<std::string> sensors;  // names in model order, for the faulty and excluded lists
  std::deque<StatusEvent> events;    // the recent ones, oldest first
  std::uint64_t events_total = 0;
  // The active calibration (an empty file and hash before there is one).
  std::string calibration_file, calibration_hash;
  bool from_calibration = false;  // a calibration block, else the geometry
  std::uint64_t generation = 0;
  std::uint64_t reloads = 0, reload_errors = 0;
  std::string last_reload_error;
  std::vector<std::string> not_applied;  // keys the last applied reload changed but left as they were
  ServerStats clients;
  std::optional<RecorderStatus> recording;  // none: recording off
};
// At most this many not_applied keys are listed (then "... N more"); the log has them all.
inline constexpr std::size_t kMaxNotApplied = 64;

// STATUS, always valid JSON and at most kMaxStatusBytes: every text it echoes from an
// input (error messages quoting a log or a config, paths, names) is escaped and cut at
// kMaxEchoBytes; should the whole still be too long, it goes again without the events
// and with texts cut shorter, and as a last resort as its counters alone.
void format_status(std::string& out, const StatusReport& r);

// STATUS "timing" read back, for gfimuctl timing: one row per node.
struct TimingRow {
  std::string node;
  std::vector<std::string> channels;
  std::uint64_t samples = 0;
  std::optional<double> mean, std, spread;  // s; none while the node has no samples
};
// The "timing" array of a STATUS line, and its window (s); nullopt when the line has none
// or it is not in the shape format_status writes.
std::optional<std::vector<TimingRow>> parse_status_timing(std::string_view status, double* window = nullptr);
// A table of the rows for a terminal, offsets in microseconds.
std::string format_timing_table(const std::vector<TimingRow>& rows, double window);

// STATUS "chips" read back, for gfimuctl status: each chip and its temperature (degC; none
// while unknown). nullopt when the line has no "chips" (a daemon before 1.4).
struct ChipRow {
  std::string name;
  std::optional<double> temperature;
};
std::optional<std::vector<ChipRow>> parse_status_chips(std::string_view status);

// The names of the set bits of mask, comma-separated ("S1,S7").
std::string sensor_list(const std::vector<std::string>& names, std::uint64_t mask);

struct Engine;
// CONFIG: the active engine's sensors, calibration and filter tuning, and the backend.
void format_config(std::string& out, const Engine& e, const hal::BackendConfig& backend);
bool state_is_finite(const PublishedState& s);

// Which watch bucket a timestamp falls in for a given rate: a watcher at `rate` Hz gets
// the first state of each bucket, so decimation follows the samples' own clock.
inline std::int64_t watch_bucket(double t, double rate) {
  // The 1e-9 s guard keeps t = k/rate (which may be stored as k/rate - 1 ulp) in bucket k.
  return static_cast<std::int64_t>(std::floor((t + 1e-9) * rate));
}

// A watch decimated to `rate` Hz (0: every state): pass(t) is true for the first state of
// each watch_bucket. The daemon keeps one per WATCH client, a ShmWatcher one of its own,
// so both decimate alike.
class WatchDecimator {
 public:
  explicit WatchDecimator(double rate = 0.0) : rate_(rate) {}
  bool pass(double t) {
    if (rate_ <= 0.0) return true;
    const std::int64_t b = watch_bucket(t, rate_);
    if (b == last_) return false;
    last_ = b;
    return true;
  }

 private:
  double rate_;
  std::int64_t last_ = INT64_MIN;
};

}  // namespace gfimu::daemon
