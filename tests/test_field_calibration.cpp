// Calibration without a rotation table: still poses (axes, scales, offsets) and a
// hand-held run with a reference gyro (clock offset and [A a_o]).
#include "estimation/field_calibration.hpp"
#include "sim/sim.hpp"
#include "units.hpp"

#include <catch2/catch.hpp>

#include <random>
#include <string>

using namespace gfimu;
using test::paper_unit;

namespace {

constexpr double kDeg = 3.14159265358979 / 180;

// The paper's unit as built: 0.5 mm / 0.5 deg off its plan, 1 % scale errors, 0.1 m/s^2
// offsets.
struct RealUnit {
  std::vector<Sensor> sensors;
  std::vector<double> offset;
};

RealUnit real_unit(const std::vector<Sensor>& plan, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  RealUnit u;
  u.sensors = sim::perturb(plan, 0.5e-3, 0.5 * kDeg, rng);
  std::normal_distribution<double> n(0, 1);
  for (auto& s : u.sensors) s.axis *= 1.0 + 0.01 * n(rng);
  for (size_t i = 0; i < plan.size(); ++i) u.offset.push_back(0.1 * n(rng));
  return u;
}

Eigen::MatrixXd readings(const RealUnit& u, const sim::Trajectory& tr, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  const auto y = sim::measure(u.sensors, tr, u.offset, rng);
  return Eigen::Map<const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(
      y.data(), static_cast<Eigen::Index>(tr.t.size()), static_cast<Eigen::Index>(u.sensors.size()));
}

// An irregular unit (four nodes within +-2.5 cm, tilted non-orthogonal triads): the gyro
// method's case. Sensors along the body axes share a_B's per-axis scale with their rows.
std::vector<Sensor> irregular_unit() {
  static const double kGeom[12][6] = {
      {-0.003469, 0.004340, 0.011892, 0.884906, 0.125306, 0.448598},
      {-0.003469, 0.004340, 0.011892, -0.069183, 0.963882, 0.257188},
      {-0.003469, 0.004340, 0.011892, -0.178329, -0.058685, 0.982219},
      {0.022813, -0.010790, 0.007427, 0.989274, 0.019766, 0.144731},
      {0.022813, -0.010790, 0.007427, -0.484080, 0.859468, -0.164257},
      {0.022813, -0.010790, 0.007427, -0.334019, 0.055338, 0.940940},
      {0.009811, -0.010364, -0.024925, 0.957071, -0.289769, 0.007033},
      {0.009811, -0.010364, -0.024925, -0.009665, 0.990530, 0.136956},
      {0.009811, -0.010364, -0.024925, 0.048959, 0.280807, 0.958515},
      {0.023673, -0.010080, -0.009301, 0.965831, 0.183501, 0.183024},
      {0.023673, -0.010080, -0.009301, -0.066459, 0.995268, 0.070891},
      {0.023673, -0.010080, -0.009301, -0.481126, 0.133140, 0.866482},
  };
  std::vector<Sensor> out;
  for (int i = 0; i < 12; ++i) {
    Sensor s;
    s.name = "S" + std::to_string(i + 1);
    s.position = Vec3(kGeom[i][0], kGeom[i][1], kGeom[i][2]);
    s.axis = Vec3(kGeom[i][3], kGeom[i][4], kGeom[i][5]).normalized();
    s.noise_std = 0.03;
    out.push_back(s);
  }
  return out;
}

// A log of still poses joined by jumps (no motion between them): gravity along dirs.
Eigen::MatrixXd jump_poses(const std::vector<Sensor>& unit, const std::vector<Vec3>& dirs, int per_pose,
                           std::vector<double>& t) {
  std::mt19937_64 rng(3);
  std::normal_distribution<double> n(0, 1);
  const auto N = static_cast<Eigen::Index>(unit.size());
  Eigen::MatrixXd Y(static_cast<Eigen::Index>(dirs.size()) * per_pose, N);
  t.clear();
  for (Eigen::Index k = 0; k < Y.rows(); ++k) {
    const Vec3 g = dirs[static_cast<size_t>(k / per_pose)].normalized() * sim::kGravity;
    for (Eigen::Index i = 0; i < N; ++i) {
      const auto& s = unit[static_cast<size_t>(i)];
      Y(k, i) = s.axis.dot(g) + s.noise_std * n(rng);
    }
    t.push_back(static_cast<double>(k) / 250.0);
  }
  return Y;
}

}  // namespace

