// Still periods (docs/filter.md, "Still periods"): the detector on still, moving and slowly
// turning data, the offset change it makes observable, and the zero-rate update.
#include "estimation/estimator.hpp"
#include "estimation/still_detector.hpp"
#include "estimation/ukf.hpp"
#include "io/config.hpp"
#include "io/config_writer.hpp"
#include "sim/sim.hpp"
#include "units.hpp"

#include <catch2/catch.hpp>

#include <Eigen/Geometry>

#include <cmath>
#include <functional>
#include <random>
#include <string>

using namespace gfimu;
using gfimu::test::paper_unit;

namespace {

constexpr double kDeg = 3.14159265358979323846 / 180.0;

// A steady turn at rate w (rad/s, body frame) from a tilted start: gravity turns in the body
// frame at |w x g_hat| and dw = 0, about as hard to tell from still as a motion gets.
sim::Trajectory steady_turn(const Vec3& w, double seconds, double rate) {
  sim::Trajectory tr;
  const Eigen::Quaterniond q0(Eigen::AngleAxisd(0.3, Vec3(1, 1, 0).normalized()));
  const auto n = static_cast<size_t>(seconds * rate);
  for (size_t k = 0; k < n; ++k) {
    const double t = static_cast<double>(k) / rate;
    const double ang = w.norm() * t;
    const Eigen::Quaterniond q = ang > 0 ? q0 * Eigen::Quaterniond(Eigen::AngleAxisd(ang, w.normalized())) : q0;
    tr.t.push_back(t);
    tr.q.push_back(q);
    tr.w.push_back(w);
    tr.dw.push_back(Vec3::Zero());
    tr.a.push_back(q.toRotationMatrix().transpose() * Vec3(0, 0, sim::kGravity));
  }
  return tr;
}

std::vector<double> measure(const std::vector<Sensor>& unit, const sim::Trajectory& tr, std::uint64_t seed,
                            const std::vector<double>& offset = {}) {
  std::mt19937_64 rng(seed);
  return sim::measure(unit, tr, offset.empty() ? std::vector<double>(unit.size(), 0.0) : offset, rng);
}

// The detector (default thresholds) over a simulated log: the fraction of the samples after
// `skip` s for which want(k) holds that it calls still.
double still_fraction(
    const Model& model, const sim::Trajectory& tr, const std::vector<double>& y,
    const std::function<bool(size_t)>& want = [](size_t) { return true; }, double skip = 1.0) {
  StillDetector det(model, FilterConfig{});
  const auto N = static_cast<size_t>(model.size());
  StillDetector::Vec e(model.size());
  int still = 0, counted = 0;
  for (size_t k = 0; k < tr.t.size(); ++k) {
    for (size_t i = 0; i < N; ++i)
      e(static_cast<Eigen::Index>(i)) = y[k * N + i] - model.offset()(static_cast<Eigen::Index>(i));
    const bool s = det.observe(k == 0 ? 0.0 : tr.t[k] - tr.t[k - 1], e);
    if (tr.t[k] < skip || !want(k)) continue;
    ++counted;
    still += s ? 1 : 0;
  }
  REQUIRE(counted > 0);
  return static_cast<double>(still) / counted;
}

FilterConfig with_still() {
  FilterConfig f;
  f.zero_rate = true;
  f.offset_tracking = true;
  return f;
}

}  // namespace

