// The UKF of section 3: agreement with an independent textbook UKF, sign recovery after a
// rate reversal, convergence from a poor start, robustness, and no heap allocation.
#include "estimation/estimator.hpp"
#include "estimation/ukf.hpp"
#include "sim/sim.hpp"
#include "units.hpp"

#include <catch2/catch.hpp>

#include <atomic>
#include <cstdlib>
#include <new>
#include <random>
#include <tuple>
#include <utility>

using namespace gfimu;
using test::paper_unit;

// Counting global allocator: every operator new in this test binary goes through here.
namespace {
std::atomic<long> g_allocs{0};
}
void* operator new(std::size_t n) {
  g_allocs.fetch_add(1, std::memory_order_relaxed);
  if (void* p = std::malloc(n ? n : 1)) return p;
  throw std::bad_alloc();
}
void* operator new[](std::size_t n) {
  g_allocs.fetch_add(1, std::memory_order_relaxed);
  if (void* p = std::malloc(n ? n : 1)) return p;
  throw std::bad_alloc();
}
// The nothrow forms too (Catch2 uses them): otherwise a sanitizer's own nothrow new would
// pair with the free() below (ASan: alloc-dealloc-mismatch).
void* operator new(std::size_t n, const std::nothrow_t&) noexcept {
  g_allocs.fetch_add(1, std::memory_order_relaxed);
  return std::malloc(n ? n : 1);
}
void* operator new[](std::size_t n, const std::nothrow_t&) noexcept {
  g_allocs.fetch_add(1, std::memory_order_relaxed);
  return std::malloc(n ? n : 1);
}
// Every operator new above takes its memory from malloc(), so free() is the matching
// release; GCC's -Wmismatched-new-delete cannot see that once it inlines them.
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wmismatched-new-delete"
#endif
void operator delete(void* p, const std::nothrow_t&) noexcept { std::free(p); }
void operator delete[](void* p, const std::nothrow_t&) noexcept { std::free(p); }
void operator delete(void* p) noexcept { std::free(p); }
void operator delete[](void* p) noexcept { std::free(p); }
void operator delete(void* p, std::size_t) noexcept { std::free(p); }
void operator delete[](void* p, std::size_t) noexcept { std::free(p); }
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic pop
#endif

namespace {


// A plain textbook UKF (Wan & van der Merwe 2000) with dynamic matrices: every sigma point
// goes through f and through h in y-space; nothing exploits the structure of the model.
// Its state is ordered [w, a, dw] like gfimu's, because the sigma points (and so the
// fourth-order terms of the quadratic observation) depend on which square root of P is
// taken: both use the lower Cholesky factor in that order.
struct TextbookUkf {
  Eigen::MatrixXd A;
  Eigen::VectorXd ao, R;
  double alpha, beta, kappa, qa, qdw, qw;
  Eigen::VectorXd x;
  Eigen::MatrixXd P;
  int n = 9;                     // 12: [w, a, dw, a_lin] (filter.linear_accel)
  double tau = 1.0, lstd = 0.0;  // a_lin's time constant and standard deviation

