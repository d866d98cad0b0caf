// The RTS smoother (Rauch, Tung & Striebel 1965) behind gfimu-replay --smooth and the
// daemon's fixed-lag output: it equals the batch least-squares solution of a linear
// Gaussian model, the fixed-lag smoother equals the full smoother run up to the current
// sample, and both lower the error of the filter on simulated hand-held motion.
#include "estimation/estimator.hpp"
#include "estimation/smoother.hpp"
#include "sim/sim.hpp"
#include "units.hpp"

#include <catch2/catch.hpp>

#include <cmath>
#include <random>

using namespace gfimu;

namespace {

struct Run {
  sim::Trajectory tr;
  std::vector<double> y;
};

Run simulate(const std::vector<Sensor>& unit, const std::string& motion, double seconds, double rate,
             std::uint64_t seed) {
  Run r;
  r.tr = sim::make_motion(motion, seconds, rate, seed);
  std::mt19937_64 rng(seed + 100);
  r.y = sim::measure(unit, r.tr, std::vector<double>(unit.size(), 0.0), rng);
  return r;
}

double rel_diff(const XVec& a, const XVec& b) {
  return ((a - b).array().abs() / (1.0 + a.array().abs().max(b.array().abs()))).maxCoeff();
}

// RMS over samples t >= warmup of (x_i - truth), i in [first, first + 3), published order.
struct Rms {
  double sq[3] = {};
  long n = 0;
  void add(const XVec& x, int first, const Vec3& truth) {
    for (int i = 0; i < 3; ++i) sq[i] += (x(first + i) - truth(i)) * (x(first + i) - truth(i));
    ++n;
  }
  double value() const { return std::sqrt((sq[0] + sq[1] + sq[2]) / (3.0 * static_cast<double>(n))); }
};

}  // namespace

TEST_CASE("the RTS smoother equals the batch least-squares solution of a linear Gaussian model", "[smoother]") {
  // A Kalman filter on eq. 4 with a random linear observation: the smoothed means and
  // variances must equal the joint posterior of all states given all measurements.
  // The smoother's own dimension (12: the state under filter.linear_accel).
  constexpr int T = 40, M = 12, kS = kFMaxDim;
  const double dt = 0.01;
  std::mt19937_64 rng(3);
  std::normal_distribution<double> n01(0, 1);
  SMat F = SMat::Identity();
  F.block<3, 3>(kFW, kFDw).diagonal().setConstant(dt);
  SMat Q = SMat::Zero();
  Q.diagonal() << 0.01, 0.02, 0.03, 0.05, 0.05, 0.05, 0.5, 0.4, 0.3, 0.02, 0.03, 0.04;
  Q(0, 6) = Q(6, 0) = 0.002;
  Eigen::Matrix<double, M, kS> H;
  for (int i = 0; i < M; ++i)
    for (int j = 0; j < kS; ++j) H(i, j) = n01(rng);
  const Eigen::Matrix<double, M, 1> Rd = Eigen::Matrix<double, M, 1>::Constant(0.3);
  const SVec m0 = SVec::Constant(0.5);
  const SMat P0 = SMat::Identity() * 2.0;
  const Eigen::LLT<SMat> lq(Q);
  SVec x = m0 + Eigen::LLT<SMat>(P0).matrixL() * SVec::NullaryExpr([&] { return n01(rng); });
  std::vector<Eigen::Matrix<double, M, 1>> ys;
  RtsSmoother rts;
  SVec xf = m0;
  SMat Pf = P0;
  for (int k = 0; k < T; ++k) {
    if (k > 0) x = F * x + lq.matrixL() * SVec::NullaryExpr([&] { return n01(rng); });
    Eigen::Matrix<double, M, 1> y = H * x;
    for (int i = 0; i < M; ++i) y(i) += std::sqrt(Rd(i)) * n01(rng);
    ys.push_back(y);
    StepRecord r;
    r.t = k * dt;
    r.seq = static_cast<std::uint64_t>(k);
    r.segment_start = k == 0;
    r.F = F;
    r.x_pred = k == 0 ? m0 : SVec(F * xf);
    r.P_pred = k == 0 ? P0 : SMat(F * Pf * F.transpose() + Q);
    const Eigen::Matrix<double, M, M> S = H * r.P_pred * H.transpose() + Eigen::Matrix<double, M, M>(Rd.asDiagonal());
    const Eigen::Matrix<double, kS, M> K = Eigen::LLT<Eigen::Matrix<double, M, M>>(S).solve(H * r.P_pred).transpose();
    xf = r.x_pred + K * (y - H * r.x_pred);
    Pf = r.P_pred - K * S * K.transpose();
    r.x_filt = xf;
    r.P_filt = Pf;
    rts.add(r);
  }
  // Batch: the information matrix and vector of the joint Gaussian of x_0 .. x_T-1.
  const int D = kS * T;
  Eigen::MatrixXd I = Eigen::MatrixXd::Zero(D, D);
  Eigen::VectorXd b = Eigen::VectorXd::Zero(D);
  const SMat P0i = P0.inverse(), Qi = Q.inverse();
  const Eigen::Matrix<double, M, M> Ri = Rd.cwiseInverse().asDiagonal();
  I.block<kS, kS>(0, 0) += P0i;
  b.segment<kS>(0) += P0i * m0;
  for (int k = 0; k < T; ++k) {
    I.block<kS, kS>(kS * k, kS * k) += H.transpose() * Ri * H;
    b.segment<kS>(kS * k) += H.transpose() * Ri * ys[static_cast<size_t>(k)];
    if (k + 1 < T) {  // x_k+1 - F x_k ~ N(0, Q)
      I.block<kS, kS>(kS * k, kS * k) += F.transpose() * Qi * F;
      I.block<kS, kS>(kS * (k + 1), kS * (k + 1)) += Qi;
      I.block<kS, kS>(kS * k, kS * (k + 1)) -= F.transpose() * Qi;
      I.block<kS, kS>(kS * (k + 1), kS * k) -= Qi * F;
    }
  }
  const Eigen::LLT<Eigen::MatrixXd> li(I);
  const Eigen::VectorXd mean = li.solve(b);
  const Eigen::MatrixXd cov = li.solve(Eigen::MatrixXd::Identity(D, D));
  const auto s = rts.smooth();
  REQUIRE(s.size() == static_cast<size_t>(T));
  double worst_x = 0, worst_sd = 0;
  for (int k = 0; k < T; ++k) {
    const XVec xb = published_state(SVec(mean.segment<kS>(kS * k)));
    const XVec sdb = published_state(SVec(cov.block<kS, kS>(kS * k, kS * k).diagonal().cwiseSqrt()));
    worst_x = std::max(worst_x, rel_diff(s[static_cast<size_t>(k)].x, xb));
    worst_sd = std::max(worst_sd, rel_diff(s[static_cast<size_t>(k)].std, sdb));
    REQUIRE(s[static_cast<size_t>(k)].seq == static_cast<std::uint64_t>(k));
  }
  INFO("worst relative difference: x " << worst_x << ", sd " << worst_sd);
  REQUIRE(worst_x < 1e-9);
  REQUIRE(worst_sd < 1e-9);
  // The last state is the filtered one.
  REQUIRE(rel_diff(s.back().x, published_state(xf)) < 1e-12);
}

