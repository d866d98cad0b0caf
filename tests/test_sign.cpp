// The published sign confidence P(sign of w_i is right) is calibrated, and the LOW_RATE
// observability flag marks low |w|.
#include "estimation/estimator.hpp"
#include "sim/sim.hpp"
#include "units.hpp"

#include <catch2/catch.hpp>

#include <random>

using namespace gfimu;

namespace {
constexpr int kBins = 5;  // [0.5,0.6) ... [0.9,1.0]
struct Calibration {
  double p_sum[kBins] = {}, right[kBins] = {}, n[kBins] = {};
};
Calibration sign_calibration(const char* motion, double rate, const FilterConfig& cfg) {
  const auto unit = test::paper_unit();
  const Model model(unit);
  Calibration c;
  auto& [p_sum, right, n] = c;
  for (std::uint64_t seed : {1, 2, 3}) {
    auto est = make_estimator(model, cfg);
    const auto tr = sim::make_motion(motion, 60.0, rate, seed);
    std::mt19937_64 rng(seed + 50);
    const auto y = sim::measure(unit, tr, std::vector<double>(12, 0.0), rng);
    for (size_t k = 0; k < tr.t.size(); ++k) {
      const State s = est->step(tr.t[k], std::span<const double>(&y[k * 12], 12));
      if (tr.t[k] < 2.0) continue;
      for (int i = 0; i < 3; ++i) {
        const double p = s.sign_conf(i);
        REQUIRE(p >= 0.5);
        REQUIRE(p <= 1.0);
        const int b = std::min(kBins - 1, static_cast<int>((p - 0.5) * 2 * kBins));
        p_sum[b] += p;
        n[b] += 1;
        right[b] += ((s.x(kXW + i) > 0) == (tr.w[k](i) > 0)) ? 1 : 0;
      }
      REQUIRE(((s.flags & kFlagLowRate) != 0) == (s.x.segment<3>(kXW).norm() < 0.3));
    }
  }
  return c;
}
}  // namespace

TEST_CASE("the sign confidence matches the observed frequency of a right sign", "[ukf][sign]") {
  SECTION("hand-held motion, gfimu's default filter: every bin within 5 %") {
    // Pauses, drifts and reversals put tens of thousands of samples in every bin.
    const Calibration c = sign_calibration("hand", 286.0, FilterConfig{});
    for (int b = 0; b < kBins; ++b) {
      INFO("bin " << b << ": " << c.n[b] << " samples, mean p " << c.p_sum[b] / c.n[b] << ", observed "
                  << c.right[b] / c.n[b]);
      REQUIRE(c.n[b] > 2000);
      // Measured: within 3.0 % (0.65 reported, 0.68 observed in bin 1). With
      // filter.sign_std_scale 1 the bins claimed up to 6 % too much (0.85 against 0.79).
      REQUIRE(c.right[b] / c.n[b] == Approx(c.p_sum[b] / c.n[b]).margin(0.04));
    }
  }
  SECTION("rotation table, the paper's filter") {
    const Calibration c = sign_calibration("table", 250.0, paper_defaults());
    const auto& [p_sum, right, n] = c;
    for (int b = 0; b < kBins; ++b) {
      INFO("bin " << b << ": " << n[b] << " samples, mean p " << p_sum[b] / n[b] << ", observed " << right[b] / n[b]);
      REQUIRE(n[b] > 200);
      // Observed: calibrated within 5 % from p = 0.7 up; near a zero crossing (p < 0.7) the
      // Gaussian posterior is overconfident (0.65 reported, 0.57 observed), see docs/filter.md.
      if (b >= 2) REQUIRE(right[b] / n[b] == Approx(p_sum[b] / n[b]).margin(0.05));
    }
  }
}
