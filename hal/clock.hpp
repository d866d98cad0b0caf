// Clock readings in nanoseconds for the backends' pacing and receive times.
// Threading: reentrant. Errors: none.
#pragma once

#include <time.h>

#include <cstdint>

namespace hal {

inline std::int64_t clock_ns(clockid_t c) {
  timespec ts;
  ::clock_gettime(c, &ts);
  return static_cast<std::int64_t>(ts.tv_sec) * 1'000'000'000 + ts.tv_nsec;
}
inline std::int64_t mono_ns() { return clock_ns(CLOCK_MONOTONIC); }

}  // namespace hal