TEST_CASE("static calibration recovers axes, scales and offsets from 12 still poses", "[calibration][field]") {
  const auto plan = paper_unit();
  const RealUnit real = real_unit(plan, 5);
  const sim::Trajectory tr = sim::make_poses({}, 250.0, 7);
  const Eigen::MatrixXd Y = readings(real, tr, 8);
  const StaticCalibration cal = calibrate_static(tr.t, Y, plan);

  REQUIRE(cal.poses.size() == 12);
  REQUIRE(cal.still_parts == 12);
  REQUIRE(cal.min_singular > 0.4);
  // The poses: gravity of magnitude g, the direction the simulator held (up to the common
  // rotation, which the Procrustes step keeps within the axes' mean tilt).
  for (const auto& p : cal.poses) {
    REQUIRE(p.gravity.norm() == Approx(sim::kGravity).epsilon(1e-9));
    const Vec3 truth = tr.a[static_cast<size_t>((p.begin + p.end) / 2)];
    REQUIRE(std::acos(std::min(1.0, p.gravity.normalized().dot(truth.normalized()))) < 0.3 * kDeg);
  }
  const CalibrationResult& res = cal.result;
  double sum_sq = 0.0;  // of the axes' angles to the truth
  for (size_t i = 0; i < plan.size(); ++i) {
    INFO("sensor " << i);
    const auto& s = res.sensors[i];
    const Sensor& r = real.sensors[i];
    REQUIRE(s.scale == Approx(r.axis.norm()).margin(1e-3));  // the 1 % errors to 0.1 %
    REQUIRE(s.offset == Approx(real.offset[i]).margin(5e-3));
    const double angle = std::acos(std::min(1.0, s.axis.dot(r.axis.normalized())));
    REQUIRE(angle < 0.5 * kDeg);  // the unit is 0.5 deg (sd) off its plan
    sum_sq += angle * angle;
    REQUIRE((s.position - plan[i].position).norm() < 1e-9);  // the plan's positions
    REQUIRE(s.residual_rms == Approx(0.05).epsilon(0.1));    // the noise floor
  }
  REQUIRE(res.A.row(0) == a_row(plan[0].position, res.sensors[0].axis * res.sensors[0].scale));
}

TEST_CASE("static calibration refuses a log it cannot identify, naming why", "[calibration][field]") {
  const auto plan = paper_unit();
  const RealUnit real = real_unit(plan, 5);
  SECTION("5 poses: the count found and the count needed") {
    sim::PoseMotion pm;
    pm.poses = 5;
    const sim::Trajectory tr = sim::make_poses(pm, 250.0, 7);
    REQUIRE_THROWS_WITH(calibrate_static(tr.t, readings(real, tr, 8), plan),
                        Catch::Contains("5 still poses found") && Catch::Contains("6 needed"));
  }
  SECTION("a pose held twice counts once") {
    std::vector<Vec3> dirs{{1, 0, 0}, {-1, 0, 0}, {0, 1, 0}, {0, -1, 0}, {0, 0, 1}, {1, 0, 0}};
    std::vector<double> t;
    const Eigen::MatrixXd Y = jump_poses(real.sensors, dirs, 1000, t);
    REQUIRE_THROWS_WITH(calibrate_static(t, Y, plan),
                        Catch::Contains("5 still poses found (6 still parts)") && Catch::Contains("6 needed"));
  }
  SECTION("poses about one axis only: the smallest singular value") {
    std::vector<Vec3> dirs;
    for (int k = 0; k < 8; ++k) dirs.emplace_back(std::cos(k * 45 * kDeg), std::sin(k * 45 * kDeg), 0.0);
    std::vector<double> t;
    const Eigen::MatrixXd Y = jump_poses(real.sensors, dirs, 1000, t);
    REQUIRE_THROWS_WITH(calibrate_static(t, Y, plan),
                        Catch::Contains("smallest singular value") && Catch::Contains("8 poses do not identify"));
  }
  SECTION("a log in motion has no still poses") {
    const sim::Trajectory tr = sim::make_motion("table", 30.0, 250.0, 4);
    REQUIRE_THROWS_WITH(calibrate_static(tr.t, readings(real, tr, 8), plan), Catch::Contains("0 still poses found"));
  }
}

