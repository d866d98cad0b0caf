// hal::Device on Linux i2c-dev (Documentation/i2c/dev-interface.rst). Register reads use
// one I2C_RDWR ioctl (write the register address, repeated start, read n bytes). On an
// adapter without plain I2C (I2C_FUNCS lacks I2C_FUNC_I2C, e.g. SMBus-only controllers
// and i2c-stub) it falls back to SMBus I2C-block reads (32 bytes at most per call) or,
// failing that, to SMBus byte reads.
#pragma once

#include "base/fd.hpp"
#include "hal/device.hpp"

#include <cstdint>
#include <string>

namespace hal {

class I2cDevice final : public Device {
 public:
  // bus: "/dev/i2c-N"; address: the 7-bit slave address (ADXL355: 0x1D or 0x53).
  I2cDevice(const std::string& bus, std::uint16_t address);

  const std::string& name() const override { return name_; }
  void transfer(std::span<const std::uint8_t> tx, std::span<std::uint8_t> rx) override;
  void read_registers(std::uint8_t reg, std::span<std::uint8_t> out) override;
  void write_register(std::uint8_t reg, std::uint8_t value) override;
  bool uses_smbus() const { return !plain_i2c_; }

 private:
  std::string name_;
  std::uint16_t addr_;
  gfimu::Fd fd_;
  bool plain_i2c_ = false;
  bool smbus_block_ = false;
};

}  // namespace hal
