// Per-sensor sample instants (estimation/aligner.hpp, docs/filter.md "Sample instants"):
// the interpolation to one instant, its error bound, pass-through, the short-history clamp,
// bad values, and the estimator with skewed sensors (N = 12 and N > 12, gfimu's model and
// the paper's).
#include "estimation/aligner.hpp"
#include "estimation/estimator.hpp"
#include "sim/sim.hpp"
#include "units.hpp"

#include <catch2/catch.hpp>

#include <cmath>
#include <limits>
#include <random>
#include <vector>

using namespace gfimu;
using test::paper_unit;

namespace {

constexpr double kPi = 3.14159265358979323846;

// Sensor i reads A sin(2 pi f T + i) at instant T.
struct Sine {
  double A = 20.0, f = 7.0;
  double at(int i, double T) const { return A * std::sin(2 * kPi * f * T + i); }
  double max_d2() const { return A * (2 * kPi * f) * (2 * kPi * f); }
};

std::vector<double> node_delays(int n, double skew) {
  std::vector<double> d(static_cast<size_t>(n));
  for (int i = 0; i < n; ++i) d[static_cast<size_t>(i)] = (i / 3) * skew;
  return d;
}

// A run of `unit` in which node k (sensors 3k..3k+2) reads the motion k*skew late.
struct SkewedRun {
  sim::Trajectory tr;  // the truth at the rows' t
  std::vector<double> y;
  size_t n = 0;
};
SkewedRun skewed_run(const std::vector<Sensor>& unit, const std::string& motion, double seconds, double skew) {
  SkewedRun r;
  r.n = unit.size();
  r.tr = sim::make_motion(motion, seconds, 250.0, 5);
  std::vector<sim::Trajectory> shifted;
  const int nodes = static_cast<int>(unit.size() + 2) / 3;
  shifted.reserve(static_cast<size_t>(nodes));
  for (int k = 0; k < nodes; ++k) shifted.push_back(sim::make_motion(motion, seconds, 250.0, 5, 1.0, k * skew));
  std::vector<const sim::Trajectory*> per(unit.size());
  for (size_t i = 0; i < unit.size(); ++i) per[i] = &shifted[i / 3];
  std::mt19937_64 rng(6);
  r.y = sim::measure(unit, per, std::vector<double>(unit.size(), 0.0), rng);
  return r;
}

std::vector<Sensor> with_delays(std::vector<Sensor> unit, const std::vector<double>& d) {
  for (size_t i = 0; i < unit.size(); ++i) unit[i].delay = d[i];
  return unit;
}

// RMS error of w (rad/s) after 1 s, against `truth` (the rows' instants unless shifted).
double w_rms(const std::vector<State>& states, const sim::Trajectory& truth) {
  double se = 0;
  size_t n = 0;
  for (size_t k = 0; k < states.size(); ++k) {
    if (truth.t[k] < 1.0) continue;
    se += (states[k].x.segment<3>(kXW) - truth.w[k]).squaredNorm();
    ++n;
  }
  return std::sqrt(se / static_cast<double>(3 * n));
}

std::vector<State> run_estimator(const Model& model, const FilterConfig& cfg, const SkewedRun& r,
                                 const std::vector<double>& offsets = {}) {
  auto est = make_estimator(model, cfg);
  std::vector<State> out;
  for (size_t k = 0; k < r.tr.t.size(); ++k) {
    const std::span<const double> y(&r.y[k * r.n], r.n);
    out.push_back(offsets.empty() ? est->step(r.tr.t[k], y) : est->step(r.tr.t[k], y, offsets));
    REQUIRE(out.back().x.allFinite());
  }
  return out;
}

}  // namespace

