// Configuration file (YAML) loading and validation.
// Errors: ConfigError, whose message starts "FILE:LINE:COL: key 'a.b.c': reason".
// Unknown keys are errors. Threading: reentrant.
#pragma once

#include "estimation/filter_config.hpp"
#include "estimation/sensor_health.hpp"
#include "hal/config.hpp"
#include "model/model.hpp"

#include <Eigen/Dense>

#include <cstddef>
#include <cstdint>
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

struct SocketConfig {
  std::string path = "/run/gfimu/gfimu.sock";
  unsigned mode = 0660;
  std::string group;  // empty: the daemon's own group
  int max_clients = 128;
};

struct RealtimeConfig {
  int priority = 0;  // SCHED_FIFO priority of the estimation thread; 0 = normal scheduling
  int cpu = -1;      // CPU of the backend, estimation and socket threads; -1 = any
  bool mlockall = false;
};

struct RecordingConfig {
  std::string path;                       // empty: no recording
  std::uint64_t max_bytes = 64ull << 20;  // rotate after this size
  int max_files = 8;                      // keep this many rotated files
};

// The daemon's fixed-lag smoothed state (estimation/smoother.hpp), published beside the
// zero-lag one in STATE.
struct SmoothingConfig {
  double lag = 0.0;  // s; 0 = off. Converted to samples from the observed sample interval.
};

// The MQTT bridge's section (gfimu-mqtt, src/bridge/): validated here so that gfimud,
// which ignores it, refuses the same bad values as the bridge.
struct MqttTlsConfig {
  std::string ca;    // CA certificate file (PEM) the broker's certificate is checked against
  std::string cert;  // client certificate (PEM); empty: none
  std::string key;   // its private key (PEM); empty with cert
};

struct MqttConfig {
  std::string host = "localhost";
  int port = 0;      // 0: 1883, or 8883 with tls
  std::string unit;  // empty: the host name
  std::string topic_prefix = "gfimu";
  double rate = 10.0;  // Hz of published states (WATCH rate); 0 = every state
  int qos = 0;         // 0..2
  std::optional<MqttTlsConfig> tls;
  std::string username;       // empty: none
  std::string password_file;  // a file holding the password; empty: none
  int keepalive = 60;         // s
};

struct Config {
  std::string path;  // the file it was read from
  std::vector<Sensor> sensors;
  std::optional<CalibrationBlock> calibration;
  FilterConfig filter;
  HealthConfig health;         // sensor checks and the divergence test (health:)
  hal::BackendConfig backend;  // hal/config.hpp
  SocketConfig socket;
  RealtimeConfig realtime;
  RecordingConfig recording;
  SmoothingConfig smoothing;
  MqttConfig mqtt;
  std::string log_level = "info";
};

// A config file is at most this size: a 64-sensor unit with its calibration block is
// about 25 KB, so a larger file is refused before it is parsed.
inline constexpr std::size_t kMaxConfigBytes = 256 * 1024;

Config load_config(const std::string& path);
Config parse_config(const std::string& text, const std::string& name);

// The validated model of a config: the calibration block if present, else geometry.
// Throws ConfigError naming the file.
Model build_model(const Config& cfg);

// Sensor names in config order.
std::vector<std::string> sensor_names(const Config& cfg);

}  // namespace gfimu
