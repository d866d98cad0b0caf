// A data-ready line: the interface (DataReadyLine, so a test can hand the chip backend a
// fake line) and its libgpiod implementation, DataReady: the line is requested for
// rising-edge events and the kernel's event timestamp is the sample time (STYLE: take
// timestamps from the kernel, not after the read). Which libgpiod API (1.6 or 2.x) it is
// built on is private to hal/gpio/ (gpiod_edges.hpp).
// Threading: one owner thread. Errors: the constructor throws naming chip and line;
// wait() returns false on timeout and throws std::system_error on a read failure.
#pragma once

#include <chrono>
#include <cstdint>
#include <memory>
#include <string>

namespace hal {

class DataReadyLine {
 public:
  virtual ~DataReadyLine() = default;
  // Waits up to `timeout` (0: only looks) for a rising edge; on success stores the edge's
  // timestamp (CLOCK_MONOTONIC, ns) and drains any further queued edges (counted as missed).
  virtual bool wait(std::chrono::nanoseconds timeout, std::int64_t& timestamp_ns) = 0;
  virtual std::uint64_t missed() const = 0;
  // "CHIP line N", for messages.
  virtual const std::string& name() const = 0;
};

class GpiodEdges;

class DataReady final : public DataReadyLine {
 public:
  // `chip`: a path (/dev/gpiochip0), a name (gpiochip0), a number (0) or a label, as
  // libgpiod 1.6's lookup takes it; `line`: the offset on that chip.
  DataReady(const std::string& chip, unsigned line, const std::string& consumer = "gfimud");
  ~DataReady() override;
  DataReady(const DataReady&) = delete;
  DataReady& operator=(const DataReady&) = delete;

  bool wait(std::chrono::nanoseconds timeout, std::int64_t& timestamp_ns) override;
  std::uint64_t missed() const override { return missed_; }
  const std::string& name() const override { return name_; }

 private:
  std::string name_;
  std::unique_ptr<GpiodEdges> edges_;
  std::uint64_t missed_ = 0;
};

}  // namespace hal
