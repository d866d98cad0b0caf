#include "estimation/ukf.hpp"

#include <algorithm>
#include <cmath>
#include <string>

namespace gfimu {

namespace {
constexpr int kSigma = 2 * kXDim + 1;
using SigmaX = Eigen::Matrix<double, kXDim, kSigma>;
using SigmaZ = Eigen::Matrix<double, kZDim, kSigma>;

template <typename Mat>
void symmetrise(Mat& P) {
  P = (0.5 * (P + P.transpose())).eval();
}
}  // namespace

template <int N>
Ukf<N>::Ukf(const Model& model, const FilterConfig& cfg) : cfg_(cfg) {
  const int n = model.size();
  if ((N != Eigen::Dynamic && n != N) || n > kMaxN) {
    throw ModelError("Ukf<" + std::to_string(N) + "> cannot run a model with " + std::to_string(n) + " sensors");
  }
  A_ = model.A();
  offset_ = model.offset();
  R_ = model.noise_var();
  pinv_ = model.pinv();
  Pyy_.resize(n, n);
  Pxy_.resize(kXDim, n);
  Kt_.resize(n, kXDim);
  APzz_.resize(n, kZDim);
  nu_ = YVec::Zero(n);
  ybar_ = YVec::Zero(n);

  // Merwe scaled sigma-point weights.
  constexpr double kN = kXDim;
  lambda_ = cfg_.alpha * cfg_.alpha * (kN + cfg_.kappa) - kN;
  if (!(kN + lambda_ > 0.0)) throw ModelError("filter: alpha^2 (9 + kappa) must be > 0");
  gamma_ = std::sqrt(kN + lambda_);
  wm0_ = lambda_ / (kN + lambda_);
  wc0_ = wm0_ + (1.0 - cfg_.alpha * cfg_.alpha + cfg_.beta);
  wi_ = 1.0 / (2.0 * (kN + lambda_));

  P0_.setZero();
  P0_.diagonal().template segment<3>(kXA).setConstant(cfg_.init_std_a * cfg_.init_std_a);
  P0_.diagonal().template segment<3>(kXW).setConstant(cfg_.init_std_w * cfg_.init_std_w);
  P0_.diagonal().template segment<3>(kXDw).setConstant(cfg_.init_std_dw * cfg_.init_std_dw);
  P_ = P0_;
}

template <int N>
void Ukf<N>::init(const YVec& y) {
  ZVec z = pinv_ * (y - offset_);  // eq. 3
  x_.template segment<3>(kXA) = z.template segment<3>(kZA);
  x_.template segment<3>(kXW) = omega_from_z(z);
  x_.template segment<3>(kXDw) = z.template segment<3>(kZDw);
  P_ = P0_;
  if (!x_.allFinite()) x_.setZero();
}

template <int N>
void Ukf<N>::mirror_w() {
  x_.template segment<3>(kXW) = -x_.template segment<3>(kXW);
  // P' = S P S with S = diag(1, -1 on w, 1): flip the w rows and columns.
  P_.template middleRows<3>(kXW) *= -1.0;
  P_.template middleCols<3>(kXW) *= -1.0;
}

template <int N>
void Ukf<N>::reset_from(const YVec& y) {
  ++counters_.resets;
  init(y);
}

template <int N>
void Ukf<N>::predict(double dt) {
  // eq. 4: x_k = F x_{k-1}, F = I except dw -> w with gain dT.
  x_.template segment<3>(kXW) += dt * x_.template segment<3>(kXDw);
  // F P F^T in place: rows, then columns.
  for (int i = 0; i < 3; ++i) P_.row(kXW + i) += dt * P_.row(kXDw + i);
  for (int i = 0; i < 3; ++i) P_.col(kXW + i) += dt * P_.col(kXDw + i);
  // Q: v_dw enters dw directly and w through dT (eq. 4).
  const double qa = cfg_.q_a * cfg_.q_a * dt;
  const double qdw = cfg_.q_dw * cfg_.q_dw * dt;
  const double qw = cfg_.q_w * cfg_.q_w * dt;
  for (int i = 0; i < 3; ++i) {
    P_(kXA + i, kXA + i) += qa;
    P_(kXDw + i, kXDw + i) += qdw;
    P_(kXW + i, kXW + i) += qdw * dt * dt + qw;
    P_(kXW + i, kXDw + i) += qdw * dt;
    P_(kXDw + i, kXW + i) += qdw * dt;
  }
  symmetrise(P_);
}

template <int N>
bool Ukf<N>::factor_sigma(const XMat& P) {
  llt_x_.compute((kXDim + lambda_) * P);
  if (llt_x_.info() == Eigen::Success) {
    L_ = llt_x_.matrixL();
    return true;
  }
  // Repair: symmetrise and add growing diagonal jitter; as a last resort fall back to P0.
  ++counters_.cholesky_recoveries;
  XMat Pr = 0.5 * (P + P.transpose());
  const double scale = std::max(1e-12, Pr.diagonal().cwiseAbs().maxCoeff());
  for (double eps = 1e-12; eps <= 1e-3; eps *= 100.0) {
    XMat Pj = Pr;
    Pj.diagonal().array() += eps * scale;
    llt_x_.compute((kXDim + lambda_) * Pj);
    if (llt_x_.info() == Eigen::Success && llt_x_.matrixL().toDenseMatrix().allFinite()) {
      P_ = Pj;
      L_ = llt_x_.matrixL();
      return false;
    }
  }
  P_ = P0_;
  llt_x_.compute((kXDim + lambda_) * P_);
  L_ = llt_x_.matrixL();
  return false;
}

template <int N>
bool Ukf<N>::update(const YVec& y) {
  bool clean = factor_sigma(P_);

  // Sigma points and their images in z (the observation depends on x only through z).
  SigmaX X;
  X.col(0) = x_;
  for (int i = 0; i < kXDim; ++i) {
    X.col(1 + i) = x_ + L_.col(i);
    X.col(1 + kXDim + i) = x_ - L_.col(i);
  }
  SigmaZ Z;
  for (int i = 0; i < kSigma; ++i) {
    Z.col(i) = z_of(X.col(i).template segment<3>(kXA), X.col(i).template segment<3>(kXW),
                    X.col(i).template segment<3>(kXDw));
  }
  Eigen::Matrix<double, kSigma, 1> wm, wc;
  wm.setConstant(wi_);
  wc.setConstant(wi_);
  wm(0) = wm0_;
  wc(0) = wc0_;
  const ZVec zbar = Z * wm;
  const XVec xbar = X * wm;
  SigmaZ Zd = Z.colwise() - zbar;
  SigmaX Xd = X.colwise() - xbar;
  const Eigen::Matrix<double, kZDim, kZDim> Pzz = Zd * wc.asDiagonal() * Zd.transpose();
  const Eigen::Matrix<double, kXDim, kZDim> Pxz = Xd * wc.asDiagonal() * Zd.transpose();

  // h is linear in z: ybar = A zbar + a_o, Pyy = A Pzz A^T + R, Pxy = Pxz A^T (eq. 2).
  ybar_.noalias() = A_ * zbar;
  ybar_ += offset_;
  APzz_.noalias() = A_ * Pzz;
  Pyy_.noalias() = APzz_ * A_.transpose();
  Pyy_.diagonal() += R_;
  Pxy_.noalias() = Pxz * A_.transpose();

  llt_y_.compute(Pyy_);
  if (llt_y_.info() != Eigen::Success) {
    ++counters_.cholesky_recoveries;
    clean = false;
    symmetrise(Pyy_);
    Pyy_.diagonal() += R_;  // the noise floor alone is positive definite
    llt_y_.compute(Pyy_);
    if (llt_y_.info() != Eigen::Success) {
      reset_from(y);
      return false;
    }
  }
  nu_ = y - ybar_;
  Kt_ = Pxy_.transpose();
  llt_y_.solveInPlace(Kt_);  // K^T = Pyy^-1 Pxy^T
  x_.noalias() += Kt_.transpose() * nu_;
  P_.noalias() -= Pxy_ * Kt_;  // P - K Pyy K^T
  symmetrise(P_);
  YVec tmp = nu_;
  llt_y_.matrixL().solveInPlace(tmp);
  nis_ = tmp.squaredNorm();

  if (!x_.allFinite() || !P_.allFinite() || !std::isfinite(nis_)) {
    reset_from(y);
    nis_ = 0.0;
    return false;
  }
  return clean;
}

template class Ukf<12>;
template class Ukf<Eigen::Dynamic>;

}  // namespace gfimu
