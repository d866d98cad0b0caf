// Calibration (section 4, eq. 5-7): recovery of a perturbed unit and refusal of an
// under-excited run.
#include "estimation/calibration.hpp"
#include "sim/sim.hpp"
#include "units.hpp"

#include <catch2/catch.hpp>

#include <random>

using namespace gfimu;
using test::paper_unit;

namespace {

struct RefRun {
  Eigen::MatrixXd Y, Z;
};

RefRun reference_run(const std::vector<Sensor>& real, const std::string& motion, double seconds,
                     const std::vector<double>& offset) {
  const auto tr = sim::make_motion(motion, seconds, 250.0, 21);
  std::mt19937_64 rng(22);
  const auto y = sim::measure(real, tr, offset, rng);
  RefRun r;
  const auto n = static_cast<Eigen::Index>(tr.t.size());
  const auto N = static_cast<Eigen::Index>(real.size());
  r.Y = Eigen::Map<const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(y.data(), n, N);
  r.Z.resize(n, kZDim);
  for (Eigen::Index k = 0; k < n; ++k) {
    r.Z.row(k) =
        z_of(tr.a[static_cast<size_t>(k)], tr.w[static_cast<size_t>(k)], tr.dw[static_cast<size_t>(k)]).transpose();
  }
  return r;
}
}  // namespace

TEST_CASE("calibration recovers a perturbed unit: A, offsets, positions and axes", "[calibration]") {
  const auto plan = paper_unit();
  std::mt19937_64 grng(5);
  const double deg = 3.14159265358979 / 180;
  const auto real = sim::perturb(plan, 0.5e-3, 0.5 * deg, grng);
  std::vector<double> offset(12);
  std::normal_distribution<double> n(0, 0.1);
  for (auto& o : offset) o = n(grng);

  const RefRun run = reference_run(real, "calibration", 120.0, offset);
  const CalibrationResult res = calibrate(run.Y, run.Z, plan);
  const Model truth(real);

  REQUIRE(res.A.rows() == 12);
  REQUIRE(res.A.cols() == 12);
  for (int i = 0; i < 12; ++i) {
    const auto& s = res.sensors[static_cast<size_t>(i)];
    const auto& r = real[static_cast<size_t>(i)];
    INFO("sensor " << i);
    REQUIRE(s.offset == Approx(offset[static_cast<size_t>(i)]).margin(0.01));
    REQUIRE((s.position - r.position).norm() < 0.2e-3);                 // 0.2 mm
    REQUIRE(std::acos(std::min(1.0, s.axis.dot(r.axis))) < 0.1 * deg);  // 0.1 deg
    REQUIRE(s.scale == Approx(1.0).margin(2e-3));
    REQUIRE(s.residual_rms == Approx(0.05).epsilon(0.05));  // the noise floor
    // The plan differs from the real unit, and the report says by how much.
    REQUIRE(s.position_error == Approx((s.position - plan[static_cast<size_t>(i)].position).norm()));
  }
  REQUIRE((res.A - truth.A()).cwiseAbs().maxCoeff() < 2e-3);
  REQUIRE(std::isfinite(res.condition));
}

TEST_CASE("calibration agrees with a pivoted least-squares solve, and its residual with Y - [Z 1] X", "[calibration]") {
  const auto plan = paper_unit();
  std::mt19937_64 grng(9);
  const auto real = sim::perturb(plan, 0.5e-3, 0.5 * 3.14159265358979 / 180, grng);
  const std::vector<double> offset{0.1, -0.2, 0.05, 0.0, 0.3, -0.1, 0.02, 0.07, -0.05, 0.2, -0.3, 0.11};
  const RefRun run = reference_run(real, "calibration", 60.0, offset);
  const Eigen::Index n = run.Y.rows();
  Eigen::MatrixXd M(n, kZDim + 1);
  M << run.Z, Eigen::VectorXd::Ones(n);

  SECTION("noisy run: [A a_o] and the RMS of eq. 6's residual per sensor") {
    const CalibrationResult res = calibrate(run.Y, run.Z, plan);
    const Eigen::MatrixXd X = M.colPivHouseholderQr().solve(run.Y);  // 13 x N, unscaled
    REQUIRE((res.A - X.topRows(kZDim).transpose()).cwiseAbs().maxCoeff() < 1e-9);
    REQUIRE((res.offset - X.row(kZDim).transpose()).cwiseAbs().maxCoeff() < 1e-9);
    const Eigen::VectorXd rms =
        ((run.Y - M * X).colwise().squaredNorm() / static_cast<double>(n)).cwiseSqrt().transpose();
    for (Eigen::Index i = 0; i < rms.size(); ++i) {
      INFO("sensor " << i);
      REQUIRE(res.residual_rms(i) == Approx(rms(i)).epsilon(1e-9));
    }
  }
  SECTION("exact fit: the residual is zero to rounding, never NaN") {
    const Model truth(real);
    Eigen::MatrixXd Y = run.Z * truth.A().transpose();
    for (Eigen::Index i = 0; i < Y.cols(); ++i) Y.col(i).array() += offset[static_cast<size_t>(i)];
    const CalibrationResult res = calibrate(Y, run.Z, plan);
    REQUIRE((res.A - truth.A()).cwiseAbs().maxCoeff() < 1e-9);
    REQUIRE(res.residual_rms.allFinite());
    REQUIRE(res.residual_rms.maxCoeff() < 1e-6);
  }
}

