// Orientation: quaternion integration of w with gravity-aided tilt correction.
#include "estimation/estimator.hpp"
#include "estimation/orientation.hpp"
#include "sim/sim.hpp"
#include "units.hpp"

#include <random>

#include <catch2/catch.hpp>

using namespace gfimu;

namespace {
// Angle between two orientations' "up" axes (tilt error) and about the vertical (yaw).
double tilt_error(const Eigen::Quaterniond& a, const Eigen::Quaterniond& b) {
  const Vec3 ua = a.conjugate() * Vec3::UnitZ(), ub = b.conjugate() * Vec3::UnitZ();
  return std::acos(std::clamp(ua.dot(ub), -1.0, 1.0));
}
}  // namespace

TEST_CASE("orientation tracks a simulated rotation from the true rate", "[orientation]") {
  {  // levelled exactly from gravity alone
    const auto still = sim::make_motion("static", 1.0, 286.0, 4);
    Orientation o;
    o.reset(still.a[0]);
    REQUIRE(tilt_error(o.q(), still.q[0]) < 1e-9);
  }
  // The hand motion carries the hand's linear acceleration, which the tilt correction
  // sees as a tilt: levelling and correction are off by up to about 1.5 deg from it.
  const auto tr = sim::make_motion("hand", 60.0, 286.0, 4);
  Orientation o;
  o.reset(tr.a[0]);
  double worst = 0;
  for (size_t k = 1; k < tr.t.size(); ++k) {
    o.update(tr.t[k] - tr.t[k - 1], tr.w[k - 1], Vec3::Constant(0.01), tr.a[k]);
    worst = std::max(worst, tilt_error(o.q(), tr.q[k]));
  }
  INFO("worst tilt error " << worst * 57.3 << " deg");
  REQUIRE(worst < 2.0 / 57.3);  // the stated bound: 2 deg of roll/pitch with the true w
  REQUIRE(o.yaw_std() > 0.0);
}

TEST_CASE("tilt stays bounded under a rate bias while heading drifts and is reported", "[orientation]") {
  const auto tr = sim::make_motion("hand", 60.0, 286.0, 9);
  const Vec3 bias(0.02, -0.015, 0.01);  // rad/s, about 1 deg/s per axis
  Orientation corrected, free_run(OrientationConfig{0.0, 0.5, 0.5});
  corrected.reset(tr.a[0]);
  free_run.reset(tr.a[0]);
  double worst_corrected = 0;
  for (size_t k = 1; k < tr.t.size(); ++k) {
    const double dt = tr.t[k] - tr.t[k - 1];
    corrected.update(dt, tr.w[k - 1] + bias, Vec3::Constant(0.02), tr.a[k]);
    free_run.update(dt, tr.w[k - 1] + bias, Vec3::Constant(0.02), tr.a[k]);
    if (tr.t[k] > 10) worst_corrected = std::max(worst_corrected, tilt_error(corrected.q(), tr.q[k]));
  }
  const double free_err = tilt_error(free_run.q(), tr.q.back());
  INFO("tilt error: corrected " << worst_corrected * 57.3 << " deg, uncorrected " << free_err * 57.3 << " deg");
  REQUIRE(worst_corrected < 5.0 / 57.3);
  REQUIRE(free_err > 2 * tilt_error(corrected.q(), tr.q.back()));
  REQUIRE(corrected.yaw_std() == Approx(0.02 * 60).epsilon(0.1));  // |w_std| along up, integrated
}

TEST_CASE("roll, pitch and yaw follow the ZYX convention", "[orientation]") {
  Orientation o;
  o.reset(Vec3(0, 0, 9.80665));
  REQUIRE(o.rpy().norm() < 1e-12);
  // 90 deg about body z: yaw = 90 deg.
  for (int k = 0; k < 100; ++k) o.update(0.01, Vec3(0, 0, 3.14159265358979 / 2), Vec3::Zero(), Vec3(0, 0, 1e3));
  REQUIRE(o.rpy().z() == Approx(3.14159265358979 / 2).margin(1e-9));
  REQUIRE(o.rpy().x() == Approx(0).margin(1e-9));
}

TEST_CASE("the estimator's orientation holds roll and pitch from its own w", "[orientation]") {
  const auto unit = gfimu::test::paper_unit();
  const Model model(unit);
  auto est = make_estimator(model, FilterConfig{});
  const auto tr = sim::make_motion("table", 60.0, 250.0, 12);
  std::mt19937_64 rng(13);
  const auto y = sim::measure(unit, tr, std::vector<double>(12, 0.0), rng);
  double worst = 0;
  for (size_t k = 0; k < tr.t.size(); ++k) {
    const State s = est->step(tr.t[k], std::span<const double>(&y[k * 12], 12));
    const Eigen::Quaterniond q(s.q(0), s.q(1), s.q(2), s.q(3));
    REQUIRE(std::abs(q.norm() - 1.0) < 1e-9);
    if (tr.t[k] > 1.0) worst = std::max(worst, tilt_error(q, tr.q[k]));
  }
  INFO("worst tilt error " << worst * 57.3 << " deg");
  // The stated bound: table motion hardly rests, so the tilt follows the integrated
  // estimated w (about 1 deg/s RMS error) with few gravity corrections.
  REQUIRE(worst < 15.0 / 57.3);
}