TEST_CASE("the fixed-lag smoother equals the full RTS smoother run up to the current sample", "[smoother]") {
  // The estimator on hand-held motion (rotating a_B: F is a Jacobian), with a time fault
  // and a gap that start new segments. At every sample, the fixed-lag output for the sample
  // L back is compared with RtsSmoother::smooth() over the records so far.
  const auto unit = test::paper_unit();
  const Model model(unit);
  const Run run = simulate(unit, "hand", 2.4, 250.0, 5);
  const size_t N = unit.size();
  // Both state sizes: 12 (linear_accel, the default) and 9, whose records are padded.
  for (const auto& [lin, L] :
       {std::pair{true, 1}, std::pair{true, 2}, std::pair{true, 3}, std::pair{true, 4}, std::pair{true, 7},
        std::pair{true, 20}, std::pair{true, 33}, std::pair{false, 3}, std::pair{false, 20}}) {
    FilterConfig cfg;
    cfg.linear_accel = lin;
    auto est = make_estimator(model, cfg);
    est->set_recording(true);
    FixedLagSmoother fl(L);
    RtsSmoother rts;
    std::vector<StepRecord> recs;
    int compared = 0, none = 0;
    long last_start = -1;
    double worst_x = 0, worst_sd = 0;
    for (size_t k = 0; k < run.tr.t.size(); ++k) {
      double t = run.tr.t[k];
      if (k == 300) t = run.tr.t[k - 1];  // a time fault
      if (k >= 450) t += 1.0;             // a gap over max_gap
      est->step(t, std::span<const double>(&run.y[k * N], N));
      const StepRecord& r = est->record();
      REQUIRE(r.seq == k);
      if (r.segment_start) last_start = static_cast<long>(k);
      rts.add(r);
      const auto out = fl.push(r);
      const long j = static_cast<long>(k) - L;
      if (j < last_start) {
        REQUIRE(!out);
        ++none;
        continue;
      }
      REQUIRE(out);
      const auto full = rts.smooth();
      const SmoothedState& ref = full[static_cast<size_t>(j)];
      REQUIRE(out->seq == ref.seq);
      REQUIRE(out->t == ref.t);
      worst_x = std::max(worst_x, rel_diff(out->x, ref.x));
      worst_sd = std::max(worst_sd, rel_diff(out->std, ref.std));
      ++compared;
    }
    INFO("linear_accel " << lin << ", L = " << L << ": " << compared << " compared, " << none
                         << " without output; worst relative difference x " << worst_x << ", sd " << worst_sd);
    REQUIRE(last_start >= 450);
    REQUIRE(none >= 3 * L);  // the first sample, the time fault and the gap
    REQUIRE(compared > 400);
    REQUIRE(worst_x < 1e-9);
    REQUIRE(worst_sd < 1e-9);
  }
}

