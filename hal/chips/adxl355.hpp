// ADXL355 three-axis accelerometer driver. It *has* a hal::Device (SPI or I2C or an
// emulator) and speaks registers only.
// Threading: one driver per I/O thread. Errors: probe() and configure() throw
// std::runtime_error / std::system_error naming the device; read_sample() returns false
// on a bus error (counted by the caller), never throws.
#pragma once

#include "hal/chips/adxl355_registers.hpp"
#include "hal/config.hpp"
#include "hal/device.hpp"

#include <array>
#include <cstdint>
#include <memory>
#include <utility>
#include <vector>

namespace hal {

struct Adxl355Config {
  int range_g = 2;       // 2, 4 or 8
  double odr_hz = 1000;  // rounded to the nearest 4000 / 2^k
  bool fifo = false;     // read samples through FIFO_DATA instead of XDATA
  ChipSync sync = ChipSync::kInternal;
  bool ext_clk = false;  // EXT_CLK: the chip's clock is the signal on its INT2 pin
};

// The SYNC register value for a configuration; throws std::invalid_argument for the
// combinations the datasheet rules out (Table 12: EXT_SYNC = 01 without EXT_CLK resets the
// digital filters on every SYNC pulse, "not recommended").
std::uint8_t adxl355_sync_register(ChipSync sync, bool ext_clk);
// Whether a chip so configured drives a data-ready signal: the DRDY pin with internal
// synchronisation; with EXT_SYNC = 10 and no EXT_CLK the DRDY pin is the SYNC input and
// DRDY comes out on INT2 (INT_MAP[7:4] = 0); otherwise there is none (Table 12, note 3).
bool adxl355_has_data_ready(ChipSync sync, bool ext_clk);

// A temperature outside these (degC) is not taken from the chip: the ADXL355 is rated for
// -40..125 degC, and a floating bus reads 0x000 (233 degC) or 0xFFF (-219 degC).
inline constexpr double kMinTemperatureC = -60.0;
inline constexpr double kMaxTemperatureC = 150.0;

class Adxl355 {
 public:
  // Checks DEVID_AD, DEVID_MST and PARTID; throws naming the device on a mismatch.
  static std::unique_ptr<Adxl355> probe(std::unique_ptr<Device> dev, const Adxl355Config& cfg);

  // Software reset (RESET <- 0x52), then writes the configuration table and enters
  // measurement mode.
  void configure();
  // The periodic check: reads DEVID_AD, DEVID_MST, PARTID and STATUS first; a mismatch
  // there is a bus error (std::system_error, EIO, naming the device and the bytes read):
  // an unplugged chip reads 0x00 or 0xFF without any bus error, and must not be taken for
  // a chip that reset. Then reads the configuration table back; on a mismatch (a chip
  // that reset or browned out) writes it again and returns true. Bus errors throw.
  bool verify_and_repair();

  // Latest sample in m/s^2 (x, y, z). With fifo, the newest complete FIFO entry is taken
  // and the FIFO drained. Returns false on a bus error or when no new data is available.
  bool read_sample(std::array<double, 3>& out);

  // The die temperature in degC from TEMP2/TEMP1 (temperature processing is on in the
  // configuration table). Returns false on a bus error, a torn read that does not settle,
  // or a value outside kMinTemperatureC..kMaxTemperatureC; never throws. Costs up to three
  // 2-byte transfers: the backend calls it about once a second, not per sample.
  bool read_temperature(double& celsius);

  const std::string& name() const { return dev_->name(); }
  double odr_hz() const { return 4000.0 / static_cast<double>(1 << odr_code_); }
  double scale() const { return scale_; }  // m/s^2 per LSB
  const std::vector<std::pair<adxl355::Reg, std::uint8_t>>& config_table() const { return table_; }
  std::uint64_t reconfigurations() const { return reconfigurations_; }

 private:
  Adxl355(std::unique_ptr<Device> dev, const Adxl355Config& cfg);
  void write_table();

  std::unique_ptr<Device> dev_;
  Adxl355Config cfg_;
  int odr_code_ = 2;
  double scale_ = 0;
  std::vector<std::pair<adxl355::Reg, std::uint8_t>> table_;
  std::uint64_t reconfigurations_ = 0;
};

}  // namespace hal
