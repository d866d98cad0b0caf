// ADXL355 register map (Analog Devices ADXL354/ADXL355 datasheet, Rev. B, "Register Map").
#pragma once

#include <cstdint>

namespace hal::adxl355 {

enum class Reg : std::uint8_t {
  kDevIdAd = 0x00,   // 0xAD
  kDevIdMst = 0x01,  // 0x1D
  kPartId = 0x02,    // 0xED
  kRevId = 0x03,
  kStatus = 0x04,
  kFifoEntries = 0x05,
  kTemp2 = 0x06,
  kTemp1 = 0x07,
  kXData3 = 0x08,  // XDATA3..ZDATA1: 0x08-0x10, 20-bit two's complement, left-justified
  kFifoData = 0x11,
  kOffsetXH = 0x1E,
  kActEnable = 0x24,
  kFilter = 0x28,  // HPF_CORNER[6:4], ODR_LPF[3:0]
  kFifoSamples = 0x29,
  kIntMap = 0x2A,
  kSync = 0x2B,
  kRange = 0x2C,     // I2C_HS[7], INT_POL[6], RANGE[1:0]
  kPowerCtl = 0x2D,  // DRDY_OFF[2], TEMP_OFF[1], STANDBY[0]
  kSelfTest = 0x2E,
  kReset = 0x2F,  // write 0x52 for a software reset
};

inline constexpr std::uint8_t kDevIdAdValue = 0xAD;
inline constexpr std::uint8_t kDevIdMstValue = 0x1D;
inline constexpr std::uint8_t kPartIdValue = 0xED;
inline constexpr std::uint8_t kResetCode = 0x52;

// STATUS bits.
inline constexpr std::uint8_t kStatusDataRdy = 0x01;
inline constexpr std::uint8_t kStatusFifoFull = 0x02;
inline constexpr std::uint8_t kStatusFifoOvr = 0x04;
// Bits 7:5 of STATUS are reserved (datasheet, "STATUS" register): a STATUS with any of them
// set did not come from the chip (MISO floating high reads 0xFF).
inline constexpr std::uint8_t kStatusReservedMask = 0xE0;
// POWER_CTL bits.
inline constexpr std::uint8_t kPowerStandby = 0x01;
inline constexpr std::uint8_t kPowerTempOff = 0x02;
// SYNC bits (datasheet, "External synchronization and interpolation", Table 12).
inline constexpr std::uint8_t kSyncExtSyncMask = 0x03;   // EXT_SYNC[1:0]
inline constexpr std::uint8_t kSyncInternal = 0x00;      // 00: internal synchronisation
inline constexpr std::uint8_t kSyncExternal = 0x01;      // 01: external sync, no interpolation (needs EXT_CLK)
inline constexpr std::uint8_t kSyncInterpolated = 0x02;  // 10: external sync, interpolation filter
inline constexpr std::uint8_t kSyncExtClk = 0x04;        // EXT_CLK: the clock comes in on INT2
// RANGE field values and the scale factor per LSB (datasheet Table 1: 3.9, 7.8, 15.6 ug/LSB).
inline constexpr std::uint8_t kRange2g = 0x01;
inline constexpr std::uint8_t kRange4g = 0x02;
inline constexpr std::uint8_t kRange8g = 0x03;
inline constexpr double kUgPerLsb2g = 3.9;
// FIFO_DATA: each 3-byte entry ends in bit 0 "x-axis marker" and bit 1 "empty indicator"
// (datasheet, "FIFO_DATA").
inline constexpr std::uint8_t kFifoXMarker = 0x01;
inline constexpr std::uint8_t kFifoEmpty = 0x02;

// TEMP2 (bits 3:0: bits 11:8) and TEMP1 (bits 7:0): the 12-bit temperature, unsigned;
// 1885 LSB at 25 degC, -9.05 LSB/degC (datasheet Table 1, "Temperature sensor"). The two
// registers are not double-buffered: a conversion between their reads tears the value.
inline constexpr double kTempLsbAt25C = 1885.0;
inline constexpr double kTempLsbPerC = -9.05;
inline constexpr double temperature_c(double code) { return 25.0 + (code - kTempLsbAt25C) / kTempLsbPerC; }

// ODR_LPF codes of the FILTER register: ODR = 4000 Hz / 2^code, code 0..10.
inline constexpr double kOdrMaxHz = 4000.0;

// I2C addresses (ASEL pin low / high).
inline constexpr std::uint16_t kI2cAddrLow = 0x1D;
inline constexpr std::uint16_t kI2cAddrHigh = 0x53;

// The 20-bit two's-complement value of one axis from its 3 data bytes (DATA3 = bits 19:12,
// DATA2 = bits 11:4, DATA1 bits 7:4 = bits 3:0).
inline std::int32_t decode_axis(const std::uint8_t* b) {
  const std::uint32_t raw = (static_cast<std::uint32_t>(b[0]) << 12) | (static_cast<std::uint32_t>(b[1]) << 4) |
                            (static_cast<std::uint32_t>(b[2]) >> 4);
  return (raw & 0x80000u) ? static_cast<std::int32_t>(raw) - (1 << 20) : static_cast<std::int32_t>(raw);
}

}  // namespace hal::adxl355
