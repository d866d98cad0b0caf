// A source of samples: the replay backend here, later spidev/i2c-dev/SocketCAN chips.
// Threading: one backend instance is driven by one I/O thread (next() blocks); name()
// and channels() may be called from any thread. Errors: construction throws BackendError
// naming the device or file; next() throws BackendError (file/line, device, errno) on a
// fault it cannot recover from, after which the backend counts as failed.
#pragma once

#include "hal/sample.hpp"

#include <cstddef>
#include <cstdint>
#include <stdexcept>
#include <stop_token>
#include <string>
#include <utility>
#include <vector>

namespace hal {

class BackendError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// One node of a backend: a chip or a CAN node, whose channels share one sampling instant
// (Sample::offset is the same for all of them).
struct NodeInfo {
  std::string name;           // the chip's device (/dev/spidev0.1, /dev/i2c-1@0x53) or CAN id (0x181)
  std::vector<int> channels;  // the sample channels it fills, in model order
};

// The clock Sample::t is on (docs/protocol.md, "Clocks"), so that the daemon can put the
// sample on CLOCK_REALTIME (STATE t_real).
enum class TimeBase {
  kMonotonic,  // CLOCK_MONOTONIC: GPIO line events, the pacing timer
  kRealtime,   // CLOCK_REALTIME: kernel receive timestamps (SO_TIMESTAMPNS)
  kLog,        // a replayed log's own t: no relation to the host's clocks
};

enum class NextResult {
  kSample,   // out holds a new sample
  kEnd,      // the source is exhausted (a replay file without loop); no more samples
  kStopped,  // stop was requested while waiting
};

class Backend {
 public:
  virtual ~Backend() = default;
  Backend() = default;
  Backend(const Backend&) = delete;
  Backend& operator=(const Backend&) = delete;

  // A short name for STATUS ("replay", later "spi:icm42688p" ...).
  virtual std::string name() const = 0;
  // A human-readable origin (file path, device path).
  virtual std::string source() const = 0;
  virtual std::size_t channels() const = 0;
  // Whether the source runs on its own clock (hardware, paced replay): then a full queue
  // downstream must drop samples. A source without a clock (replay at speed 0) may be
  // back-pressured instead.
  virtual bool paced() const = 0;
  // Blocks until the next sample is due, then fills out. Wakes within ~50 ms of a stop
  // request.
  virtual NextResult next(Sample& out, std::stop_token stop) = 0;
  // Backend-specific counters for STATUS (dropped epochs, reconfigured chips, bus errors,
  // error frames ...). Safe to call from any thread.
  virtual std::vector<std::pair<std::string, std::uint64_t>> counters() const { return {}; }
  // Why the backend is running in a fallback mode right now (polling by timer because its
  // data-ready line went silent, re-opening a CAN interface that went down), for STATUS's
  // health_reason; empty while it runs normally. Safe to call from any thread.
  virtual std::string degraded() const { return {}; }
  // The nodes and the channels each fills, for the per-node timing in STATUS; empty for a
  // source without nodes (a log replay). Fixed for the backend's lifetime; any thread.
  virtual std::vector<NodeInfo> nodes() const { return {}; }
  // Whether Sample::offset carries measured instants (so a recording keeps them in
  // delay_ columns): every source with nodes, and a log replay whose log has them.
  virtual bool measures_offsets() const { return !nodes().empty(); }
  // Which clock Sample::t is on. Fixed for the backend's lifetime; any thread.
  virtual TimeBase time_base() const { return TimeBase::kMonotonic; }
  // The latest die temperature of each node (nodes() order), degC, NaN where unknown (not
  // read yet, a node without a sensor); empty for a backend without temperatures. Any thread.
  virtual std::vector<double> temperatures() const { return {}; }
};

}  // namespace hal
