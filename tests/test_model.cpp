// Model: A against eq. 1 evaluated directly, the direct solution (eq. 3) and the
// refusal of degenerate placements.
#include "model/model.hpp"
#include "units.hpp"

#include <catch2/catch.hpp>

#include <random>

using namespace gfimu;

using test::paper_unit;
using test::random_unit;

TEST_CASE("A z equals eq. 1 evaluated directly on random geometries", "[model]") {
  std::mt19937_64 rng(42);
  std::normal_distribution<double> n(0, 3);
  for (int trial = 0; trial < 20; ++trial) {
    const auto unit = random_unit(rng, 4 + trial % 3);
    const Model m(unit);
    for (int k = 0; k < 10; ++k) {
      const Vec3 a{n(rng), n(rng), n(rng)}, w{n(rng), n(rng), n(rng)}, dw{n(rng), n(rng), n(rng)};
      const Eigen::VectorXd y = m.predict(z_of(a, w, dw));
      for (size_t i = 0; i < unit.size(); ++i) {
        const auto& s = unit[i];
        // eq. 1: a_S = s^T (a_B + dw x r + w x (w x r))
        const double direct = s.axis.dot(a + dw.cross(s.position) + w.cross(w.cross(s.position)));
        REQUIRE(y(static_cast<Eigen::Index>(i)) == Approx(direct).margin(1e-12));
      }
    }
  }
}

TEST_CASE("the direct solution (eq. 3) recovers z exactly from noise-free readings", "[model]") {
  std::mt19937_64 rng(7);
  std::normal_distribution<double> n(0, 2);
  for (int nodes : {4, 5, 8, 16}) {  // N = 12, 15, 24, 48
    const auto unit = random_unit(rng, nodes);
    const Model m(unit);
    REQUIRE(m.size() == 3 * nodes);
    REQUIRE(m.condition_number() > 1.0);
    REQUIRE(std::isfinite(m.condition_number()));
    // Braces: the draws in their written order, the same on every target.
    const Vec3 a{n(rng), n(rng), n(rng)}, w{n(rng), n(rng), n(rng)}, dw{n(rng), n(rng), n(rng)};
    const ZVec z = z_of(a, w, dw);
    const ZVec zh = m.direct(m.predict(z));
    REQUIRE((zh - z).cwiseAbs().maxCoeff() < 1e-9);
  }
}

TEST_CASE("for N > 12 the direct solution is the noise-weighted least-squares fit", "[model]") {
  std::mt19937_64 rng(9);
  const auto unit = random_unit(rng, 6);
  const Model m(unit);
  std::normal_distribution<double> n(0, 1);
  Eigen::VectorXd y(m.size());
  for (Eigen::Index i = 0; i < y.size(); ++i) y(i) = n(rng);
  const ZVec z = m.direct(y);
  // Normal equations of the weighted problem: A^T R^-1 (y - A z) = 0.
  const Eigen::VectorXd grad = m.A().transpose() * m.noise_var().cwiseInverse().asDiagonal() * (y - m.A() * z);
  REQUIRE(grad.cwiseAbs().maxCoeff() < 1e-8);
}

TEST_CASE("degenerate placements are refused with the reason", "[model]") {
  SECTION("coplanar nodes") {
    auto unit = paper_unit();
    for (auto& s : unit) s.position.z() = 0.0;  // all four nodes in z = 0
    try {
      Model m(unit);
      FAIL("a coplanar unit was accepted");
    } catch (const ModelError& e) {
      REQUIRE_THAT(e.what(), Catch::Contains("coplanar"));
      REQUIRE_THAT(e.what(), Catch::Contains("full column rank"));
    }
  }
  SECTION("dependent axes") {
    auto unit = paper_unit();
    for (auto& s : unit) s.axis = Vec3::UnitX();
    try {
      Model m(unit);
      FAIL("a unit with parallel axes was accepted");
    } catch (const ModelError& e) {
      REQUIRE_THAT(e.what(), Catch::Contains("dependent axes"));
    }
  }
  SECTION("fewer than 12 sensors") {
    auto unit = paper_unit();
    unit.pop_back();
    REQUIRE_THROWS_WITH(Model(unit), Catch::Contains("at least 12"));
  }
  SECTION("the paper's unit is accepted") {
    const Model m(paper_unit());
    REQUIRE(m.condition_number() < 1e3);
  }
}

TEST_CASE("w from the quadratic terms loses only the overall sign", "[model][sign]") {
  const Vec3 w(0.4, -1.3, 0.7);
  const ZVec z = z_of(Vec3::Zero(), w, Vec3::Zero());
  REQUIRE(z_of(Vec3::Zero(), -w, Vec3::Zero()) == z);  // section 3: the sign is lost
  const Vec3 wh = omega_from_z(z);
  // The largest component is taken positive: -w here.
  REQUIRE((wh + w).norm() < 1e-12);
}