TEST_CASE("the still detector works on the measurements: still, moving and slowly turning", "[still]") {
  const auto unit = paper_unit();
  const Model model(unit);
  SECTION("at rest in any orientation it is still within half a window") {
    const sim::Trajectory tr = steady_turn(Vec3::Zero(), 10.0, 250.0);
    REQUIRE(still_fraction(
                model, tr, measure(unit, tr, 1), [](size_t) { return true; }, 0.3) > 0.93);
  }
  SECTION("on the rotation table it is never still") {
    const sim::Trajectory tr = sim::make_motion("table", 10.0, 250.0, 3);
    REQUIRE(still_fraction(model, tr, measure(unit, tr, 2)) == 0.0);
  }
  SECTION("a steady turn of 1-5 deg/s about a horizontal axis is not still") {
    for (const double rate : {1.0, 2.0, 5.0}) {
      const sim::Trajectory tr = steady_turn(Vec3(1, -0.5, 0).normalized() * rate * kDeg, 10.0, 250.0);
      INFO("rate " << rate << " deg/s");
      REQUIRE(still_fraction(model, tr, measure(unit, tr, 3)) < 0.01);
    }
  }
  SECTION("slow turns over a hand's tremor are not still; a hand-held unit's pauses are not either") {
    const sim::Trajectory tr = sim::make_motion("slow-turns", 60.0, 250.0, 12);
    const std::vector<double> y = measure(unit, tr, 13);
    REQUIRE(still_fraction(model, tr, y, [&](size_t k) { return tr.w[k].norm() >= 1.0 * kDeg; }) < 0.001);
    const sim::Trajectory hand = sim::make_motion("hand", 60.0, 250.0, 14);
    REQUIRE(still_fraction(model, hand, measure(unit, hand, 15)) < 0.001);
  }
  SECTION("a unit set down between hand-held movements is found still in most of the rests") {
    const sim::Trajectory tr = sim::make_motion("hand-rest", 60.0, 250.0, 16);
    const std::vector<double> y = measure(unit, tr, 17);
    REQUIRE(still_fraction(model, tr, y, [&](size_t k) { return tr.w[k].norm() == 0.0; }) > 0.8);
    REQUIRE(still_fraction(model, tr, y, [&](size_t k) { return tr.w[k].norm() >= 1.0 * kDeg; }) < 0.002);
  }
}

TEST_CASE("an offset step is recovered in the complement of the axis columns from one still period", "[still]") {
  const auto unit = paper_unit();
  const Model model(unit);
  const sim::Trajectory tr = steady_turn(Vec3::Zero(), 10.0, 250.0);
  std::vector<double> offset(unit.size(), 0.0);
  offset[2] = 0.08;
  offset[7] = -0.05;
  const std::vector<double> y = measure(unit, tr, 4, offset);
  OffsetTracker track(model, 0.001);
  // 100 s of motion first (variance 1e-4): the step is a jump beyond the gate, measured
  // afresh after kRelearn stretches.
  track.update(100.0, false, StillDetector::Vec::Zero(12));
  StillDetector::Vec e(12);
  for (size_t k = 0; k < tr.t.size(); ++k) {
    for (int i = 0; i < 12; ++i) e(i) = y[k * 12 + static_cast<size_t>(i)];
    track.update(0.004, true, e);
  }
  // What is observable: P_perp of the step (the rest only shifts a_B).
  const Eigen::MatrixXd S = model.A().leftCols<3>();
  const Eigen::MatrixXd perp = Eigen::MatrixXd::Identity(12, 12) - S * (S.transpose() * S).ldlt().solve(S.transpose());
  const Eigen::VectorXd want = perp * Eigen::Map<const Eigen::VectorXd>(offset.data(), 12);
  for (int i = 0; i < 12; ++i) {
    INFO("sensor " << i);
    REQUIRE(std::abs(track.change()(i) - want(i)) < 0.006);
    REQUIRE(track.variance()(i) < 1e-5);
  }
  REQUIRE(std::abs(want(2)) > 0.04);  // the step is mostly observable
}

TEST_CASE("the zero-rate update is the linear Kalman update on w and dw and keeps P positive definite",
          "[still][ukf]") {
  const Model model(paper_unit());
  FilterConfig cfg;
  Ukf<12, kFMaxDim> ukf(model, cfg);
  const sim::Trajectory tr = sim::make_motion("table", 1.0, 250.0, 5);
  const std::vector<double> y = measure(paper_unit(), tr, 6);
  using Y = Ukf<12, kFMaxDim>::YVec;
  ukf.init(Eigen::Map<const Y>(y.data()));
  for (size_t k = 1; k < 50; ++k) {
    ukf.predict(0.004);
    ukf.update(Eigen::Map<const Y>(&y[k * 12]));
  }
  const auto x0 = ukf.x();
  const auto P0 = ukf.P();
  const double vw = 1e-4, vdw = 1e-2;
  REQUIRE(ukf.zero_rate_update(vw, vdw));
  // Dense reference: K = P H^T (H P H^T + R)^-1.
  Eigen::MatrixXd H = Eigen::MatrixXd::Zero(6, 12);
  for (int i = 0; i < 3; ++i) {
    H(i, kFW + i) = 1.0;
    H(3 + i, kFDw + i) = 1.0;
  }
  Eigen::VectorXd r(6);
  r << vw, vw, vw, vdw, vdw, vdw;
  const Eigen::MatrixXd Sm = H * P0 * H.transpose() + Eigen::MatrixXd(r.asDiagonal());
  const Eigen::MatrixXd K = P0 * H.transpose() * Sm.inverse();
  const Eigen::VectorXd x_ref = x0 - K * (H * x0);
  const Eigen::MatrixXd P_ref = P0 - K * H * P0;
  REQUIRE((ukf.x() - x_ref).cwiseAbs().maxCoeff() < 1e-9);
  REQUIRE((ukf.P() - P_ref).cwiseAbs().maxCoeff() < 1e-9 * P0.cwiseAbs().maxCoeff());
  REQUIRE((ukf.P() - ukf.P().transpose()).cwiseAbs().maxCoeff() == 0.0);
  REQUIRE(Eigen::LLT<Eigen::MatrixXd>(ukf.P()).info() == Eigen::Success);
  // Repeated n times it is one update with variances / n (the information adds up), and
  // it pulls w and dw towards 0.
  Ukf<12, kFMaxDim> once(model, cfg);
  once.adopt(ukf);
  for (int k = 0; k < 20; ++k) REQUIRE(ukf.zero_rate_update(vw, vdw));
  REQUIRE(once.zero_rate_update(vw / 20.0, vdw / 20.0));
  REQUIRE((ukf.x() - once.x()).cwiseAbs().maxCoeff() < 1e-6);
  REQUIRE(ukf.x().segment<3>(kFW).norm() < 0.5 * x_ref.segment<3>(kFW).norm());
  REQUIRE(Eigen::LLT<Eigen::MatrixXd>(ukf.P()).info() == Eigen::Success);
}

