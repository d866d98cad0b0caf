// Replay backend: a log CSV (the core format, io/log_csv.hpp) delivered as if it came
// from a sensor, paced by the log's own timestamps.
//   speed 1: real time; speed k: k times faster; speed 0: as fast as the consumer takes.
//   loop: at the end of the file start again; t keeps increasing (each pass adds the
//   file's duration plus one median sample period) so the estimator sees no time fault.
// Threading and errors: see backend.hpp; a malformed row throws BackendError carrying
// the LogError text "FILE:LINE: column 'NAME': reason".
#pragma once

#include "hal/backend.hpp"

#include <chrono>
#include <memory>
#include <string>
#include <vector>

namespace gfimu {
class LogReader;
struct LogRow;
}  // namespace gfimu

namespace hal {

struct ReplayOptions {
  std::string file;
  std::vector<std::string> channels;  // column names, in model order
  double speed = 1.0;
  bool loop = false;
};

class ReplayBackend final : public Backend {
 public:
  explicit ReplayBackend(ReplayOptions opt);
  ~ReplayBackend() override;

  std::string name() const override { return "replay"; }
  std::string source() const override { return opt_.file; }
  std::size_t channels() const override { return opt_.channels.size(); }
  bool paced() const override { return opt_.speed > 0.0; }
  NextResult next(Sample& out, std::stop_token stop) override;

 private:
  bool read_row();
  // Sleeps until the monotonic time `due_ns`; false when stop was requested.
  static bool sleep_until(std::int64_t due_ns, const std::stop_token& stop);

  ReplayOptions opt_;
  std::unique_ptr<gfimu::LogReader> reader_;
  std::unique_ptr<gfimu::LogRow> row_;
  std::uint64_t seq_ = 0;
  bool started_ = false;
  bool looped_ = false;
  double t_first_ = 0.0;   // the file's first t
  double t_last_ = 0.0;    // the last t read in this pass
  double t_offset_ = 0.0;  // added to t after each loop
  double period_ = 0.0;    // median-ish sample period (first intervals) for the loop gap
  std::int64_t wall0_ns_ = 0;  // monotonic time of the first delivered sample
  double t0_ = 0.0;            // (offset) t of the first delivered sample
};

}  // namespace hal
