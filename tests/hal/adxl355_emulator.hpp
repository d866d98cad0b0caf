// A register-level ADXL355 behind hal::Device, for unit tests (the datasheet register map
// of hal/chips/adxl355_registers.hpp). Each burst read starting at XDATA3 returns the next
// sample of `samples` (m/s^2, quantised to the configured range) and advances; FIFO_DATA
// pops whole samples. Faults can be injected: a bus error on the next read, a reset (the
// registers go back to their power-on values, as after a brown-out), a wrong ID, a chip
// that is unplugged (MISO floats: every byte reads `floating`, 0x00 or 0xFF, and writes
// are lost).
#pragma once

#include "hal/chips/adxl355_registers.hpp"
#include "hal/device.hpp"

#include <array>
#include <cmath>
#include <deque>
#include <memory>
#include <optional>
#include <system_error>
#include <vector>

class Adxl355Emulator final : public hal::Device {
 public:
  struct State {
    std::array<std::uint8_t, 0x30> regs{};
    std::vector<std::array<double, 3>> samples;
    size_t next = 0;
    int fail_reads = 0;                    // the next n register reads fail with EIO
    std::optional<std::uint8_t> floating;  // unplugged: every read gives this byte
    std::uint64_t reads = 0;
    std::uint64_t writes = 0;
  };

  explicit Adxl355Emulator(std::string name, std::shared_ptr<State> st = std::make_shared<State>())
      : name_(std::move(name)), st_(std::move(st)) {
    power_on();
  }
  std::shared_ptr<State> state() { return st_; }

  // Power-on register values (datasheet register map "Reset" column).
  void power_on() {
    auto& r = st_->regs;
    r.fill(0);
    r[0x00] = hal::adxl355::kDevIdAdValue;
    r[0x01] = hal::adxl355::kDevIdMstValue;
    r[0x02] = hal::adxl355::kPartIdValue;
    r[0x03] = 0x01;
    r[0x28] = 0x00;
    r[0x29] = 0x60;
    r[0x2C] = 0x81;
    r[0x2D] = 0x01;
  }

  double lsb() const {
    const int range = st_->regs[0x2C] & 0x03;
    return hal::adxl355::kUgPerLsb2g * 1e-6 * 9.80665 * static_cast<double>(1 << (range - 1));
  }

  const std::string& name() const override { return name_; }
  void transfer(std::span<const std::uint8_t>, std::span<std::uint8_t>) override {
    throw std::system_error(ENOTSUP, std::generic_category(), name_ + ": raw transfer");
  }
  void read_registers(std::uint8_t reg, std::span<std::uint8_t> out) override {
    ++st_->reads;
    if (st_->fail_reads > 0) {
      --st_->fail_reads;
      throw std::system_error(EIO, std::generic_category(), name_ + ": emulated bus error");
    }
    if (st_->floating) {  // nobody answers: the bus reads its idle level, no error
      for (auto& b : out) b = *st_->floating;
      return;
    }
    if (reg == 0x08 || reg == 0x11) {
      const bool fifo = reg == 0x11;
      std::array<double, 3> v{};
      if (st_->next < st_->samples.size()) v = st_->samples[st_->next];
      ++st_->next;
      const bool standby = st_->regs[0x2D] & 0x01;
      for (int a = 0; a < 3; ++a) {
        const auto raw = standby ? 0 : static_cast<std::int32_t>(std::lround(v[static_cast<size_t>(a)] / lsb()));
        const auto u = static_cast<std::uint32_t>(raw) & 0xFFFFFu;
        out[static_cast<size_t>(3 * a)] = static_cast<std::uint8_t>(u >> 12);
        out[static_cast<size_t>(3 * a + 1)] = static_cast<std::uint8_t>(u >> 4);
        out[static_cast<size_t>(3 * a + 2)] =
            static_cast<std::uint8_t>((u & 0xF) << 4 | (fifo && a == 0 ? hal::adxl355::kFifoXMarker : 0));
      }
      return;
    }
    if (reg == 0x05) {  // FIFO_ENTRIES: one pending sample (3 axis entries)
      out[0] = 3;
      return;
    }
    for (size_t i = 0; i < out.size(); ++i) {
      const size_t r = (reg + i) % st_->regs.size();
      // STATUS: DATA_RDY while measuring (as the kernel tier's SPI model); other bits 0.
      out[i] = r == 0x04 ? ((st_->regs[0x2D] & 0x01) ? 0x00 : hal::adxl355::kStatusDataRdy) : st_->regs[r];
    }
  }
  void write_register(std::uint8_t reg, std::uint8_t value) override {
    ++st_->writes;
    if (st_->floating) return;
    if (reg == 0x2F && value == hal::adxl355::kResetCode) {
      power_on();
      return;
    }
    if (reg < st_->regs.size() && reg > 0x03) st_->regs[reg] = value;
  }

 private:
  std::string name_;
  std::shared_ptr<State> st_;
};
