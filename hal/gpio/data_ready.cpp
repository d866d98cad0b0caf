#include "hal/gpio/data_ready.hpp"

#include "hal/gpio/gpiod_edges.hpp"

#include <stdexcept>
#include <system_error>

namespace hal {

DataReady::DataReady(const std::string& chip, unsigned line, const std::string& consumer)
    : name_(chip + " line " + std::to_string(line)) {
  try {
    edges_ = std::make_unique<GpiodEdges>(chip, line, consumer);
  } catch (const std::system_error& e) {
    throw std::system_error(e.code(), name_ + ": cannot request the data-ready line for rising edges");
  } catch (const std::exception& e) {
    throw std::runtime_error(name_ + ": cannot request the data-ready line: " + e.what());
  }
}

DataReady::~DataReady() = default;

bool DataReady::wait(std::chrono::nanoseconds timeout, std::int64_t& timestamp_ns) {
  try {
    if (!edges_->wait(timeout)) return false;
    // Edges that queued up while we were busy: keep the newest, count the others.
    std::int64_t newest = 0;
    missed_ += edges_->read(newest) - 1;
    while (edges_->wait(std::chrono::nanoseconds(0))) missed_ += edges_->read(newest);
    timestamp_ns = newest;
    return true;
  } catch (const std::system_error& e) {
    throw std::system_error(e.code(), name_ + ": reading the line event");
  }
}

}  // namespace hal
