// hal::Device on Linux spidev (Documentation/spi/spidev.rst): SPI_IOC_MESSAGE full-duplex
// transfers with the configured mode, speed and word size.
// Register addressing is chip-specific; the default is the ADXL355's (datasheet, "SPI
// protocol"): the command byte is reg << 1 | R/W, with R/W = 1 for a read.
#pragma once

#include "base/fd.hpp"
#include "hal/device.hpp"

#include <cstdint>
#include <string>
#include <vector>

namespace hal {

struct SpiOptions {
  std::uint8_t mode = 0;  // SPI_MODE_0..3 (ADXL355: mode 0)
  std::uint32_t speed_hz = 1000000;
  std::uint8_t bits = 8;
  std::uint8_t reg_shift = 1;  // command byte = reg << reg_shift | (read ? read_flag : 0)
  std::uint8_t read_flag = 0x01;
};

class SpiDevice final : public Device {
 public:
  // Opens and configures the device; throws std::system_error naming the path.
  SpiDevice(std::string path, SpiOptions opt);

  const std::string& name() const override { return path_; }
  void transfer(std::span<const std::uint8_t> tx, std::span<std::uint8_t> rx) override;
  void read_registers(std::uint8_t reg, std::span<std::uint8_t> out) override;
  void write_register(std::uint8_t reg, std::uint8_t value) override;

 private:
  // One full-duplex SPI_IOC_MESSAGE of tx_.size() bytes into rx_.
  void message(const char* what);

  std::string path_;
  SpiOptions opt_;
  gfimu::Fd fd_;
  std::vector<std::uint8_t> tx_, rx_;  // reused buffers: no allocation per read
};

}  // namespace hal
