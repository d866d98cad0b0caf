// gfimuctl calibrate: records a field-calibration log from a running gfimud (its raw
// SAMPLE stream, protocol 1.4) while CalibrationGuide tells the person what to do, then
// judges the log with the method's own fit (calibration_verdict).
// Errors: throws std::runtime_error with a message for the user (the socket path, the
// file, the daemon's ERROR).
#pragma once

#include "estimation/calibration_guide.hpp"
#include "io/config.hpp"

#include <string>
#include <string_view>
#include <vector>

namespace gfimu::tools {

struct GuidedRecordingOptions {
  std::string socket;
  std::string output;  // the log, written atomically (nothing is left behind on an error)
  GuideOptions guide;
  int timeout_ms = 10000;  // the longest gap between samples
};

// One SAMPLE line's t and readings; false if the line is not a SAMPLE or carries a null.
bool parse_sample(std::string_view line, double& t, std::vector<double>& y, std::vector<double>& delay);

// Records until the guide is done or SIGINT/SIGTERM, prints the guidance and the verdict
// to out; returns the exit status: 0 when the log is usable for the method, 1 otherwise.
int run_guided_recording(const Config& cfg, const GuidedRecordingOptions& opt, std::FILE* out);

}  // namespace gfimu::tools
