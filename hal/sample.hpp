// The value type every backend produces and the daemon consumes: one timestamped vector
// of single-axis accelerometer readings, with the instant each reading was taken. Plain,
// fixed-size and trivially copyable so it can cross threads through a lock-free queue
// without allocation.
// Threading: a value type, no sharing. Errors: none.
#pragma once

#include "base/limits.hpp"

#include <array>
#include <cstdint>
#include <limits>
#include <type_traits>

namespace hal {

// Capacity of a sample: every sensor a unit may have.
inline constexpr int kMaxChannels = gfimu::kMaxSensors;

// Bits of Sample::status.
enum SampleStatus : std::uint32_t {
  kSampleLooped = 1u << 0,       // first sample after a replay backend started its file again
  kSampleOverrun = 1u << 1,      // the backend missed its schedule before this sample
  kSampleBadValue = 1u << 2,     // a channel was not finite (the estimator flags it invalid)
  kSampleNoDataReady = 1u << 3,  // polled by timer: the data-ready line has been silent for backend.timeout
  kSampleGapSkipped = 1u << 4,   // a replayed log jumped forward further than the replay waits: not waited out
};

// Sample::temperature before a node's temperature is known (and for nodes without one).
inline constexpr std::array<float, kMaxChannels> no_temperatures() {
  std::array<float, kMaxChannels> a{};
  a.fill(std::numeric_limits<float>::quiet_NaN());
  return a;
}

struct Sample {
  double t = 0.0;            // the sensor's own time (s): kernel event time, or the log's t
  std::uint64_t seq = 0;     // backend sample counter, from 0
  std::int64_t rx_ns = 0;    // CLOCK_MONOTONIC when the sample arrived (latency measurement)
  int n = 0;                 // channels used in y, in model order
  std::uint32_t status = 0;  // SampleStatus bits
  std::array<double, kMaxChannels> y{};
  // When channel i's value was taken, in s after t, as the backend measured it (the time of
  // its chip's transfer or data-ready edge, its CAN frame's receive time; 0: at t). The
  // estimator adds the sensor's configured delay and aligns the channels to one instant.
  std::array<double, kMaxChannels> offset{};
  // The die temperature of node k (Backend::nodes() order), in degC, as last read (the
  // chip backends read it about once a second, not per sample); NaN where unknown.
  std::array<float, kMaxChannels> temperature = no_temperatures();
};
static_assert(std::is_trivially_copyable_v<Sample>);

}  // namespace hal
