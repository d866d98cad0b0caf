// gfimu-calibrate: [A a_o] from a rotation-table run (section 4, eq. 5-7), from still poses,
// or from a hand-held run with a reference gyro.
#include "io/atomic_file.hpp"
#include "io/config.hpp"
#include "io/config_writer.hpp"
#include "offline/offline.hpp"
#include "tools/cli.hpp"

#include <sys/stat.h>

#include <cstdio>
#include <exception>
#include <fstream>
#include <sstream>

namespace {
constexpr const char* kUsage =
    "usage: gfimu-calibrate --config CFG --input LOG --output CFG_OUT [--method M] [options]\n"
    "\n"
    "Estimates the unit's calibration from LOG and writes CFG_OUT: the text of CFG with its\n"
    "calibration: block replaced by the new one. CFG is never overwritten; CFG_OUT is\n"
    "written atomically, and not at all when LOG does not identify the calibration (the\n"
    "error names what is missing). A per-sensor report (residual, recovered axis, scale,\n"
    "position and offset against the construction plan, as in the paper's Fig. 6) goes to\n"
    "standard output.\n"
    "\n"
    "methods:\n"
    "  --method table    [A a_o] by eq. 7 of the paper from a rotation-table run: LOG carries\n"
    "                    the reference columns ref_ax,ref_ay,ref_az,ref_wx,ref_wy,ref_wz,\n"
    "                    ref_dwx,ref_dwy,ref_dwz and turns about all three axes. The default\n"
    "                    when LOG has them.\n"
    "  --method static   axes, scales and offsets from at least 6 still poses in distinct\n"
    "                    orientations (a few seconds each, gravity pointing along +/- each\n"
    "                    axis); the moves between them are detected and skipped. Positions\n"
    "                    stay CFG's.\n"
    "  --method gyro     [A a_o], positions included, from a hand-held run with a reference\n"
    "                    gyro strapped on (--gyro); the gyro's clock offset is found and\n"
    "                    reported.\n"
    "\n"
    "options:\n"
    "  --gyro CSV        the reference gyro: header t,wx,wy,wz (s on its own clock, rad/s in\n"
    "                    the unit's body axes), any rate\n"
    "  --max-offset S    gyro: the clock offsets searched, +/-S s (default 0.5)\n"
    "  --gravity G       |g| in the still parts, m/s^2 (default 9.80665; static and gyro)\n"
    "  --quiet           no report\n";

bool same_file(const std::string& a, const std::string& b) {
  struct stat sa {
  }, sb{};
  return ::stat(a.c_str(), &sa) == 0 && ::stat(b.c_str(), &sb) == 0 && sa.st_dev == sb.st_dev && sa.st_ino == sb.st_ino;
}
}  // namespace

int main(int argc, char** argv) {
  using namespace gfimu;
  try {
    const cli::Args args(argc, argv, {"config", "input", "output", "method", "gyro", "gravity", "max-offset"},
                         {"help", "quiet"});
    if (args.has("help")) {
      std::fputs(kUsage, stdout);
      return 0;
    }
    const std::string cfg_path = args.required("config");
    const std::string out_path = args.required("output");
    const std::string input = args.required("input");
    if (same_file(cfg_path, out_path) || cfg_path == out_path) {
      throw std::runtime_error(out_path + ": refusing to overwrite the input config; choose another --output");
    }
    if (same_file(input, out_path)) throw std::runtime_error(out_path + ": refusing to overwrite the input log");
    const Config cfg = load_config(cfg_path);
    std::string method = args.get("method");
    if (method.empty()) {
      if (!log_has_reference(cfg, input)) {
        throw std::runtime_error(input +
                                 ": no ref_* columns, so no --method table; choose --method static (still poses) or "
                                 "--method gyro --gyro GYRO_CSV (hand-held with a reference gyro)");
      }
      method = "table";
    }
    if (method != "table" && method != "static" && method != "gyro") {
      throw cli::UsageError("--method: '" + method + "' is not one of table, static, gyro");
    }
    if (args.has("gyro") != (method == "gyro"))
      throw cli::UsageError("--gyro goes with --method gyro, and only with it");
    const double gravity = args.number("gravity", kStandardGravity);
    if (!(gravity > 0)) throw cli::UsageError("--gravity must be > 0");
    CalibrationResult res;
    if (method == "table") {
      res = calibrate_log(cfg, input);
    } else if (method == "static") {
      StaticOptions opt;
      opt.gravity = gravity;
      res = calibrate_static_log(cfg, input, opt).result;
    } else {
      GyroOptions opt;
      opt.gravity = gravity;
      opt.max_offset = args.number("max-offset", opt.max_offset);
      if (!(opt.max_offset > 0)) throw cli::UsageError("--max-offset must be > 0");
      res = calibrate_gyro_log(cfg, input, args.get("gyro"), opt).result;
    }
    std::ifstream in(cfg_path, std::ios::binary);
    std::stringstream text;
    text << in.rdbuf();
    const std::string out = replace_calibration(text.str(), calibration_yaml(res.A, res.offset));
    // Validate what we are about to write: it must load and give a usable model.
    build_model(parse_config(out, out_path));
    write_file_atomically(out_path, out);
    if (!args.has("quiet")) std::fputs(calibration_report(cfg, res).c_str(), stdout);
    std::fprintf(stderr, "gfimu-calibrate: wrote %s\n", out_path.c_str());
    return 0;
  } catch (const cli::UsageError& e) {
    std::fprintf(stderr, "gfimu-calibrate: %s\n%s", e.what(), kUsage);
    return 2;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "gfimu-calibrate: error: %s\n", e.what());
    return 1;
  }
}
