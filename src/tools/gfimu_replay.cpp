// gfimu-replay: runs the estimator over a whole log as fast as it can.
#include "io/config.hpp"
#include "offline/offline.hpp"
#include "tools/cli.hpp"

#include <chrono>
#include <cstdio>
#include <exception>

namespace {
constexpr const char* kUsage =
    "usage: gfimu-replay --config CFG --input LOG --output EST [--smooth [--lag S]] [--quiet]\n"
    "\n"
    "Runs the gfimu estimator (the daemon's UKF, section 3 of the paper) over every row of\n"
    "LOG and writes one row per sample to EST:\n"
    "  t,ax,ay,az,wx,wy,wz,dwx,dwy,dwz,sd_ax..sd_dwz,flags,p_sign_wx..p_sign_wz (SI units)\n"
    "EST appears only when the whole run succeeded (written to a temporary file, then\n"
    "renamed). When LOG has ref_* columns, the RMS error against them is printed. Its\n"
    "delay_<sensor> columns (the offsets a backend measured, s) are passed to the estimator\n"
    "as gfimud passes them, which aligns the sensors' sample instants (filter.align).\n"
    "\n"
    "  --smooth   write smoothed states instead: the filter runs over the whole log, then\n"
    "             the Rauch-Tung-Striebel smoother runs backwards over it, so each row's\n"
    "             state and sd use the samples after it too (same rows and columns; p_sign\n"
    "             follows the smoothed state, flags, orientation and nis stay the filter's;\n"
    "             about 1.8 KB of memory per sample). Nothing is smoothed across a reset.\n"
    "  --lag S    with --smooth: the daemon's fixed-lag smoother instead (smoothing: lag),\n"
    "             S seconds, 0 < S <= 1; rows it has no output for keep the filter's state.\n";

// Still periods (filter.zero_rate, filter.offset_tracking): how many samples, the last one,
// and each sensor's tracked offset change since the calibration.
void print_still(const gfimu::EstimatorHealth& h, int n) {
  std::fprintf(stderr, "gfimu-replay: still samples %llu", static_cast<unsigned long long>(h.still_samples));
  if (h.has_still) std::fprintf(stderr, ", last at t = %.3f s", h.last_still);
  std::fprintf(stderr, "\ngfimu-replay: offset change (m/s^2):");
  for (int i = 0; i < n; ++i)
    std::fprintf(stderr, " %.4f", static_cast<double>(h.offset_change[static_cast<size_t>(i)]));
  if (h.offset_fault_mask)
    std::fprintf(stderr, " (beyond health.offset_limit: mask 0x%llx)",
                 static_cast<unsigned long long>(h.offset_fault_mask));
  std::fprintf(stderr, "\n");
}
}  // namespace

int main(int argc, char** argv) {
  using namespace gfimu;
  try {
    const cli::Args args(argc, argv, {"config", "input", "output", "lag"}, {"help", "quiet", "smooth"});
    if (args.has("help")) {
      std::fputs(kUsage, stdout);
      return 0;
    }
    ReplayOptions opt;
    opt.smooth = args.has("smooth");
    opt.lag = args.number("lag", 0.0);
    if (args.has("lag") && !opt.smooth) throw cli::UsageError("--lag needs --smooth");
    if (args.has("lag") && !(opt.lag > 0.0 && opt.lag <= 1.0)) throw cli::UsageError("--lag must be > 0 and <= 1 (s)");
    const Config cfg = load_config(args.required("config"));
    const Model model = build_model(cfg);
    const auto t0 = std::chrono::steady_clock::now();
    const ReplayStats st = replay_log(cfg, model, args.required("input"), args.required("output"), opt);
    const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    if (!args.has("quiet")) {
      std::fprintf(stderr, "gfimu-replay: %llu samples in %.3f s (%.0f samples/s), %d sensors, cond(A) %.3g\n",
                   static_cast<unsigned long long>(st.samples), secs, static_cast<double>(st.samples) / secs,
                   model.size(), model.condition_number());
      std::fprintf(stderr, "gfimu-replay: CPU %.3f s parse + format, %.3f s estimation (%.2f + %.2f us/sample)\n",
                   st.io_cpu_s, st.estimate_cpu_s, 1e6 * st.io_cpu_s / static_cast<double>(st.samples),
                   1e6 * st.estimate_cpu_s / static_cast<double>(st.samples));
      std::fprintf(stderr,
                   "gfimu-replay: filter health: resets %llu, cholesky recoveries %llu, time faults %llu, "
                   "align clamped %llu\n",
                   static_cast<unsigned long long>(st.health.resets),
                   static_cast<unsigned long long>(st.health.cholesky_recoveries),
                   static_cast<unsigned long long>(st.health.time_faults),
                   static_cast<unsigned long long>(st.health.align_clamped));
      print_still(st.health, model.size());
      if (opt.smooth) {
        std::fprintf(stderr, "gfimu-replay: %llu of %llu rows smoothed (%s)\n",
                     static_cast<unsigned long long>(st.smoothed), static_cast<unsigned long long>(st.samples),
                     opt.lag > 0.0 ? "fixed lag" : "RTS over the whole log");
      }
      if (st.scored > 0) {
        constexpr double kDeg = 57.29577951308232;
        const auto print = [&](const char* what, const std::array<double, 9>& r) {
          std::printf("RMS error against ref_* (%llu samples after 2 s warm-up)%s:\n",
                      static_cast<unsigned long long>(st.scored), what);
          std::printf("  a_B  m/s^2    x %8.4f  y %8.4f  z %8.4f\n", r[0], r[1], r[2]);
          std::printf("  w    deg/s    x %8.4f  y %8.4f  z %8.4f\n", r[3] * kDeg, r[4] * kDeg, r[5] * kDeg);
          std::printf("  dw   deg/s^2  x %8.4f  y %8.4f  z %8.4f\n", r[6] * kDeg, r[7] * kDeg, r[8] * kDeg);
        };
        print("", st.rms);
        if (opt.smooth) print(", zero-lag filter", st.rms_filter);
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