TEST_CASE("an ill-conditioned but identifiable run is solved to the QR's accuracy", "[calibration]") {
  // Two entries of z that move together but for 1.5e-3 of their RMS: identifiable (the
  // check asks for 1e-3), cond([Z 1]) about 1300. The normal equations would lose
  // eps cond^2, about 2e-10 relative, where the QR loses about eps cond.
  const Eigen::Index n = 20000;
  std::mt19937_64 rng(31);
  std::normal_distribution<double> g(0.0, 1.0);
  Eigen::MatrixXd Z(n, kZDim);
  for (Eigen::Index k = 0; k < n; ++k) {
    for (int j = 0; j < kZDim; ++j) Z(k, j) = g(rng);
    Z(k, 1) = Z(k, 0) + 1.5e-3 * g(rng);
  }
  Eigen::MatrixXd M(n, kZDim + 1);
  M << Z, Eigen::VectorXd::Ones(n);
  const Eigen::MatrixXd Xt = Eigen::MatrixXd::Random(kZDim + 1, 12);
  Eigen::MatrixXd Y = M * Xt;
  for (Eigen::Index k = 0; k < n; ++k) {
    for (Eigen::Index i = 0; i < Y.cols(); ++i) Y(k, i) += 1e-3 * g(rng);
  }
  const CalibrationResult res = calibrate(Y, Z, paper_unit());
  REQUIRE(res.condition > 1000.0);
  const Eigen::MatrixXd X = M.colPivHouseholderQr().solve(Y);
  Eigen::MatrixXd got(kZDim + 1, 12);
  got << res.A.transpose(), res.offset.transpose();
  REQUIRE((got - X).cwiseAbs().maxCoeff() < 1e-11 * X.cwiseAbs().maxCoeff());
}

TEST_CASE("recover_sensor inverts a row of A exactly", "[calibration]") {
  std::mt19937_64 rng(3);
  std::normal_distribution<double> n(0, 1);
  for (int k = 0; k < 50; ++k) {
    const Vec3 r = 0.05 * Vec3{n(rng), n(rng), n(rng)};
    const Vec3 s = Vec3{n(rng), n(rng), n(rng)}.normalized();
    const RecoveredSensor out = recover_sensor(a_row(r, s));
    REQUIRE((out.position - r).norm() < 1e-12);
    REQUIRE((out.axis - s).norm() < 1e-12);
    REQUIRE(out.scale == Approx(1.0));
  }
}

TEST_CASE("an under-excited calibration run is refused and the lost entries are named", "[calibration]") {
  const auto plan = paper_unit();
  // Turning about z only: wx, wy, dw_x, dw_y and their products never move, and with the
  // unit level a_x, a_y stay at zero and a_z at g (inseparable from the offsets).
  const RefRun run = reference_run(plan, "zrot", 60.0, std::vector<double>(12, 0.0));
  try {
    calibrate(run.Y, run.Z, plan);
    FAIL("an under-excited run was accepted");
  } catch (const CalibrationError& e) {
    const std::string msg = e.what();
    for (const char* name : {"wx^2", "wy^2", "wx*wy", "wx*wz", "wy*wz", "dw_x", "dw_y", "a_z"}) {
      INFO(msg);
      REQUIRE_THAT(msg, Catch::Contains(name));
    }
    REQUIRE_THAT(msg, !Catch::Contains("wz^2"));  // wz does vary
    REQUIRE_THAT(msg, !Catch::Contains("dw_z"));
  }
}
