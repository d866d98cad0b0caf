#include "estimation/still_detector.hpp"

#include <algorithm>
#include <cmath>

namespace gfimu {

namespace {
constexpr double kG = 9.80665;  // m/s^2, standard gravity

// (S^T R^-1 S)^-1 S^T R^-1 for the axis columns S of A: gravity from still readings.
Eigen::MatrixXd gravity_fit(const Model& model) {
  const Eigen::MatrixXd S = model.A().leftCols<3>();
  const Eigen::MatrixXd StW = S.transpose() * model.noise_var().cwiseInverse().asDiagonal();
  const Eigen::LLT<Eigen::Matrix3d> llt(Eigen::Matrix3d(StW * S));
  if (llt.info() != Eigen::Success) throw ModelError("filter: the axis columns of A do not span 3 axes");
  return llt.solve(StW);
}

// P_perp = I - S (S^T R^-1 S)^-1 S^T R^-1: what of y - a_o is not gravity.
Eigen::MatrixXd perp_of(const Model& model) {
  const Eigen::MatrixXd S = model.A().leftCols<3>();
  return Eigen::MatrixXd::Identity(model.size(), model.size()) - S * gravity_fit(model);
}
}  // namespace

StillDetector::StillDetector(const Model& model, const FilterConfig& cfg) : cfg_(cfg), n_(model.size()) {
  if (!(cfg_.still_window > 0.0)) throw ModelError("filter: still.window must be > 0");
  fit_ = gravity_fit(model);
  inv_var_ = model.noise_var().cwiseInverse();
  S_ = model.A().leftCols<3>();
  g_info_ = S_.transpose() * inv_var_.asDiagonal() * S_;
  tmp_ = Vec::Zero(n_);
  perp_b_ = Vec::Zero(n_);
  sy_ = Vec::Zero(n_);
  sty_ = Vec::Zero(n_);
  syy_ = Vec::Zero(n_);
}

void StillDetector::restart() noexcept {
  s0_ = s1_ = s2_ = sw2_ = 0.0;
  sy_.setZero();
  sty_.setZero();
  syy_.setZero();
  gy_.setZero();
  gty_.setZero();
  g_dev_.setZero();
  elapsed_ = 0.0;
}

void StillDetector::reset() noexcept {
  restart();
  var_ratio_ = turn_rate_ = g_norm_ = fast_ratio_ = g_chi2_ = mean_perp_ = 0.0;
  still_ = quiet_ = false;
}

bool StillDetector::observe(double dt, const Vec& e) noexcept {
  if (!(dt > 0.0) || dt > cfg_.still_window || !e.allFinite()) reset();
  if (!e.allFinite()) return false;
  const Vec3 g = fit_.lazyProduct(e);
  if (s0_ > 0.0) {
    // Age every sum by dt (weights times lambda, times t - dt); this sample is at t = 0.
    if (dt != dt_) {
      // The sample interval rarely changes: its decays are computed once per change.
      dt_ = dt;
      lam_ = std::exp(-dt / cfg_.still_window);
      lam_fast_ = std::exp(-dt / (kFast * cfg_.still_window));
      lam_mid_ = std::exp(-dt / (kMid * cfg_.still_window));
    }
    const double lam = lam_;
    s2_ = lam * (s2_ - 2.0 * dt * s1_ + dt * dt * s0_);
    s1_ = lam * (s1_ - dt * s0_);
    s0_ *= lam;
    sw2_ *= lam * lam;
    sty_ = lam * (sty_ - dt * sy_);
    sy_ *= lam;
    syy_ *= lam;
    gty_ = lam * (gty_ - dt * gy_);
    gy_ *= lam;
    elapsed_ += dt;
    // This sample against the window's line extrapolated to now, over the noise and the
    // line's own uncertainty there (h: its leverage). A movement's onset shows here within
    // a few samples; the window's variance would lag by its length.
    const double stt = s2_ - s1_ * s1_ / s0_;
    const bool line = s0_ >= 3.0 && stt > 0.0;
    const double tm = s1_ / s0_;
    const double h = 1.0 / s0_ + (line ? tm * tm / stt : 0.0);
    double dev = 0.0;
    for (int i = 0; i < n_; ++i) {
      const double mean = sy_(i) / s0_;
      const double slope = line ? (sty_(i) - tm * sy_(i)) / stt : 0.0;
      const double r = e(i) - (mean - slope * tm);
      dev += r * r * inv_var_(i);
    }
    dev /= n_ * (1.0 + h);
    // Clamped, so that the average recovers within a few of its time constants after a
    // movement however violent.
    const double lam_fast = lam_fast_;
    fast_ratio_ = lam_fast * fast_ratio_ + (1.0 - lam_fast) * std::min(dev, 10.0 * cfg_.still_var);
    // Gravity against the window's line, averaged over kMid of the window: a turn that
    // starts bends gravity away from the line long before the window's slope shows it.
    // Its Mahalanobis norm is chi-square with 3 degrees of freedom while still.
    const Vec3 gm = gy_ / s0_;
    const Vec3 slope_g = line ? Vec3((gty_ - tm * gy_) / stt) : Vec3::Zero();
    const double lam_mid = lam_mid_;
    g_dev_ = lam_mid * g_dev_ + (1.0 - lam_mid) * (g - (gm - slope_g * tm));
    const double var_mid = (1.0 - lam_mid) / (1.0 + lam_mid) * (1.0 + h);
    g_chi2_ = g_dev_.dot(g_info_ * g_dev_) / var_mid;
    if (fast_ratio_ > cfg_.still_var || g_chi2_ > kGravityGate) restart();
  }
  s0_ += 1.0;
  sw2_ += 1.0;
  sy_ += e;
  syy_ += e.cwiseProduct(e);
  gy_ += g;

  const double n_eff = s0_ * s0_ / sw2_;
  const double stt = s2_ - s1_ * s1_ / s0_;
  if (elapsed_ < kMinLength * cfg_.still_window || n_eff < 10.0 || !(stt > 0.0)) {
    still_ = quiet_ = false;
    return still_;
  }
  // Weighted variance about a line whose slope is gravity's alone (S times a 3-vector: the
  // rest of e is constant while still), per sensor, over its noise variance. Each sensor's
  // residual sum of squares grows by stt times the square of the slope it was denied; the
  // 1 - 2 / n_eff corrects for the fitted parameters.
  // P_perp = I - S fit_, and fit_ of the sums are the gravity sums.
  const double tm = s1_ / s0_;
  const Vec3 gm = gy_ / s0_;
  const Vec3 slope_g = (gty_ - tm * gy_) / stt;
  tmp_ = (sty_ - tm * sy_) / stt;  // every sensor's own slope
  perp_b_ = tmp_;
  perp_b_.noalias() -= S_.lazyProduct(slope_g);
  double ratio = 0.0;
  for (int i = 0; i < n_; ++i) {
    const double rss = syy_(i) - sy_(i) * sy_(i) / s0_ - tmp_(i) * tmp_(i) * stt;
    ratio += (std::max(rss, 0.0) + perp_b_(i) * perp_b_(i) * stt) * inv_var_(i);
  }
  var_ratio_ = ratio / (n_ * s0_ * (1.0 - 2.0 / n_eff));
  // The window's mean outside gravity's span: 0 while still, up to the offsets' error. A
  // steady dw (a reversal) or w (a steady turn about the vertical) shows only here.
  perp_b_ = sy_ / s0_;
  perp_b_.noalias() -= S_.lazyProduct(gm);
  mean_perp_ = perp_b_.cwiseAbs().maxCoeff();
  // Gravity turns as dg/dt = g x w: its slope across g over |g| is the turn rate about the
  // two axes that are not vertical (a turn about g itself leaves no trace while dw = 0).
  g_norm_ = gm.norm();
  const Vec3 u = gm / std::max(g_norm_, 1e-9);
  turn_rate_ = (slope_g - slope_g.dot(u) * u).norm() / std::max(g_norm_, 1e-9);
  quiet_ = fast_ratio_ < cfg_.still_var && var_ratio_ < cfg_.still_var && turn_rate_ < cfg_.still_rate &&
           std::abs(g_norm_ - kG) < cfg_.still_g;
  still_ = quiet_ && mean_perp_ < cfg_.still_offset;
  return still_;
}

OffsetTracker::OffsetTracker(const Model& model, double walk) : n_(model.size()), walk2_(walk * walk) {
  const Eigen::MatrixXd perp = perp_of(model);
  S_ = model.A().leftCols<3>();
  fit_ = gravity_fit(model);
  // var(P_perp n) = P_perp R P_perp^T, of which each sensor's own entry is used.
  r_ = (perp * model.noise_var().asDiagonal() * perp.transpose()).diagonal();
  d_ = Vec::Zero(n_);
  p_ = Vec::Zero(n_);
  nu_ = Vec::Zero(n_);
  sum_ = Vec::Zero(n_);
  held_ = Vec::Zero(n_);
}

void OffsetTracker::update(double dt, bool still, const Vec& e) noexcept {
  if (dt > 0.0) p_.array() += walk2_ * dt;
  if (!still || !e.allFinite()) {
    // A movement: the stretch being summed and the one held back may hold its onset.
    sum_.setZero();
    count_ = time_ = held_count_ = 0.0;
    return;
  }
  // P_perp e = e - S (fit e).
  const Vec3 g = fit_.lazyProduct(e);
  sum_ += e;
  sum_.noalias() -= S_.lazyProduct(g);
  count_ += 1.0;
  time_ += std::max(dt, 0.0);
  if (time_ < kStretch) return;
  if (held_count_ > 0.0) {
    nu_ = held_ / held_count_;
    measure(nu_, held_count_);
  }
  held_ = sum_;
  held_count_ = count_;
  sum_.setZero();
  count_ = time_ = 0.0;
}

void OffsetTracker::measure(const Vec& mean, double count) noexcept {
  nu_ = mean - d_;
  bool outlier = false;
  for (int i = 0; i < n_; ++i) outlier = outlier || nu_(i) * nu_(i) > 16.0 * (p_(i) + r_(i) / count);
  if (outlier && ++rejected_ < kRelearn) return;
  if (outlier) {
    // kRelearn stretches in a row, all beyond the gate: the offset jumped rather than walked.
    // Its variance takes the jump in, so that this stretch measures it afresh.
    p_ += nu_.cwiseProduct(nu_);
  }
  rejected_ = 0;
  for (int i = 0; i < n_; ++i) {
    const double k = p_(i) / (p_(i) + r_(i) / count);
    d_(i) += k * nu_(i);
    p_(i) *= 1.0 - k;
  }
}

}  // namespace gfimu
