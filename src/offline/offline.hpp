// The offline jobs behind gfimu-replay and gfimu-calibrate: the same Estimator the daemon
// runs, fed from a log file. Errors: LogError / ConfigError / CalibrationError /
// std::runtime_error with file, line or key. Outputs are written atomically.
#pragma once

#include "estimation/calibration.hpp"
#include "estimation/estimator.hpp"
#include "io/config.hpp"

#include <array>
#include <cstdint>
#include <string>

namespace gfimu {

struct ReplayStats {
  std::uint64_t samples = 0;
  EstimatorHealth health;
  bool has_ref = false;
  std::uint64_t scored = 0;     // samples compared with the reference (after warm-up)
  std::array<double, 9> rms{};  // RMS error of [a, w, dw] against ref_* columns
  // CPU seconds of the two replay threads: parse + format (the caller's) and estimation.
  double io_cpu_s = 0.0;
  double estimate_cpu_s = 0.0;
};

// Runs the estimator over every row of `input` and writes one EST row per sample.
ReplayStats replay_log(const Config& cfg, const Model& model, const std::string& input, const std::string& output,
                       double warmup = 2.0);

// eq. 7 from a log with ref_* columns, for the sensors of cfg.
CalibrationResult calibrate_log(const Config& cfg, const std::string& input);

// A human-readable report of a calibration: per-sensor residual, axis, position and offset
// against the construction plan (positions in mm and angles in degrees, for display).
std::string calibration_report(const Config& cfg, const CalibrationResult& res);

}  // namespace gfimu
