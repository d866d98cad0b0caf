// A data-ready line through libgpiod 1.6 (C++ bindings): the line is requested for
// rising-edge events and the kernel's event timestamp is the sample time (STYLE: take
// timestamps from the kernel, not after the read).
// Threading: one owner thread. Errors: the constructor throws naming chip and line;
// wait() returns false on timeout and throws std::system_error on a read failure.
#pragma once

#include <chrono>
#include <cstdint>
#include <memory>
#include <string>

namespace gpiod {
class chip;
class line;
}  // namespace gpiod

namespace hal {

class DataReady {
 public:
  DataReady(const std::string& chip, unsigned line, const std::string& consumer = "gfimud");
  ~DataReady();
  DataReady(const DataReady&) = delete;
  DataReady& operator=(const DataReady&) = delete;

  // Waits up to `timeout` for a rising edge; on success stores the event's kernel
  // timestamp (CLOCK_MONOTONIC, ns) and drains any further queued edges (counted as missed).
  bool wait(std::chrono::nanoseconds timeout, std::int64_t& timestamp_ns);
  std::uint64_t missed() const { return missed_; }
  const std::string& name() const { return name_; }

 private:
  std::string name_;
  std::unique_ptr<gpiod::chip> chip_;
  std::unique_ptr<gpiod::line> line_;
  std::uint64_t missed_ = 0;
};

}  // namespace hal
