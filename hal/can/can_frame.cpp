#include "hal/can/can_frame.hpp"

#include <cmath>
#include <stdexcept>

namespace hal {

namespace {
// The bit positions of a signal from its most to its least significant bit.
template <typename F>
void for_each_bit(const CanSignal& s, F&& f) {
  if (s.little_endian) {
    for (int k = s.length - 1; k >= 0; --k) f(s.start + k, k);
  } else {
    int b = s.start;
    for (int k = s.length - 1; k >= 0; --k) {
      f(b, k);
      b = (b % 8 == 0) ? b + 15 : b - 1;  // next less significant bit, DBC sawtooth
    }
  }
}
}  // namespace

void validate(const CanSignal& s, int dlc) {
  if (s.length < 1 || s.length > 64) throw std::invalid_argument("length must be 1..64 bits");
  if (s.start < 0 || s.start > 63) throw std::invalid_argument("start bit must be 0..63");
  if (!(s.scale != 0.0) || !std::isfinite(s.scale) || !std::isfinite(s.offset)) {
    throw std::invalid_argument("scale must be finite and non-zero, offset finite");
  }
  bool fits = true;
  for_each_bit(s, [&](int bit, int) { fits = fits && bit >= 0 && bit < dlc * 8; });
  if (!fits) throw std::invalid_argument("signal does not fit in " + std::to_string(dlc) + " data bytes");
}

std::uint64_t extract_raw(const CanSignal& s, const std::uint8_t* data) {
  std::uint64_t raw = 0;
  for_each_bit(s, [&](int bit, int k) {
    if ((data[bit / 8] >> (bit % 8)) & 1u) raw |= std::uint64_t{1} << k;
  });
  return raw;
}

double decode(const CanSignal& s, const std::uint8_t* data) {
  const std::uint64_t raw = extract_raw(s, data);
  double v = 0;
  if (s.is_signed) {
    // Two's complement: extend the sign bit over the upper bits (raw - 2^length would
    // overflow int64 for a 63-bit signal; found by fuzz-can_frame).
    const bool negative = s.length < 64 && ((raw >> (s.length - 1)) & 1u);
    const std::uint64_t ext = negative ? raw | (~std::uint64_t{0} << s.length) : raw;
    v = static_cast<double>(static_cast<std::int64_t>(ext));
  } else {
    v = static_cast<double>(raw);
  }
  return v * s.scale + s.offset;
}

void encode(const CanSignal& s, double value, std::uint8_t* data) {
  const auto raw = static_cast<std::uint64_t>(std::llround((value - s.offset) / s.scale));
  for_each_bit(s, [&](int bit, int k) {
    const auto mask = static_cast<std::uint8_t>(1u << (bit % 8));
    if ((raw >> k) & 1u) {
      data[bit / 8] |= mask;
    } else {
      data[bit / 8] &= static_cast<std::uint8_t>(~mask);
    }
  });
}

}  // namespace hal