TEST_CASE("the estimator holds w at 0 while still and lets a slow turn through", "[still]") {
  const auto unit = paper_unit();
  const Model model(unit);
  SECTION("still: w near 0, counted in the health, the time of the last still sample") {
    const sim::Trajectory tr = steady_turn(Vec3::Zero(), 5.0, 250.0);
    const std::vector<double> y = measure(unit, tr, 7);
    auto on = make_estimator(model, with_still());
    FilterConfig no;
    no.zero_rate = false;
    auto off = make_estimator(model, no);
    double err_on = 0, err_off = 0;
    int n = 0;
    for (size_t k = 0; k < tr.t.size(); ++k) {
      const State a = on->step(tr.t[k], std::span<const double>(&y[k * 12], 12));
      const State b = off->step(tr.t[k], std::span<const double>(&y[k * 12], 12));
      if (tr.t[k] < 1.0) continue;
      err_on += a.x.segment<3>(kXW).squaredNorm();
      err_off += b.x.segment<3>(kXW).squaredNorm();
      ++n;
    }
    REQUIRE(std::sqrt(err_on / n) < 0.5 * kDeg);
    REQUIRE(std::sqrt(err_on / n) < 0.5 * std::sqrt(err_off / n));
    REQUIRE(on->health().still_samples > 1100);
    REQUIRE(on->health().has_still);
    REQUIRE(std::abs(on->health().last_still - tr.t.back()) < 1e-9);
    REQUIRE(off->health().still_samples == 0);
  }
  SECTION("a steady 3 deg/s turn is never called still and keeps its rate") {
    const sim::Trajectory tr = steady_turn(Vec3(0.2, 1, 0).normalized() * 3 * kDeg, 10.0, 250.0);
    const std::vector<double> y = measure(unit, tr, 8);
    auto est = make_estimator(model, with_still());
    for (size_t k = 0; k < tr.t.size(); ++k) est->step(tr.t[k], std::span<const double>(&y[k * 12], 12));
    REQUIRE(est->health().still_samples < 25);  // the detector's first window at most
  }
}

TEST_CASE("with both off the estimator's states are those of the paper model's switches", "[still]") {
  // filter.model: paper turns both off; zero_rate and offset_tracking off leave every state
  // as the filter without the still path gives it (the path is skipped, not neutralised).
  REQUIRE_FALSE(paper_defaults().zero_rate);
  REQUIRE_FALSE(paper_defaults().offset_tracking);
  const auto unit = paper_unit();
  const Model model(unit);
  const sim::Trajectory tr = sim::make_motion("hand", 20.0, 250.0, 9);
  const std::vector<double> y = measure(unit, tr, 10);
  FilterConfig off;
  off.zero_rate = false;
  off.offset_tracking = false;
  // A detector that can never fire: the still path runs but changes nothing.
  FilterConfig never = with_still();
  never.still_var = 1e-300;
  auto a = make_estimator(model, off);
  auto b = make_estimator(model, never);
  double diff = 0;
  for (size_t k = 0; k < tr.t.size(); ++k) {
    const State sa = a->step(tr.t[k], std::span<const double>(&y[k * 12], 12));
    const State sb = b->step(tr.t[k], std::span<const double>(&y[k * 12], 12));
    diff = std::max(diff, (sa.x - sb.x).cwiseAbs().maxCoeff());
  }
  REQUIRE(diff <= 1e-12);
  REQUIRE(b->health().still_samples == 0);
}

