// Unscented Kalman Filter of section 3.
//   process (eq. 4):      a_k = a_{k-1} + v_a,  w_k = w_{k-1} + (dw_{k-1} + v_dw) dT,
//                         dw_k = dw_{k-1} + v_dw
//   observation (eq. 2):  y_k = A z(x_k) + a_o + n_k
// D is the state dimension: 9 for the paper's state, 12 under filter.linear_accel, which
// appends the linear (non-gravity) part of a_B, a_lin, as a mean-reverting state:
//   a_B = g_B + a_lin,  g_B rotates with the body (filter.rotating_a),
//   a_lin,k = phi a_lin,k-1 + v_lin,  phi = exp(-dT / tau),
//   var(v_lin) = s^2 (1 - phi^2) (1 + |a_lin,k-1|^2 / b^2)  (b = filter.linear_accel.burst)
//
// The filter state is ordered [w, a_B, dw (, a_lin)] (kFW, kFA, kFDw, kFL), so that the
// lower-triangular square root of P moves w only in its first three columns: the other
// 2 D - 6 sigma points leave the quadratic terms of z unchanged. With that, the linearity
// of eq. 4 and the linearity of y in z, the unscented predict and update have closed forms,
// equal to the sigma-point computation up to rounding (docs/filter.md, "The UKF in z-space"):
//   predict: F P F^T + Q (a linear model propagates the sigma points' covariance exactly);
//   update in z-space: zhat = Rz A^T R^-1 (y - a_o), Rz = (A^T R^-1 A)^-1 (Model), and
//   K = Pxz (Pzz + Rz)^-1, x+ = x + K (zhat - zbar), P+ = P - K Pxz^T, which equals the
//   y-space update for any N >= 12 with A of full column rank.
// N is the number of sensors: 12 (fixed size) or Eigen::Dynamic (any N up to kMaxSensors,
// storage sized at compile time, so no step touches the heap). Only the projection of eq. 3
// depends on N.
//
// Threading: one instance belongs to one thread. Errors: the constructor may throw;
// predict()/update() never throw, never allocate, and keep x and P finite (a failed
// Cholesky factorisation is repaired and counted; a non-finite result re-initialises).
#pragma once

#include "estimation/filter_config.hpp"
#include "model/model.hpp"

#include <Eigen/Dense>

#include <algorithm>
#include <cstdint>

namespace gfimu {

// Indices into the published state x = [a_B, w, dw] (State::x).
inline constexpr int kXDim = 9;
inline constexpr int kXA = 0;
inline constexpr int kXW = 3;
inline constexpr int kXDw = 6;
// Indices into the filter's own state [w, a_B, dw (, a_lin)] (Ukf::x()).
inline constexpr int kFW = 0;
inline constexpr int kFA = 3;
inline constexpr int kFDw = 6;
inline constexpr int kFL = 9;  // a_lin (D = 12 only)
inline constexpr int kFMaxDim = 12;
static_assert(filter_states(false) == kXDim && filter_states(true) == kFMaxDim);

using XVec = Eigen::Matrix<double, kXDim, 1>;
using XMat = Eigen::Matrix<double, kXDim, kXDim>;

// The published [a_B, w, dw] of a vector in the filter's order (a state, or the diagonal of
// its covariance): a 12-state filter publishes its first nine entries.
template <typename V>
XVec published_state(const V& xf) {
  XVec x;
  x << xf.template segment<3>(kFA), xf.template segment<3>(kFW), xf.template segment<3>(kFDw);
  return x;
}

struct UkfCounters {
  std::uint64_t cholesky_recoveries = 0;  // a factorisation of P_ww or of the innovation repaired
  std::uint64_t resets = 0;               // re-initialisations from the direct solution
};

template <int N, int D = kXDim>
class Ukf {
 public:
  static_assert(D == kXDim || D == kFMaxDim, "the state is [w, a_B, dw] or [w, a_B, dw, a_lin]");
  static constexpr int kDim = D;
  using FVec = Eigen::Matrix<double, D, 1>;
  using FMat = Eigen::Matrix<double, D, D>;
  static constexpr int kMaxN = (N == Eigen::Dynamic) ? kMaxSensors : N;
  using YVec = Eigen::Matrix<double, N, 1, 0, kMaxN, 1>;
  using ProjMat = Eigen::Matrix<double, kZDim, N, 0, kZDim, kMaxN>;

  Ukf(const Model& model, const FilterConfig& cfg);