TEST_CASE("a lag in seconds is converted to records from the first sample intervals", "[smoother]") {
  // Eight intervals with jitter, mean 4 ms: 0.02 s is 5 records. A segment start in
  // between does not count as an interval.
  FixedLagSmoother fl(0.02, 100);
  FixedLagSmoother capped(1.0, 40);
  StepRecord r;
  const double t[] = {0, 0.0035, 0.0085, 0.012, 0.0165, 0.020, 1.0, 1.004, 1.008, 1.012, 1.016};
  for (int k = 0; k < 11; ++k) {
    r.t = t[k];
    r.seq = static_cast<std::uint64_t>(k);
    r.segment_start = k == 0 || k == 6;
    REQUIRE(fl.lag() == (k < 10 ? 0 : 5));
    REQUIRE(!fl.push(r));
    capped.push(r);
  }
  REQUIRE(fl.lag() == 5);
  REQUIRE(capped.lag() == 40);  // 250 records, capped at max_lag
}

TEST_CASE("smoothing lowers the w, dw and a_B error of the filter on hand-held motion", "[smoother]") {
  const auto unit = test::paper_unit();
  const Model model(unit);
  const size_t N = unit.size();
  const int L = 50;  // 0.2 s at 250 Hz: w gains over seconds, a_B and dw within 0.02 s
  Rms f_w, f_dw, f_a, s_w, s_dw, s_a, l_w;
  for (const std::uint64_t seed : {1, 2}) {
    const Run run = simulate(unit, "hand", 30.0, 250.0, seed);
    auto est = make_estimator(model, FilterConfig{});
    est->set_recording(true);
    RtsSmoother rts;
    FixedLagSmoother fl(L);
    std::vector<State> filt;
    for (size_t k = 0; k < run.tr.t.size(); ++k) {
      filt.push_back(est->step(run.tr.t[k], std::span<const double>(&run.y[k * N], N)));
      rts.add(est->record());
      if (const auto o = fl.push(est->record()); o && run.tr.t[o->seq] >= 2.0) l_w.add(o->x, kXW, run.tr.w[o->seq]);
    }
    const auto sm = rts.smooth();
    for (size_t k = 0; k < sm.size(); ++k) {
      if (run.tr.t[k] < 2.0) continue;
      f_w.add(filt[k].x, kXW, run.tr.w[k]);
      f_dw.add(filt[k].x, kXDw, run.tr.dw[k]);
      f_a.add(filt[k].x, kXA, run.tr.a[k]);
      s_w.add(sm[k].x, kXW, run.tr.w[k]);
      s_dw.add(sm[k].x, kXDw, run.tr.dw[k]);
      s_a.add(sm[k].x, kXA, run.tr.a[k]);
    }
  }
  constexpr double kDeg = 57.29577951308232;
  const double rw = s_w.value() / f_w.value(), rdw = s_dw.value() / f_dw.value(), ra = s_a.value() / f_a.value();
  const double rl = l_w.value() / f_w.value();
  INFO("w RMS: filter " << f_w.value() * kDeg << " deg/s, RTS " << s_w.value() * kDeg << " (" << rw << "x), lag " << L
                        << " " << l_w.value() * kDeg << " (" << rl << "x)");
  INFO("dw RMS: filter " << f_dw.value() * kDeg << " deg/s^2, RTS " << s_dw.value() * kDeg << " (" << rdw << "x)");
  INFO("a_B RMS: filter " << f_a.value() << " m/s^2, RTS " << s_a.value() << " (" << ra << "x)");
  // Measured with the default model (trapezoid integration, process_noise.dw 1200,
  // linear_accel): w 0.73, dw 0.996 and a_B 0.96 (the model lets dw and a_lin change fast,
  // so there is little to smooth), w at lag 0.2 s 0.89 (docs/filter.md, "Smoothing").
  CHECK(rw < 0.8);
  CHECK(rdw < 1.0);
  CHECK(ra < 0.99);
  CHECK(rl < 0.95);
}
