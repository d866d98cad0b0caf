#include "estimation/still_detector.hpp"

#include <cmath>

namespace gfimu {

namespace {
constexpr double kG = 9.80665;  // m/s^2, standard gravity
}

StillDetector::StillDetector(const Model& model, const FilterConfig& cfg) : cfg_(cfg), n_(model.size()) {
  if (!(cfg_.still_window > 0.0)) throw ModelError("filter: still_window must be > 0");
  const Eigen::MatrixXd S = model.A().leftCols<3>();
  inv_var_ = model.noise_var().cwiseInverse();
  const Eigen::MatrixXd StW = S.transpose() * inv_var_.asDiagonal();
  const Eigen::Matrix3d info = StW * S;
  const Eigen::LLT<Eigen::Matrix3d> llt(info);
  if (llt.info() != Eigen::Success) throw ModelError("filter: the axis columns of A do not span 3 axes");
  fit_ = llt.solve(StW);
  sy_ = Vec::Zero(n_);
  sty_ = Vec::Zero(n_);
  syy_ = Vec::Zero(n_);
}

void StillDetector::reset() noexcept {
  s0_ = s1_ = s2_ = sw2_ = 0.0;
  sy_.setZero();
  sty_.setZero();
  syy_.setZero();
  gy_.setZero();
  gty_.setZero();
  g_slow_valid_ = false;
  elapsed_ = 0.0;
  fast_ratio_ = 0.0;
  still_ = false;
}

bool StillDetector::observe(double dt, const Vec& e) noexcept {
  if (!(dt > 0.0) || dt > cfg_.still_window) reset();
  if (!e.allFinite()) {
    reset();
    return false;
  }
  const Vec3 g = fit_.lazyProduct(e);
  // Age every sum by dt (weights times lambda, times t - dt), then add this sample at t = 0.
  if (s0_ > 0.0) {
    const double lam = std::exp(-dt / cfg_.still_window);
    s2_ = lam * (s2_ - 2.0 * dt * s1_ + dt * dt * s0_);
    s1_ = lam * (s1_ - dt * s0_);
    s0_ *= lam;
    sw2_ *= lam * lam;
    sty_ = lam * (sty_ - dt * sy_);
    sy_ *= lam;
    syy_ *= lam;
    gty_ = lam * (gty_ - dt * gy_);
    gy_ *= lam;
  }
  s0_ += 1.0;
  sw2_ += 1.0;
  sy_ += e;
  syy_ += e.cwiseProduct(e);
  gy_ += g;
  // Gravity over a window kSlow times longer: a turn moves it away from the short window's
  // by the turn rate times the difference of their lags, while the hand's sway, bounded,
  // does not accumulate.
  const double lam_slow = std::exp(-dt / (kSlow * cfg_.still_window));
  g_slow_ = g_slow_valid_ ? Vec3(lam_slow * g_slow_ + (1.0 - lam_slow) * g) : g;
  g_slow_valid_ = true;
  elapsed_ += dt > 0.0 ? dt : 0.0;

  // The window must hold several times the samples of a straight-line fit.
  const double n_eff = s0_ * s0_ / sw2_;
  const double stt = s2_ - s1_ * s1_ / s0_;
  if (n_eff < 10.0 || !(stt > 0.0) || elapsed_ < kSlow * cfg_.still_window) {
    still_ = false;
    return still_;
  }
  // Weighted variance about the fitted line, per sensor, over its noise variance; the
  // 1 - 2 / n_eff corrects for the two fitted parameters.
  double ratio = 0.0;
  for (int i = 0; i < n_; ++i) {
    const double slope = (sty_(i) - s1_ * sy_(i) / s0_) / stt;
    const double rss = syy_(i) - sy_(i) * sy_(i) / s0_ - slope * slope * stt;
    ratio += std::max(rss, 0.0) * inv_var_(i);
  }
  var_ratio_ = ratio / (n_ * s0_ * (1.0 - 2.0 / n_eff));
  // Gravity turns as dg/dt = g x w: its slope across g over |g| is the turn rate about the
  // two axes that are not vertical (a turn about g itself leaves no trace while dw = 0).
  const Vec3 gm = gy_ / s0_;
  g_norm_ = gm.norm();
  const Vec3 slope_g = (gty_ - s1_ * gm) / stt;
  const Vec3 u = gm / std::max(g_norm_, 1e-9);
  turn_rate_ = (slope_g - slope_g.dot(u) * u).norm() / std::max(g_norm_, 1e-9);
  tilt_ = (gm - g_slow_).norm();
  // The onset of a movement, within a few samples: this sample's deviation from the
  // window's mean over the noise, averaged over kFast of the window (the window's own
  // variance lags by its length).
  double dev = 0.0;
  for (int i = 0; i < n_; ++i) {
    const double r = e(i) - sy_(i) / s0_;
    dev += r * r * inv_var_(i);
  }
  const double lam_fast = std::exp(-dt / (kFast * cfg_.still_window));
  fast_ratio_ = lam_fast * fast_ratio_ + (1.0 - lam_fast) * dev / n_;
  still_ = fast_ratio_ < cfg_.still_var && var_ratio_ < cfg_.still_var && turn_rate_ < cfg_.still_rate &&
           std::abs(g_norm_ - kG) < cfg_.still_g && tilt_ < cfg_.still_g;
  return still_;
}

OffsetTracker::OffsetTracker(const Model& model, double walk) : n_(model.size()), walk2_(walk * walk) {
  const Eigen::MatrixXd S = model.A().leftCols<3>();
  const Eigen::VectorXd inv_var = model.noise_var().cwiseInverse();
  const Eigen::MatrixXd StW = S.transpose() * inv_var.asDiagonal();
  const Eigen::LLT<Eigen::Matrix3d> llt(Eigen::Matrix3d(StW * S));
  if (llt.info() != Eigen::Success) throw ModelError("filter: the axis columns of A do not span 3 axes");
  const Eigen::MatrixXd perp = Eigen::MatrixXd::Identity(n_, n_) - S * llt.solve(StW);
  perp_ = perp;
  // var(P_perp n) = P_perp R P_perp^T, of which each sensor's own entry is used.
  r_ = (perp * model.noise_var().asDiagonal() * perp.transpose()).diagonal();
  d_ = Vec::Zero(n_);
  p_ = Vec::Zero(n_);
  nu_ = Vec::Zero(n_);
}

void OffsetTracker::update(double dt, bool measure, const Vec& e, double scale) noexcept {
  if (dt > 0.0) p_.array() += walk2_ * dt;
  if (!measure || !e.allFinite() || !(scale > 0.0)) return;
  nu_.noalias() = perp_.lazyProduct(e);
  nu_ -= d_;
  bool outlier = false;
  for (int i = 0; i < n_; ++i) outlier = outlier || nu_(i) * nu_(i) > 16.0 * (p_(i) + scale * r_(i));
  if (outlier && ++rejected_ < kRelearn) return;
  if (outlier) {
    // kRelearn still windows in a row, all beyond the gate: the offset jumped rather than walked.
    // Its variance takes the jump in, so the following samples measure it afresh.
    p_ += nu_.cwiseProduct(nu_);
  }
  rejected_ = 0;
  for (int i = 0; i < n_; ++i) {
    const double k = p_(i) / (p_(i) + scale * r_(i));
    d_(i) += k * nu_(i);
    p_(i) *= 1.0 - k;
  }
}

}  // namespace gfimu
