// gfimu-sim: simulated logs and truth for a unit described by a config.
#include "estimation/aligner.hpp"
#include "io/config.hpp"
#include "io/config_writer.hpp"
#include "io/log_csv.hpp"
#include "sim/sim.hpp"
#include "tools/cli.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <exception>
#include <random>

namespace {
constexpr const char* kUsage =
    "usage: gfimu-sim --config PLAN --out PREFIX [options]\n"
    "\n"
    "Simulates the unit of PLAN (its sensors: block is the construction plan) moving on a\n"
    "3D rotation table, evaluating eq. 1 of the paper directly, with gravity rotating with\n"
    "the body. Writes:\n"
    "  PREFIX.csv             the log: t,<sensor names>[,ref_ax..ref_dwz]\n"
    "  PREFIX.truth.csv       t,ax,ay,az,wx,wy,wz,dwx,dwy,dwz of the true motion\n"
    "  PREFIX.true.yaml       config of the real unit (its true A and offsets)\n"
    "  PREFIX.offsetadj.yaml  construction plan A with the offsets adjusted\n"
    "\n"
    "options:\n"
    "  --motion M        zrot (Fig. 4, default) | calibration (2 min overlay of all table\n"
    "                    axes) | table | hand (pauses, drifts, reversals, flicks over a\n"
    "                    tremor) | hand-busy (the same without pauses) | hand-translate (slow\n"
    "                    turns to 80 deg/s, translations of 1-6 m/s^2) | hand-rest (hand, set\n"
    "                    down in 3x longer pauses: no tremor there) | slow-turns (pauses and\n"
    "                    steady turns of 1-5 deg/s over the tremor) | slow-turns-quiet (the\n"
    "                    same turns without tremor or sway) | static | poses (still\n"
    "                    poses in distinct orientations joined by smooth turns, for\n"
    "                    gfimu-calibrate --method static; its length follows from --poses)\n"
    "  --poses K         poses: how many (default 12)\n"
    "  --pose-seconds P  poses: seconds still in each (default 4); the turns take 2 s\n"
    "  --seconds S       duration, s (default 60; 120 for calibration)\n"
    "  --rate HZ         sample rate, Hz (default 250)\n"
    "  --noise SD        accelerometer noise std, m/s^2 (default: each sensor's noise_std)\n"
    "  --perturb-mm MM   real positions differ from the plan by N(0, MM) mm per axis\n"
    "  --perturb-deg DEG real axes differ from the plan by N(0, DEG) degrees\n"
    "  --offset-std SD   per-sensor offsets a_o ~ N(0, SD), m/s^2\n"
    "  --offset-walk W   each sensor's offset also walks at random, W (m/s^2)/sqrt(s), from\n"
    "                    its calibrated value at t = 0 (the configs carry that value)\n"
    "  --scale-std SD    real sensitivities |s| are 1 + N(0, SD) (0.01: 1 %)\n"
    "  --linear SCALE    hand motions: scale of the hand's linear acceleration (default 1)\n"
    "  --seed N          seed of the motion and the noise (default 1)\n"
    "  --geom-seed N     seed of the real unit: perturbation and offsets (default 1000);\n"
    "                    keep it fixed to simulate several runs of one unit\n"
    "  --skew S          node k is read k*S seconds after the sample's t (S may be < 0): the\n"
    "                    log value of its sensors at row time t is the true reading at\n"
    "                    t + k*S, and both configs carry the matching delay: per sensor.\n"
    "                    Nodes: the chips or CAN nodes of PLAN's backend:, in its order,\n"
    "                    if it has them, else consecutive groups of 3 sensors (S1-S3 node 0,\n"
    "                    S4-S6 node 1, ...). Every delay must be within +/-0.01 s\n"
    "  --with-ref        add the ref_* columns (for gfimu-calibrate)\n"
    "  --gyro-out FILE   also write a strapped-on reference gyro: t,wx,wy,wz (rad/s, body\n"
    "                    axes) on its own clock, t_gyro = t + --gyro-offset\n"
    "  --gyro-rate HZ    its sample rate (default 1000)\n"
    "  --gyro-noise SD   its white noise, rad/s (default 0.002)\n"
    "  --gyro-offset S   its clock's offset, s (default 0)\n";

// The node of each sensor: its chip's or CAN node's place in backend.nodes, or i / 3.
std::vector<int> sensor_nodes(const gfimu::Config& cfg) {
  std::vector<int> node(cfg.sensors.size(), -1);
  int k = 0;
  for (const auto& chip : cfg.backend.chips) {
    for (const auto& t : chip.axes) {
      if (t) node[static_cast<size_t>(t->index)] = k;
    }
    ++k;
  }
  for (const auto& can : cfg.backend.can_nodes) {
    for (const auto& sig : can.signals) {
      if (sig.target) node[static_cast<size_t>(sig.target->index)] = k;
    }
    ++k;
  }
  for (size_t i = 0; i < node.size(); ++i) {
    if (node[i] < 0) node[i] = static_cast<int>(i / 3);  // no backend nodes (the parser maps every sensor else)
  }
  return node;
}
// --offset-walk: sensor i's offset at sample k is its calibrated value plus a random walk of
// N(0, W^2 dt) steps (its own seed, so the motion and the noise stay those of the run).
void add_offset_walk(std::vector<double>& y, std::size_t n, const std::vector<double>& t, double walk,
                     std::uint64_t seed) {
  if (!(walk >= 0)) throw gfimu::cli::UsageError("--offset-walk must be >= 0");
  if (walk == 0.0) return;
  std::mt19937_64 rng(seed * 104729 + 3);
  std::normal_distribution<double> nd(0, 1);
  std::vector<double> drift(n, 0.0);
  for (std::size_t k = 1; k < t.size(); ++k) {
    const double step = walk * std::sqrt(t[k] - t[k - 1]);
    for (std::size_t i = 0; i < n; ++i) {
      drift[i] += step * nd(rng);
      y[k * n + i] += drift[i];
    }
  }
}
}  // namespace

