// Raw recording: every incoming sample written to a log CSV in the core format
// (io/log_csv.hpp), with size-based rotation (PATH, PATH.1 ... PATH.max_files), on its
// own thread so no file write ever sits in the estimation path.
// Threading: offer() from the backend thread only; status() from any thread.
// Errors: the constructor throws std::system_error if the first file cannot be opened
// (a start-up error); a later write error (full disk, I/O error) stops the recording and
// is reported by status().error; samples keep flowing to the estimator regardless.
#pragma once

#include "daemon/fd.hpp"
#include "daemon/spsc_queue.hpp"
#include "hal/sample.hpp"

#include <atomic>
#include <cstdint>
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
  std::size_t queue_capacity = 8192;
};

struct RecorderStatus {
  enum class State { kRecording, kError, kStopped } state = State::kStopped;
  std::string path;
  std::uint64_t samples = 0;   // rows written
  std::uint64_t bytes = 0;     // bytes written, all files
  std::uint64_t rotations = 0;
  std::uint64_t dropped = 0;   // samples not recorded because the queue was full
  std::string error;           // set with kError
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
  void run(std::stop_token stop);
  void open_file();
  void rotate();
  bool flush();  // false after a write error (state becomes kError)
  void fail(const std::string& what, int err);

  RecorderOptions opt_;
  SpscQueue<hal::Sample> queue_;
  Fd fd_;
  std::string buf_;
  std::uint64_t file_bytes_ = 0;
  std::string error_;  // written once, before state_ becomes kError (release)
  std::atomic<int> state_{static_cast<int>(RecorderStatus::State::kRecording)};
  std::atomic<std::uint64_t> samples_{0}, bytes_{0}, rotations_{0}, dropped_{0};
  std::jthread thread_;
};

}  // namespace gfimu::daemon
