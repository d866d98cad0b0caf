// Raw recording: every incoming sample written to a log CSV in the core format
// (io/log_csv.hpp), with size-based rotation (PATH, PATH.1 ... PATH.max_files), on its
// own thread so no file write ever sits in the estimation path. When the backend measures
// offsets (hal::Backend::measures_offsets), every file has delay_<sensor> columns with
// them, as the estimator uses them (estimation/aligner.hpp), so that a replay of the
// recording gives the daemon's states. A backend that reads its chips' temperatures adds
// temp_<chip> columns (degC), which the log reader ignores.
// Threading: offer() from the backend thread only; status() from any thread.
// Errors: the constructor throws std::runtime_error if the first file cannot be opened or
// PATH is a symbolic link (a start-up error; PATH is opened with O_NOFOLLOW at every
// rotation too). A full disk (ENOSPC, EDQUOT) suspends the recording (state kDiskFull):
// the file keeps whole rows only (a row cut by the error is truncated off again), the
// rows that could not be written are counted, and one row is tried again every second, so
// the recording resumes by itself once space returns. Any other write error (EIO, a
// folder removed) stops it for good (kError). Either way samples keep flowing to the
// estimator.
#pragma once

#include "base/fd.hpp"
#include "daemon/spsc_queue.hpp"
#include "hal/sample.hpp"

#include <atomic>
#include <chrono>
#include <cstdint>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

namespace gfimu::daemon {

struct RecorderOptions {
  std::string path;
  std::uint64_t max_bytes = 64ull << 20;
  int max_files = 8;
  std::vector<std::string> names;  // sensor column names
  std::string origin;              // written into the provenance comment
  bool offsets = false;            // delay_<sensor> columns with each sample's offsets
  // Node names (hal::Backend::nodes()) for temp_<node> columns: each sample's
  // Sample::temperature of node k in degC, an empty field while unknown. Empty: none.
  std::vector<std::string> temperatures;
  std::size_t queue_capacity = 8192;
  std::chrono::milliseconds retry{1000};  // while the disk is full, one row is tried this often
  // Each write's space is reserved first (fallocate): on a full disk nothing of a row reaches
  // the file, so a reader never sees a partial one. false: write and cut back to the last
  // whole row, what file systems without fallocate get (tests choose it to reach that path).
  bool reserve = true;
};

struct RecorderStatus {
  enum class State { kRecording, kDiskFull, kError, kStopped } state = State::kStopped;
  std::string path;
  std::uint64_t samples = 0;  // rows written (whole rows in the files)
  std::uint64_t bytes = 0;    // bytes written, all files
  std::uint64_t rotations = 0;
  std::uint64_t dropped = 0;            // samples not recorded because the queue was full
  std::uint64_t disk_full_dropped = 0;  // samples not recorded because the disk was full
  std::uint64_t disk_full_events = 0;   // times the recording was suspended by a full disk
  std::string error;                    // with kError, and with kDiskFull (the ENOSPC text)
};

class Recorder {
 public:
  explicit Recorder(RecorderOptions opt);
  ~Recorder();
  Recorder(const Recorder&) = delete;
  Recorder& operator=(const Recorder&) = delete;

  // Never blocks: a full queue drops the sample and counts it.
  void offer(const hal::Sample& s) noexcept;
  RecorderStatus status() const;

 private:
  using Clock = std::chrono::steady_clock;
  void run(std::stop_token stop);
  bool open_file();  // false: the recording is suspended (full disk) or failed
  void rotate();
  bool flush();   // false after a write error that ends the recording (state kError)
  int reserve();  // 0, or the errno of a full disk
  void reset_buffer();
  void suspend(int err);
  void fail(const std::string& what, int err);
  int state() const { return state_.load(std::memory_order_acquire); }
  void set_error(std::string e);

  RecorderOptions opt_;
  SpscQueue<hal::Sample> queue_;
  Fd fd_;
  std::string header_;  // provenance comment and column line, at the start of each file
  std::uint64_t header_lines_ = 0;
  std::string buf_;  // whole rows not yet written (after header_ while the file is empty)
  std::uint64_t buf_rows_ = 0;
  std::uint64_t file_bytes_ = 0;  // whole rows (and the header) in the current file
  Clock::time_point retry_at_{};
  bool started_ = false;  // the constructor is done: the first file was opened
  bool reserve_ = true;   // fallocate works on this file
  mutable std::mutex error_mutex_;
  std::string error_;  // guarded by error_mutex_
  std::atomic<int> state_{static_cast<int>(RecorderStatus::State::kRecording)};
  std::atomic<std::uint64_t> samples_{0}, bytes_{0}, rotations_{0}, dropped_{0};
  std::atomic<std::uint64_t> disk_full_dropped_{0}, disk_full_events_{0};
  std::jthread thread_;
};

}  // namespace gfimu::daemon
