// The guidance of a field-calibration recording (gfimuctl calibrate): it counts the poses
// calibrate_static will find, notices a repeated face, and follows a hand-held run.
#include "estimation/calibration_guide.hpp"
#include "sim/sim.hpp"
#include "units.hpp"

#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <random>
#include <string>
#include <vector>

using namespace gfimu;
using test::paper_unit;

namespace {

struct Run {
  std::vector<std::string> messages;  // each change, in order
  int done_at = -1;                   // the sample index at which the guide said done
};

Run guide(CalibrationGuide& g, const std::vector<Sensor>& unit, const sim::Trajectory& tr, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  const std::vector<double> offsets(unit.size(), 0.0);
  const auto y = sim::measure(unit, tr, offsets, rng);
  const auto N = static_cast<Eigen::Index>(unit.size());
  Run r;
  for (size_t k = 0; k < tr.t.size(); ++k) {
    const Eigen::Map<const Eigen::VectorXd> yk(y.data() + k * unit.size(), N);
    if (g.observe(tr.t[k], yk)) r.messages.push_back(g.message());
    if (g.done() && r.done_at < 0) r.done_at = static_cast<int>(k);
  }
  return r;
}

}  // namespace

TEST_CASE("the calibration guide counts 12 distinct still poses and then says done", "[calibration][guide]") {
  const auto unit = paper_unit();
  sim::PoseMotion pm;
  pm.poses = 12;
  pm.pose_seconds = 5.0;
  const sim::Trajectory tr = sim::make_poses(pm, 250.0, 7);
  GuideOptions opt;
  opt.pose_seconds = 4.0;
  CalibrationGuide g(unit, opt);
  REQUIRE(g.message() == "hold still");
  const Run r = guide(g, unit, tr, 3);
  CHECK(g.poses() == 12);
  REQUIRE(g.done());
  CHECK(g.message() == "all 12 poses recorded");
  // Done within the last pose: after 11 poses and turns, 4 s into the 12th (and its window).
  const double t_done = tr.t[static_cast<size_t>(r.done_at)];
  const double last_pose = 11 * (pm.pose_seconds + pm.move_seconds);
  CHECK(t_done > last_pose + opt.pose_seconds);
  CHECK(t_done < last_pose + pm.pose_seconds);
  // "hold still", then "pose k of 12 recorded: turn to a new face" for k = 1..11.
  int recorded = 0;
  for (const auto& m : r.messages) recorded += m.find("recorded: turn to a new face") != std::string::npos;
  CHECK(recorded == 11);
  CHECK(g.faces_seen() >= 6);
  CHECK(g.progress().find("poses 12 of 12") == 0);
}

TEST_CASE("the calibration guide does not count a face twice", "[calibration][guide]") {
  const auto unit = paper_unit();
  // Still on one face for 5 s, a turn about the vertical (gravity stays where it was in
  // the body) from 5 to 6 s, still again until 11 s.
  sim::Trajectory tr;
  for (int k = 0; k < 11 * 250; ++k) {
    const double t = k / 250.0;
    const double u = std::clamp(t - 5.0, 0.0, 1.0);
    const double pi = 3.14159265358979;
    tr.t.push_back(t);
    tr.a.push_back({0, 0, 9.80665});
    tr.w.push_back({0, 0, 2.0 * std::sin(pi * u) * std::sin(pi * u)});
    tr.dw.push_back({0, 0, 2.0 * 2 * pi * std::sin(pi * u) * std::cos(pi * u)});
    tr.q.push_back(Eigen::Quaterniond::Identity());
  }
  GuideOptions opt;
  opt.poses = 6;
  opt.pose_seconds = 3.0;
  CalibrationGuide g(unit, opt);
  const Run r = guide(g, unit, tr, 5);
  CHECK(g.poses() == 1);
  CHECK_FALSE(g.done());
  REQUIRE(r.messages.size() >= 3);
  CHECK(r.messages[0] == "pose 1 of 6 recorded: turn to a new face");
  CHECK(r.messages[1] == "hold still");
  CHECK(r.messages.back() == "this face is recorded already (pose 1): turn to a new face");
}

TEST_CASE("the calibration guide follows a hand-held run for the gyro method", "[calibration][guide]") {
  const auto unit = paper_unit();
  const sim::Trajectory tr = sim::make_motion("hand", 30.0, 250.0, 10, 0.0);
  GuideOptions opt;
  opt.method = GuideOptions::Method::kGyro;
  opt.gyro_seconds = 20.0;
  CalibrationGuide g(unit, opt);
  CHECK(g.prompt() == CalibrationGuide::Prompt::kWave);
  const Run r = guide(g, unit, tr, 5);
  REQUIRE(g.done());
  CHECK(tr.t[static_cast<size_t>(r.done_at)] == Approx(20.0).margin(0.01));
  // The peak rate of the plan's eq. 3 is that of the motion (hand: flicks of hundreds of deg/s).
  double peak = 0;
  for (const auto& w : tr.w) peak = std::max(peak, w.norm());
  const std::string p = g.progress();
  double shown = 0;
  REQUIRE(std::sscanf(p.c_str(), "%*f of %*f s, peak rate %lf", &shown) == 1);
  CHECK(shown == Approx(peak * 180 / 3.14159265358979).epsilon(0.05));
}

TEST_CASE("the calibration guide refuses options it cannot follow", "[calibration][guide]") {
  const auto unit = paper_unit();
  GuideOptions opt;
  opt.poses = 4;
  CHECK_THROWS_WITH(CalibrationGuide(unit, opt), Catch::Contains("at least 6 poses"));
  opt = {};
  opt.pose_seconds = 0.2;
  CHECK_THROWS_WITH(CalibrationGuide(unit, opt), Catch::Contains("stillness window"));
  std::vector<Sensor> few(unit.begin(), unit.begin() + 6);
  CHECK_THROWS_WITH(CalibrationGuide(few, {}), Catch::Contains("fewer than 12"));
}