  // Initialise x from the direct solution of eq. 3 and P from the configured stds.
  void init(const YVec& y);
  // Replace (w, P) by the mirrored hypothesis (-w): the quadratic terms of eq. 2 cannot tell
  // the two apart, only the evolution under eq. 4 with the measured dw can.
  void mirror_w();
  // Take over another filter's state and covariance (not its counters).
  void adopt(const Ukf& other) {
    x_ = other.x_;
    P_ = other.P_;
  }
  // eq. 4 (or its extension under rotating_a / linear_accel), then Q.
  void predict(double dt);
  // Unscented measurement update with y = A z(x) + a_o, in z-space. Returns false if the
  // step had to be repaired (factorisation failure or non-finite result).
  bool update(const YVec& y);
  // The pseudo-measurement w = 0, dw = 0 of a still period (filter.zero_rate) with noise
  // variances var_w and var_dw: a linear Kalman update, H selecting w and dw. Returns false,
  // with x and P unchanged, if its innovation covariance is not positive definite.
  bool zero_rate_update(double var_w, double var_dw);

  // State [w, a_B, dw (, a_lin)] and covariance in the filter's order (kFW, kFA, kFDw, kFL).
  const FVec& x() const { return x_; }
  const FMat& P() const { return P_; }
  // The normalised innovation squared of the last update, (zhat - zbar)^T (Pzz + Rz)^-1
  // (zhat - zbar), chi^2 with 12 degrees of freedom. It differs from the y-space NIS by a
  // term that does not depend on the state (the residual of y outside the range of A).
  double nis() const { return nis_; }
  const UkfCounters& counters() const { return counters_; }
  // The transition matrix of the last predict(): F of eq. 4, or its Jacobian under
  // rotating_a (for the RTS smoother, smoother.hpp), built from the blocks predict() kept.
  FMat last_F() const;
  int size() const { return static_cast<int>(proj_.cols()); }

 private:
  using Mat3 = Eigen::Matrix3d;
  using PxzMat = Eigen::Matrix<double, D, kZDim>;
  // F = I but for these blocks: w += dT dw, and the a_B rows under rotating_a or
  // linear_accel, a_B' = Faw w + Faa a_B + Fal a_lin (Jacobians); a_lin' = phi a_lin.
  struct Transition {
    double dt = 0.0;
    Mat3 Faw = Mat3::Zero(), Faa = Mat3::Identity(), Fal = Mat3::Zero();
    double phi = 1.0;
  };

  // predict(), one function per process model: each moves x and sets F_.
  void predict_paper(double dt);
  void predict_rotating(double dt);
  double predict_linear_accel(double dt);  // returns var(v_lin)
  void propagate_covariance();             // P = F P F^T
  // F's a_B rows differ from the identity (rotating_a or linear_accel).
  bool mixes_a() const { return D == kFMaxDim || cfg_.rotating_a; }
  void add_process_noise(double dt, double q_lin);
  // update(), in its steps.
  ZVec project(const YVec& y) const;  // eq. 3
  bool factor_w(Mat3& Lw) const;      // chol(P_ww)
  void innovation_moments(const Mat3& Lw, ZVec& zbar, PxzMat& Pxz, ZMat& S) const;
  void adapt_noise(const ZVec& nu, const ZMat& S);
  bool gain_and_downdate(const ZMat& S, const PxzMat& Pxz, const ZVec& nu);
  void reset_from(const YVec& y);
  void repair_P();
  double noise_scale_a() const { return cfg_.adaptive ? std::clamp(eps_a_, 1.0, cfg_.adapt_max) : 1.0; }
  double noise_scale_dw() const {
    return cfg_.adaptive && cfg_.adapt_dw ? std::clamp(eps_dw_, 1.0, cfg_.adapt_max) : 1.0;
  }

  YVec offset_;
  ProjMat proj_;  // Model::pinv(): zhat = proj_ (y - a_o)
  ZMat Rz_;       // Model::direct_cov(): (A^T R^-1 A)^-1
  FilterConfig cfg_;
  double wc0_ = 0.0, wi_ = 0.0, gamma2_ = 0.0;  // sigma-point weights and spread

  FVec x_ = FVec::Zero();
  FMat P_ = FMat::Identity();
  FMat P0_ = FMat::Identity();
  double nis_ = 0.0;
  double eps_a_ = 1.0, eps_dw_ = 1.0;  // averaged normalised innovations (adaptive noise)
  Transition F_;
  UkfCounters counters_;
};

extern template class Ukf<12>;
extern template class Ukf<Eigen::Dynamic>;
extern template class Ukf<12, kFMaxDim>;
extern template class Ukf<Eigen::Dynamic, kFMaxDim>;

}  // namespace gfimu
