// The straightforward UKF that gfimu-bench compares BM_UkfStep with: the same
// model (eq. 4 process, eq. 2 observation) with fixed-size Eigen matrices and nothing of
// its structure exploited. Every predict and every update draws 2n+1 = 19 sigma points from
// chol((n + lambda) P) (Merwe scaled weights), pushes them through f and through h into
// y-space (N = 12) and forms the means, Pyy, Pxy and K = Pxy Pyy^-1 with an LLT solve.
// The state is ordered [w, a, dw] like Ukf<12>, because the sigma points, and so the
// fourth-order terms of the quadratic observation, depend on which square root of P is
// taken (tests/test_ukf.cpp).
// Threading: one instance per thread. Errors: none reported; a benchmark/test helper only.
#pragma once

#include "estimation/filter_config.hpp"
#include "estimation/ukf.hpp"
#include "model/model.hpp"

#include <Eigen/Dense>

namespace gfimu::bench {

class BaselineUkf {
 public:
  static constexpr int kN = kXDim;  // 9 states
  static constexpr int kY = 12;     // sensors
  static constexpr int kS = 2 * kN + 1;
  using X = Eigen::Matrix<double, kN, 1>;
  using P = Eigen::Matrix<double, kN, kN>;
  using Y = Eigen::Matrix<double, kY, 1>;
  using Sig = Eigen::Matrix<double, kN, kS>;
  using YSig = Eigen::Matrix<double, kY, kS>;

  BaselineUkf(const Model& model, const FilterConfig& cfg) : cfg_(cfg) {
    A_ = model.A();
    ao_ = model.offset();
    R_ = model.noise_var();
    lambda_ = cfg.alpha * cfg.alpha * (kN + cfg.kappa) - kN;
    wm_.setConstant(1.0 / (2.0 * (kN + lambda_)));
    wc_ = wm_;
    wm_(0) = lambda_ / (kN + lambda_);
    wc_(0) = wm_(0) + 1.0 - cfg.alpha * cfg.alpha + cfg.beta;
  }

  void set(const X& x, const P& p) {
    x_ = x;
    P_ = p;
  }
  const X& x() const { return x_; }
  const P& cov() const { return P_; }

  void predict(double dt) {
    const Sig X0 = sigma();
    Sig Xp;
    for (int i = 0; i < kS; ++i) Xp.col(i) = f(X0.col(i), dt);
    x_ = Xp * wm_;
    P_.setZero();
    for (int i = 0; i < kS; ++i) {
      const X d = Xp.col(i) - x_;
      P_ += wc_(i) * d * d.transpose();
    }
    // Q = G Qv G^T, v = [v_a, v_dw, v_w] (eq. 4): v_dw enters dw and, through dT, w.
    const double qa = cfg_.q_a * cfg_.q_a * dt, qdw = cfg_.q_dw * cfg_.q_dw * dt, qw = cfg_.q_w * cfg_.q_w * dt;
    for (int i = 0; i < 3; ++i) {
      P_(kFA + i, kFA + i) += qa;
      P_(kFDw + i, kFDw + i) += qdw;
      P_(kFW + i, kFW + i) += qdw * dt * dt + qw;
      P_(kFW + i, kFDw + i) += qdw * dt;
      P_(kFDw + i, kFW + i) += qdw * dt;
    }
  }

  void update(const Y& y) {
    const Sig X0 = sigma();
    YSig Ys;
    for (int i = 0; i < kS; ++i) Ys.col(i) = h(X0.col(i));
    const Y yb = Ys * wm_;
    Eigen::Matrix<double, kY, kY> Pyy = R_.asDiagonal();
    Eigen::Matrix<double, kN, kY> Pxy = Eigen::Matrix<double, kN, kY>::Zero();
    for (int i = 0; i < kS; ++i) {
      const Y dy = Ys.col(i) - yb;
      Pyy += wc_(i) * dy * dy.transpose();
      Pxy += wc_(i) * (X0.col(i) - x_) * dy.transpose();
    }
    const Eigen::LLT<Eigen::Matrix<double, kY, kY>> llt(Pyy);
    const Eigen::Matrix<double, kN, kY> K = llt.solve(Pxy.transpose()).transpose();
    x_ += K * (y - yb);
    P_ -= K * Pxy.transpose();  // K Pyy K^T
  }

 private:
  Sig sigma() const {
    const P L = ((kN + lambda_) * P_).llt().matrixL();
    Sig X0;
    X0.col(0) = x_;
    for (int i = 0; i < kN; ++i) {
      X0.col(1 + i) = x_ + L.col(i);
      X0.col(1 + kN + i) = x_ - L.col(i);
    }
    return X0;
  }
  static X f(const X& s, double dt) {  // eq. 4 without noise
    X o = s;
    o.segment<3>(kFW) += dt * s.segment<3>(kFDw);
    return o;
  }
  Y h(const X& s) const {  // eq. 2
    const Vec3 w = s.segment<3>(kFW);
    ZVec z;
    z << s.segment<3>(kFA), s.segment<3>(kFDw), w(0) * w(0), w(1) * w(1), w(2) * w(2), w(0) * w(1), w(0) * w(2),
        w(1) * w(2);
    return A_ * z + ao_;
  }

  FilterConfig cfg_;
  Eigen::Matrix<double, kY, kZDim> A_;
  Y ao_, R_;
  double lambda_ = 0.0;
  Eigen::Matrix<double, kS, 1> wm_, wc_;
  X x_ = X::Zero();
  P P_ = P::Identity();
};

}  // namespace gfimu::bench
