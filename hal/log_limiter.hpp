// Rate limit for one kind of log line, so that a fault which repeats thousands of times a
// second (a CAN error-frame storm, a chip that keeps failing its check) is counted in full
// but cannot flood the journal: a burst of lines, then at most one per interval; each line
// let through says how many were left out before it.
// Threading: one owner thread. Errors: none.
#pragma once

#include <algorithm>
#include <cstdint>
#include <utility>

namespace hal {

class LogLimiter {
 public:
  LogLimiter(int burst, std::int64_t interval_ns) : burst_(burst), interval_ns_(interval_ns), tokens_(burst) {}

  // True when a line may be logged at monotonic time now_ns; false counts it as left out.
  bool allow(std::int64_t now_ns) {
    if (tokens_ < burst_) {
      const std::int64_t refill = (now_ns - last_ns_) / interval_ns_;
      if (refill > 0) {
        tokens_ = static_cast<int>(std::min<std::int64_t>(burst_, tokens_ + refill));
        last_ns_ += refill * interval_ns_;
      }
    }
    if (tokens_ == 0) {
      ++left_out_;
      return false;
    }
    if (tokens_ == burst_) last_ns_ = now_ns;  // refilling starts when a full bucket is first drawn on
    --tokens_;
    return true;
  }
  // True right after allow() let the last line of a burst through: say that further ones
  // are left out for now.
  bool exhausted() const { return tokens_ == 0; }
  // Lines left out since the last call (then 0): the next line logged says it.
  std::uint64_t take_left_out() { return std::exchange(left_out_, 0); }

 private:
  int burst_;
  std::int64_t interval_ns_;
  int tokens_;
  std::int64_t last_ns_ = 0;
  std::uint64_t left_out_ = 0;
};

}  // namespace hal
