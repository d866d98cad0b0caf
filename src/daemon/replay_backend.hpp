// Replay backend: a log CSV (the core format, io/log_csv.hpp) delivered as if it came
// from a sensor, paced by the log's own timestamps. The log's delay_<sensor> columns, the
// offsets a backend measured when it was recorded, become Sample::offset (0 without). It
// lives with the daemon, not in hal/, because it reads io's log format and hal depends on
// nothing above it.
//   speed 1: real time; speed k: k times faster; speed 0: as fast as the consumer takes.
//   loop: at the end of the file start again; t keeps increasing (each pass adds the
//   file's duration plus one median sample period) so the estimator sees no time fault.
//   A step in t that would hold a paced replay for more than max_wait_s of wall time (a
//   clock jump in the recording, two recordings joined) is not waited out: the row is
//   delivered at once with its own t (the estimator sees the gap and re-initialises),
//   flagged kSampleGapSkipped and counted (skipped_gaps); pacing restarts from it. A step
//   backwards restarts pacing from that row too (backward_steps), so the rest of the file
//   is not delivered at full speed.
// Threading and errors: see backend.hpp; a malformed row throws BackendError carrying
// the LogError text "FILE:LINE: column 'NAME': reason".
#pragma once

#include "hal/backend.hpp"
#include "hal/log_limiter.hpp"

#include <atomic>
#include <chrono>
#include <memory>
#include <string>
#include <vector>

namespace gfimu {
class LogReader;
struct LogRow;
}  // namespace gfimu

namespace gfimu::daemon {

struct ReplayOptions {
  std::string file;
  std::vector<std::string> channels;  // column names, in model order
  double speed = 1.0;
  bool loop = false;
  double max_wait_s = 10.0;  // the longest wall-clock wait between two rows (speed > 0)
};

class ReplayBackend final : public hal::Backend {
 public:
  explicit ReplayBackend(ReplayOptions opt);
  ~ReplayBackend() override;

  std::string name() const override { return "replay"; }
  std::string source() const override { return opt_.file; }
  std::size_t channels() const override { return opt_.channels.size(); }
  bool paced() const override { return opt_.speed > 0.0; }
  hal::TimeBase time_base() const override { return hal::TimeBase::kLog; }  // the log's t
  hal::NextResult next(hal::Sample& out, std::stop_token stop) override;
  std::vector<std::pair<std::string, std::uint64_t>> counters() const override;
  bool measures_offsets() const override;

 private:
  bool read_row();
  // Sleeps until the monotonic time `due_ns`; false when stop was requested.
  static bool sleep_until(std::int64_t due_ns, const std::stop_token& stop);

  ReplayOptions opt_;
  std::unique_ptr<LogReader> reader_;
  std::unique_ptr<LogRow> row_;
  std::uint64_t seq_ = 0;
  bool started_ = false;
  bool looped_ = false;
  double t_first_ = 0.0;       // the file's first t
  double t_last_ = 0.0;        // the last t read in this pass
  double t_offset_ = 0.0;      // added to t after each loop
  double period_ = 0.0;        // median-ish sample period (first intervals) for the loop gap
  std::int64_t wall0_ns_ = 0;  // monotonic time of the sample pacing is anchored on
  double t0_ = 0.0;            // (offset) t of that sample
  double t_prev_ = 0.0;        // (offset) t of the previous delivered sample
  std::atomic<std::uint64_t> skipped_gaps_{0}, backward_steps_{0};
  hal::LogLimiter gap_log_{3, 10'000'000'000};
};

}  // namespace gfimu::daemon
