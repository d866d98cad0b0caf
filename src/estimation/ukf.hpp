// Unscented Kalman Filter of section 3 with state x = [a_B, w, dw] (9 entries).
//   process (eq. 4):      a_k = a_{k-1} + v_a,  w_k = w_{k-1} + (dw_{k-1} + v_dw) dT,
//                         dw_k = dw_{k-1} + v_dw
//   observation (eq. 2):  y_k = A z(x_k) + a_o + n_k
// N is the number of sensors: 12 (fixed-size) or Eigen::Dynamic (any N up to
// kMaxSensors, still without heap allocation: storage is sized for kMaxSensors).
//
// Threading: one instance belongs to one thread. Errors: the constructor may throw;
// predict()/update() never throw, never allocate, and keep x and P finite (a failed
// Cholesky factorisation is repaired and counted; a non-finite result re-initialises).
#pragma once

#include "estimation/filter_config.hpp"
#include "model/model.hpp"

#include <Eigen/Dense>

#include <cstdint>

namespace gfimu {

inline constexpr int kMaxSensors = 64;

// Indices into the state x.
inline constexpr int kXDim = 9;
inline constexpr int kXA = 0;
inline constexpr int kXW = 3;
inline constexpr int kXDw = 6;

using XVec = Eigen::Matrix<double, kXDim, 1>;
using XMat = Eigen::Matrix<double, kXDim, kXDim>;

struct UkfCounters {
  std::uint64_t cholesky_recoveries = 0;  // sigma-point or innovation factorisation repaired
  std::uint64_t resets = 0;               // re-initialisations from the direct solution
};

template <int N>
class Ukf {
 public:
  static constexpr int kMaxN = (N == Eigen::Dynamic) ? kMaxSensors : N;
  using YVec = Eigen::Matrix<double, N, 1, 0, kMaxN, 1>;
  using YMat = Eigen::Matrix<double, N, N, 0, kMaxN, kMaxN>;
  using AMat = Eigen::Matrix<double, N, kZDim, 0, kMaxN, kZDim>;
  using PinvMat = Eigen::Matrix<double, kZDim, N, 0, kZDim, kMaxN>;
  using XYMat = Eigen::Matrix<double, kXDim, N, 0, kXDim, kMaxN>;
  using YXMat = Eigen::Matrix<double, N, kXDim, 0, kMaxN, kXDim>;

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
  // eq. 4. The model is linear, so propagating the sigma points is exactly F P F^T + Q.
  void predict(double dt);
  // Unscented measurement update with y = A z(x) + a_o. Returns false if the step had
  // to be repaired (factorisation failure or non-finite result).
  bool update(const YVec& y);

  const XVec& x() const { return x_; }
  const XMat& P() const { return P_; }
  const YVec& innovation() const { return nu_; }
  // Normalised innovation squared of the last update, nu^T Pyy^-1 nu (chi^2 with N dof).
  double nis() const { return nis_; }
  const UkfCounters& counters() const { return counters_; }
  int size() const { return static_cast<int>(A_.rows()); }

 private:
  bool factor_sigma(const XMat& P);
  void reset_from(const YVec& y);

  AMat A_;
  YVec offset_;
  YVec R_;  // diagonal of the observation noise covariance
  PinvMat pinv_;
  FilterConfig cfg_;
  double lambda_ = 0.0, wm0_ = 0.0, wc0_ = 0.0, wi_ = 0.0, gamma_ = 0.0;

  XVec x_ = XVec::Zero();
  XMat P_ = XMat::Identity();
  XMat P0_ = XMat::Identity();
  XMat L_ = XMat::Zero();  // sqrt((n+lambda) P), columns are sigma offsets
  Eigen::LLT<XMat> llt_x_;
  // Update workspace (members so that no step allocates for N = Dynamic).
  YMat Pyy_;
  XYMat Pxy_;
  YXMat Kt_;
  Eigen::Matrix<double, N, kZDim, 0, kMaxN, kZDim> APzz_;
  Eigen::LLT<YMat> llt_y_;
  YVec nu_;
  YVec ybar_;
  double nis_ = 0.0;
  UkfCounters counters_;
};

extern template class Ukf<12>;
extern template class Ukf<Eigen::Dynamic>;

}  // namespace gfimu