  double lambda() const { return alpha * alpha * (n + kappa) - n; }
  Eigen::MatrixXd sigma() const {
    const Eigen::MatrixXd L = ((n + lambda()) * P).llt().matrixL();
    Eigen::MatrixXd X(n, 2 * n + 1);
    X.col(0) = x;
    for (int i = 0; i < n; ++i) {
      X.col(1 + i) = x + L.col(i);
      X.col(1 + n + i) = x - L.col(i);
    }
    return X;
  }
  void weights(Eigen::VectorXd& wm, Eigen::VectorXd& wc) const {
    wm = Eigen::VectorXd::Constant(2 * n + 1, 1.0 / (2 * (n + lambda())));
    wc = wm;
    wm(0) = lambda() / (n + lambda());
    wc(0) = wm(0) + 1 - alpha * alpha + beta;
  }
  Eigen::VectorXd f(const Eigen::VectorXd& s, double dt) const {  // eq. 4 without noise
    Eigen::VectorXd o = s;
    o.segment(0, 3) += dt * s.segment(6, 3);
    if (n == 12) {  // a = g + a_lin with g constant: a' = a + (phi - 1) a_lin, a_lin' = phi a_lin
      const double phi = std::exp(-dt / tau);
      o.segment(3, 3) += (phi - 1.0) * s.segment(9, 3);
      o.segment(9, 3) = phi * s.segment(9, 3);
    }
    return o;
  }
  Eigen::VectorXd h(const Eigen::VectorXd& s) const {
    const Vec3 w = s.segment(0, 3), a = s.segment(3, 3), dw = s.segment(6, 3);
    Eigen::VectorXd z(12);
    z << a, dw, w(0) * w(0), w(1) * w(1), w(2) * w(2), w(0) * w(1), w(0) * w(2), w(1) * w(2);
    return A * z + ao;
  }
  void predict(double dt) {
    Eigen::VectorXd wm, wc;
    weights(wm, wc);
    const Eigen::MatrixXd X = sigma();
    Eigen::MatrixXd Xp(n, 2 * n + 1);
    for (int i = 0; i < 2 * n + 1; ++i) Xp.col(i) = f(X.col(i), dt);
    x = Xp * wm;
    P = Eigen::MatrixXd::Zero(n, n);
    for (int i = 0; i < 2 * n + 1; ++i) P += wc(i) * (Xp.col(i) - x) * (Xp.col(i) - x).transpose();
    // Q = G Qv G^T with v = [v_a, v_dw, v_w (, v_lin)] and G from eq. 4 (rows w, a, dw (, a_lin)).
    const int nv = n == 12 ? 12 : 9;
    Eigen::MatrixXd G = Eigen::MatrixXd::Zero(n, nv);
    G.block(3, 0, 3, 3).setIdentity();
    G.block(0, 3, 3, 3) = dt * Eigen::MatrixXd::Identity(3, 3);
    G.block(6, 3, 3, 3).setIdentity();
    G.block(0, 6, 3, 3).setIdentity();
    Eigen::VectorXd qv(nv);
    qv.head(9) << Eigen::VectorXd::Constant(3, qa * qa * dt), Eigen::VectorXd::Constant(3, qdw * qdw * dt),
        Eigen::VectorXd::Constant(3, qw * qw * dt);
    if (n == 12) {  // v_lin enters a_lin and a
      G.block(3, 9, 3, 3).setIdentity();
      G.block(9, 9, 3, 3).setIdentity();
      qv.tail(3).setConstant(lstd * lstd * (1.0 - std::exp(-2.0 * dt / tau)));
    }
    P += G * qv.asDiagonal() * G.transpose();
  }
  void update(const Eigen::VectorXd& y) {
    Eigen::VectorXd wm, wc;
    weights(wm, wc);
    const Eigen::MatrixXd X = sigma();
    const int m = static_cast<int>(y.size());
    Eigen::MatrixXd Y(m, 2 * n + 1);
    for (int i = 0; i < 2 * n + 1; ++i) Y.col(i) = h(X.col(i));
    const Eigen::VectorXd yb = Y * wm;
    Eigen::MatrixXd Pyy = R.asDiagonal();
    Eigen::MatrixXd Pxy = Eigen::MatrixXd::Zero(n, m);
    for (int i = 0; i < 2 * n + 1; ++i) {
      Pyy += wc(i) * (Y.col(i) - yb) * (Y.col(i) - yb).transpose();
      Pxy += wc(i) * (X.col(i) - x) * (Y.col(i) - yb).transpose();
    }
    const Eigen::MatrixXd K = Pxy * Pyy.inverse();
    x += K * (y - yb);
    P -= K * Pyy * K.transpose();
  }
};

struct Run {
  sim::Trajectory tr;
  std::vector<double> y;
};

Run simulate(const std::vector<Sensor>& unit, const std::string& motion, double seconds, std::uint64_t seed) {
  Run r;
  r.tr = sim::make_motion(motion, seconds, 250.0, seed);
  std::mt19937_64 rng(seed + 1);
  r.y = sim::measure(unit, r.tr, std::vector<double>(unit.size(), 0.0), rng);
  return r;
}

// D = 12: the paper's model plus filter.linear_accel, whose predict is linear too while
// a_B does not rotate (rotating_a off), so the sigma points through f are F P F^T + Q.
template <int N, int D = kXDim>
void compare_with_textbook(const std::vector<Sensor>& unit, double alpha, double beta, double kappa) {
  const Model model(unit);
  FilterConfig cfg = paper_defaults();  // the textbook UKF implements eq. 4 as published
  cfg.alpha = alpha;
  cfg.beta = beta;
  cfg.kappa = kappa;
  cfg.q_w = 0.01;
  cfg.linear_accel = D == kFMaxDim;
  cfg.lin_tau = 0.05;  // short, so that a_lin matters over the 4 s
  cfg.lin_std = 1.5;
  cfg.lin_burst = 0.0;  // a constant v_lin, as the textbook's Q (the burst term: next test)
  Ukf<N, D> ukf(model, cfg);
  TextbookUkf ref{model.A(), model.offset(), model.noise_var(), alpha, beta, kappa, cfg.q_a, cfg.q_dw, cfg.q_w, {}, {},
                  D,         cfg.lin_tau,    cfg.lin_std};
  const Run run = simulate(unit, "table", 4.0, 3);
  const auto Nn = static_cast<Eigen::Index>(unit.size());
  auto y_at = [&](size_t k) { return Eigen::Map<const Eigen::VectorXd>(&run.y[k * unit.size()], Nn); };
  typename Ukf<N, D>::YVec y0 = y_at(0);
  ukf.init(y0);
  ref.x = ukf.x();
  ref.P = ukf.P();
  double worst_x = 0, worst_p = 0;
  for (size_t k = 0; k < run.tr.t.size(); ++k) {
    const typename Ukf<N, D>::YVec y = y_at(k);
    if (k > 0) {
      // Irregular sample spacing: dt taken from each sample's own timestamp.
      const double dt = 0.004 * (1.0 + 0.2 * std::sin(static_cast<double>(k)));
      ukf.predict(dt);
      ref.predict(dt);
    }
    REQUIRE(ukf.update(y));
    ref.update(y);
    worst_x = std::max(worst_x, (ukf.x() - ref.x).cwiseAbs().maxCoeff());
    worst_p = std::max(worst_p, (ukf.P() - ref.P).cwiseAbs().maxCoeff());
  }
  INFO("max |x - x_ref| " << worst_x << ", max |P - P_ref| " << worst_p);
  REQUIRE(worst_x < 1e-9);
  REQUIRE(worst_p < 1e-9);
}

}  // namespace

