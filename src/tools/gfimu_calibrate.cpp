// gfimu-calibrate: [A a_o] by least squares from a reference run (section 4, eq. 5-7).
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
    "usage: gfimu-calibrate --config CFG --input LOG --output CFG_OUT [--quiet]\n"
    "\n"
    "Estimates [A a_o] (eq. 7 of the paper) from LOG, which must carry the reference\n"
    "columns ref_ax,ref_ay,ref_az,ref_wx,ref_wy,ref_wz,ref_dwx,ref_dwy,ref_dwz, and writes\n"
    "CFG_OUT: the text of CFG with its calibration: block replaced by the new one. The run\n"
    "must rotate about all three axes; otherwise the entries of z it cannot identify are\n"
    "named and nothing is written. CFG is never overwritten; CFG_OUT is written atomically.\n"
    "A per-sensor report (residual, recovered axis, position and offset against the\n"
    "construction plan, as in the paper's Fig. 6) goes to standard output.\n";

bool same_file(const std::string& a, const std::string& b) {
  struct stat sa {
  }, sb{};
  return ::stat(a.c_str(), &sa) == 0 && ::stat(b.c_str(), &sb) == 0 && sa.st_dev == sb.st_dev && sa.st_ino == sb.st_ino;
}
}  // namespace

int main(int argc, char** argv) {
  using namespace gfimu;
  try {
    const cli::Args args(argc, argv, {"config", "input", "output"}, {"help", "quiet"});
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
    const CalibrationResult res = calibrate_log(cfg, input);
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
