// Per-sensor sample instants (docs/filter.md, "Sample instants"). The chips of a unit are
// not read at one instant: sensor i's value of the sample at t_k was taken at
//   T_ik = t_k + offset_ik + delay_i
// (offset: measured by the backend, hal::Sample::offset; delay: configured per sensor,
// Sensor::delay). Eq. 2 relates readings of one instant, so the Aligner keeps the last
// kHistory (T, value) pairs of each sensor and interpolates each one linearly to the
// common instant tau_k = t_k + d_ref, d_ref = min(0, min_i delay_i). With every delay >= 0
// (chips read after their data-ready edge) d_ref = 0: the output refers to the sample's
// own t and adds no latency. A value whose T equals tau passes through unchanged.
//
// Threading: one instance belongs to one thread. Errors: the constructor throws
// std::invalid_argument for a delay beyond kMaxDelay; align() never throws and never
// allocates (the history is sized at construction).
#pragma once

#include <cmath>
#include <span>
#include <vector>

namespace gfimu {

// The largest |delay| of a sensor and |offset| of a measured reading (s): 10 ms, several
// sample periods of any unit (and a 10 ms skew is a fault to fix, not to interpolate over).
inline constexpr double kMaxDelay = 0.01;

// A measured offset as the estimator uses it (and the daemon's recording writes it): one
// that is not finite or beyond kMaxDelay is no measurement, and reads as 0 (at t).
inline double usable_offset(double v) { return std::isfinite(v) && std::fabs(v) <= kMaxDelay ? v : 0.0; }

class Aligner {
 public:
  // Samples of history per sensor: a delay of up to kHistory - 1 sample periods is
  // interpolated (10 ms is 40 periods at 4 kHz).
  static constexpr int kHistory = 48;

  // delays: one per sensor (s). The history restarts after a step in t of more than
  // max_gap (s) or a t that does not increase; values that are not finite or beyond
  // max_abs (m/s^2) are passed on unchanged (the estimator refuses their sample) and never
  // enter the history, so they spoil no later sample.
  Aligner(std::span<const double> delays, double max_gap, double max_abs);

  int size() const { return n_; }
  // d_ref (s, <= 0): the aligned values are those of the instant t + d_ref.
  double reference_delay() const { return d_ref_; }

  // One sample: y and out have size() entries; offset has size() entries or none (all 0).
  // Returns the number of sensors whose value could not be interpolated at tau (the
  // history too short: the first sample, after a restart, a delay longer than the history,
  // or a reading taken before tau) and took their nearest value instead.
  int align(double t, std::span<const double> y, std::span<const double> offset, std::span<double> out) noexcept;

 private:
  void push(int i, double T, double v) noexcept;
  double at(int i, double tau, int& clamped) const noexcept;

  int n_;
  double max_gap_, max_abs_;
  double d_ref_ = 0.0;
  std::vector<double> delay_;
  std::vector<double> time_, value_;  // sensor i's ring at [i * kHistory, (i + 1) * kHistory)
  std::vector<int> head_, count_;     // slot of sensor i's newest pair, and how many it holds
  bool have_last_ = false;
  double t_last_ = 0.0;
};

}  // namespace gfimu