TEST_CASE("the UKF agrees step by step with a textbook UKF to 1e-9", "[ukf]") {
  SECTION("N = 12, fixed size, default sigma points") { compare_with_textbook<12>(paper_unit(), 0.5, 2.0, 0.0); }
  SECTION("N = 12, other alpha, beta, kappa") { compare_with_textbook<12>(paper_unit(), 1.0, 0.0, 3.0); }
  SECTION("N = 15, dynamic size") { compare_with_textbook<Eigen::Dynamic>(paper_unit(1), 0.5, 2.0, 0.0); }
  SECTION("12 states (linear_accel), N = 12") { compare_with_textbook<12, kFMaxDim>(paper_unit(), 0.5, 2.0, 0.0); }
  SECTION("12 states (linear_accel), N = 15") {
    compare_with_textbook<Eigen::Dynamic, kFMaxDim>(paper_unit(1), 1.0, 0.0, 3.0);
  }
}

TEST_CASE("the sign of w is recovered after a rate reversal", "[ukf][sign]") {
  const auto unit = paper_unit();
  const Model model(unit);
  auto est = make_estimator(model, FilterConfig{});
  // zrot: w_z swings between about +140 and -140 deg/s, reversing several times.
  const Run run = simulate(unit, "zrot", 20.0, 5);
  size_t checked = 0, right = 0, reversals = 0;
  for (size_t k = 0; k < run.tr.t.size(); ++k) {
    const State s = est->step(run.tr.t[k], std::span<const double>(&run.y[k * 12], 12));
    const double wz = run.tr.w[k].z();
    if (k > 0 && (wz > 0) != (run.tr.w[k - 1].z() > 0)) ++reversals;
    if (run.tr.t[k] > 1.0 && std::abs(wz) > 0.3) {
      ++checked;
      right += (s.x(kXW + 2) > 0) == (wz > 0) ? 1 : 0;
    }
  }
  REQUIRE(reversals >= 4);
  REQUIRE(checked > 2000);
  REQUIRE(right == checked);
}

