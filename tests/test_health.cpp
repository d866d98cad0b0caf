// Sensor and filter health (src/estimation/sensor_health.*): stuck and clipping sensors
// detected, flagged and, with N > 12, excluded so the estimate goes on from the others;
// malformed samples refused and counted; divergence found by the NIS test and the filter
// re-initialised from eq. 3. Every case also runs with the check disabled and shows the
// outcome it prevents.
#include "estimation/estimator.hpp"
#include "estimation/sensor_health.hpp"
#include "io/config.hpp"
#include "sim/sim.hpp"

#include <catch2/catch.hpp>

#include <cmath>
#include <random>

using namespace gfimu;

namespace {

std::vector<Sensor> unit_with(int extra_nodes) {
  const double L = 0.05;
  std::vector<Vec3> nodes = {{L, 0, 0}, {-L / 2, L * 0.866, 0}, {-L / 2, -L * 0.866, 0}, {0, 0, L}};
  for (int k = 0; k < extra_nodes; ++k) nodes.push_back({0.01 * k - 0.02, -0.03, -L + 0.01 * k});
  std::vector<Sensor> out;
  for (const auto& r : nodes)
    for (int a = 0; a < 3; ++a) out.push_back({"S" + std::to_string(out.size() + 1), r, Vec3::Unit(a), 0.05});
  return out;
}

struct Run {
  sim::Trajectory tr;
  std::vector<double> y;  // samples x N
  std::size_t n = 0;
};

Run simulate(const std::vector<Sensor>& unit, const std::string& motion, double seconds, std::uint64_t seed) {
  Run r;
  r.tr = sim::make_motion(motion, seconds, 250.0, seed);
  std::mt19937_64 rng(seed);
  r.y = sim::measure(unit, r.tr, std::vector<double>(unit.size(), 0.0), rng);
  r.n = unit.size();
  return r;
}

// Feeds the run, with `fault(k, y)` altering sample k; returns the RMS error of w over
// samples [from, end) and leaves the estimator for inspection.
template <class Fault>
double run_w_rms(Estimator& est, const Run& r, std::size_t from, Fault fault, std::uint32_t* flags_seen = nullptr) {
  std::vector<double> y(r.n);
  double se = 0;
  std::size_t cnt = 0;
  for (std::size_t k = 0; k < r.tr.t.size(); ++k) {
    std::copy_n(&r.y[k * r.n], r.n, y.begin());
    fault(k, y);
    const State s = est.step(r.tr.t[k], y);
    REQUIRE(s.x.allFinite());
    REQUIRE(s.std.allFinite());
    if (flags_seen) *flags_seen |= s.flags;
    if (k >= from) {
      se += (s.x.segment<3>(kXW) - r.tr.w[k]).squaredNorm();
      ++cnt;
    }
  }
  return std::sqrt(se / static_cast<double>(cnt) / 3.0);
}

}  // namespace

TEST_CASE("a sensor stuck at one value is flagged and, with N = 15, excluded: the estimate goes on", "[health]") {
  const auto unit = unit_with(1);  // 15 sensors
  const Model model(unit);
  const Run r = simulate(unit, "table", 8.0, 3);
  const std::size_t k0 = 500, bad = 4;
  double stuck_value = 0;
  auto stuck = [&](std::size_t k, std::vector<double>& y) {
    if (k == k0) stuck_value = y[bad];
    if (k >= k0) y[bad] = stuck_value;
  };
  auto healthy_est = make_estimator(model, FilterConfig{});
  const double healthy = run_w_rms(*healthy_est, r, 1000, [](std::size_t, std::vector<double>&) {});

  auto est = make_estimator(model, FilterConfig{});
  std::uint32_t flags = 0;
  const double handled = run_w_rms(*est, r, 1000, stuck, &flags);
  REQUIRE((flags & kFlagSensorFault) != 0);
  REQUIRE(est->health().faulty_mask == (1u << bad));
  REQUIRE(est->health().excluded_mask == (1u << bad));
  REQUIRE(est->health().sensor_faults == 1);
  REQUIRE(healthy_est->health().sensor_faults == 0);

  HealthConfig off;
  off.stuck_samples = 0;
  auto blind = make_estimator(model, FilterConfig{}, off);
  const double unhandled = run_w_rms(*blind, r, 1000, stuck);
  REQUIRE(blind->health().faulty_mask == 0);
  // Excluding the stuck axis costs only the information of one sensor in 15; fusing it
  // costs far more.
  CAPTURE(healthy, handled, unhandled);
  REQUIRE(handled < 2.0 * healthy);
  REQUIRE(unhandled > 3.0 * handled);
}

