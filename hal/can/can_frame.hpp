// CAN frame layout decoding, DBC-style: a signal is (start bit, length, byte order,
// signedness, scale, offset), value = raw * scale + offset.
//   little_endian ("Intel", DBC @1): start is the LSB; bit n is bit n%8 of byte n/8.
//   big_endian ("Motorola", DBC @0): start is the MSB in the same numbering, and the
//   signal continues towards less significant bits, wrapping from bit 0 of a byte to bit 7
//   of the next byte (the DBC "sawtooth").
// Threading: pure functions. Errors: validate() throws std::invalid_argument.
#pragma once

#include <array>
#include <cstdint>
#include <string>

namespace hal {

struct CanFrame {
  std::uint32_t id = 0;  // 11- or 29-bit identifier (no flag bits)
  bool extended = false;
  bool rtr = false;
  bool error = false;  // an error frame (CAN_ERR_FLAG); id holds the CAN_ERR_* class bits
  std::uint8_t dlc = 0;
  std::array<std::uint8_t, 8> data{};
};

struct CanSignal {
  int start = 0;
  int length = 16;
  bool little_endian = true;
  bool is_signed = true;
  double scale = 1.0;
  double offset = 0.0;
};

// Throws std::invalid_argument if the signal does not fit in `dlc` bytes.
void validate(const CanSignal& s, int dlc = 8);
std::uint64_t extract_raw(const CanSignal& s, const std::uint8_t* data);
double decode(const CanSignal& s, const std::uint8_t* data);
// The inverse (for simulated nodes and tests): writes round((v - offset) / scale).
void encode(const CanSignal& s, double value, std::uint8_t* data);

}  // namespace hal
