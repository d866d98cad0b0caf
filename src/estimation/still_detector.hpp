// Still periods from the measurements alone (docs/filter.md, "Still periods"), and the
// offset change they make observable.
//
// While the unit is still (w = dw = 0), eq. 2 reduces to y = S g_B + a_o + n with S the axis
// columns of A (N x 3) and |g_B| = g. StillDetector tests that over an exponential window:
// the readings vary at their noise level about a straight line, gravity fitted through S
// turns slower than a threshold and has the norm g. It never looks at the filter's state,
// whose w may be biased by the very offsets the still periods correct.
//
// OffsetTracker: the part of a_o in the span of S only shifts a_B; the rest, P_perp a_o with
// P_perp = I - S (S^T R^-1 S)^-1 S^T R^-1, corrupts dw and w and is observable from one still
// period: P_perp (y - a_o) = P_perp (a_o,true - a_o) + noise. Its change d since the
// calibration follows a random walk; each still sample is a Kalman update of it.
//
// Threading: one instance belongs to one thread. Errors: the constructors may throw
// ModelError; observe() / update() never throw and never allocate.
#pragma once

#include "estimation/filter_config.hpp"
#include "model/model.hpp"

#include <Eigen/Dense>

namespace gfimu {

class StillDetector {
 public:
  using Vec = Eigen::Matrix<double, Eigen::Dynamic, 1, 0, kMaxSensors, 1>;
  StillDetector(const Model& model, const FilterConfig& cfg);

  // One sample's readings less the offsets (y - a_o - d), dt (s) after the previous one
  // (<= 0: the first of a new window). Returns whether the unit is still now.
  bool observe(double dt, const Vec& e) noexcept;
  void reset() noexcept;

  bool still() const { return still_; }
  // The statistics of the last observe(): the mean over the sensors of the windowed variance
  // about a straight line over the noise variance (1 when still), the rate at which the
  // fitted gravity turns (rad/s) and its norm (m/s^2).
  double var_ratio() const { return var_ratio_; }
  double turn_rate() const { return turn_rate_; }
  double g_norm() const { return g_norm_; }
  // |g over the window - g over kSlow windows| (m/s^2).
  double tilt() const { return tilt_; }
  // The window's mean of e (what observe() was given) and its variance over the noise's.
  Vec mean() const { return sy_ / s0_; }
  double n_eff() const { return s0_ * s0_ / sw2_; }
  static constexpr double kSlow = 5.0;
  static constexpr double kFast = 0.1;
  double fast_ratio() const { return fast_ratio_; }

 private:
  using GMat = Eigen::Matrix<double, 3, Eigen::Dynamic, 0, 3, kMaxSensors>;
  FilterConfig cfg_;
  int n_;
  GMat fit_;  // (S^T R^-1 S)^-1 S^T R^-1: gravity from y - a_o while still
  Vec inv_var_;
  // Exponentially weighted sums over the window, times measured from now: sum w, sum w t,
  // sum w t^2, sum w^2 and, per sensor and per axis of g, sum w e, sum w t e, sum w e^2.
  double s0_ = 0, s1_ = 0, s2_ = 0, sw2_ = 0;
  Vec sy_, sty_, syy_;
  Vec3 gy_ = Vec3::Zero(), gty_ = Vec3::Zero();
  double var_ratio_ = 0, turn_rate_ = 0, g_norm_ = 0, tilt_ = 0, fast_ratio_ = 0;
  Vec3 g_slow_ = Vec3::Zero();
  bool g_slow_valid_ = false;
  double elapsed_ = 0.0;
  bool still_ = false;
};

class OffsetTracker {
 public:
  using Vec = StillDetector::Vec;
  OffsetTracker(const Model& model, double walk);

  // dt (s) of random walk; then, if measure, one Kalman update from e, the mean of
  // y - a_o (the calibrated offsets) over a still window, whose noise variance is scale
  // times one sample's (StillDetector: var_ratio / n_eff; the tremor of a hand raises it).
  // A window whose innovation is beyond 4 sd on a sensor is skipped (motion the detector
  // missed), unless kRelearn windows in a row were: the offset jumped.
  void update(double dt, bool measure, const Vec& e, double scale) noexcept;
  // The offset change since the calibration, in the complement of the span of S (m/s^2).
  const Vec& change() const { return d_; }
  const Vec& variance() const { return p_; }

 private:
  using PMat = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, 0, kMaxSensors, kMaxSensors>;
  int n_;
  double walk2_;
  PMat perp_;  // P_perp
  Vec r_;      // variance of one sample's P_perp (y - a_o), per sensor
  Vec d_, p_, nu_;
  static constexpr int kRelearn = 5;
  int rejected_ = 0;  // consecutive still windows beyond the gate
};

}  // namespace gfimu
