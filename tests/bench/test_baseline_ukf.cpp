// The straightforward UKF of BM_UkfStepBaseline computes the same filter as gfimu's
// Ukf<12>: step by step to 1e-9 over a simulated run, so that the benchmark ratio compares
// like with like. Not timed.
#include "baseline_ukf.hpp"
#include "estimation/ukf.hpp"
#include "sim/sim.hpp"

#include <catch2/catch.hpp>

#include <random>

using namespace gfimu;

namespace {
std::vector<Sensor> paper_unit() {
  const double L = 0.05;
  const Vec3 nodes[4] = {{L, 0, 0}, {-L / 2, L * 0.866, 0}, {-L / 2, -L * 0.866, 0}, {0, 0, L}};
  std::vector<Sensor> out;
  for (const auto& r : nodes) {
    for (int a = 0; a < 3; ++a) out.push_back({"S" + std::to_string(out.size() + 1), r, Vec3::Unit(a), 0.05});
  }
  return out;
}

void compare(const std::string& motion, double rate, const FilterConfig& cfg) {
  const auto unit = paper_unit();
  const Model model(unit);
  const auto tr = sim::make_motion(motion, 5.0, rate, 7);
  std::mt19937_64 rng(8);
  const auto y = sim::measure(unit, tr, std::vector<double>(12, 0.0), rng);
  Ukf<12> ukf(model, cfg);
  bench::BaselineUkf base(model, cfg);
  ukf.init(Eigen::Map<const Ukf<12>::YVec>(y.data()));
  base.set(ukf.x(), ukf.P());
  double worst_x = 0, worst_p = 0;
  for (size_t k = 0; k < tr.t.size(); ++k) {
    const Eigen::Map<const Ukf<12>::YVec> yk(&y[k * 12]);
    if (k > 0) {
      ukf.predict(tr.t[k] - tr.t[k - 1]);
      base.predict(tr.t[k] - tr.t[k - 1]);
    }
    REQUIRE(ukf.update(yk));
    base.update(yk);
    worst_x = std::max(worst_x, (ukf.x() - base.x()).cwiseAbs().maxCoeff());
    worst_p = std::max(worst_p, (ukf.P() - base.cov()).cwiseAbs().maxCoeff());
  }
  INFO(motion << " at " << rate << " Hz: max |x - x_base| " << worst_x << ", max |P - P_base| " << worst_p);
  REQUIRE(worst_x < 1e-9);
  REQUIRE(worst_p < 1e-9);
}
}  // namespace

TEST_CASE("the benchmark's straightforward UKF equals Ukf<12> to 1e-9", "[bench][ukf]") {
  FilterConfig cfg = paper_defaults();  // the baseline implements eq. 4 as published
  cfg.q_w = 0.01;
  SECTION("table motion at 1 kHz") { compare("table", 1000.0, cfg); }
  SECTION("calibration motion at 250 Hz") { compare("calibration", 250.0, cfg); }
  SECTION("other sigma-point parameters") {
    cfg.alpha = 1.0;
    cfg.beta = 0.0;
    cfg.kappa = 3.0;
    compare("table", 250.0, cfg);
  }
}
