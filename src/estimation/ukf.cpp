#include "estimation/ukf.hpp"

#include "estimation/ukf_kernels.hpp"

#include <cmath>
#include <string>

namespace gfimu {

namespace {
using Vec6 = Eigen::Matrix<double, 6, 1>;
using Mat6 = Eigen::Matrix<double, 6, 6>;
using Mat63 = Eigen::Matrix<double, 6, 3>;

// The quadratic entries of z (eq. 2) of a vector v: [vx^2, vy^2, vz^2, vxvy, vxvz, vyvz].
Vec6 quad(const Vec3& v) {
  Vec6 q;
  q << v.x() * v.x(), v.y() * v.y(), v.z() * v.z(), v.x() * v.y(), v.x() * v.z(), v.y() * v.z();
  return q;
}

// d quad(w) / dw at w.
Mat63 quad_jacobian(const Vec3& w) {
  Mat63 J;
  J << 2 * w.x(), 0, 0, 0, 2 * w.y(), 0, 0, 0, 2 * w.z(), w.y(), w.x(), 0, w.z(), 0, w.x(), 0, w.z(), w.y();
  return J;
}

Eigen::Matrix3d skew(const Vec3& v) {
  Eigen::Matrix3d m;
  m << 0, -v.z(), v.y(), v.z(), 0, -v.x(), -v.y(), v.x(), 0;
  return m;
}

// The strictly upper triangle of P from its lower one.
template <typename Mat>
void mirror_lower(Mat& P) {
  for (Eigen::Index j = 0; j < P.cols(); ++j) {
    for (Eigen::Index i = j + 1; i < P.rows(); ++i) P(j, i) = P(i, j);
  }
}

}  // namespace

template <int N, int D>
Ukf<N, D>::Ukf(const Model& model, const FilterConfig& cfg) : cfg_(cfg) {
  const int n = model.size();
  if ((N != Eigen::Dynamic && n != N) || n > kMaxN) {
    throw ModelError("Ukf<" + std::to_string(N) + "> cannot run a model with " + std::to_string(n) + " sensors");
  }
  offset_ = model.offset();
  proj_ = model.pinv();
  Rz_ = model.direct_cov();

  // Merwe scaled sigma-point weights.
  constexpr double kN = D;
  if (!sigma_spread_positive(cfg_, D)) {
    throw ModelError("filter: alpha^2 (" + std::to_string(D) + " + kappa) must be > 0");
  }
  const double lambda = cfg_.alpha * cfg_.alpha * (kN + cfg_.kappa) - kN;
  gamma2_ = kN + lambda;
  wc0_ = lambda / (kN + lambda) + (1.0 - cfg_.alpha * cfg_.alpha + cfg_.beta);
  wi_ = 1.0 / (2.0 * (kN + lambda));

  P0_.setZero();
  P0_.diagonal().template segment<3>(kFW).setConstant(cfg_.init_std_w * cfg_.init_std_w);
  P0_.diagonal().template segment<3>(kFA).setConstant(cfg_.init_std_a * cfg_.init_std_a);
  P0_.diagonal().template segment<3>(kFDw).setConstant(cfg_.init_std_dw * cfg_.init_std_dw);
  if constexpr (D == kFMaxDim) {
    if (!(cfg_.lin_tau > 0.0) || !(cfg_.lin_std > 0.0)) {
      throw ModelError("filter.linear_accel: tau and std must be > 0");
    }
    // a_lin starts at its stationary distribution; a_B's own uncertainty includes it.
    P0_.diagonal().template segment<3>(kFL).setConstant(cfg_.lin_std * cfg_.lin_std);
  }
  P_ = P0_;
}

template <int N, int D>
ZVec Ukf<N, D>::project(const YVec& y) const {
  // Coefficient-based: for these fixed sizes Eigen's GEMV kernel costs more than the sums.
  return proj_.lazyProduct(y - offset_);
}

template <int N, int D>
void Ukf<N, D>::init(const YVec& y) {
  const ZVec z = project(y);
  x_.template segment<3>(kFW) = omega_from_z(z);
  x_.template segment<3>(kFA) = z.template segment<3>(kZA);
  x_.template segment<3>(kFDw) = z.template segment<3>(kZDw);
  if constexpr (D == kFMaxDim) x_.template segment<3>(kFL).setZero();
  P_ = P0_;
  if (!x_.allFinite()) x_.setZero();
}

template <int N, int D>
void Ukf<N, D>::mirror_w() {
  x_.template segment<3>(kFW) = -x_.template segment<3>(kFW);
  // P' = S P S with S = diag(-1 on w, 1): flip the w rows and columns.
  P_.template topRows<3>() *= -1.0;
  P_.template leftCols<3>() *= -1.0;
}

template <int N, int D>
void Ukf<N, D>::reset_from(const YVec& y) {
  ++counters_.resets;
  init(y);
}

// ---- predict ----

template <int N, int D>
void Ukf<N, D>::predict_paper(double dt) {
  // eq. 4: F = I except dw -> w with gain dT.
  F_ = Transition{};
  F_.dt = dt;
  x_.template segment<3>(kFW) += dt * x_.template segment<3>(kFDw);
}

template <int N, int D>
void Ukf<N, D>::predict_rotating(double dt) {
  // a_B rotates with the body, a' = a + dT (a x w); the Jacobian F_aa = I - dT [w]x,
  // F_aw = dT [a]x propagates P (the bilinear term's second-order effect is O(dT^2)).
  const Vec3 w = x_.template segment<3>(kFW);
  const Vec3 a = x_.template segment<3>(kFA);
  F_ = Transition{};
  F_.dt = dt;
  F_.Faw = dt * skew(a);
  F_.Faa = Mat3::Identity() - dt * skew(w);
  x_.template segment<3>(kFA) += dt * a.cross(w);
  x_.template segment<3>(kFW) += dt * x_.template segment<3>(kFDw);
}

template <int N, int D>
double Ukf<N, D>::predict_linear_accel(double dt) {
  // g_B = a_B - a_lin rotates (under rotating_a), a_lin decays:
  //   a_B' = g + dT g x w + phi a_lin,  a_lin' = phi a_lin,  phi = exp(-dT / tau),
  // so F_aw = dT [g]x, F_aa = I - dT [w]x, F_al = (phi - 1) I + dT [w]x (without rotation:
  // 0, I and (phi - 1) I).
  const Vec3 w = x_.template segment<3>(kFW);
  const Vec3 l = x_.template segment<3>(kFL);
  const Vec3 g = x_.template segment<3>(kFA) - l;
  const double phi = std::exp(-dt / cfg_.lin_tau);
  F_ = Transition{};
  F_.dt = dt;
  F_.phi = phi;
  F_.Fal = (phi - 1.0) * Mat3::Identity();
  if (cfg_.rotating_a) {
    F_.Faw = dt * skew(g);
    F_.Faa -= dt * skew(w);
    F_.Fal += dt * skew(w);
  }
  x_.template segment<3>(kFA) = (cfg_.rotating_a ? Vec3(g + dt * g.cross(w)) : g) + phi * l;
  x_.template segment<3>(kFL) = phi * l;
  x_.template segment<3>(kFW) += dt * x_.template segment<3>(kFDw);
  // v_lin enters a_lin and, through it, a_B: var s^2 (1 - phi^2), scaled like a_B's noise
  // and by (1 + |a_lin|^2 / burst^2): a body that is accelerating changes its
  // acceleration faster than one at rest (the movements of a hand come in bursts).
  const double burst = cfg_.lin_burst > 0.0 ? 1.0 + l.squaredNorm() / (cfg_.lin_burst * cfg_.lin_burst) : 1.0;
  return cfg_.lin_std * cfg_.lin_std * (1.0 - phi * phi) * noise_scale_a() * burst;
}

template <int N, int D>
void Ukf<N, D>::propagate_covariance() {
  // F P F^T in place by blocks of F: its rows (F P), then its columns ((F P) F^T). Only the
  // w, a_B and a_lin rows of F differ from the identity, so each pass rewrites those three
  // rows (columns) of P from the old ones: a fraction of the flops of two dense products.
  const double dt = F_.dt;
  const auto rows = [&](int i) { return P_.template middleRows<3>(i); };
  const auto cols = [&](int i) { return P_.template middleCols<3>(i); };
  if (mixes_a()) {
    Eigen::Matrix<double, 3, D> Ra = F_.Faa.lazyProduct(rows(kFA));
    Ra.noalias() += F_.Faw.lazyProduct(rows(kFW));
    if constexpr (D == kFMaxDim) Ra.noalias() += F_.Fal.lazyProduct(rows(kFL));
    rows(kFW) += dt * rows(kFDw);
    rows(kFA) = Ra;
    if constexpr (D == kFMaxDim) rows(kFL) *= F_.phi;
    Eigen::Matrix<double, D, 3> Ca = cols(kFA).lazyProduct(F_.Faa.transpose());
    Ca.noalias() += cols(kFW).lazyProduct(F_.Faw.transpose());
    if constexpr (D == kFMaxDim) Ca.noalias() += cols(kFL).lazyProduct(F_.Fal.transpose());
    cols(kFW) += dt * cols(kFDw);
    cols(kFA) = Ca;
    if constexpr (D == kFMaxDim) cols(kFL) *= F_.phi;
  } else {
    rows(kFW) += dt * rows(kFDw);
    cols(kFW) += dt * cols(kFDw);
  }
}

template <int N, int D>
void Ukf<N, D>::add_process_noise(double dt, double q_lin) {
  const double qa = cfg_.q_a * cfg_.q_a * dt * noise_scale_a();
  const double qdw = cfg_.q_dw * cfg_.q_dw * dt * noise_scale_dw();
  const double qw = cfg_.q_w * cfg_.q_w * dt;
  // v_dw enters dw directly and w through the integration (filter_config.hpp): eq. 4's
  // backward Euler, the trapezoid rule or white jerk.
  using I = FilterConfig::Integration;
  const double qww = cfg_.integration == I::kEuler       ? qdw * dt * dt
                     : cfg_.integration == I::kTrapezoid ? qdw * dt * dt / 4.0
                                                         : qdw * dt * dt / 3.0;
  const double qwdw = cfg_.integration == I::kEuler ? qdw * dt : qdw * dt / 2.0;
  for (int i = 0; i < 3; ++i) {
    P_(kFA + i, kFA + i) += qa;
    P_(kFDw + i, kFDw + i) += qdw;
    P_(kFW + i, kFW + i) += qww + qw;
    P_(kFW + i, kFDw + i) += qwdw;
    P_(kFDw + i, kFW + i) += qwdw;
    if constexpr (D == kFMaxDim) {
      P_(kFA + i, kFA + i) += q_lin;
      P_(kFL + i, kFL + i) += q_lin;
      P_(kFA + i, kFL + i) += q_lin;
      P_(kFL + i, kFA + i) += q_lin;
    }
  }
}

template <int N, int D>
void Ukf<N, D>::predict(double dt) {
  double q_lin = 0.0;
  if constexpr (D == kFMaxDim) {
    q_lin = predict_linear_accel(dt);
  } else if (cfg_.rotating_a) {
    predict_rotating(dt);
  } else {
    predict_paper(dt);
  }
  propagate_covariance();
  add_process_noise(dt, q_lin);
  mirror_lower(P_);  // the two passes round the two triangles differently
}

template <int N, int D>
typename Ukf<N, D>::FMat Ukf<N, D>::last_F() const {
  FMat F = FMat::Identity();
  F.template block<3, 3>(kFW, kFDw).diagonal().setConstant(F_.dt);
  if (mixes_a()) {
    F.template block<3, 3>(kFA, kFW) = F_.Faw;
    F.template block<3, 3>(kFA, kFA) = F_.Faa;
  }
  if constexpr (D == kFMaxDim) {
    F.template block<3, 3>(kFA, kFL) = F_.Fal;
    F.template block<3, 3>(kFL, kFL) = F_.phi * Mat3::Identity();
  }
  return F;
}

// ---- update ----

template <int N, int D>
void Ukf<N, D>::repair_P() {
  // Symmetrise and add growing diagonal jitter; as a last resort fall back to P0.
  ++counters_.cholesky_recoveries;
  kernels::symmetrise(P_);
  const double scale = std::max(1e-12, P_.diagonal().cwiseAbs().maxCoeff());
  for (double eps = 1e-12; eps <= 1e-3; eps *= 100.0) {
    FMat Pj = P_;
    Pj.diagonal().array() += eps * scale;
    Eigen::LLT<FMat> llt(Pj);
    if (llt.info() == Eigen::Success && (Pj.diagonal().array() > 0.0).all()) {
      P_ = Pj;
      return;
    }
  }
  P_ = P0_;
}

template <int N, int D>
bool Ukf<N, D>::factor_w(Mat3& Lw) const {
  const Eigen::LLT<Mat3> llt(P_.template topLeftCorner<3, 3>());
  Lw = llt.matrixL();
  return llt.info() == Eigen::Success && (P_.diagonal().array() > 0.0).all();
}

// The unscented mean of z, the cross-covariance of the state with z and the innovation
// covariance S = Pzz + Rz, in closed form (docs/filter.md, "The UKF in z-space"). The sigma
// points are x and x +- gamma L_i with L = chol(P): only L_0..L_2 move w, and their w-block
// is Lw = chol(P_ww). z's linear entries (a_B, dw) are states, so their moments are P's; the
// quadratic entries q(w) = quad(w) at a sigma point are q(m) +- gamma J l_i + gamma^2 quad(l_i)
// (m the mean of w, J = d quad / dw at m, l_i = Lw's column i).
template <int N, int D>
void Ukf<N, D>::innovation_moments(const Mat3& Lw, ZVec& zbar, PxzMat& Pxz, ZMat& S) const {
  const Vec3 m = x_.template segment<3>(kFW);
  const Mat3 Pww = P_.template topLeftCorner<3, 3>();
  const Vec6 p(Pww(0, 0), Pww(1, 1), Pww(2, 2), Pww(0, 1), Pww(0, 2), Pww(1, 2));
  const Mat63 J = quad_jacobian(m);

  // Mean: E[wi wj] = mi mj + Pij.
  zbar.template head<3>() = x_.template segment<3>(kFA);
  zbar.template segment<3>(3) = x_.template segment<3>(kFDw);
  zbar.template tail<6>() = quad(m) + p;

  // Cross-covariance: the +- pairs cancel the even terms, leaving P_xw J^T exactly.
  Pxz.template leftCols<6>() = P_.template middleCols<6>(kFA);
  Pxz.template rightCols<6>().noalias() = P_.template leftCols<3>().lazyProduct(J.transpose());

  // Covariance of q: J P_ww J^T plus the fourth-order terms. The centre and the 2 D - 6
  // points that leave w unchanged deviate from the mean by -p, the 6 that move it by
  // +-gamma J l_i + r_i with r_i = gamma^2 quad(l_i) - p.
  Mat6 Pqq = J.lazyProduct(Pww.lazyProduct(J.transpose()));
  Pqq.noalias() += (wc0_ + static_cast<double>(2 * D - 6) * wi_) * p * p.transpose();
  for (int i = 0; i < 3; ++i) {
    const Vec6 r = gamma2_ * quad(Lw.col(i)) - p;
    Pqq.noalias() += (2.0 * wi_) * r * r.transpose();
  }

  S.template topLeftCorner<6, 6>() = P_.template block<6, 6>(kFA, kFA);
  S.template topRightCorner<6, 6>() = Pxz.template block<6, 6>(kFA, 6);
  S.template bottomLeftCorner<6, 6>() = Pxz.template block<6, 6>(kFA, 6).transpose();
  S.template bottomRightCorner<6, 6>() = Pqq;
  S += Rz_;
}

template <int N, int D>
void Ukf<N, D>::adapt_noise(const ZVec& nu, const ZMat& S) {
  // Normalised innovations of the a_B and dw entries (per entry, ~1 when consistent).
  double ea = 0, edw = 0;
  for (int i = 0; i < 3; ++i) {
    ea += nu(kZA + i) * nu(kZA + i) / S(kZA + i, kZA + i);
    edw += nu(kZDw + i) * nu(kZDw + i) / S(kZDw + i, kZDw + i);
  }
  // Fast attack (a surprising innovation raises the noise at once), slow release over
  // adapt_tau, so that the onset of a fast movement is not lagged.
  const double decay = std::exp(-F_.dt / cfg_.adapt_tau);
  eps_a_ = std::max(ea / 3.0 * noise_scale_a(), 1.0 + (eps_a_ - 1.0) * decay);
  eps_dw_ = std::max(edw / 3.0 * noise_scale_dw(), 1.0 + (eps_dw_ - 1.0) * decay);
}

// With S = L L^T (the innovation covariance) and B = L^-1 [Pxz^T nu]: the gain applied to
// the innovation is K nu = Pxz S^-1 nu = B_x^T b_nu, the covariance it removes
// K S K^T = B_x^T B_x, and the NIS nu^T S^-1 nu = |b_nu|^2. One factorisation
// (ukf_kernels.hpp) yields them all without forming L or B. False, with x and P unchanged, if S is not
// positive definite.
template <int N, int D>
bool Ukf<N, D>::gain_and_downdate(const ZMat& S, const PxzMat& Pxz, const ZVec& nu) {
  kernels::Stacked<D + 1> M;  // [S; Pxz; nu^T] in, [U; V_x; v^T] out (ukf_kernels.hpp)
  M.template topRows<kZDim>() = S;
  M.template middleRows<D>(kZDim) = Pxz;
  M.row(kZDim + D) = nu.transpose();
  ZVec inv_d;
  if (!kernels::factor_and_solve<D + 1>(M, inv_d)) return false;
  const ZVec v_d = M.row(kZDim + D).transpose().cwiseProduct(inv_d);  // D^-1 v
  x_.noalias() += M.template middleRows<D>(kZDim).lazyProduct(v_d);   // B_x^T b_nu = V_x D^-1 v
  kernels::downdate<D, D + 1>(M, inv_d, P_);
  nis_ = M.row(kZDim + D).dot(v_d.transpose());
  return true;
}

template <int N, int D>
bool Ukf<N, D>::update(const YVec& y) {
  bool clean = true;
  const ZVec zhat = project(y);
  Mat3 Lw;
  if (!factor_w(Lw)) {
    repair_P();
    clean = false;
    factor_w(Lw);
  }
  ZVec zbar;
  PxzMat Pxz;
  ZMat S;
  innovation_moments(Lw, zbar, Pxz, S);
  const ZVec nu = zhat - zbar;
  if (cfg_.adaptive && F_.dt > 0.0) adapt_noise(nu, S);

  if (!gain_and_downdate(S, Pxz, nu)) {
    ++counters_.cholesky_recoveries;
    clean = false;
    kernels::symmetrise(S);
    S += Rz_;  // the measurement noise alone is positive definite
    if (!gain_and_downdate(S, Pxz, nu)) {
      reset_from(y);
      return false;
    }
  }
  if (!x_.allFinite() || !P_.allFinite() || !std::isfinite(nis_)) {
    reset_from(y);
    nis_ = 0.0;
    return false;
  }
  return clean;
}

template <int N, int D>
bool Ukf<N, D>::zero_rate_update(double var_w, double var_dw) {
  // H x = [w; dw], measured 0: S = H P H^T + R, K = P H^T S^-1, x -= K H x, P -= K H P.
  // With L = chol(S) and B = L^-1 H P: K H x = B^T L^-1 (H x) and K H P = B^T B, so P stays
  // symmetric by construction.
  Eigen::Matrix<double, 6, D> HP;
  HP.template topRows<3>() = P_.template middleRows<3>(kFW);
  HP.template bottomRows<3>() = P_.template middleRows<3>(kFDw);
  Mat6 S;
  S.template leftCols<3>() = HP.template middleCols<3>(kFW);
  S.template rightCols<3>() = HP.template middleCols<3>(kFDw);
  S.diagonal().template head<3>().array() += var_w;
  S.diagonal().template tail<3>().array() += var_dw;
  const Eigen::LLT<Mat6> llt(S);
  if (llt.info() != Eigen::Success) return false;
  Vec6 hx;
  hx << x_.template segment<3>(kFW), x_.template segment<3>(kFDw);
  // L^-1 by forward substitution, row by row (6 rows: cheaper than the general solver).
  const Mat6 L = llt.matrixL();
  for (int i = 0; i < 6; ++i) {
    for (int j = 0; j < i; ++j) {
      HP.row(i) -= L(i, j) * HP.row(j);
      hx(i) -= L(i, j) * hx(j);
    }
    HP.row(i) /= L(i, i);
    hx(i) /= L(i, i);
  }
  const FVec x_new = x_ - HP.transpose().lazyProduct(hx);
  FMat P_new = P_;
  P_new.noalias() -= HP.transpose().lazyProduct(HP);
  kernels::symmetrise(P_new);
  if (!x_new.allFinite() || !P_new.allFinite() || !(P_new.diagonal().array() > 0.0).all()) return false;
  x_ = x_new;
  P_ = P_new;
  return true;
}

template class Ukf<12>;
template class Ukf<Eigen::Dynamic>;
template class Ukf<12, kFMaxDim>;
template class Ukf<Eigen::Dynamic, kFMaxDim>;

}  // namespace gfimu
