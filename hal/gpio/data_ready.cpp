#include "hal/gpio/data_ready.hpp"

#include <gpiod.hpp>

#include <system_error>

namespace hal {

DataReady::DataReady(const std::string& chip, unsigned line, const std::string& consumer)
    : name_(chip + " line " + std::to_string(line)) {
  try {
    chip_ = std::make_unique<gpiod::chip>(chip, gpiod::chip::OPEN_LOOKUP);
    line_ = std::make_unique<gpiod::line>(chip_->get_line(line));
    line_->request({consumer, gpiod::line_request::EVENT_RISING_EDGE, 0});
  } catch (const std::system_error& e) {
    throw std::system_error(e.code(), name_ + ": cannot request the data-ready line for rising edges");
  } catch (const std::exception& e) {
    throw std::runtime_error(name_ + ": cannot request the data-ready line: " + e.what());
  }
}

DataReady::~DataReady() = default;

bool DataReady::wait(std::chrono::nanoseconds timeout, std::int64_t& timestamp_ns) {
  try {
    if (!line_->event_wait(timeout)) return false;
    auto ev = line_->event_read();
    // Edges that queued up while we were busy: keep the newest, count the others.
    while (line_->event_wait(std::chrono::nanoseconds(0))) {
      ev = line_->event_read();
      ++missed_;
    }
    timestamp_ns = ev.timestamp.count();
    return true;
  } catch (const std::system_error& e) {
    throw std::system_error(e.code(), name_ + ": reading the line event");
  }
}

}  // namespace hal