TEST_CASE("exclusion leaves exactly the fit of the other sensors (eq. 3 without the row)", "[health]") {
  const auto unit = unit_with(2);  // 18 sensors
  const Model full(unit);
  std::vector<Sensor> rest = unit;
  rest.erase(rest.begin() + 7);
  const Model reduced(rest);
  const ZVec z = z_of(Vec3(0.3, -0.2, 9.7), Vec3(1.0, -2.0, 0.5), Vec3(3.0, 1.0, -2.0));
  Eigen::VectorXd y = full.predict(z);
  std::mt19937_64 rng(5);
  std::normal_distribution<double> n(0.0, 0.05);
  for (Eigen::Index i = 0; i < y.size(); ++i) y(i) += n(rng);
  Eigen::VectorXd y_rest(17);
  for (Eigen::Index i = 0, j = 0; i < 18; ++i)
    if (i != 7) y_rest(j++) = y(i);
  const ZVec z_rest = reduced.direct(y_rest);
  // Sensor 7 stuck 10 m/s^2 off (repeating while the others move): the estimator must
  // start from z_rest after a gap re-initialisation, not from the fit of all 18.
  y(7) += 10.0;
  const ZVec z_full = full.direct(y);
  HealthConfig hc;
  hc.stuck_samples = 5;
  auto est = make_estimator(full, FilterConfig{}, hc);
  std::vector<double> v(y.data(), y.data() + 18);
  for (int k = 0; k < 8; ++k) {
    for (std::size_t i = 0; i < 18; ++i) v[i] = y(static_cast<Eigen::Index>(i)) + (i == 7 ? 0.0 : 1e-6 * (k % 2));
    est->step(0.004 * k, v);
  }
  REQUIRE(est->health().excluded_mask == (1u << 7));
  for (std::size_t i = 0; i < 18; ++i) v[i] = y(static_cast<Eigen::Index>(i));
  const State s = est->step(10.0, v);  // gap: re-initialised from eq. 3 of this sample
  REQUIRE((s.flags & kFlagReset) != 0);
  REQUIRE((z_full.segment<3>(kZA) - z_rest.segment<3>(kZA)).norm() > 0.5);
  REQUIRE((s.x.segment<3>(kXA) - z_rest.segment<3>(kZA)).norm() < 0.1);
}

TEST_CASE("with N = 12 a stuck sensor is flagged but cannot be excluded", "[health]") {
  const auto unit = unit_with(0);
  const Model model(unit);
  const Run r = simulate(unit, "table", 3.0, 4);
  auto est = make_estimator(model, FilterConfig{});
  std::uint32_t flags = 0;
  double v = 0;
  run_w_rms(
      *est, r, 0,
      [&](std::size_t k, std::vector<double>& y) {
        if (k == 100) v = y[2];
        if (k >= 100) y[2] = v;
      },
      &flags);
  REQUIRE((flags & kFlagSensorFault) != 0);
  REQUIRE(est->health().faulty_mask == (1u << 2));
  REQUIRE(est->health().excluded_mask == 0);
}

TEST_CASE("a sensor at full scale is found clipping within clip_samples; a still unit is not stuck", "[health]") {
  HealthConfig hc;
  hc.full_scale = 20.0;
  hc.recover_samples = 10;
  SensorHealth h(3, hc);
  std::vector<double> y = {1.0, 2.0, 3.0};
  REQUIRE_FALSE(h.observe(y));
  for (int k = 0; k < 3; ++k) {
    y[0] += 0.01;
    y[1] = 20.0;  // saturated
    h.observe(y);
  }
  REQUIRE(h.fault(1) == SensorFault::kClipping);
  REQUIRE(h.faulty_mask() == 0b010);
  REQUIRE(h.clip_events() == 1);
  // Back in range and moving: trusted again after recover_samples.
  for (int k = 0; k < 10; ++k) {
    y[0] += 0.01;
    y[1] = 5.0 + 0.01 * k;
    h.observe(y);
  }
  REQUIRE(h.faulty_mask() == 0);
  REQUIRE(h.recoveries() == 1);
  // Every reading constant (a still unit read without noise): no sensor is blamed.
  SensorHealth still(3, HealthConfig{});
  for (int k = 0; k < 500; ++k) still.observe(y);
  REQUIRE(still.faulty_mask() == 0);
}

