// Configuration file (YAML) loading and validation.
// Errors: ConfigError, whose message starts "FILE:LINE:COL: key 'a.b.c': reason".
// Unknown keys are errors. Threading: reentrant.
#pragma once

#include "estimation/filter_config.hpp"
#include "model/model.hpp"

#include <Eigen/Dense>

#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

namespace gfimu {

class ConfigError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct CalibrationBlock {
  Eigen::MatrixXd A;       // N x 12
  Eigen::VectorXd offset;  // N
};

struct BackendConfig {
  std::string type = "replay";  // replay (issue 3); spi, i2c, can, candump (hardware issue)
  std::string file;             // replay: the log CSV
  double speed = 1.0;           // replay: 1 = real time, k = k times faster, 0 = as fast as possible
  bool loop = false;            // replay: start again at the end of the file
  double timeout = 0.5;         // s without a sample before the backend counts as stalled
};

struct SocketConfig {
  std::string path = "/run/gfimu/gfimu.sock";
  unsigned mode = 0660;
  std::string group;  // empty: the daemon's own group
  int max_clients = 128;
};

struct RealtimeConfig {
  int priority = 0;   // SCHED_FIFO priority of the estimation thread; 0 = normal scheduling
  int cpu = -1;       // CPU affinity of the estimation thread; -1 = any
  bool mlockall = false;
};

struct RecordingConfig {
  std::string path;                         // empty: no recording
  std::uint64_t max_bytes = 64ull << 20;    // rotate after this size
  int max_files = 8;                        // keep this many rotated files
};

struct Config {
  std::string path;  // the file it was read from
  std::vector<Sensor> sensors;
  std::optional<CalibrationBlock> calibration;
  FilterConfig filter;
  BackendConfig backend;
  SocketConfig socket;
  RealtimeConfig realtime;
  RecordingConfig recording;
  std::string log_level = "info";
  double publish_rate = 0.0;  // unused by the core; reserved
};

Config load_config(const std::string& path);
Config parse_config(const std::string& text, const std::string& name);

// The validated model of a config: the calibration block if present, else geometry.
// Throws ConfigError naming the file.
Model build_model(const Config& cfg);

// Sensor names in config order.
std::vector<std::string> sensor_names(const Config& cfg);

}  // namespace gfimu