namespace {
// Constant angular acceleration from w0: readings of eq. 2 with noise.
struct Spin {
  const Model& model;
  Vec3 w, dw, a{0.3, -0.2, 9.81};
  std::mt19937_64 rng{11};
  std::normal_distribution<double> n{0, 0.05};
  Ukf<12>::YVec reading() {
    Ukf<12>::YVec y = model.predict(z_of(a, w, dw));
    for (int i = 0; i < 12; ++i) y(i) += n(rng);
    return y;
  }
};
}  // namespace

TEST_CASE("the predict of each process model is F P F^T + Q", "[ukf]") {
  // With the process noise off, P after predict must be exactly F P F^T for last_F():
  // eq. 4 (paper, white jerk) and the rotating-a_B Jacobian, whose in-place block product
  // is checked against the plain 9x9 one.
  const auto unit = paper_unit();
  const Model model(unit);
  Spin spin{model, Vec3(3.0, 1.0, 0.5), Vec3(2.0, -1.5, 1.0)};
  using I = FilterConfig::Integration;
  for (const auto& [rotating, integration] : {std::pair{false, I::kEuler}, std::pair{true, I::kTrapezoid}}) {
    FilterConfig cfg = paper_defaults();
    cfg.rotating_a = rotating;
    cfg.integration = integration;
    cfg.q_a = cfg.q_dw = 0.0;
    Ukf<12> ukf(model, cfg);
    ukf.init(spin.reading());
    for (int k = 0; k < 20; ++k) {  // a P with all correlations
      ukf.predict(0.004);
      ukf.update(spin.reading());
    }
    const XMat P = ukf.P();
    const XVec x = ukf.x();
    ukf.predict(0.01);
    const XMat& F = ukf.last_F();
    CAPTURE(rotating);
    REQUIRE((F.block<3, 3>(kFW, kFDw) - 0.01 * Eigen::Matrix3d::Identity()).norm() < 1e-15);
    if (rotating) {
      const Vec3 w = x.segment<3>(kFW), a = x.segment<3>(kFA);
      REQUIRE((F.block<3, 3>(kFA, kFW) * Vec3(1, 2, 3) - 0.01 * a.cross(Vec3(1, 2, 3))).norm() < 1e-12);
      REQUIRE((F.block<3, 3>(kFA, kFA) * Vec3(1, 2, 3) - (Vec3(1, 2, 3) + 0.01 * Vec3(1, 2, 3).cross(w))).norm() <
              1e-12);
    }
    const XMat expect = F * P * F.transpose();
    REQUIRE((ukf.P() - expect).cwiseAbs().maxCoeff() < 1e-12 * P.cwiseAbs().maxCoeff());
  }
}

TEST_CASE("the process noise Q of each integration of w", "[ukf]") {
  // Q = P(after predict) - F P F^T; per axis [w, dw] block q^2 dT [[c dT^2, g dT], [g dT, 1]]:
  // euler (eq. 4) c = 1, g = 1; trapezoid c = 1/4, g = 1/2 (rank one); white jerk c = 1/3, g = 1/2.
  const auto unit = paper_unit();
  const Model model(unit);
  Spin spin{model, Vec3(3.0, 1.0, 0.5), Vec3(2.0, -1.5, 1.0)};
  using I = FilterConfig::Integration;
  for (const auto& [integration, c, g] : {std::tuple{I::kEuler, 1.0, 1.0}, std::tuple{I::kTrapezoid, 0.25, 0.5},
                                          std::tuple{I::kWhiteJerk, 1.0 / 3.0, 0.5}}) {
    FilterConfig cfg = paper_defaults();
    cfg.integration = integration;
    cfg.q_dw = 30.0;
    cfg.q_a = 0.0;
    Ukf<12> ukf(model, cfg);
    ukf.init(spin.reading());
    const XMat P = ukf.P();
    const double dt = 0.004, q2 = 900.0;
    ukf.predict(dt);
    const XMat Q = ukf.P() - ukf.last_F() * P * ukf.last_F().transpose();
    for (int i = 0; i < 3; ++i) {
      REQUIRE(Q(kFW + i, kFW + i) == Approx(q2 * dt * c * dt * dt).epsilon(1e-9));
      REQUIRE(Q(kFW + i, kFDw + i) == Approx(q2 * dt * g * dt).epsilon(1e-9));
      REQUIRE(Q(kFDw + i, kFDw + i) == Approx(q2 * dt).epsilon(1e-9));
    }
  }
}