TEST_CASE("an offset change beyond health.offset_limit flags the sensor faulty", "[still][health]") {
  const auto unit = paper_unit();
  const Model model(unit);
  const sim::Trajectory tr = steady_turn(Vec3::Zero(), 20.0, 250.0);
  std::vector<double> offset(unit.size(), 0.0);
  offset[4] = 1.0;  // far beyond a drift
  const std::vector<double> y = measure(unit, tr, 11, offset);
  FilterConfig cfg = with_still();
  cfg.offset_walk = 0.05;
  HealthConfig hc;
  hc.offset_limit = 0.3;
  auto est = make_estimator(model, cfg, hc);
  State s;
  for (size_t k = 0; k < tr.t.size(); ++k) s = est->step(tr.t[k], std::span<const double>(&y[k * 12], 12));
  INFO("offset change " << est->health().offset_change[4]);
  REQUIRE(((est->health().offset_fault_mask >> 4) & 1u) == 1u);
  REQUIRE(((est->health().faulty_mask >> 4) & 1u) == 1u);
  REQUIRE((s.flags & kFlagSensorFault) != 0);
  REQUIRE(std::abs(est->health().offset_change[4]) > 0.3);
}

TEST_CASE("the still periods' keys are parsed and their errors name the key", "[still][config]") {
  const std::string sensors = sensors_yaml(paper_unit());
  const auto filter = [&](const std::string& f) { return parse_config(sensors + "filter:\n" + f, "u.yaml").filter; };
  const auto error_of = [&](const std::string& f) {
    try {
      filter(f);
    } catch (const std::exception& e) {
      return std::string(e.what());
    }
    return std::string();
  };
  SECTION("defaults: zero_rate on, offset_tracking off; the paper model has neither") {
    const FilterConfig d = parse_config(sensors, "u.yaml").filter;
    REQUIRE(d.zero_rate);
    REQUIRE_FALSE(d.offset_tracking);
    REQUIRE_FALSE(filter("  model: paper\n").zero_rate);
  }
  SECTION("switches and their tuning") {
    const FilterConfig f = filter(
        "  zero_rate: {std_w: 0.05, std_dw: 2}\n  offset_tracking: {walk: 0.002}\n"
        "  still: {window: 0.5, var: 3, rate: 0.01, g: 0.2}\n");
    REQUIRE(f.zero_rate);
    REQUIRE(f.zero_rate_std_w == 0.05);
    REQUIRE(f.zero_rate_std_dw == 2.0);
    REQUIRE(f.offset_tracking);
    REQUIRE(f.offset_walk == 0.002);
    REQUIRE(f.still_window == 0.5);
    REQUIRE(f.still_var == 3.0);
    REQUIRE(f.still_rate == 0.01);
    REQUIRE(f.still_g == 0.2);
    REQUIRE_FALSE(filter("  zero_rate: false\n").zero_rate);
    REQUIRE_FALSE(filter("  zero_rate: {enabled: false, std_w: 0.05}\n").zero_rate);
  }
  SECTION("bad values name the key") {
    REQUIRE_THAT(error_of("  still: {window: -1}\n"), Catch::Contains("filter.still.window"));
    REQUIRE_THAT(error_of("  still: {windw: 1}\n"), Catch::Contains("windw"));
    REQUIRE_THAT(error_of("  zero_rate: {std_w: 0}\n"), Catch::Contains("filter.zero_rate.std_w"));
    REQUIRE_THAT(error_of("  zero_rate: maybe\n"), Catch::Contains("filter.zero_rate"));
    REQUIRE_THAT(error_of("  offset_tracking: {walk: -0.1}\n"), Catch::Contains("filter.offset_tracking.walk"));
    const std::string health = sensors + "health:\n  offset_limit: 0\n";
    std::string msg;
    try {
      parse_config(health, "u.yaml");
    } catch (const std::exception& e) {
      msg = e.what();
    }
    REQUIRE_THAT(msg, Catch::Contains("health.offset_limit") && Catch::Contains("u.yaml"));
  }
}
