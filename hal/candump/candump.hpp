// candump log files (can-utils `candump -l`): one frame per line,
//   (1436509052.249713) can0 123#DEADBEEF
// with a 3-hex-digit standard id, an 8-hex-digit extended id (bit 0x20000000 marks an
// error frame), data as hex byte pairs (up to 8), or R for a remote frame. CAN FD lines
// (id##flags data) are refused. The candump backend replays such a log through the same
// epoch assembler as the SocketCAN backend, paced by the log's timestamps like replay,
// with replay's bound on waiting: a gap longer than max_wait_s of wall time is skipped
// (kSampleGapSkipped, counted in skipped_gaps; a step back restarts pacing, counted in
// backward_steps). With loop, a whole pass of the file that gives no epoch (no frame of a
// configured node, only comments or error frames) is an error naming the file, not a
// busy loop.
// Errors: CandumpError "FILE:LINE: reason"; the backend throws BackendError with it.
#pragma once

#include "hal/backend.hpp"
#include "hal/can/epoch_assembler.hpp"
#include "hal/log_limiter.hpp"

#include <atomic>
#include <cstdio>
#include <memory>
#include <stdexcept>
#include <string>
#include <string_view>

namespace hal {

class CandumpError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct CandumpRecord {
  double t = 0;
  std::string iface;
  CanFrame frame;
};

// Parses one line; throws CandumpError with "where:LINE: reason".
CandumpRecord parse_candump_line(std::string_view line, const std::string& where, std::uint64_t line_no);

struct CandumpOptions {
  std::string file;
  double speed = 1.0;  // 1 real time, k faster, 0 as fast as possible
  bool loop = false;
  double max_wait_s = 10.0;  // the longest wall-clock wait between two epochs (speed > 0)
};

class CandumpBackend final : public Backend {
 public:
  CandumpBackend(CandumpOptions opt, EpochAssembler assembler, std::size_t channels);
  ~CandumpBackend() override;

  std::string name() const override { return "candump"; }
  std::string source() const override { return opt_.file; }
  std::size_t channels() const override { return channels_; }
  bool paced() const override { return opt_.speed > 0; }
  TimeBase time_base() const override { return TimeBase::kLog; }  // the log's timestamps
  NextResult next(Sample& out, std::stop_token stop) override;
  std::vector<std::pair<std::string, std::uint64_t>> counters() const override;
  std::vector<NodeInfo> nodes() const override { return asm_.node_info(); }

 private:
  bool read_record(CandumpRecord& r);

  CandumpOptions opt_;
  EpochAssembler asm_;
  std::size_t channels_;
  std::FILE* f_ = nullptr;
  std::uint64_t line_ = 0;
  std::uint64_t seq_ = 0;
  bool started_ = false;
  bool have_first_ = false;
  double t0_ = 0, t_offset_ = 0, t_last_ = 0, t_first_ = 0;
  std::int64_t wall0_ns_ = 0;
  double t_prev_ = 0;              // t of the previous epoch delivered
  std::uint64_t pass_epochs_ = 0;  // epochs delivered in this pass of the file
  std::uint64_t pass_frames_ = 0;  // frames (data and error) parsed in this pass
  std::atomic<std::uint64_t> dropped_{0}, missing_{0}, unknown_{0}, error_frames_{0}, skipped_gaps_{0},
      backward_steps_{0};
  LogLimiter gap_log_{3, 10'000'000'000};
};

}  // namespace hal
