// Unscented Kalman Filter of section 3.
//   process (eq. 4):      a_k = a_{k-1} + v_a,  w_k = w_{k-1} + (dw_{k-1} + v_dw) dT,
//                         dw_k = dw_{k-1} + v_dw
//   observation (eq. 2):  y_k = A z(x_k) + a_o + n_k
// D is the state dimension: 9 for the paper's state, 12 under filter.linear_accel, which
// appends the linear (non-gravity) part of a_B, a_lin, as a mean-reverting state:
//   a_B = g_B + a_lin,  g_B rotates with the body (filter.rotating_a),
//   a_lin,k = phi a_lin,k-1 + v_lin,  phi = exp(-dT / tau),
//   var(v_lin) = s^2 (1 - phi^2) (1 + |a_lin,k-1|^2 / b^2)  (b = filter.linear_accel.burst)
// a_lin does not enter z, so the update's structure below is the same for both.
// The filter state is ordered [w, a_B, dw (, a_lin)] (kFW, kFA, kFDw, kFL), so that the
// lower-triangular square root of P moves w only in its first three columns: the other
// 2 D - 6 sigma points leave the quadratic terms of z unchanged. With that and the linearity of eq. 4 and of
// y in z, the unscented predict and update have closed forms (docs/filter.md,
// docs/performance.md), equal to the sigma-point computation up to rounding:
//   predict: F P F^T + Q;
//   update in z-space: zhat = Rz A^T R^-1 (y - a_o), Rz = (A^T R^-1 A)^-1, and
//   K = Pxz (Pzz + Rz)^-1, x+ = x + K (zhat - zbar), P+ = P - K Pxz^T, which equals the
//   y-space update (push-through identity) for any N >= 12 with A of full column rank.
// N is the number of sensors: 12 (fixed-size) or Eigen::Dynamic (any N up to kMaxSensors,
// storage sized at compile time, so no step touches the heap). Only the projection
// zhat = M (y - a_o) depends on N.
//
// Threading: one instance belongs to one thread. Errors: the constructor may throw;
// predict()/update() never throw, never allocate, and keep x and P finite (a failed
// Cholesky factorisation is repaired and counted; a non-finite result re-initialises).
#pragma once

#include "estimation/filter_config.hpp"
#include "model/model.hpp"

#include <Eigen/Dense>

#include <algorithm>
#include <cmath>
#include <cstdint>

namespace gfimu {

// Indices into the published state x = [a_B, w, dw] (State::x).
inline constexpr int kXDim = 9;
inline constexpr int kXA = 0;
inline constexpr int kXW = 3;
inline constexpr int kXDw = 6;
// Indices into the filter's own state [w, a_B, dw] (Ukf::x()).
inline constexpr int kFW = 0;
inline constexpr int kFA = 3;
inline constexpr int kFDw = 6;
inline constexpr int kFL = 9;  // a_lin (D = 12 only)
inline constexpr int kFMaxDim = 12;
static_assert(filter_states(false) == kXDim && filter_states(true) == kFMaxDim);

using XVec = Eigen::Matrix<double, kXDim, 1>;
using XMat = Eigen::Matrix<double, kXDim, kXDim>;
using ZMat = Eigen::Matrix<double, kZDim, kZDim>;

// Between the filter order [w, a, dw] and the published order [a, w, dw]; of a 12-state
// filter, the published state is its first nine entries.
XVec to_published(const XVec& xf);
XMat to_published(const XMat& Pf);
XVec to_filter(const XVec& x);
template <typename V>
XVec published_state(const V& xf) {
  return to_published(XVec(xf.template head<kXDim>()));
}
template <typename M>
XMat published_cov(const M& Pf) {
  return to_published(XMat(Pf.template topLeftCorner<kXDim, kXDim>()));
}

// A factor of dT such as exp(-dT / tau), kept for the last dT: a logged dT differs from
// the last one in its last bits (the difference of two parsed times), so the factor is
// reused while dT stays within 1e-9 of the dT it was computed for: exp(-dT / tau) then
// differs by at most 1e-9 dT / tau relative (1e-11 at 1 kHz with tau = 0.1 s). 12-state
// filter only: the 9-state one keeps its exact arithmetic.
struct DtMemo {
  double dt = -1.0;
  // True (and dt remembered) when the factor must be computed for d.
  bool stale(double d) {
    if (std::abs(d - dt) <= 1e-9 * d) return false;
    dt = d;
    return true;
  }
};

// The update's three largest kernels (the 12 x 12 Cholesky factor, the forward
// substitution, P - B^T B) run with 256-bit vectors where the CPU has AVX, chosen once at
// start-up; they give bit-identical results to the generic SSE2 code (ukf.cpp). For tests
// and benchmarks: set_vector_kernels(false) forces the generic code, (true) goes back to
// AVX if the CPU has it; both return what is now in use. Process-wide.
bool cpu_has_avx();
bool set_vector_kernels(bool on);
bool vector_kernels();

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
  using AMat = Eigen::Matrix<double, N, kZDim, 0, kMaxN, kZDim>;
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
  // eq. 4. The model is linear, so propagating the sigma points is exactly F P F^T + Q.
  void predict(double dt);
  // Unscented measurement update with y = A z(x) + a_o, in z-space. Returns false if the
  // step had to be repaired (factorisation failure or non-finite result).
  bool update(const YVec& y);