TEST_CASE("aligner: a value taken at the output instant passes through bit for bit", "[align]") {
  std::mt19937_64 rng(1);
  std::normal_distribution<double> n(0, 10);
  const std::vector<double> zero(12, 0.0);
  SECTION("every delay and offset 0: the row itself, with or without offsets") {
    Aligner a(zero, 0.5, 1e4);
    REQUIRE(a.reference_delay() == 0.0);
    std::vector<double> y(12), out(12);
    for (int k = 0; k < 500; ++k) {
      for (auto& v : y) v = n(rng);
      const double t = 0.0035 * k;
      REQUIRE(a.align(t, y, k % 2 ? std::span<const double>(zero) : std::span<const double>(), out) == 0);
      for (size_t i = 0; i < 12; ++i) REQUIRE(out[i] == y[i]);
    }
  }
  SECTION("a negative delay: that sensor is the reference and passes through, the others are interpolated") {
    std::vector<double> d(12, 0.0);
    d[4] = -0.0012;
    Aligner a(d, 0.5, 1e4);
    REQUIRE(a.reference_delay() == -0.0012);
    const Sine s;
    std::vector<double> y(12), out(12);
    for (int k = 0; k < 100; ++k) {
      const double t = 0.004 * k;
      for (int i = 0; i < 12; ++i) y[static_cast<size_t>(i)] = s.at(i, t + d[static_cast<size_t>(i)]);
      a.align(t, y, {}, out);
      REQUIRE(out[4] == y[4]);
      if (k > 0) {
        for (int i = 0; i < 12; ++i)
          REQUIRE(std::abs(out[static_cast<size_t>(i)] - s.at(i, t - 0.0012)) <= 0.004 * 0.004 / 8 * s.max_d2());
      }
    }
  }
}

TEST_CASE("aligner: a skewed sensor is interpolated to the sample's t within dt^2/8 max|y''|", "[align]") {
  const Sine s;
  const double dt = 1.0 / 286.0;
  std::vector<double> d(12);
  for (int i = 0; i < 12; ++i) d[static_cast<size_t>(i)] = (i / 3) * 0.001 + (i == 11 ? 0.006 : 0.0);  // 0..9 ms
  Aligner a(d, 0.5, 1e4);
  std::mt19937_64 rng(2);
  std::uniform_real_distribution<double> jitter(0.0, 2e-4);
  std::vector<double> y(12), off(12), out(12);
  double worst = 0.0, worst_uncompensated = 0.0;
  for (int k = 0; k < 2000; ++k) {
    const double t = dt * k;
    for (int i = 0; i < 12; ++i) {
      off[static_cast<size_t>(i)] = jitter(rng);  // measured by the backend, on top of the delay
      y[static_cast<size_t>(i)] = s.at(i, t + off[static_cast<size_t>(i)] + d[static_cast<size_t>(i)]);
    }
    const int clamped = a.align(t, y, off, out);
    if (k < 4) continue;  // sensor 12's 9 ms need 4 rows of history
    REQUIRE(clamped == 0);
    for (int i = 0; i < 12; ++i) {
      worst = std::max(worst, std::abs(out[static_cast<size_t>(i)] - s.at(i, t)));
      worst_uncompensated = std::max(worst_uncompensated, std::abs(y[static_cast<size_t>(i)] - s.at(i, t)));
    }
  }
  // The bound for an interval of dt + the jitter's spread.
  const double h = dt + 2e-4;
  REQUIRE(worst <= h * h / 8 * s.max_d2());
  REQUIRE(worst < 0.05 * worst_uncompensated);
}

TEST_CASE("aligner: too little history clamps to the nearest value and says how many", "[align]") {
  const Sine s;
  std::vector<double> d(12, 0.0);
  d[0] = 0.001;
  d[1] = 0.002;
  Aligner a(d, 0.5, 1e4);
  std::vector<double> y(12), out(12);
  const auto row = [&](double t, std::span<const double> off = {}) {
    for (int i = 0; i < 12; ++i) y[static_cast<size_t>(i)] = s.at(i, t + d[static_cast<size_t>(i)]);
    return a.align(t, y, off, out);
  };
  SECTION("the first sample, then interpolation") {
    REQUIRE(row(1.0) == 2);
    REQUIRE(out[0] == y[0]);  // the nearest (and only) value
    REQUIRE(row(1.004) == 0);
    REQUIRE(std::abs(out[0] - s.at(0, 1.004)) < 1e-2);
  }
  SECTION("after a gap longer than max_gap, and after a time that does not increase") {
    for (int k = 0; k < 10; ++k) REQUIRE(row(1.0 + 0.004 * k) == (k == 0 ? 2 : 0));
    REQUIRE(row(2.0) == 2);    // 0.96 s later
    REQUIRE(row(2.004) == 0);  // the history has started again
    REQUIRE(row(2.004) == 2);  // the same t again
    REQUIRE(row(2.008) == 0);
  }
  SECTION("a reading taken before the output instant, with nothing later yet") {
    row(1.0);
    std::vector<double> off(12, 0.0);
    off[5] = -0.002;
    REQUIRE(row(1.004, off) == 1);
    REQUIRE(out[5] == y[5]);
  }
  SECTION("a delay longer than the history: always the oldest value held") {
    std::vector<double> far(12, 0.0);
    far[3] = 0.01;  // 100 periods at 10 kHz, more than kHistory
    Aligner b(far, 0.5, 1e4);
    std::vector<double> v(12, 0.0), o(12);
    for (int k = 0; k < 200; ++k) {
      v[3] = k;
      REQUIRE(b.align(1e-4 * k, v, {}, o) == 1);
      REQUIRE(o[3] == std::max(0, k - (Aligner::kHistory - 1)));
    }
  }
  SECTION("out-of-range offsets read as 0") {
    REQUIRE(usable_offset(0.0099) == 0.0099);
    REQUIRE(usable_offset(-0.011) == 0.0);
    REQUIRE(usable_offset(std::numeric_limits<double>::quiet_NaN()) == 0.0);
    REQUIRE(usable_offset(std::numeric_limits<double>::infinity()) == 0.0);
  }
}

