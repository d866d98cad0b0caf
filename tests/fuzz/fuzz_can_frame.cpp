// libFuzzer target: the CAN frame decoder and epoch assembler. The input chooses a signal
// layout (validated first, as the config loader does) and a stream of frames with
// receive times; the assembler must never read out of bounds nor yield a stale or
// non-finite value.
#include "hal/can/can_frame.hpp"
#include "hal/can/epoch_assembler.hpp"

#include <cmath>
#include <cstring>
#include <stdexcept>

namespace {
struct Reader {
  const std::uint8_t* p;
  std::size_t n;
  std::uint8_t byte() {
    if (n == 0) return 0;
    --n;
    return *p++;
  }
};
}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  Reader in{data, size};
  hal::CanSignal sig;
  sig.start = in.byte() % 72;
  sig.length = 1 + in.byte() % 64;
  const std::uint8_t mode = in.byte();
  sig.little_endian = mode & 1;
  sig.is_signed = mode & 2;
  sig.scale = (mode & 4) ? 0.001 : 1.0;
  sig.offset = (mode & 8) ? -3.5 : 0.0;
  const bool with_counter = mode & 16;
  try {
    hal::validate(sig, 8);
  } catch (const std::invalid_argument&) {
    return 0;
  }
  std::uint8_t probe[8];
  for (auto& b : probe) b = in.byte();
  if (!std::isfinite(hal::decode(sig, probe))) __builtin_trap();

  // Two nodes, one channel each; optional counter in the last byte.
  std::vector<hal::CanNode> nodes(2);
  hal::CanSignal counter{56, 8, true, false, 1.0, 0.0};
  for (int k = 0; k < 2; ++k) {
    nodes[static_cast<std::size_t>(k)].id = 0x100u + static_cast<std::uint32_t>(k);
    nodes[static_cast<std::size_t>(k)].channels.push_back({k, k ? -1.0 : 1.0, sig});
    if (with_counter && sig.start + sig.length <= 56) nodes[static_cast<std::size_t>(k)].counter = counter;
  }
  hal::EpochAssembler a(nodes, 2, 5'000'000);
  std::int64_t t = 0;
  while (in.n > 0) {
    hal::CanFrame f;
    const std::uint8_t h = in.byte();
    f.id = (h & 0x80) ? in.byte() : 0x100u + (h & 1u);
    f.dlc = static_cast<std::uint8_t>(in.byte() % 9);
    f.rtr = h & 0x40;
    f.error = h & 0x20;
    for (std::size_t i = 0; i < f.dlc; ++i) f.data[i] = in.byte();
    t += in.byte() * 100'000;
    if (h & 0x10) a.expire(t);
    if (const hal::Epoch* e = a.feed(f, t)) {
      if (e->y.size() != 2) __builtin_trap();
      for (double v : e->y)
        if (!std::isfinite(v)) __builtin_trap();
    }
  }
  return 0;
}