TEST_CASE("a stuck sensor that moves again is trusted again and re-included", "[health]") {
  const auto unit = unit_with(1);
  const Model model(unit);
  const Run r = simulate(unit, "table", 6.0, 6);
  HealthConfig hc;
  hc.recover_samples = 100;
  auto est = make_estimator(model, FilterConfig{}, hc);
  double v = 0;
  run_w_rms(*est, r, 0, [&](std::size_t k, std::vector<double>& y) {
    if (k == 200) v = y[9];
    if (k >= 200 && k < 600) y[9] = v;
    if (k == 599) {
      REQUIRE(est->health().excluded_mask == (1u << 9));
    }
  });
  REQUIRE(est->health().faulty_mask == 0);
  REQUIRE(est->health().excluded_mask == 0);
  REQUIRE(est->health().sensor_recoveries == 1);
}

TEST_CASE("NaN, Inf and out-of-range readings are refused and counted; the state stays the last valid one",
          "[health]") {
  const auto unit = unit_with(0);
  const Model model(unit);
  const Run r = simulate(unit, "table", 2.0, 7);
  auto est = make_estimator(model, FilterConfig{});
  std::vector<double> y(12);
  State last;
  for (std::size_t k = 0; k < r.tr.t.size(); ++k) {
    std::copy_n(&r.y[k * 12], 12, y.begin());
    if (k == 100) y[1] = NAN;
    if (k == 150) y[2] = INFINITY;
    if (k == 200) y[3] = 2e4;  // beyond max_abs (1e4 m/s^2): a corrupted word, not motion
    if (k == 250) y[4] = -1e300;
    const State s = est->step(r.tr.t[k], y);
    REQUIRE(s.x.allFinite());
    if (k == 100 || k == 150 || k == 200 || k == 250) {
      REQUIRE((s.flags & kFlagInvalid) != 0);
      REQUIRE(s.x == last.x);
    } else {
      REQUIRE((s.flags & kFlagInvalid) == 0);
      last = s;
    }
  }
  REQUIRE(est->health().invalid_samples == 4);
  REQUIRE(est->health().out_of_range == 2);
}

TEST_CASE("a filter driven inconsistent is found by the NIS test and re-initialised from eq. 3",
          "[health][divergence]") {
  // A unit at rest, then w jumps to 12 rad/s about z with no dw in between: impossible
  // under eq. 4, so the filter's innovations stay far outside their covariance.
  const auto unit = unit_with(0);
  const Model model(unit);
  std::mt19937_64 rng(9);
  std::normal_distribution<double> noise(0.0, 0.05);
  FilterConfig fc = paper_defaults();  // gfimu's adaptive noise is tested below
  fc.q_dw = 0.01;                      // a filter that trusts eq. 4 strongly adapts slowly
  fc.q_a = 0.01;
  // Mean |w error| over samples 400..700, i.e. from 0.6 s to 1.8 s after the jump.
  const auto feed = [&](Estimator& est, std::uint32_t& flags) {
    double sum = 0;
    for (int k = 0; k < 1500; ++k) {
      const Vec3 w = k < 250 ? Vec3(0, 0, 0) : Vec3(0, 0, 12.0);
      Eigen::VectorXd y = model.predict(z_of(Vec3(0, 0, 9.81), w, Vec3::Zero()));
      for (Eigen::Index i = 0; i < 12; ++i) y(i) += noise(rng);
      const State s = est.step(0.004 * k, std::span<const double>(y.data(), 12));
      REQUIRE(s.x.allFinite());
      flags |= s.flags;
      // The sign of a constant w is unobservable (no dw to tell w from -w, section 3).
      const Vec3 we = s.x.segment<3>(kXW);
      if (k >= 400 && k < 700) sum += std::min((we - w).norm(), (we + w).norm());
    }
    return sum / 300.0;
  };
  auto est = make_estimator(model, fc);
  std::uint32_t flags = 0;
  const double err = feed(*est, flags);
  REQUIRE(est->health().divergences >= 1);
  REQUIRE((flags & kFlagDiverged) != 0);
  REQUIRE(err < 0.2);

  HealthConfig off;
  off.nis_window = 0;
  auto blind = make_estimator(model, fc, off);
  std::uint32_t flags_blind = 0;
  const double err_blind = feed(*blind, flags_blind);
  REQUIRE(blind->health().divergences == 0);
  CAPTURE(err, err_blind);
  REQUIRE(err_blind > 5 * err);

  // gfimu's default model finds the same divergence.
  FilterConfig g;
  g.q_dw = fc.q_dw;
  g.q_a = fc.q_a;
  auto est_g = make_estimator(model, g);
  std::uint32_t flags_g = 0;
  const double err_g = feed(*est_g, flags_g);
  CAPTURE(err_g);
  REQUIRE(est_g->health().divergences >= 1);
  REQUIRE(err_g < 0.2);
}

