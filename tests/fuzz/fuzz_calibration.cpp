// libFuzzer target: the calibration input path. The input is a log CSV (with ref_*
// columns) for a 12-sensor unit; calibrate_log parses it and solves eq. 7. Contract: a
// finite result, or LogError / CalibrationError; never NaN in A, never a crash.
#include "fuzz_common.hpp"
#include "io/config.hpp"
#include "io/log_csv.hpp"
#include "offline/offline.hpp"

#include <cmath>

namespace {
const gfimu::Config& unit() {
  // The paper-like unit: four triaxial nodes 5 cm from the centre.
  static const gfimu::Config cfg = gfimu::parse_config(R"(sensors:
  - {name: S1, position: [0.05, 0, 0], axis: [1, 0, 0], noise_std: 0.05}
  - {name: S2, position: [0.05, 0, 0], axis: [0, 1, 0], noise_std: 0.05}
  - {name: S3, position: [0.05, 0, 0], axis: [0, 0, 1], noise_std: 0.05}
  - {name: S4, position: [0, 0.05, 0], axis: [1, 0, 0], noise_std: 0.05}
  - {name: S5, position: [0, 0.05, 0], axis: [0, 1, 0], noise_std: 0.05}
  - {name: S6, position: [0, 0.05, 0], axis: [0, 0, 1], noise_std: 0.05}
  - {name: S7, position: [0, 0, 0.05], axis: [1, 0, 0], noise_std: 0.05}
  - {name: S8, position: [0, 0, 0.05], axis: [0, 1, 0], noise_std: 0.05}
  - {name: S9, position: [0, 0, 0.05], axis: [0, 0, 1], noise_std: 0.05}
  - {name: S10, position: [-0.03, -0.03, -0.03], axis: [1, 0, 0], noise_std: 0.05}
  - {name: S11, position: [-0.03, -0.03, -0.03], axis: [0, 1, 0], noise_std: 0.05}
  - {name: S12, position: [-0.03, -0.03, -0.03], axis: [0, 0, 1], noise_std: 0.05}
)",
                                                       "fuzz-unit.yaml");
  return cfg;
}
}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const gfimu::Config& cfg = unit();
  const gfimu::fuzz::MemFile f(data, size);
  try {
    const gfimu::CalibrationResult r = gfimu::calibrate_log(cfg, f.path());
    if (!r.A.allFinite() || !r.offset.allFinite()) __builtin_trap();
    (void)gfimu::calibration_report(cfg, r);
  } catch (const gfimu::LogError&) {
  } catch (const gfimu::CalibrationError&) {
  }
  return 0;
}