TEST_CASE("the linear-acceleration state: its predict is F P F^T + Q with the Jacobian of g_B and a_lin", "[ukf]") {
  // filter.linear_accel (ukf.hpp): a_B = g_B + a_lin, g_B rotates, a_lin decays by phi.
  // With q_a = q_dw = 0, the only noise is v_lin, s^2 (1 - phi^2) (1 + |a_lin|^2 / b^2) on
  // a_B, a_lin and between.
  const auto unit = paper_unit();
  const Model model(unit);
  Spin spin{model, Vec3(3.0, 1.0, 0.5), Vec3(2.0, -1.5, 1.0)};
  FilterConfig cfg;  // the default: rotating a_B, trapezoid, linear_accel
  REQUIRE(cfg.linear_accel);
  cfg.q_a = cfg.q_dw = 0.0;
  cfg.adaptive = false;
  cfg.lin_tau = 0.1;
  cfg.lin_std = 1.5;
  using Filter = Ukf<12, kFMaxDim>;
  Filter ukf(model, cfg);
  ukf.init(spin.reading());
  for (int k = 0; k < 40; ++k) {  // a_B jumps: a_lin takes part of it, all correlations set
    spin.a = Vec3(0.3 + (k > 20 ? 2.0 : 0.0), -0.2, 9.81);
    ukf.predict(0.004);
    ukf.update(spin.reading());
  }
  const Filter::FMat P = ukf.P();
  const Filter::FVec x = ukf.x();
  const Vec3 w = x.segment<3>(kFW), l = x.segment<3>(kFL), g = x.segment<3>(kFA) - l;
  REQUIRE(l.norm() > 0.1);
  const double dt = 0.01, phi = std::exp(-dt / cfg.lin_tau);
  ukf.predict(dt);
  // The mean: a_lin' = phi a_lin, a_B' = g + dT g x w + phi a_lin, w' = w + dT dw.
  REQUIRE((ukf.x().segment<3>(kFL) - phi * l).norm() < 1e-14);
  REQUIRE((ukf.x().segment<3>(kFA) - (g + dt * g.cross(w) + phi * l)).norm() < 1e-12);
  REQUIRE((ukf.x().segment<3>(kFW) - (w + dt * x.segment<3>(kFDw))).norm() < 1e-12);
  const Filter::FMat F = ukf.last_F();
  const Vec3 v(1, 2, 3);
  REQUIRE((F.block<3, 3>(kFA, kFW) * v - dt * g.cross(v)).norm() < 1e-12);
  REQUIRE((F.block<3, 3>(kFA, kFA) * v - (v + dt * v.cross(w))).norm() < 1e-12);
  REQUIRE((F.block<3, 3>(kFA, kFL) * v - ((phi - 1.0) * v - dt * v.cross(w))).norm() < 1e-12);
  REQUIRE((F.block<3, 3>(kFL, kFL) - phi * Eigen::Matrix3d::Identity()).norm() < 1e-15);
  REQUIRE(F.block<3, 9>(kFL, 0).norm() == 0.0);
  const Filter::FMat Q = ukf.P() - F * P * F.transpose();
  const double burst = 1.0 + l.squaredNorm() / (cfg.lin_burst * cfg.lin_burst);
  REQUIRE(burst > 1.001);
  const double ql = cfg.lin_std * cfg.lin_std * (1.0 - phi * phi) * burst;
  Filter::FMat expect = Filter::FMat::Zero();
  for (int i = 0; i < 3; ++i) {
    expect(kFA + i, kFA + i) = expect(kFL + i, kFL + i) = ql;
    expect(kFA + i, kFL + i) = expect(kFL + i, kFA + i) = ql;
  }
  REQUIRE((Q - expect).cwiseAbs().maxCoeff() < 1e-12 * P.cwiseAbs().maxCoeff());
  // P stays exactly symmetric.
  REQUIRE(ukf.P() == ukf.P().transpose());
}

