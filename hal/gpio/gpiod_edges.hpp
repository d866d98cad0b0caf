// The seam between DataReady and one libgpiod API: gpiod_edges_v1.cpp (libgpiod 1.6, the
// C++ bindings' gpiod::line) or gpiod_edges_v2.cpp (libgpiod 2.x, gpiod::line_request),
// chosen by hal/CMakeLists.txt from the libgpiodcxx version (GFIMU_GPIOD_V2 for 2.x). Both
// request one line as an input for rising edges only, with CLOCK_MONOTONIC event stamps.
// Errors: any exception of libgpiod or std (DataReady adds the chip and line to it).
#pragma once

#include <chrono>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>

namespace hal {

class GpiodEdges {
 public:
  // Opens `chip` (path, name, number or label) and requests line `line` for rising edges.
  GpiodEdges(const std::string& chip, unsigned line, const std::string& consumer);
  ~GpiodEdges();
  GpiodEdges(const GpiodEdges&) = delete;
  GpiodEdges& operator=(const GpiodEdges&) = delete;

  // True when an edge is queued within `timeout` (0: only looks).
  bool wait(std::chrono::nanoseconds timeout);
  // Reads queued edges, at least one (blocks until there is one): returns how many it
  // read and stores the newest one's timestamp (CLOCK_MONOTONIC, ns).
  std::size_t read(std::int64_t& newest_ns);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace hal
