// Configuration file (YAML) loading and validation.
// Errors: ConfigError, whose message starts "FILE:LINE:COL: key 'a.b.c': reason".
// Unknown keys are errors. Threading: reentrant.
#pragma once

#include "estimation/filter_config.hpp"
#include "estimation/sensor_health.hpp"
#include "model/model.hpp"

#include <Eigen/Dense>

#include <array>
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

// Where one chip axis (or CAN signal) goes: a sensor of `sensors:` with a sign.
struct ChannelTarget {
  std::string sensor;
  int index = -1;     // position of the sensor in `sensors:`
  double sign = 1.0;  // written "-S3" in the config
};

// One ADXL355 on SPI (device: /dev/spidevB.C) or I2C (device: /dev/i2c-N, address).
struct ChipNodeConfig {
  std::string device;
  unsigned address = 0x1D;  // I2C only
  std::array<std::optional<ChannelTarget>, 3> axes;  // chip x, y, z
};

// A signal of a CAN node's frame, DBC-style (see hal/can/can_frame.hpp).
struct CanSignalConfig {
  std::optional<ChannelTarget> target;  // absent for the counter
  int start = 0;
  int length = 16;
  bool little_endian = true;
  bool is_signed = true;
  double scale = 1.0;
  double offset = 0.0;
};

struct CanNodeConfig {
  std::uint32_t id = 0;
  bool extended = false;
  std::vector<CanSignalConfig> signals;
  std::optional<CanSignalConfig> counter;
};

struct BackendConfig {
  std::string type = "replay";  // replay | spi | i2c | can | candump
  std::string file;             // replay, candump: the log to replay
  double speed = 1.0;           // replay, candump: 1 = real time, k = k times faster, 0 = as fast as possible
  bool loop = false;            // replay, candump: start again at the end of the file
  double timeout = 0.5;         // s without a sample before the backend counts as stalled
  // spi, i2c: ADXL355 chips.
  double rate = 1000.0;         // Hz: chip ODR, and the poll rate without a data-ready line
  int range_g = 2;
  bool fifo = false;
  double recheck = 1.0;         // s between configuration re-checks
  std::string drdy_chip;        // data-ready line: gpiochip (empty: timer at `rate`)
  unsigned drdy_line = 0;
  std::uint8_t spi_mode = 0;
  std::uint32_t spi_speed_hz = 5000000;
  std::uint8_t spi_bits = 8;
  std::vector<ChipNodeConfig> chips;
  // can, candump: CAN nodes.
  std::string interface = "can0";
  bool sync = false;            // send a SYNC frame at `rate`
  std::uint32_t sync_id = 0x80;
  double epoch_timeout = 0.02;  // s an epoch may stay incomplete
  std::vector<CanNodeConfig> can_nodes;
};

struct SocketConfig {
  std::string path = "/run/gfimu/gfimu.sock";
  unsigned mode = 0660;
  std::string group;  // empty: the daemon's own group
  int max_clients = 128;
};

struct RealtimeConfig {
  int priority = 0;   // SCHED_FIFO priority of the estimation thread; 0 = normal scheduling
  int cpu = -1;       // CPU of the backend, estimation and socket threads; -1 = any
  bool mlockall = false;
};

struct RecordingConfig {
  std::string path;                         // empty: no recording
  std::uint64_t max_bytes = 64ull << 20;    // rotate after this size
  int max_files = 8;                        // keep this many rotated files
};

// The daemon's fixed-lag smoothed state (estimation/smoother.hpp), published beside the
// zero-lag one in STATE.
struct SmoothingConfig {
  double lag = 0.0;  // s; 0 = off. Converted to samples from the observed sample interval.
};

struct Config {
  std::string path;  // the file it was read from
  std::vector<Sensor> sensors;
  std::optional<CalibrationBlock> calibration;
  FilterConfig filter;
  HealthConfig health;  // sensor checks and the divergence test (health:)
  BackendConfig backend;
  SocketConfig socket;
  RealtimeConfig realtime;
  RecordingConfig recording;
  SmoothingConfig smoothing;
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
