// The bus a chip sits on (ArduPilot's Device::transfer shape): a driver *has* a Device and
// never learns whether it is spidev, i2c-dev or a register-level emulator in a test.
// Threading: one Device belongs to one thread. Errors: every call throws
// std::system_error whose text names the device path and gives the errno text.
#pragma once

#include <cstdint>
#include <span>
#include <string>

namespace hal {

class Device {
 public:
  virtual ~Device() = default;
  // The device path (for messages), e.g. "/dev/spidev0.1" or "/dev/i2c-1@0x1d".
  virtual const std::string& name() const = 0;
  // One bus transaction: send tx, then (SPI: simultaneously) receive rx.size() bytes.
  // On SPI the transfer is full duplex and rx[i] is clocked in with tx[i].
  virtual void transfer(std::span<const std::uint8_t> tx, std::span<std::uint8_t> rx) = 0;
  // Register helpers: a burst read with auto-increment from `reg`, and a single write.
  virtual void read_registers(std::uint8_t reg, std::span<std::uint8_t> out) = 0;
  virtual void write_register(std::uint8_t reg, std::uint8_t value) = 0;

  std::uint8_t read_register(std::uint8_t reg) {
    std::uint8_t v = 0;
    read_registers(reg, std::span<std::uint8_t>(&v, 1));
    return v;
  }
};

}  // namespace hal