TEST_CASE("gyro calibration recovers a known clock offset and [A a_o]", "[calibration][field]") {
  const auto plan = irregular_unit();
  const RealUnit real = real_unit(plan, 9);
  // Hand-held, without the simulator's body-frame linear acceleration (whose integral, a
  // velocity, is not bounded the way a hand's is).
  const double offset = 0.0137;
  const sim::Trajectory tr = sim::make_motion("hand", 60.0, 250.0, 10, 0.0);
  const sim::Trajectory gtr = sim::make_motion("hand", 60.0, 1000.0, 10, 0.0, -offset);
  std::mt19937_64 rng(11);
  std::normal_distribution<double> n(0, 0.002);
  std::vector<Vec3> gw;
  for (const Vec3& w : gtr.w) {
    // One draw a statement: the order of a call's arguments is unspecified.
    const double nx = n(rng);
    const double ny = n(rng);
    const double nz = n(rng);
    gw.push_back(w + Vec3(nx, ny, nz));
  }
  const Eigen::MatrixXd Y = readings(real, tr, 12);
  const GyroCalibration cal = calibrate_gyro(tr.t, Y, gtr.t, gw, plan);

  REQUIRE(cal.time_offset == Approx(offset).margin(1e-3));
  REQUIRE(cal.correlation > 0.8);
  const Model truth(real.sensors, Model(real.sensors).A(),
                    Eigen::Map<const Eigen::VectorXd>(real.offset.data(),
                                                      static_cast<Eigen::Index>(real.offset.size())));
  const CalibrationResult& res = cal.result;
  double sum_sq = 0.0;  // of the axes' angles to the truth
  for (size_t i = 0; i < plan.size(); ++i) {
    INFO("sensor " << i);
    const auto& s = res.sensors[i];
    const Sensor& r = real.sensors[i];
    REQUIRE(s.scale == Approx(r.axis.norm()).margin(0.015));
    REQUIRE(s.offset == Approx(real.offset[i]).margin(0.06));
    const double angle = std::acos(std::min(1.0, s.axis.dot(r.axis.normalized())));
    REQUIRE(angle < 0.5 * kDeg);  // the unit is 0.5 deg (sd) off its plan
    sum_sq += angle * angle;
    REQUIRE(s.residual_rms < 0.05);  // the noise less what a_B absorbs
  }
  REQUIRE(std::sqrt(sum_sq / static_cast<double>(plan.size())) < 0.3 * kDeg);
  // The rotational columns (positions included) to 1e-3, the a_B columns to 0.015.
  REQUIRE((res.A.rightCols(9) - truth.A().rightCols(9)).cwiseAbs().maxCoeff() < 1e-3);
  REQUIRE((res.A.leftCols(3) - truth.A().leftCols(3)).cwiseAbs().maxCoeff() < 0.015);
}

TEST_CASE("gyro calibration refuses a gyro log of another run", "[calibration][field]") {
  const auto plan = paper_unit();
  const RealUnit real = real_unit(plan, 9);
  const sim::Trajectory tr = sim::make_motion("hand", 30.0, 250.0, 10, 0.0);
  const sim::Trajectory other = sim::make_motion("hand", 30.0, 500.0, 99, 0.0);
  REQUIRE_THROWS_WITH(calibrate_gyro(tr.t, readings(real, tr, 12), other.t, other.w, plan),
                      Catch::Contains("the gyro does not match the log"));
}