TEST_CASE("the linear-acceleration state keeps a translation of the body from reading as rotation", "[ukf]") {
  // hand-translate: slow turns while the hand moves the body about (1-6 m/s^2). The
  // 9-state model explains part of each change of a_B by a turning of gravity, so w errs.
  const auto unit = paper_unit();
  const Model model(unit);
  double sq[2] = {0, 0};
  int n = 0;
  for (const std::uint64_t seed : {21, 22}) {
    const Run run = simulate(unit, "hand-translate", 30.0, seed);
    for (const bool lin : {false, true}) {
      FilterConfig cfg;
      cfg.linear_accel = lin;
      if (!lin) cfg.q_a = 1.0;  // the 9-state model's own tuning (docs/filter.md)
      auto est = make_estimator(model, cfg);
      for (size_t k = 0; k < run.tr.t.size(); ++k) {
        const State s = est->step(run.tr.t[k], std::span<const double>(&run.y[k * 12], 12));
        if (run.tr.t[k] < 2.0) continue;
        sq[lin ? 1 : 0] += (s.x.segment<3>(kXW) - run.tr.w[k]).squaredNorm();
        n += lin ? 1 : 0;
      }
    }
  }
  const double rms9 = std::sqrt(sq[0] / n), rms12 = std::sqrt(sq[1] / n);
  INFO("w RMS: 9 states " << rms9 * 57.29578 << " deg/s, 12 states " << rms12 * 57.29578 << " deg/s");
  REQUIRE(rms12 < 0.92 * rms9);
}

TEST_CASE("the UKF converges from a poor start", "[ukf]") {
  const auto unit = paper_unit();
  const Model model(unit);
  Ukf<12> ukf(model, FilterConfig{});
  Spin spin{model, Vec3(3.0, 1.0, 0.5), Vec3(2.0, -1.5, 1.0)};
  // Start from the reading of an entirely different motion.
  Spin other{model, Vec3(0.5, 0.1, 0.2), Vec3(-5, 5, 0)};
  other.a = Vec3(5, 5, 0);
  ukf.init(other.reading());
  REQUIRE((ukf.x().segment<3>(kFW) - spin.w).norm() > 2.0);
  double err_end = 0;
  for (int k = 1; k <= 500; ++k) {  // 2 s at 250 Hz
    spin.w += spin.dw * 0.004;
    ukf.predict(0.004);
    ukf.update(spin.reading());
    if (k > 375) err_end = std::max(err_end, (ukf.x().segment<3>(kFW) - spin.w).norm());
  }
  REQUIRE(err_end < 0.05);  // rad/s, over the last 0.5 s
  // dw within 3 of its own standard deviations (the default lets dw change fast, so it
  // stays close to the measurement's noise, about 0.7 rad/s^2 per axis here).
  const double sd_dw = std::sqrt(ukf.P().block<3, 3>(kFDw, kFDw).trace());
  REQUIRE(sd_dw < 2.0);
  REQUIRE((ukf.x().segment<3>(kFDw) - spin.dw).norm() < 3.0 * sd_dw);
  REQUIRE((ukf.x().segment<3>(kFA) - spin.a).norm() < 0.1);
}

TEST_CASE("the estimator picks the right sign of w at start-up from the measured dw", "[ukf][sign]") {
  const auto unit = paper_unit();
  const Model model(unit);
  for (double sign : {1.0, -1.0}) {
    auto est = make_estimator(model, FilterConfig{});
    // The largest component of w negative (sign = -1): eq. 3 alone starts on the wrong branch.
    Spin spin{model, sign * Vec3(-3.0, 1.0, 0.5), sign * Vec3(2.0, -1.5, 1.0)};
    State s;
    for (int k = 0; k < 250; ++k) {
      spin.w += spin.dw * 0.004;
      const auto y = spin.reading();
      s = est->step(k * 0.004, std::span<const double>(y.data(), 12));
    }
    INFO("sign " << sign);
    REQUIRE((s.x.segment<3>(kXW) - spin.w).norm() < 0.15);  // the wrong branch is ~6.6 away
    REQUIRE((s.flags & kFlagInitialising) == 0);
  }
}

