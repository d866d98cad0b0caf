// gfimu-replay: runs the estimator over a whole log as fast as it can.
#include "io/config.hpp"
#include "offline/offline.hpp"
#include "tools/cli.hpp"

#include <chrono>
#include <cstdio>
#include <exception>

namespace {
constexpr const char* kUsage =
    "usage: gfimu-replay --config CFG --input LOG --output EST [--quiet]\n"
    "\n"
    "Runs the gfimu estimator (the daemon's UKF, section 3 of the paper) over every row of\n"
    "LOG and writes one row per sample to EST:\n"
    "  t,ax,ay,az,wx,wy,wz,dwx,dwy,dwz,sd_ax..sd_dwz,flags,p_sign_wx..p_sign_wz (SI units)\n"
    "EST appears only when the whole run succeeded (written to a temporary file, then\n"
    "renamed). When LOG has ref_* columns, the RMS error against them is printed.\n";
}

int main(int argc, char** argv) {
  using namespace gfimu;
  try {
    const cli::Args args(argc, argv, {"config", "input", "output"}, {"help", "quiet"});
    if (args.has("help")) {
      std::fputs(kUsage, stdout);
      return 0;
    }
    const Config cfg = load_config(args.required("config"));
    const Model model = build_model(cfg);
    const auto t0 = std::chrono::steady_clock::now();
    const ReplayStats st = replay_log(cfg, model, args.required("input"), args.required("output"));
    const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    if (!args.has("quiet")) {
      std::fprintf(stderr, "gfimu-replay: %llu samples in %.3f s (%.0f samples/s), %d sensors, cond(A) %.3g\n",
                   static_cast<unsigned long long>(st.samples), secs, static_cast<double>(st.samples) / secs,
                   model.size(), model.condition_number());
      std::fprintf(stderr, "gfimu-replay: CPU %.3f s parse + format, %.3f s estimation (%.2f + %.2f us/sample)\n",
                   st.io_cpu_s, st.estimate_cpu_s, 1e6 * st.io_cpu_s / static_cast<double>(st.samples),
                   1e6 * st.estimate_cpu_s / static_cast<double>(st.samples));
      std::fprintf(stderr, "gfimu-replay: filter health: resets %llu, cholesky recoveries %llu, time faults %llu\n",
                   static_cast<unsigned long long>(st.health.resets),
                   static_cast<unsigned long long>(st.health.cholesky_recoveries),
                   static_cast<unsigned long long>(st.health.time_faults));
      if (st.scored > 0) {
        constexpr double kDeg = 57.29577951308232;
        std::printf("RMS error against ref_* (%llu samples after 2 s warm-up):\n",
                    static_cast<unsigned long long>(st.scored));
        std::printf("  a_B  m/s^2    x %8.4f  y %8.4f  z %8.4f\n", st.rms[0], st.rms[1], st.rms[2]);
        std::printf("  w    deg/s    x %8.4f  y %8.4f  z %8.4f\n", st.rms[3] * kDeg, st.rms[4] * kDeg, st.rms[5] * kDeg);
        std::printf("  dw   deg/s^2  x %8.4f  y %8.4f  z %8.4f\n", st.rms[6] * kDeg, st.rms[7] * kDeg, st.rms[8] * kDeg);
      }
    }
    return 0;
  } catch (const cli::UsageError& e) {
    std::fprintf(stderr, "gfimu-replay: %s\n%s", e.what(), kUsage);
    return 2;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "gfimu-replay: error: %s\n", e.what());
    return 1;
  }
}
