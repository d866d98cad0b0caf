// The plain values the estimation thread publishes to the socket thread (through
// seqlock.hpp), and the ring of raw samples. Threading: value types. Errors: none.
#pragma once

#include "daemon/seqlock.hpp"
#include "estimation/sensor_health.hpp"
#include "hal/sample.hpp"

#include <array>
#include <cstdint>

namespace gfimu::daemon {

// Daemon-level bits of PublishedState::flags, above the estimator's StateFlag bits.
// The estimate is usable but its inputs were not clean (repaired factorisation, time
// fault, late or looped sample).
inline constexpr std::uint32_t kFlagDegraded = 1u << 8;
// No sample for backend.timeout: the last state republished once, flagged invalid, so a
// client that polls or watches never takes a frozen estimate for a live one.
inline constexpr std::uint32_t kFlagStale = 1u << 9;

// The fixed-lag smoothed state of an earlier sample (smoothing.lag), in STATE "smoothed".
struct PublishedSmoothed {
  bool valid = false;     // false: none for this sample (the first lag samples of a segment)
  std::uint64_t seq = 0;  // the smoothed sample's backend counter
  double t = 0.0;
  std::array<double, 9> x{};
  std::array<double, 9> sd{};
};

struct PublishedState {
  std::uint64_t index = 0;     // position in the published stream (SeqRing index)
  std::uint64_t seq = 0;       // the sample's backend counter
  double t = 0.0;              // the sample's own timestamp (s)
  double t_real = 0.0;         // the same instant on CLOCK_REALTIME (s; docs/protocol.md, "Clocks")
  std::array<double, 9> x{};   // a_B, w, dw
  std::array<double, 9> sd{};  // their standard deviations
  std::uint32_t flags = 0;     // StateFlag bits | kFlagDegraded
  double nis = 0.0;
  std::array<double, 3> sign_conf{};    // P(sign of w_i is right), State::sign_conf
  std::array<double, 4> q{1, 0, 0, 0};  // orientation quaternion [w x y z], State::q; STATE's rpy from it
  double yaw_std = 0.0;
  std::int64_t rx_ns = 0;   // CLOCK_MONOTONIC when the backend delivered the sample
  std::int64_t pub_ns = 0;  // CLOCK_MONOTONIC when the estimate was published
  bool smoothing = false;   // the engine smooths: STATE carries "smoothed" (null when !valid)
  PublishedSmoothed smoothed;
};

// One raw sample as the estimator took it (WATCH raw: SAMPLE), published beside the state
// it produced, under the same index, while a client watches raw samples.
struct PublishedSample {
  std::uint64_t index = 0;  // the PublishedState::index of the state it produced
  std::uint64_t seq = 0;    // the backend counter
  double t = 0.0;
  double t_real = 0.0;                             // as PublishedState::t_real
  int n = 0;                                       // channels used, model order
  std::uint64_t fault_mask = 0;                    // sensors faulty or excluded after this sample (sensor_health.hpp)
  std::array<double, hal::kMaxChannels> y{};       // m/s^2
  std::array<double, hal::kMaxChannels> offset{};  // hal::Sample::offset (s)
  std::array<float, hal::kMaxChannels> temperature{};  // hal::Sample::temperature, per node (NaN: unknown)
};

// The latest raw samples (by state index): half a second at 1 kHz for a socket thread that
// fell behind; a SAMPLE whose slot was overwritten is skipped (counted).
using SampleRing = SeqRing<PublishedSample, 512>;

// Filter health plus pipeline counters, republished after every sample.
struct HealthSnapshot {
  EstimatorHealth filter;                  // summed over the calibrations since start; masks: the active one's
  std::uint64_t stale_published = 0;       // stale states published (backend silent)
  std::uint64_t nonfinite_suppressed = 0;  // states not published because not finite
  std::uint64_t engine_generation = 0;     // which calibration produced the last state
};

}  // namespace gfimu::daemon