int main(int argc, char** argv) {
  using namespace gfimu;
  try {
    const cli::Args args(argc, argv,
                         {"config",    "out",        "motion",      "seconds",      "rate",        "noise",
                          "linear",    "perturb-mm", "perturb-deg", "offset-std",   "offset-walk", "seed",
                          "geom-seed", "skew",       "poses",       "pose-seconds", "scale-std",   "gyro-out",
                          "gyro-rate", "gyro-noise", "gyro-offset"},
                         {"help", "with-ref"});
    if (args.has("help")) {
      std::fputs(kUsage, stdout);
      return 0;
    }
    const Config cfg = load_config(args.required("config"));
    const std::string out = args.required("out");
    const std::string motion = args.get("motion", "zrot");
    sim::PoseMotion pm;
    pm.poses = static_cast<int>(args.number("poses", pm.poses));
    pm.pose_seconds = args.number("pose-seconds", pm.pose_seconds);
    if (pm.poses < 1 || !(pm.pose_seconds > 0)) throw cli::UsageError("--poses must be >= 1, --pose-seconds > 0");
    const bool poses = motion == "poses";
    const double seconds =
        poses ? sim::pose_motion_seconds(pm) : args.number("seconds", motion == "calibration" ? 120.0 : 60.0);
    const double rate = args.number("rate", 250.0);
    if (!(seconds > 0) || !(rate > 0)) throw cli::UsageError("--seconds and --rate must be > 0");
    const auto seed = static_cast<std::uint64_t>(args.number("seed", 1));
    const auto geom_seed = static_cast<std::uint64_t>(args.number("geom-seed", 1000));

    std::vector<Sensor> plan = cfg.sensors;
    if (args.has("noise")) {
      const double sd = args.number("noise", 0);
      if (!(sd >= 0)) throw cli::UsageError("--noise must be >= 0");
      for (auto& s : plan) s.noise_std = sd > 0 ? sd : 1e-9;
    }
    std::mt19937_64 grng(geom_seed);
    const double deg = 3.14159265358979323846 / 180.0;
    std::vector<Sensor> unit =
        sim::perturb(plan, args.number("perturb-mm", 0) * 1e-3, args.number("perturb-deg", 0) * deg, grng);
    std::normal_distribution<double> nd(0, 1);
    std::vector<double> offset(plan.size());
    const double off_sd = args.number("offset-std", 0);
    for (auto& o : offset) o = off_sd * nd(grng);
    if (args.has("scale-std")) {  // drawn after the offsets: a unit without it stays the same
      const double sc = args.number("scale-std", 0);
      if (!(sc >= 0)) throw cli::UsageError("--scale-std must be >= 0");
      for (auto& s : unit) s.axis *= 1.0 + sc * nd(grng);
    }

    const double linear = args.number("linear", 1.0);
    if (!(linear >= 0)) throw cli::UsageError("--linear must be >= 0");
    // The motion sampled at rate, shift s later (poses or one of make_motion's).
    const auto motion_at = [&](double r, double shift) {
      return poses ? sim::make_poses(pm, r, seed, shift) : sim::make_motion(motion, seconds, r, seed, linear, shift);
    };
    const sim::Trajectory tr = motion_at(rate, 0.0);
    // --skew: one trajectory per node, the motion k*S later; the reference columns and the
    // truth stay those of the row's t.
    const double skew = args.number("skew", 0.0);
    const std::vector<int> node = sensor_nodes(cfg);
    std::vector<sim::Trajectory> shifted;
    std::vector<const sim::Trajectory*> per_sensor(plan.size(), &tr);
    if (skew != 0.0) {
      const int nodes = *std::max_element(node.begin(), node.end()) + 1;
      if (!(std::fabs(skew * (nodes - 1)) <= kMaxDelay)) {
        throw cli::UsageError("--skew: " + std::to_string(nodes) + " nodes read " + std::to_string(skew) +
                              " s apart need delays beyond +/-0.01 s");
      }
      shifted.reserve(static_cast<size_t>(nodes));
      for (int k = 0; k < nodes; ++k) shifted.push_back(motion_at(rate, k * skew));
      for (size_t i = 0; i < plan.size(); ++i) {
        per_sensor[i] = &shifted[static_cast<size_t>(node[i])];
        plan[i].delay = unit[i].delay = node[i] * skew;
      }
    }
    std::mt19937_64 nrng(seed * 7919 + 17);
    std::vector<double> y = sim::measure(unit, per_sensor, offset, nrng);
    add_offset_walk(y, plan.size(), tr.t, args.number("offset-walk", 0.0), seed);

    std::vector<std::string> names;
    for (const auto& s : plan) names.push_back(s.name);
    const bool with_ref = args.has("with-ref");
    char skew_text[64] = "";
    if (skew != 0.0) std::snprintf(skew_text, sizeof skew_text, ", node k read k*%g s late", skew);
    char prov[320];
    std::snprintf(prov, sizeof prov, "gfimu-sim: motion %s, %.1f s at %.1f Hz, seed %llu, unit seed %llu%s",
                  motion.c_str(), seconds, rate, static_cast<unsigned long long>(seed),
                  static_cast<unsigned long long>(geom_seed), skew_text);
    // 9 significant digits: far below the sensor noise, and half the size of exact text.
    LogWriter log(out + ".csv", names, with_ref, {prov, "SI units: t in s, accelerations in m/s^2"}, 9);
    LogWriter truth(out + ".truth.csv", {"ax", "ay", "az", "wx", "wy", "wz", "dwx", "dwy", "dwz"}, false, {}, 9);
    for (size_t k = 0; k < tr.t.size(); ++k) {
      double ref[9];
      for (int i = 0; i < 3; ++i) {
        ref[i] = tr.a[k](i);
        ref[3 + i] = tr.w[k](i);
        ref[6 + i] = tr.dw[k](i);
      }
      log.row(tr.t[k], &y[k * plan.size()], ref);
      truth.row(tr.t[k], ref);
    }
    log.commit();
    truth.commit();
    if (args.has("gyro-out")) {
      // The gyro reads the motion at its own t_g, which is log time t_g - offset.
      const double grate = args.number("gyro-rate", 1000.0), gnoise = args.number("gyro-noise", 0.002),
                   goff = args.number("gyro-offset", 0.0);
      if (!(grate > 0) || !(gnoise >= 0) || !(std::fabs(goff) < seconds)) {
        throw cli::UsageError("--gyro-rate must be > 0, --gyro-noise >= 0 and |--gyro-offset| below the run");
      }
      const sim::Trajectory gtr = motion_at(grate, -goff);
      std::mt19937_64 grng2(seed * 104729 + 3);
      char gprov[400];
      std::snprintf(gprov, sizeof gprov, "reference gyro of %s: %.1f Hz, noise %g rad/s, t_gyro = t + %g s", prov + 11,
                    grate, gnoise, goff);
      LogWriter gyro(args.get("gyro-out"), {"wx", "wy", "wz"}, false, {gprov, "SI units: t in s, w in rad/s"}, 9);
      for (size_t k = 0; k < gtr.t.size(); ++k) {
        const double gw[3] = {gtr.w[k].x() + gnoise * nd(grng2), gtr.w[k].y() + gnoise * nd(grng2),
                              gtr.w[k].z() + gnoise * nd(grng2)};
        gyro.row(gtr.t[k], gw);
      }
      gyro.commit();
    }

    Eigen::VectorXd off = Eigen::Map<const Eigen::VectorXd>(offset.data(), static_cast<Eigen::Index>(offset.size()));
    const std::string head = "# written by gfimu-sim (" + std::string(prov + 11) + ")\n";
    write_file_atomically(out + ".true.yaml", head + "# the real unit: true positions, axes, A and offsets\n" +
                                                  sensors_yaml(unit) + calibration_yaml(Model(unit).A(), off));
    write_file_atomically(out + ".offsetadj.yaml", head + "# construction plan with adjusted offsets\n" +
                                                       sensors_yaml(plan) + calibration_yaml(Model(plan).A(), off));
    std::fprintf(stderr, "gfimu-sim: wrote %s.csv (%zu samples, %zu sensors) and its truth and configs\n", out.c_str(),
                 tr.t.size(), plan.size());
    return 0;
  } catch (const cli::UsageError& e) {
    std::fprintf(stderr, "gfimu-sim: %s\n%s", e.what(), kUsage);
    return 2;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "gfimu-sim: error: %s\n", e.what());
    return 1;
  }
}