  // State [w, a_B, dw (, a_lin)] and covariance in the filter's order (kFW, kFA, kFDw, kFL).
  const FVec& x() const { return x_; }
  const FMat& P() const { return P_; }
  // The z-space measurement zhat of the last update (eq. 3, noise-weighted) and the
  // normalised innovation squared (zhat - zbar)^T (Pzz + Rz)^-1 (zhat - zbar), chi^2 with
  // 12 degrees of freedom. It differs from the y-space NIS by a term that does not depend
  // on the state (the residual of y outside the range of A, see residual()).
  const ZVec& zhat() const { return zhat_; }
  double nis() const { return nis_; }
  // y - A zhat - a_o of the last update: what the 12 entries of z cannot explain (zero
  // for N = 12). Computed on demand, for fault detection.
  YVec residual(const YVec& y) const;
  const UkfCounters& counters() const { return counters_; }
  // The transition matrix of the last predict(): F of eq. 4, or its Jacobian under
  // filter.rotating_a (for the RTS smoother, smoother.hpp). Built on demand from what
  // predict() kept (dT and, under rotating_a, the w and g_B it linearised about), so the
  // hot path stores six numbers instead of a D x D matrix.
  FMat last_F() const;
  // Current multipliers of the a_B and dw process noise (1 unless filter.adaptive).
  double noise_scale_a() const { return cfg_.adaptive ? std::clamp(eps_a_, 1.0, cfg_.adapt_max) : 1.0; }
  double noise_scale_dw() const {
    return cfg_.adaptive && cfg_.adapt_dw ? std::clamp(eps_dw_, 1.0, cfg_.adapt_max) : 1.0;
  }
  int size() const { return static_cast<int>(A_.rows()); }

 private:
  void reset_from(const YVec& y);
  void repair_P();

  AMat A_;
  YVec offset_;
  ProjMat proj_;   // Rz A^T R^-1: zhat = proj_ (y - a_o)
  ZMat Rz_;        // (A^T R^-1 A)^-1
  ZMat L_ = ZMat::Zero();  // the update's factor of Pzz + Rz: its strictly upper triangle stays 0
  ZMat A_ldl_ = ZMat::Zero();  // the 12-state factor's scratch: its columns before scaling
  FilterConfig cfg_;
  double lambda_ = 0.0, wc0_ = 0.0, wi_ = 0.0, gamma2_ = 0.0;

  FVec x_ = FVec::Zero();
  FMat P_ = FMat::Identity();
  FMat P0_ = FMat::Identity();
  ZVec zhat_ = ZVec::Zero();
  double nis_ = 0.0;
  double eps_a_ = 1.0, eps_dw_ = 1.0;  // averaged normalised innovations (adaptive noise)
  double last_dt_ = 0.0, last_phi_ = 1.0;  // last_F(): dT, and phi of a_lin
  // D = 12: exp(-dT / lin_tau), -expm1(-2 dT / lin_tau) and exp(-dT / adapt_tau) of the
  // last dT (nearly always the same).
  DtMemo lin_memo_, decay_memo_;
  double lin_phi_ = 1.0, lin_var_ = 0.0, decay_ = 1.0;
  Vec3 F_w_ = Vec3::Zero(), F_a_ = Vec3::Zero();  // last_F(): w, g_B before the last predict
  UkfCounters counters_;
};

extern template class Ukf<12>;
extern template class Ukf<Eigen::Dynamic>;
extern template class Ukf<12, kFMaxDim>;
extern template class Ukf<Eigen::Dynamic, kFMaxDim>;

}  // namespace gfimu
