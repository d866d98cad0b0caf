// Per-sensor and per-filter health checks used by the Estimator:
//   - range:    a reading with |y| > max_abs is malformed, the sample is refused;
//   - stuck:    a sensor whose reading repeats exactly for stuck_samples samples while
//               other sensors change (so a still or noise-free input is not a fault);
//   - clipping: |y - 0| >= full_scale for clip_samples consecutive samples;
//   - recovery: a faulty sensor is trusted again after recover_samples clean samples;
//   - divergence: the windowed mean of the NIS (chi^2, 12 dof in z-space, mean 12) over
//               nis_window samples above nis_limit.
// A faulty sensor is excluded when N > 12 and the remaining rows of A keep full column
// rank (see Estimator): its reading is replaced by the value the other sensors' weighted
// least-squares fit (eq. 3) predicts for it, so the update uses only the others.
//
// Threading: one instance belongs to one thread. Errors: none; observe() never throws
// and never allocates (fixed-size storage for kMaxSensors sensors).
#pragma once

#include "base/limits.hpp"

#include <array>
#include <cstdint>
#include <span>

namespace gfimu {

static_assert(kMaxSensors <= 64, "the health masks hold one bit per sensor");

struct HealthConfig {
  double max_abs = 1.0e4;     // m/s^2 (about 1000 g): above this a reading is malformed
  double full_scale = 0.0;    // m/s^2: the sensors' range; 0 disables the clipping check
  int clip_samples = 3;       // consecutive samples at full scale that mark a sensor faulty
  int stuck_samples = 50;     // consecutive identical readings that mark it stuck (0: off)
  int recover_samples = 250;  // consecutive clean samples before a faulty sensor is trusted
  int nis_window = 100;       // samples in the divergence test (0: off)
  double nis_limit = 120.0;   // windowed mean NIS above this is divergence (10x its mean)
  // m/s^2: a tracked offset change (filter.offset_tracking) beyond this marks the sensor
  // faulty: a chip whose offset moved that far is broken, not drifting.
  double offset_limit = 0.5;
};

// The estimator's counters (events since it started) and the sensors' state now.
struct EstimatorHealth {
  std::uint64_t samples = 0;
  std::uint64_t resets = 0;
  std::uint64_t cholesky_recoveries = 0;
  std::uint64_t time_faults = 0;
  std::uint64_t gaps = 0;
  std::uint64_t invalid_samples = 0;  // refused: not finite, wrong size or out of range
  std::uint64_t out_of_range = 0;     // of those, a reading beyond HealthConfig::max_abs
  std::uint64_t divergences = 0;      // re-initialisations by the NIS test
  std::uint64_t sensor_faults = 0;    // sensors found stuck or clipping (events)
  std::uint64_t sensor_recoveries = 0;
  // samples in which a sensor's value could not be interpolated to the sample's instant
  // (filter.align: too little history) and took its nearest value
  std::uint64_t align_clamped = 0;
  std::uint64_t faulty_mask = 0;    // bit i: sensor i is faulty now
  std::uint64_t excluded_mask = 0;  // bit i: sensor i is excluded from the update now
  // Still periods (still_detector.hpp): samples found still, the t of the last one (while
  // has_still), and each sensor's tracked offset change since the calibration (m/s^2,
  // filter.offset_tracking), with the mask of those beyond HealthConfig::offset_limit.
  std::uint64_t still_samples = 0;
  bool has_still = false;
  double last_still = 0.0;
  std::array<float, kMaxSensors> offset_change{};
  std::uint64_t offset_fault_mask = 0;
  // The counters of a later estimator added (the daemon's stay cumulative across
  // calibrations); the masks become the later one's, since they say what is now.
  EstimatorHealth& operator+=(const EstimatorHealth& later) {
    samples += later.samples;
    resets += later.resets;
    cholesky_recoveries += later.cholesky_recoveries;
    time_faults += later.time_faults;
    gaps += later.gaps;
    invalid_samples += later.invalid_samples;
    out_of_range += later.out_of_range;
    divergences += later.divergences;
    sensor_faults += later.sensor_faults;
    sensor_recoveries += later.sensor_recoveries;
    align_clamped += later.align_clamped;
    faulty_mask = later.faulty_mask;
    excluded_mask = later.excluded_mask;
    still_samples += later.still_samples;
    if (later.has_still) {
      has_still = true;
      last_still = later.last_still;
    }
    offset_change = later.offset_change;  // relative to the later calibration
    offset_fault_mask = later.offset_fault_mask;
    return *this;
  }
};

enum class SensorFault : std::uint8_t { kNone, kStuck, kClipping };

class SensorHealth {
 public:
  SensorHealth(int n, const HealthConfig& cfg);

  // Whether every reading is within max_abs (and finite). Does not change the state.
  bool in_range(std::span<const double> y) const noexcept;
  // One accepted sample (finite, in range). Returns true if the set of faulty sensors
  // changed.
  bool observe(std::span<const double> y) noexcept;

  std::uint64_t faulty_mask() const { return faulty_; }
  SensorFault fault(int i) const { return fault_[static_cast<std::size_t>(i)]; }
  std::uint64_t stuck_events() const { return stuck_events_; }
  std::uint64_t clip_events() const { return clip_events_; }
  std::uint64_t recoveries() const { return recoveries_; }

 private:
  int n_;
  HealthConfig cfg_;
  bool have_last_ = false;
  std::array<double, kMaxSensors> last_{};
  std::array<std::int32_t, kMaxSensors> same_{};
  std::array<std::int32_t, kMaxSensors> clipped_{};
  std::array<std::int32_t, kMaxSensors> good_{};
  std::array<SensorFault, kMaxSensors> fault_{};
  std::uint64_t faulty_ = 0;
  std::uint64_t stuck_events_ = 0, clip_events_ = 0, recoveries_ = 0;
};

// The divergence test: a ring of the last nis_window NIS values and their sum. After a
// trigger the next test waits nis_window * 2^k samples (k: triggers since the last window
// that passed), so a unit whose model is off (an uncalibrated unit has a large NIS all the
// time, and re-initialising does not help it) is reset O(log t) times, not every window.
class NisMonitor {
 public:
  explicit NisMonitor(const HealthConfig& cfg) : window_(cfg.nis_window), limit_(cfg.nis_limit) {
    if (window_ > kMaxWindow) window_ = kMaxWindow;
  }
  // Adds one NIS; returns true when the window is full and its mean exceeds the limit
  // (the caller re-initialises the filter; the window restarts with the hold-off).
  bool add(double nis) noexcept;
  // Restart the window (a re-initialisation for another reason).
  void clear() noexcept {
    count_ = 0;
    next_ = 0;
    sum_ = 0.0;
  }
  double mean() const { return count_ ? sum_ / count_ : 0.0; }

 private:
  static constexpr int kMaxWindow = 1024;
  int window_;
  double limit_;
  std::array<double, kMaxWindow> ring_{};
  int count_ = 0, next_ = 0;
  double sum_ = 0.0;
  long holdoff_ = 0;  // samples to skip before testing again
  int strikes_ = 0;   // triggers since the last window that passed
};

}  // namespace gfimu