TEST_CASE("the estimator never emits NaN or Inf and recovers from bad input", "[ukf][robust]") {
  const auto unit = paper_unit();
  const Model model(unit);
  auto est = make_estimator(model, FilterConfig{});
  const Run run = simulate(unit, "table", 3.0, 8);
  std::vector<double> y(12);
  for (size_t k = 0; k < run.tr.t.size(); ++k) {
    std::copy_n(&run.y[k * 12], 12, y.begin());
    double t = run.tr.t[k];
    if (k == 100) y[3] = NAN;
    if (k == 200) y[5] = 1e300;         // absurd but finite
    if (k == 300) t = run.tr.t[k - 2];  // time going backwards
    if (k == 400) t += 0.0;
    const State s = est->step(t, y);
    REQUIRE(s.x.allFinite());
    REQUIRE(s.std.allFinite());
    if (k == 100) REQUIRE((s.flags & kFlagInvalid) != 0);
    if (k == 300) REQUIRE((s.flags & kFlagTimeFault) != 0);
  }
  REQUIRE(est->health().invalid_samples == 2);  // the NaN, and 1e300 (out of range)
  REQUIRE(est->health().out_of_range == 1);
  REQUIRE(est->health().time_faults >= 1);
  // A gap longer than max_gap re-initialises from eq. 3.
  const auto resets = est->health().resets;
  std::copy_n(&run.y[0], 12, y.begin());
  const State s = est->step(run.tr.t.back() + 5.0, y);
  REQUIRE((s.flags & kFlagReset) != 0);
  REQUIRE(est->health().resets == resets + 1);
}

TEST_CASE("a covariance that is not positive definite is repaired and counted", "[ukf][robust]") {
  const auto unit = paper_unit();
  const Model model(unit);
  FilterConfig cfg;
  cfg.init_std_w = 1e-200;  // P underflows to a singular matrix
  cfg.init_std_a = 1e-200;
  cfg.init_std_dw = 1e-200;
  cfg.q_a = cfg.q_dw = 0.0;
  const Ukf<12>::YVec y = model.predict(z_of(Vec3(0, 0, 9.81), Vec3(1, 2, 3), Vec3::Zero()));
  const auto check = [&](auto& ukf) {
    ukf.init(y);
    ukf.predict(0.004);
    ukf.update(y);
    REQUIRE(ukf.counters().cholesky_recoveries >= 1);
    REQUIRE(ukf.x().allFinite());
    REQUIRE(ukf.P().allFinite());
  };
  SECTION("9 states") {
    cfg.linear_accel = false;
    Ukf<12> ukf(model, cfg);
    check(ukf);
  }
  SECTION("12 states (linear_accel)") {
    cfg.lin_std = 1e-200;
    Ukf<12, kFMaxDim> ukf(model, cfg);
    check(ukf);
  }
}

TEST_CASE("a steady step aligning skewed sensors performs no heap allocation", "[ukf][alloc][align]") {
  // N = 12 and 24, configured delays (one negative) and measured offsets on every sample.
  for (const int extra : {0, 4}) {
    auto unit = paper_unit(extra);
    const size_t N = unit.size();
    for (size_t i = 0; i < N; ++i) unit[i].delay = static_cast<double>(i / 3) * 0.0007 - 0.0005;
    const Model model(unit);
    auto est = make_estimator(model, FilterConfig{});
    const Run run = simulate(unit, "table", 2.0, 4);
    std::vector<double> offset(N);
    long before = 0;
    for (size_t k = 0; k < 2000; ++k) {
      if (k == 10) before = g_allocs.load();
      for (size_t i = 0; i < N; ++i) offset[i] = 1e-5 * static_cast<double>((k + i) % 7);
      const State s = est->step(static_cast<double>(k) * 0.004,
                                std::span<const double>(&run.y[(k % run.tr.t.size()) * N], N), offset);
      REQUIRE(s.x.allFinite());
    }
    REQUIRE(g_allocs.load() - before == 0);
  }
}