TEST_CASE("aligner: a non-finite or absurd value spoils its own sample only", "[align]") {
  // A linear signal: the interpolation is exact, so a later sample shows any leftover.
  std::vector<double> d(12, 0.0015);
  d[0] = 0.0;
  Aligner a(d, 0.5, 1e4);
  const auto value = [](int i, double T) { return 3.0 * i + 100.0 * T; };
  std::vector<double> y(12), out(12);
  for (const double bad : {std::numeric_limits<double>::quiet_NaN(), std::numeric_limits<double>::infinity(), 5e4}) {
    for (int k = 0; k < 30; ++k) {
      const double t = 10.0 * (bad == 5e4) + 0.004 * k;
      for (int i = 0; i < 12; ++i) y[static_cast<size_t>(i)] = value(i, t + d[static_cast<size_t>(i)]);
      if (k == 10) y[2] = bad;
      a.align(t, y, {}, out);
      if (k == 10) {
        REQUIRE_FALSE(std::abs(out[2]) <= 1e4);  // passed on: the estimator refuses the sample
        continue;
      }
      if (k == 0) continue;  // the first sample: clamped
      for (int i = 0; i < 12; ++i) REQUIRE(std::abs(out[static_cast<size_t>(i)] - value(i, t)) < 1e-9);
    }
  }
  SECTION("a non-finite time changes nothing") {
    Aligner b(d, 0.5, 1e4);
    std::vector<double> o1(12), o2(12);
    for (int k = 0; k < 5; ++k) {
      for (int i = 0; i < 12; ++i) y[static_cast<size_t>(i)] = value(i, 0.004 * k + d[static_cast<size_t>(i)]);
      a.align(0.004 * k, y, {}, o1);
      if (k == 3) REQUIRE(b.align(std::numeric_limits<double>::quiet_NaN(), y, {}, o2) == 0);
      b.align(0.004 * k, y, {}, o2);
      REQUIRE(o1 == o2);
    }
  }
}

TEST_CASE("a motion shifted by one sample period is the unshifted one a row later", "[align][sim]") {
  const sim::Trajectory a = sim::make_motion("hand", 3.0, 250.0, 2);
  const sim::Trajectory b = sim::make_motion("hand", 3.0, 250.0, 2, 1.0, 0.004);
  REQUIRE(b.t == a.t);
  for (size_t k = 0; k + 1 < a.t.size(); ++k) {
    REQUIRE((b.w[k] - a.w[k + 1]).norm() < 1e-9);
    REQUIRE((b.dw[k] - a.dw[k + 1]).norm() < 1e-6);
    REQUIRE((b.a[k] - a.a[k + 1]).norm() < 1e-9);
  }
}

