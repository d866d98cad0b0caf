// Orientation: quaternion integration of w with gravity-aided tilt correction.
#include "estimation/orientation.hpp"
#include "sim/sim.hpp"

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
  const auto tr = sim::make_motion("hand", 60.0, 286.0, 4);
  Orientation o;
  o.reset(tr.a[0]);
  REQUIRE(tilt_error(o.q(), tr.q[0]) < 1e-9);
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
