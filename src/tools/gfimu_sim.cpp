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
    "                    turns to 80 deg/s, translations of 1-6 m/s^2) | static\n"
    "  --seconds S       duration, s (default 60; 120 for calibration)\n"
    "  --rate HZ         sample rate, Hz (default 250)\n"
    "  --noise SD        accelerometer noise std, m/s^2 (default: each sensor's noise_std)\n"
    "  --perturb-mm MM   real positions differ from the plan by N(0, MM) mm per axis\n"
    "  --perturb-deg DEG real axes differ from the plan by N(0, DEG) degrees\n"
    "  --offset-std SD   per-sensor offsets a_o ~ N(0, SD), m/s^2\n"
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
    "  --with-ref        add the ref_* columns (for gfimu-calibrate)\n";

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
}  // namespace

int main(int argc, char** argv) {
  using namespace gfimu;
  try {
    const cli::Args args(argc, argv,
                         {"config", "out", "motion", "seconds", "rate", "noise", "linear", "perturb-mm", "perturb-deg",
                          "offset-std", "seed", "geom-seed", "skew"},
                         {"help", "with-ref"});
    if (args.has("help")) {
      std::fputs(kUsage, stdout);
      return 0;
    }
    const Config cfg = load_config(args.required("config"));
    const std::string out = args.required("out");
    const std::string motion = args.get("motion", "zrot");
    const double seconds = args.number("seconds", motion == "calibration" ? 120.0 : 60.0);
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

    const double linear = args.number("linear", 1.0);
    if (!(linear >= 0)) throw cli::UsageError("--linear must be >= 0");
    const sim::Trajectory tr = sim::make_motion(motion, seconds, rate, seed, linear);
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
      for (int k = 0; k < nodes; ++k)
        shifted.push_back(sim::make_motion(motion, seconds, rate, seed, linear, k * skew));
      for (size_t i = 0; i < plan.size(); ++i) {
        per_sensor[i] = &shifted[static_cast<size_t>(node[i])];
        plan[i].delay = unit[i].delay = node[i] * skew;
      }
    }
    std::mt19937_64 nrng(seed * 7919 + 17);
    const std::vector<double> y = sim::measure(unit, per_sensor, offset, nrng);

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
