// Still periods from the measurements alone (docs/filter.md, "Still periods"), and the
// offset change they make observable.
//
// While the unit is still (w = dw = 0), eq. 2 reduces to y = S g_B + a_o + n with S the axis
// columns of A (N x 3) and |g_B| = g. StillDetector tests that over a window that restarts
// whenever a sample leaves the straight line the window's readings follow by more than
// their noise (a movement begins), and otherwise grows, weighted exponentially: the
// readings vary at their noise level about a line that only gravity's turning may tilt,
// gravity fitted through S turns slower than a threshold and has the norm g, and what is
// not gravity, P_perp (y - a_o), is near 0. It never looks at the filter's state, whose
// w may be biased by the very offsets the still periods correct.
//
// OffsetTracker: the part of a_o in the span of S only shifts a_B; the rest, P_perp a_o with
// P_perp = I - S (S^T R^-1 S)^-1 S^T R^-1, corrupts dw and w and is observable while still:
// P_perp (y - a_o) = P_perp (a_o,true - a_o) + noise. Its change d since the calibration
// follows a random walk, measured by the mean of each stretch of still samples.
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

  // still: the readings fit w = dw = 0 with the offsets given (what filter.zero_rate
  // uses). quiet: they are constant but for gravity's turning, whatever their mean outside
  // gravity's span (what offset tracking measures): still, or the offsets changed, or a
  // steady dw or w the readings alone cannot tell from an offset.
  bool still() const { return still_; }
  bool quiet() const { return quiet_; }
  // The statistics of the last observe(): the mean over the sensors of the window's
  // variance about the line only gravity may tilt, over the noise variance (1 when still),
  // that of the latest samples about the window's line (fast_ratio), gravity's deviation
  // from its line (chi-square, 3 degrees of freedom), the rate at which the fitted gravity
  // turns (rad/s), its norm (m/s^2), the window's length (s since its restart) and the
  // largest |P_perp mean| over the sensors (m/s^2).
  double var_ratio() const { return var_ratio_; }
  double fast_ratio() const { return fast_ratio_; }
  double gravity_chi2() const { return g_chi2_; }
  double turn_rate() const { return turn_rate_; }
  double g_norm() const { return g_norm_; }
  double elapsed() const { return elapsed_; }
  double mean_perp() const { return mean_perp_; }
  // The window must be this fraction of still_window long before it may be called still;
  // the latest samples' ratio is averaged over kFast of it.
  static constexpr double kMinLength = 0.5;
  static constexpr double kFast = 0.05;
  // Gravity's deviation from the window's line is averaged over kMid of it; beyond
  // kGravityGate (chi-square, 3 degrees of freedom) a turn has begun and the window restarts.
  static constexpr double kMid = 0.15;
  static constexpr double kGravityGate = 12.0;

 private:
  void restart() noexcept;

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
  Eigen::Matrix3d g_info_;     // S^T R^-1 S: the information of one sample's gravity
  Vec3 g_dev_ = Vec3::Zero();  // the average of gravity less the line's prediction
  double g_chi2_ = 0.0;
  using SMat = Eigen::Matrix<double, Eigen::Dynamic, 3, 0, kMaxSensors, 3>;
  SMat S_;  // the axis columns of A; P_perp = I - S_ fit_
  Vec tmp_, perp_b_;
  double dt_ = 0.0, lam_ = 0.0, lam_fast_ = 0.0, lam_mid_ = 0.0;  // the decays over dt_
  double mean_perp_ = 0.0;
  bool quiet_ = false;
  double var_ratio_ = 0, turn_rate_ = 0, g_norm_ = 0, fast_ratio_ = 0;
  double elapsed_ = 0.0;
  bool still_ = false;
};

class OffsetTracker {
 public:
  using Vec = StillDetector::Vec;
  OffsetTracker(const Model& model, double walk);

  // dt (s) of random walk; then, if still, e (y - a_o with the calibrated offsets) joins
  // the current stretch of still samples. Each stretch of kStretch s is one Kalman update
  // of d, made once the next stretch has been still too: the last stretch before a
  // movement, which the detector may have seen late, is dropped. A stretch whose innovation
  // is beyond 4 sd on a sensor is skipped (motion the detector missed), unless kRelearn in a
  // row were: the offset jumped.
  void update(double dt, bool still, const Vec& e) noexcept;
  // The offset change since the calibration, in the complement of the span of S (m/s^2).
  const Vec& change() const { return d_; }
  const Vec& variance() const { return p_; }
  static constexpr double kStretch = 0.25;

 private:
  void measure(const Vec& mean, double count) noexcept;

  int n_;
  double walk2_;
  Eigen::Matrix<double, Eigen::Dynamic, 3, 0, kMaxSensors, 3> S_;  // P_perp = I - S_ fit_
  Eigen::Matrix<double, 3, Eigen::Dynamic, 0, 3, kMaxSensors> fit_;
  Vec r_;  // variance of one sample's P_perp (y - a_o), per sensor
  Vec d_, p_, nu_;
  // The stretch being summed (sum of P_perp e, samples, s) and the last complete one.
  Vec sum_, held_;
  double count_ = 0.0, time_ = 0.0, held_count_ = 0.0;
  static constexpr int kRelearn = 5;
  int rejected_ = 0;  // consecutive stretches beyond the gate
};

}  // namespace gfimu
