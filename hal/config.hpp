// The backend section of the configuration (backend:) as plain values: what the backends
// are built from. io/config.cpp parses the YAML into these and checks them against the
// sensor list; the daemon's factory (src/daemon/backend_factory.cpp) builds the backend.
// hal itself never sees the YAML file. Threading: value types. Errors: none.
#pragma once

#include "hal/can/can_frame.hpp"

#include <array>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

namespace hal {

// Where one chip axis (or CAN signal) goes: a sensor of `sensors:` with a sign.
struct ChannelTarget {
  std::string sensor;
  int index = -1;     // position of the sensor in `sensors:` (the sample's channel)
  double sign = 1.0;  // written "-S3" in the config
};

// One ADXL355 on SPI (device: /dev/spidevB.C) or I2C (device: /dev/i2c-N, address).
struct ChipNodeConfig {
  std::string device;
  unsigned address = 0x1D;                           // I2C only
  std::array<std::optional<ChannelTarget>, 3> axes;  // chip x, y, z
  // The chip's own data-ready line (drdy: {chip, line}; empty: none): its edges time the
  // chip's readings. The same line as backend.data_ready says this chip drives that line.
  std::string drdy_chip;
  unsigned drdy_line = 0;
};

// ADXL355 synchronisation (SYNC register 0x2B, EXT_SYNC bits 1:0; datasheet, "External
// synchronization and interpolation").
enum class ChipSync {
  kInternal,              // 00: each chip on its own oscillator
  kExternal,              // 01: conversions on the SYNC pin's edges, decimation on EXT_CLK
  kExternalInterpolated,  // 10: own oscillator, outputs interpolated to the SYNC edges
};

// A signal of a CAN node's frame (DBC-style, hal/can/can_frame.hpp) and where it goes.
struct CanSignalConfig {
  std::optional<ChannelTarget> target;  // absent for the counter
  CanSignal signal;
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
  double rate = 1000.0;  // Hz: chip ODR, and the poll rate without a data-ready line
  int range_g = 2;
  bool fifo = false;
  ChipSync chip_sync = ChipSync::kInternal;  // backend.sync (spi, i2c)
  bool ext_clk = false;                      // backend.ext_clk: SYNC.EXT_CLK, the clock on INT2
  double recheck = 1.0;                      // s between configuration re-checks
  std::string drdy_chip;                     // data-ready line: gpiochip (empty: timer at `rate`)
  unsigned drdy_line = 0;
  std::uint8_t spi_mode = 0;
  std::uint32_t spi_speed_hz = 5000000;
  std::uint8_t spi_bits = 8;
  std::vector<ChipNodeConfig> chips;
  // can, candump: CAN nodes.
  std::string interface = "can0";
  bool sync = false;  // send a SYNC frame at `rate`
  std::uint32_t sync_id = 0x80;
  double epoch_timeout = 0.02;  // s an epoch may stay incomplete
  std::vector<CanNodeConfig> can_nodes;
};

}  // namespace hal
