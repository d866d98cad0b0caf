// libgpiod 2.x (Debian trixie, Raspberry Pi OS): a gpiod::line_request for one input line
// with rising-edge detection and the CLOCK_MONOTONIC event clock, read through an
// edge_event_buffer allocated once. libgpiod 2 opens chips by path only, so the chip is
// looked up here the way libgpiod 1.6's OPEN_LOOKUP did: a path, a number (0 is
// /dev/gpiochip0), a name under /dev, or a chip label.
#include "hal/gpio/gpiod_edges.hpp"

#if !defined(GFIMU_GPIOD_V2)
#error "gpiod_edges_v2.cpp is the libgpiod 2.x implementation; build it with GFIMU_GPIOD_V2"
#endif

#include <gpiod.hpp>

#include <algorithm>
#include <cerrno>
#include <filesystem>
#include <system_error>
#include <vector>

namespace hal {
namespace {

// Up to this many queued edges are read per read() call; more are read by the next one.
constexpr std::size_t kEventBatch = 16;

bool is_chip(const std::filesystem::path& p) {
  std::error_code ec;
  return std::filesystem::exists(p, ec) && gpiod::is_gpiochip_device(p);
}

std::filesystem::path find_chip(const std::string& chip) {
  if (chip.find('/') != std::string::npos) return chip;
  if (!chip.empty() && std::all_of(chip.begin(), chip.end(), [](char c) { return c >= '0' && c <= '9'; }))
    return "/dev/gpiochip" + chip;
  const std::filesystem::path by_name = std::filesystem::path("/dev") / chip;
  if (is_chip(by_name)) return by_name;
  std::vector<std::filesystem::path> chips;
  std::error_code ec;
  for (const auto& e : std::filesystem::directory_iterator("/dev", ec))
    if (e.path().filename().string().rfind("gpiochip", 0) == 0 && is_chip(e.path())) chips.push_back(e.path());
  std::sort(chips.begin(), chips.end());
  for (const auto& p : chips)
    if (gpiod::chip(p).get_info().label() == chip) return p;
  throw std::system_error(ENOENT, std::generic_category(), "no GPIO chip with that path, number, name or label");
}

}  // namespace

struct GpiodEdges::Impl {
  explicit Impl(gpiod::line_request r) : request(std::move(r)) {}
  gpiod::line_request request;
  gpiod::edge_event_buffer events{kEventBatch};
};

GpiodEdges::GpiodEdges(const std::string& chip, unsigned line, const std::string& consumer) {
  gpiod::line_settings settings;
  settings.set_direction(gpiod::line::direction::INPUT)
      .set_edge_detection(gpiod::line::edge::RISING)
      .set_event_clock(gpiod::line::clock::MONOTONIC);
  // The request holds its own file descriptor: the chip may close once it is made.
  impl_ = std::make_unique<Impl>(gpiod::chip(find_chip(chip))
                                     .prepare_request()
                                     .set_consumer(consumer)
                                     .add_line_settings(gpiod::line::offset(line), settings)
                                     .do_request());
}

GpiodEdges::~GpiodEdges() = default;

bool GpiodEdges::wait(std::chrono::nanoseconds timeout) { return impl_->request.wait_edge_events(timeout); }

std::size_t GpiodEdges::read(std::int64_t& newest_ns) {
  const std::size_t n = impl_->request.read_edge_events(impl_->events, kEventBatch);
  if (n == 0) throw std::system_error(EIO, std::generic_category(), "no edge event to read");
  newest_ns = static_cast<std::int64_t>(impl_->events.get_event(static_cast<unsigned>(n - 1)).timestamp_ns().ns());
  return n;
}

}  // namespace hal