TEST_CASE("estimator: with every delay and offset 0, filter.align changes nothing", "[align][ukf]") {
  for (const int extra : {0, 4}) {  // N = 12 (fixed size) and 24
    const auto unit = paper_unit(extra);
    const Model model(unit);
    const SkewedRun r = skewed_run(unit, "hand", 6.0, 0.0);
    for (const bool paper : {false, true}) {
      FilterConfig on = paper ? paper_defaults() : FilterConfig{};
      FilterConfig off = on;
      off.align = false;
      const std::vector<double> zeros(unit.size(), 0.0);
      const auto a = run_estimator(model, on, r, zeros);
      const auto b = run_estimator(model, off, r);
      double diff = 0.0;
      for (size_t k = 0; k < a.size(); ++k) {
        REQUIRE(a[k].t == b[k].t);
        REQUIRE(a[k].flags == b[k].flags);
        diff = std::max({diff, (a[k].x - b[k].x).cwiseAbs().maxCoeff(), (a[k].std - b[k].std).cwiseAbs().maxCoeff()});
      }
      INFO("N = " << unit.size() << (paper ? ", model paper" : ", model gfimu"));
      REQUIRE(diff <= 1e-12);
    }
  }
}

TEST_CASE("estimator: skewed sensors with their delays keep the unskewed accuracy", "[align][ukf]") {
  // Node k read k ms late at 250 Hz: node 3 three quarters of a period late.
  const double skew = 0.001;
  for (const int extra : {0, 4}) {
    const auto unit = paper_unit(extra);
    const std::vector<double> d = node_delays(static_cast<int>(unit.size()), skew);
    const Model plain(unit), delayed(with_delays(unit, d));
    const SkewedRun clean = skewed_run(unit, "hand", 20.0, 0.0);
    const SkewedRun skewed = skewed_run(unit, "hand", 20.0, skew);
    for (const bool paper : {false, true}) {
      const FilterConfig cfg = paper ? paper_defaults() : FilterConfig{};
      FilterConfig off = cfg;
      off.align = false;
      const double base = w_rms(run_estimator(plain, cfg, clean), clean.tr);
      const double uncompensated = w_rms(run_estimator(delayed, off, skewed), skewed.tr);
      const auto comp = run_estimator(delayed, cfg, skewed);
      const double compensated = w_rms(comp, skewed.tr);
      INFO("N = " << unit.size() << (paper ? ", model paper" : ", model gfimu") << ": w RMS " << base * 57.3
                  << " deg/s unskewed, " << uncompensated * 57.3 << " uncompensated, " << compensated * 57.3
                  << " compensated");
      REQUIRE(compensated <= 1.05 * base);
      REQUIRE(uncompensated >= 1.2 * base);
      // The same skew measured by the backend (Sample::offset) instead of configured.
      const auto measured = run_estimator(plain, cfg, skewed, d);
      for (size_t k = 0; k < comp.size(); ++k) REQUIRE((measured[k].x - comp[k].x).cwiseAbs().maxCoeff() <= 1e-12);
    }
  }
}

TEST_CASE("estimator: a negative delay moves the output instant earlier, and clamps are counted", "[align][ukf]") {
  const auto unit = paper_unit();
  std::vector<double> d(12, 0.0);
  for (int i = 0; i < 3; ++i) d[static_cast<size_t>(i)] = -0.002;  // node 0 read 2 ms before t
  const SkewedRun r = skewed_run(unit, "hand", 10.0, 0.0);
  // The log of such a unit: node 0's values are the motion 2 ms before the row's t.
  const sim::Trajectory early = sim::make_motion("hand", 10.0, 250.0, 5, 1.0, -0.002);
  SkewedRun log = r;
  std::mt19937_64 rng(6);
  std::vector<const sim::Trajectory*> per(12, &r.tr);
  for (int i = 0; i < 3; ++i) per[static_cast<size_t>(i)] = &early;
  log.y = sim::measure(unit, per, std::vector<double>(12, 0.0), rng);
  const Model model(with_delays(unit, d));
  auto est = make_estimator(model, FilterConfig{});
  std::vector<State> states;
  for (size_t k = 0; k < r.tr.t.size(); ++k) {
    states.push_back(est->step(r.tr.t[k], std::span<const double>(&log.y[k * 12], 12)));
    REQUIRE(states.back().t == r.tr.t[k] + -0.002);
  }
  // The first sample: nodes 1-3 (read at t, after tau) have no earlier value.
  REQUIRE(est->health().align_clamped == 1);
  REQUIRE(w_rms(states, early) < 0.8 * w_rms(states, r.tr));
  // A gap restarts the history: clamped once more.
  est->step(r.tr.t.back() + 1.0, std::span<const double>(&log.y[0], 12));
  REQUIRE(est->health().align_clamped == 2);
}
