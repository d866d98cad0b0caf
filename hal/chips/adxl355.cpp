#include "hal/chips/adxl355.hpp"

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <stdexcept>
#include <system_error>

namespace hal {

using namespace adxl355;

namespace {
constexpr double kG = 9.80665;
std::uint8_t u8(Reg r) { return static_cast<std::uint8_t>(r); }
std::string reg_hex(unsigned v) {
  char b[8];
  std::snprintf(b, sizeof b, "0x%02X", v);
  return b;
}
}  // namespace

std::uint8_t adxl355_sync_register(ChipSync sync, bool ext_clk) {
  const std::uint8_t clk = ext_clk ? kSyncExtClk : 0;
  switch (sync) {
    case ChipSync::kInternal: return static_cast<std::uint8_t>(kSyncInternal | clk);
    case ChipSync::kExternal:
      if (!ext_clk) {
        throw std::invalid_argument(
            "external synchronisation without interpolation (EXT_SYNC = 01) needs the external clock (EXT_CLK): "
            "without it the chip resets its digital filters on every SYNC pulse (datasheet, Table 12)");
      }
      return static_cast<std::uint8_t>(kSyncExternal | clk);
    case ChipSync::kExternalInterpolated: return static_cast<std::uint8_t>(kSyncInterpolated | clk);
  }
  throw std::invalid_argument("unknown ADXL355 synchronisation mode");
}

bool adxl355_has_data_ready(ChipSync sync, bool ext_clk) { return sync == ChipSync::kInternal || !ext_clk; }

Adxl355::Adxl355(std::unique_ptr<Device> dev, const Adxl355Config& cfg) : dev_(std::move(dev)), cfg_(cfg) {
  std::uint8_t range = 0;
  switch (cfg_.range_g) {
    case 2: range = kRange2g; break;
    case 4: range = kRange4g; break;
    case 8: range = kRange8g; break;
    default: throw std::runtime_error(dev_->name() + ": ADXL355 range must be 2, 4 or 8 g");
  }
  // Datasheet Table 1: 3.9 ug/LSB at +/-2 g, doubling with each range step.
  scale_ = kUgPerLsb2g * 1e-6 * kG * static_cast<double>(1 << (range - 1));
  if (!(cfg_.odr_hz > 0)) throw std::runtime_error(dev_->name() + ": ODR must be > 0");
  odr_code_ = static_cast<int>(std::lround(std::log2(kOdrMaxHz / cfg_.odr_hz)));
  odr_code_ = std::clamp(odr_code_, 0, 10);
  std::uint8_t sync = 0;
  try {
    sync = adxl355_sync_register(cfg_.sync, cfg_.ext_clk);
  } catch (const std::invalid_argument& e) {
    throw std::runtime_error(dev_->name() + ": " + e.what());
  }
  // Configuration table, written at start and re-checked while running (PX4 style).
  table_ = {
      {Reg::kFilter, static_cast<std::uint8_t>(odr_code_)},    // no high-pass, ODR_LPF
      {Reg::kRange, static_cast<std::uint8_t>(0x80 | range)},  // I2C high speed, INT active high
      {Reg::kFifoSamples, 0x60},                               // reset value
      {Reg::kIntMap, 0x00},    // nothing on INT1/INT2: with EXT_SYNC = 10, INT2 then carries DRDY
      {Reg::kSync, sync},      // EXT_SYNC and EXT_CLK (backend.sync, backend.ext_clk)
      {Reg::kPowerCtl, 0x00},  // measurement mode, temperature on (read_temperature)
  };
}

std::unique_ptr<Adxl355> Adxl355::probe(std::unique_ptr<Device> dev, const Adxl355Config& cfg) {
  std::uint8_t id[3] = {};
  dev->read_registers(u8(Reg::kDevIdAd), id);
  if (id[0] != kDevIdAdValue || id[1] != kDevIdMstValue || id[2] != kPartIdValue) {
    throw std::runtime_error(dev->name() + ": not an ADXL355: DEVID_AD/DEVID_MST/PARTID read " + reg_hex(id[0]) + " " +
                             reg_hex(id[1]) + " " + reg_hex(id[2]) + ", expected 0xAD 0x1D 0xED");
  }
  return std::unique_ptr<Adxl355>(new Adxl355(std::move(dev), cfg));
}

void Adxl355::write_table() {
  // Registers other than POWER_CTL may only be written in standby (datasheet, POWER_CTL).
  dev_->write_register(u8(Reg::kPowerCtl), kPowerStandby);
  for (const auto& [reg, value] : table_) dev_->write_register(u8(reg), value);
}

void Adxl355::configure() {
  dev_->write_register(u8(Reg::kReset), kResetCode);
  write_table();
}

bool Adxl355::verify_and_repair() {
  // DEVID_AD, DEVID_MST, PARTID, REVID, STATUS in one burst (0x00-0x04).
  std::uint8_t id[5] = {};
  dev_->read_registers(u8(Reg::kDevIdAd), id);
  if (id[0] != kDevIdAdValue || id[1] != kDevIdMstValue || id[2] != kPartIdValue || (id[4] & kStatusReservedMask)) {
    throw std::system_error(EIO, std::generic_category(),
                            dev_->name() + ": ADXL355 check: DEVID_AD/DEVID_MST/PARTID/STATUS read " + reg_hex(id[0]) +
                                " " + reg_hex(id[1]) + " " + reg_hex(id[2]) + " " + reg_hex(id[4]) +
                                ", expected 0xAD 0x1D 0xED and STATUS bits 7:5 clear (chip unplugged or bus fault)");
  }
  for (const auto& [reg, value] : table_) {
    if (dev_->read_register(u8(reg)) != value) {
      write_table();
      ++reconfigurations_;
      return true;
    }
  }
  return false;
}

bool Adxl355::read_sample(std::array<double, 3>& out) {
  try {
    std::uint8_t b[9];
    if (!cfg_.fifo) {
      dev_->read_registers(u8(Reg::kXData3), b);  // one burst: all three axes coherent
    } else {
      // FIFO_ENTRIES counts axis entries (3 per sample); read whole samples and keep the newest.
      const unsigned entries = dev_->read_register(u8(Reg::kFifoEntries)) & 0x7F;
      const unsigned samples = entries / 3;
      if (samples == 0) return false;
      for (unsigned k = 0; k < samples; ++k) {
        dev_->read_registers(u8(Reg::kFifoData), b);
        if ((b[2] & kFifoXMarker) == 0 || (b[2] & kFifoEmpty) || (b[8] & kFifoEmpty)) return false;  // out of step
      }
    }
    for (int i = 0; i < 3; ++i) out[static_cast<size_t>(i)] = decode_axis(b + 3 * i) * scale_;
    return true;
  } catch (const std::system_error&) {
    return false;
  }
}

bool Adxl355::read_temperature(double& celsius) {
  try {
    // TEMP2 and TEMP1 are not double-buffered (datasheet, "TEMP2"/"TEMP1"): a conversion
    // between the two bytes of a burst tears the value (a jump of ~30 degC when TEMP1 wraps).
    // Two equal bursts in a row are a value the chip held; three tries, then none this time.
    unsigned last = 0x10000;
    for (int k = 0; k < 3; ++k) {
      std::uint8_t b[2] = {};
      dev_->read_registers(u8(Reg::kTemp2), b);
      const unsigned raw = (static_cast<unsigned>(b[0] & 0x0F) << 8) | b[1];
      if (raw == last) {
        const double c = temperature_c(static_cast<double>(raw));
        // Outside the chip's rating with margin (-40..125 degC): a bus that reads 0x000 or
        // 0xFFF (no chip answering), not a temperature.
        if (!(c > kMinTemperatureC && c < kMaxTemperatureC)) return false;
        celsius = c;
        return true;
      }
      last = raw;
    }
    return false;
  } catch (const std::system_error&) {
    return false;
  }
}

}  // namespace hal