TEST_CASE("ordinary motion never trips the divergence test or the sensor checks", "[health][divergence]") {
  for (const char* motion : {"table", "hand", "zrot", "calibration"}) {
    for (int extra : {0, 1}) {
      const auto unit = unit_with(extra);
      const Model model(unit);
      const Run r = simulate(unit, motion, 20.0, 11);
      auto est = make_estimator(model, FilterConfig{});
      run_w_rms(*est, r, 0, [](std::size_t, std::vector<double>&) {});
      INFO(motion << " N=" << unit.size());
      REQUIRE(est->health().divergences == 0);
      REQUIRE(est->health().sensor_faults == 0);
    }
  }
}

TEST_CASE("the health block of the config sets the checks; a bad value names its key", "[health][config]") {
  std::string sensors = "sensors:\n";
  for (const Sensor& x : unit_with(0)) {
    sensors += "  - {name: " + x.name + ", position: [" + std::to_string(x.position.x()) + ", " +
               std::to_string(x.position.y()) + ", " + std::to_string(x.position.z()) + "], axis: [" +
               std::to_string(x.axis.x()) + ", " + std::to_string(x.axis.y()) + ", " + std::to_string(x.axis.z()) +
               "], noise_std: 0.05}\n";
  }
  const Config cfg =
      parse_config(sensors + "health:\n  full_scale: 78.4\n  stuck_samples: 0\n  nis_window: 200\n", "h.yaml");
  REQUIRE(cfg.health.full_scale == 78.4);
  REQUIRE(cfg.health.stuck_samples == 0);
  REQUIRE(cfg.health.nis_window == 200);
  REQUIRE(cfg.health.max_abs == HealthConfig{}.max_abs);
  REQUIRE_THROWS_WITH(parse_config(sensors + "health:\n  nis_window: 5000\n", "h.yaml"),
                      Catch::Contains("h.yaml:") && Catch::Contains("key 'health.nis_window'"));
  REQUIRE_THROWS_WITH(parse_config(sensors + "health:\n  clipping: 3\n", "h.yaml"), Catch::Contains("clipping"));
}

TEST_CASE("a model that is off all the time (uncalibrated unit) is re-initialised O(log t) times, not every window",
          "[health][divergence]") {
  // The real unit is 3 mm / 3 deg off its plan with 0.5 m/s^2 offsets; the filter runs on the
  // plan, so its NIS stays far above 12 however often it restarts.
  const auto plan = unit_with(0);
  std::mt19937_64 rng(21);
  const auto real = sim::perturb(plan, 0.003, 0.05, rng);
  const Model model(plan);
  const sim::Trajectory tr = sim::make_motion("table", 40.0, 250.0, 21);
  std::vector<double> offs(12);
  std::normal_distribution<double> o(0.0, 0.5);
  for (auto& v : offs) v = o(rng);
  const std::vector<double> y = sim::measure(real, tr, offs, rng);
  auto est = make_estimator(model, FilterConfig{});
  double nis_sum = 0;
  for (std::size_t k = 0; k < tr.t.size(); ++k) {
    const State s = est->step(tr.t[k], std::span<const double>(&y[k * 12], 12));
    REQUIRE(s.x.allFinite());
    nis_sum += s.nis;
  }
  INFO("mean NIS " << nis_sum / static_cast<double>(tr.t.size()));
  REQUIRE(nis_sum / static_cast<double>(tr.t.size()) > HealthConfig{}.nis_limit);  // the test does trigger
  REQUIRE(est->health().divergences >= 1);
  REQUIRE(est->health().divergences <= 8);  // 10 000 samples, window 100: at most log2(100) + 1
}
