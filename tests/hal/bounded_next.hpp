// Test helpers for fault cases: Backend::next() on its own thread, bounded, so a backend
// that would block for days (a dead data-ready line, a 1e6 s jump in a log) fails the
// test instead of hanging it; and a counter lookup by name.
#pragma once

#include "hal/backend.hpp"

#include <catch2/catch.hpp>

#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <stop_token>
#include <string>
#include <thread>

struct BoundedNext {
  hal::NextResult result = hal::NextResult::kStopped;
  double seconds = 0;
  std::string error;  // what() of an exception next() threw, empty if none
};

// When next() has not returned within `limit` seconds, a stop is requested (every backend
// honours it within ~50 ms) and the result is kStopped; a backend that ignores the stop
// aborts the test binary with a message.
inline BoundedNext next_bounded(hal::Backend& b, hal::Sample& s, double limit) {
  BoundedNext out;
  std::atomic<bool> done{false};
  std::stop_source stop;
  const auto t0 = std::chrono::steady_clock::now();
  std::thread th([&] {
    try {
      out.result = b.next(s, stop.get_token());
    } catch (const std::exception& e) {
      out.error = e.what();
    }
    done = true;
  });
  while (!done && std::chrono::steady_clock::now() - t0 < std::chrono::duration<double>(limit)) {
    std::this_thread::sleep_for(std::chrono::milliseconds(2));
  }
  stop.request_stop();
  // A backend that does not honour the stop within a second is stuck inside next(): abort
  // with a message (the thread cannot be joined, nor abandoned safely).
  for (int k = 0; k < 500 && !done; ++k) std::this_thread::sleep_for(std::chrono::milliseconds(2));
  if (!done) {
    std::fprintf(stderr, "next_bounded: next() ignored the stop request for 1 s (a busy loop inside the backend)\n");
    std::abort();
  }
  th.join();
  out.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return out;
}

inline std::uint64_t backend_counter(const hal::Backend& b, const std::string& name) {
  for (const auto& [k, v] : b.counters()) {
    if (k == name) return v;
  }
  FAIL("the backend has no counter " << name);
  return 0;
}
