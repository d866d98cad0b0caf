// The client protocol (docs/protocol.md): newline-delimited JSON, one object per line,
// every object with a "class". This file parses requests and formats replies; it knows
// nothing about sockets.
// Threading: pure functions, reentrant. Errors: parse_request() never throws (a bad
// request is a Request with kind kInvalid and a message); formatters append to a
// caller-owned string and never emit NaN or Inf (non-finite numbers become null).
#pragma once

#include "daemon/published.hpp"

#include <climits>
#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>

namespace gfimu::daemon {

inline constexpr int kProtoMajor = 1;
inline constexpr int kProtoMinor = 2;  // 1.1: STATE "smoothed", CONFIG "smoothing"; 1.2: SHM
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
  std::string error;   // kInvalid: why
};

// One request line (without the newline; a trailing '\r' is ignored).
Request parse_request(std::string_view line);

// JSON pieces.
void append_json_number(std::string& out, double v);  // null when not finite
// s as a JSON string that is always valid UTF-8 whatever s holds: '"', '\\' and control
// characters (C0 and DEL) escaped, each byte that is not part of valid UTF-8 replaced by
// U+FFFD. A value longer than max_bytes (bytes of s) is cut at a character boundary at or
// before max_bytes and ends in an escaped ellipsis ("\\u2026"), so the output is at most
// 6 * max_bytes + 8 bytes long. Output outside ASCII is only the valid UTF-8 of s.
void append_json_string(std::string& out, std::string_view s, std::size_t max_bytes = SIZE_MAX);
// The bound for text STATUS echoes from its inputs (error messages quoting a log or a
// config, paths, device and sensor names): one long or binary input field never makes
// STATUS large or invalid.
inline constexpr std::size_t kMaxEchoBytes = 256;
// STATUS is at most this long (the daemon drops its events and shortens its texts first).
inline constexpr std::size_t kMaxStatusBytes = 64 * 1024;

void format_version(std::string& out, std::string_view release);
void format_error(std::string& out, std::string_view message);
void format_watch_ack(std::string& out, bool enable, double rate);
// The SHM reply; the server sends it with the ring's memfd and the shared-memory
// eventfd attached (SCM_RIGHTS), in that order.
void format_shm(std::string& out, std::uint32_t layout, std::size_t bytes, std::size_t slots);
void format_state(std::string& out, const PublishedState& s);
// Names of the set bits of flags ("initialising", "reset", "repaired", "time_fault",
// "invalid", "degraded"), as a JSON array.
void append_flag_names(std::string& out, std::uint32_t flags);
bool state_is_finite(const PublishedState& s);

// Which watch bucket a timestamp falls in for a given rate: a watcher at `rate` Hz gets
// the first state of each bucket, so decimation follows the samples' own clock.
std::int64_t watch_bucket(double t, double rate);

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
