// The offline jobs behind gfimu-replay and gfimu-calibrate: the same Estimator the daemon
// runs, fed from a log file. Errors: LogError / ConfigError / CalibrationError /
// std::runtime_error with file, line or key. Outputs are written atomically.
#pragma once

#include "estimation/calibration.hpp"
#include "estimation/estimator.hpp"
#include "estimation/field_calibration.hpp"
#include "io/config.hpp"

#include <array>
#include <cstdint>
#include <string>

namespace gfimu {

struct ReplayStats {
  std::uint64_t samples = 0;
  EstimatorHealth health;
  bool has_ref = false;
  std::uint64_t scored = 0;            // samples compared with the reference (after warm-up)
  std::array<double, 9> rms{};         // RMS error of [a, w, dw] against ref_* columns (of EST)
  std::array<double, 9> rms_filter{};  // the same for the zero-lag filter (= rms unless smoothing)
  std::uint64_t smoothed = 0;          // rows of EST that carry a smoothed state
  // CPU seconds of the two replay threads: parse + format (the caller's) and estimation.
  double io_cpu_s = 0.0;
  double estimate_cpu_s = 0.0;
};

struct ReplayOptions {
  double warmup = 2.0;  // s from the first sample before the RMS scoring starts
  // Write smoothed states (estimation/smoother.hpp) instead of the filter's: the full RTS
  // smoother over the whole log (lag 0; memory about 2.7 KB per sample), or the daemon's
  // fixed-lag smoother with a lag in seconds (rows it has no output for keep the filter's).
  bool smooth = false;
  double lag = 0.0;
};

// Runs the estimator over every row of `input` and writes one EST row per sample.
ReplayStats replay_log(const Config& cfg, const Model& model, const std::string& input, const std::string& output,
                       const ReplayOptions& opt = {});

// eq. 7 from a log with ref_* columns, for the sensors of cfg.
CalibrationResult calibrate_log(const Config& cfg, const std::string& input);

// Axes, scales and offsets from the still poses of a log (no ref_* columns needed).
StaticCalibration calibrate_static_log(const Config& cfg, const std::string& input, const StaticOptions& opt = {});

// [A a_o] from a hand-held log and a reference gyro's CSV (t,wx,wy,wz on its own clock).
GyroCalibration calibrate_gyro_log(const Config& cfg, const std::string& input, const std::string& gyro,
                                   const GyroOptions& opt = {});

// How good a recorded field-calibration log is (gfimuctl calibrate's last words): static,
// calibrate_static's poses, their spread and residual; gyro, the run's length, peak rate and
// eq. 7's identifiability with z from the plan (the gyro log is not needed). good: the
// method's study targets hold for a run like it; usable: the method accepts it.
struct CalibrationVerdict {
  bool usable = false;
  bool good = false;
  std::string text;  // one line per finding, the verdict last
};
CalibrationVerdict calibration_verdict(const Config& cfg, const std::string& log, bool gyro);

// Whether a log's header has the ref_* columns (the rotation-table method's input).
bool log_has_reference(const Config& cfg, const std::string& input);

// A human-readable report of a calibration: per-sensor residual, axis, position and offset
// against the construction plan (positions in mm and angles in degrees, for display).
std::string calibration_report(const Config& cfg, const CalibrationResult& res);

}  // namespace gfimu