TEST_CASE("a steady step performs no heap allocation", "[ukf][alloc]") {
  const auto check = [](const std::vector<Sensor>& unit, const FilterConfig& cfg = FilterConfig{}) {
    const Model model(unit);
    auto est = make_estimator(model, cfg);
    const Run run = simulate(unit, "table", 2.0, 4);
    const size_t N = unit.size();
    const size_t n = run.tr.t.size();
    for (size_t k = 0; k < 10; ++k) est->step(run.tr.t[k], std::span<const double>(&run.y[k * N], N));
    const long before = g_allocs.load();
    double sink = 0;
    for (size_t k = 10; k < 10010; ++k) {  // 10k steps
      const size_t j = k % n;
      const State s = est->step(static_cast<double>(k) * 0.004, std::span<const double>(&run.y[j * N], N));
      sink += s.x(0);
    }
    const long after = g_allocs.load();
    REQUIRE(std::isfinite(sink));
    return after - before;
  };
  SECTION("N = 12 (fixed size)") { REQUIRE(check(paper_unit()) == 0); }
  SECTION("N = 24 (dynamic size)") { REQUIRE(check(paper_unit(4)) == 0); }
  SECTION("N = 12 and 24, 9 states (linear_accel off)") {
    FilterConfig nine;
    nine.linear_accel = false;
    REQUIRE(check(paper_unit(), nine) == 0);
    REQUIRE(check(paper_unit(4), nine) == 0);
  }
  SECTION("N = 24 with a stuck sensor excluded") {
    const auto unit = paper_unit(4);
    const Model model(unit);
    auto est = make_estimator(model, FilterConfig{});
    const Run run = simulate(unit, "table", 2.0, 4);
    const size_t N = unit.size();
    std::vector<double> y(N);
    long before = 0;
    for (size_t k = 0; k < 2000; ++k) {
      if (k == 10) before = g_allocs.load();
      std::copy_n(&run.y[(k % run.tr.t.size()) * N], N, y.begin());
      y[5] = 1.0;  // stuck
      est->step(static_cast<double>(k) * 0.004, y);
    }
    REQUIRE(est->health().excluded_mask == (1u << 5));
    REQUIRE(g_allocs.load() - before == 0);
  }
  SECTION("N = 12 with recording and a fixed-lag smoother (lag 20)") {
    const auto unit = paper_unit();
    const Model model(unit);
    auto est = make_estimator(model, FilterConfig{});
    est->set_recording(true);
    FixedLagSmoother fl(20);
    const Run run = simulate(unit, "table", 2.0, 4);
    long before = 0;
    int outputs = 0;
    for (size_t k = 0; k < 2000; ++k) {
      if (k == 10) before = g_allocs.load();
      est->step(static_cast<double>(k) * 0.004, std::span<const double>(&run.y[(k % run.tr.t.size()) * 12], 12));
      outputs += fl.push(est->record()) ? 1 : 0;
    }
    REQUIRE(outputs > 1000);  // the looped log restarts the filter now and then
    REQUIRE(g_allocs.load() - before == 0);
  }
  SECTION("N = 12 and 24 at rest with the zero-rate update and offset tracking") {
    for (const int extra : {0, 4}) {
      const auto unit = paper_unit(extra);
      const Model model(unit);
      FilterConfig cfg;
      cfg.zero_rate = true;
      cfg.offset_tracking = true;
      auto est = make_estimator(model, cfg);
      const Run run = simulate(unit, "static", 2.0, 4);
      const size_t N = unit.size();
      long before = 0;
      for (size_t k = 0; k < 3000; ++k) {
        if (k == 10) before = g_allocs.load();
        est->step(static_cast<double>(k) * 0.004, std::span<const double>(&run.y[(k % run.tr.t.size()) * N], N));
      }
      REQUIRE(est->health().still_samples > 1000);
      REQUIRE(g_allocs.load() - before == 0);
    }
  }
  SECTION("the counter itself works") {
    const long before = g_allocs.load();
    // Through a volatile pointer: a compiler may drop or merge the allocation of a
    // new-expression whose result it can see is unused.
    static std::vector<int>* volatile sink = nullptr;
    sink = new std::vector<int>(100);
    delete sink;
    REQUIRE(g_allocs.load() - before >= 2);
  }
}
