// gfimu-sim: simulated logs and truth for a unit described by a config.
#include "io/config.hpp"
#include "io/config_writer.hpp"
#include "io/log_csv.hpp"
#include "sim/sim.hpp"
#include "tools/cli.hpp"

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
    "  --with-ref        add the ref_* columns (for gfimu-calibrate)\n";
}

int main(int argc, char** argv) {
  using namespace gfimu;
  try {
    const cli::Args args(argc, argv,
                         {"config", "out", "motion", "seconds", "rate", "noise", "linear", "perturb-mm", "perturb-deg",
                          "offset-std", "seed", "geom-seed"},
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
    const std::vector<Sensor> unit =
        sim::perturb(plan, args.number("perturb-mm", 0) * 1e-3, args.number("perturb-deg", 0) * deg, grng);
    std::normal_distribution<double> nd(0, 1);
    std::vector<double> offset(plan.size());
    const double off_sd = args.number("offset-std", 0);
    for (auto& o : offset) o = off_sd * nd(grng);

    const double linear = args.number("linear", 1.0);
    if (!(linear >= 0)) throw cli::UsageError("--linear must be >= 0");
    const sim::Trajectory tr = sim::make_motion(motion, seconds, rate, seed, linear);
    std::mt19937_64 nrng(seed * 7919 + 17);
    const std::vector<double> y = sim::measure(unit, tr, offset, nrng);

    std::vector<std::string> names;
    for (const auto& s : plan) names.push_back(s.name);
    const bool with_ref = args.has("with-ref");
    char prov[256];
    std::snprintf(prov, sizeof prov, "gfimu-sim: motion %s, %.1f s at %.1f Hz, seed %llu, unit seed %llu",
                  motion.c_str(), seconds, rate, static_cast<unsigned long long>(seed),
                  static_cast<unsigned long long>(geom_seed));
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
