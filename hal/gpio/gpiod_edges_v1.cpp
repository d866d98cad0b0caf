// libgpiod 1.6 (Debian bookworm): gpiod::chip opened with OPEN_LOOKUP, one gpiod::line
// requested as EVENT_RISING_EDGE; events are read one at a time (no allocation).
#include "hal/gpio/gpiod_edges.hpp"

#if defined(GFIMU_GPIOD_V2)
#error "gpiod_edges_v1.cpp is the libgpiod 1.6 implementation; GFIMU_GPIOD_V2 builds gpiod_edges_v2.cpp"
#endif

#include <gpiod.hpp>

namespace hal {

struct GpiodEdges::Impl {
  gpiod::chip chip;
  gpiod::line line;
};

GpiodEdges::GpiodEdges(const std::string& chip, unsigned line, const std::string& consumer)
    : impl_(std::make_unique<Impl>()) {
  impl_->chip.open(chip, gpiod::chip::OPEN_LOOKUP);
  impl_->line = impl_->chip.get_line(line);
  impl_->line.request({consumer, gpiod::line_request::EVENT_RISING_EDGE, 0});
}

GpiodEdges::~GpiodEdges() = default;

bool GpiodEdges::wait(std::chrono::nanoseconds timeout) { return impl_->line.event_wait(timeout); }

std::size_t GpiodEdges::read(std::int64_t& newest_ns) {
  newest_ns = impl_->line.event_read().timestamp.count();
  return 1;
}

}  // namespace hal
