#include "daemon/recorder.hpp"

#include "estimation/aligner.hpp"
#include "io/log_csv.hpp"

#include <fcntl.h>
#include <pthread.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <stdexcept>

namespace gfimu::daemon {

namespace {
constexpr std::size_t kFlushBytes = 64 * 1024;  // one write() per this much data
constexpr auto kIdle = std::chrono::milliseconds(20);
constexpr int kRecording = static_cast<int>(RecorderStatus::State::kRecording);
constexpr int kDiskFull = static_cast<int>(RecorderStatus::State::kDiskFull);
constexpr int kError = static_cast<int>(RecorderStatus::State::kError);

// Errors that mean "no space now" (a full file system or a full quota): worth a retry.
bool disk_full(int err) { return err == ENOSPC || err == EDQUOT; }
}  // namespace

Recorder::Recorder(RecorderOptions opt) : opt_(std::move(opt)), queue_(opt_.queue_capacity) {
  header_ = "# gfimud raw recording (core log format): " + opt_.origin + "\nt";
  for (const auto& n : opt_.names) {
    header_.push_back(',');
    header_ += n;
  }
  for (std::size_t i = 0; opt_.offsets && i < opt_.names.size(); ++i) {
    header_.push_back(',');
    header_ += kDelayPrefix;
    header_ += opt_.names[i];
  }
  for (const auto& node : opt_.temperatures) {
    header_ += ",temp_";
    // A column name of the CSV: the node's name without separators, quotes or blanks.
    for (const char c : node) header_.push_back(static_cast<unsigned char>(c) <= ' ' || c == ',' || c == '"' ? '_' : c);
  }
  header_.push_back('\n');
  header_lines_ = static_cast<std::uint64_t>(std::count(header_.begin(), header_.end(), '\n'));
  buf_.reserve(kFlushBytes + 4096);
  reset_buffer();
  struct stat st {};
  // An existing recording is rotated out, never appended to with a second header. lstat:
  // a symbolic link at PATH is neither rotated nor followed (open_file refuses it).
  if (::lstat(opt_.path.c_str(), &st) == 0 && S_ISREG(st.st_mode) && st.st_size > 0) rotate();
  if (state() == kRecording) open_file();
  if (state() != kRecording) throw std::runtime_error("recording: " + status().error);
  started_ = true;  // from here a full disk suspends the recording instead of failing it
  thread_ = std::jthread([this](std::stop_token st2) { run(st2); });
}

Recorder::~Recorder() {
  thread_.request_stop();
  if (thread_.joinable()) thread_.join();
}

void Recorder::offer(const hal::Sample& s) noexcept {
  // While the disk is full the recorder thread still takes samples: it needs them to
  // count what is lost and to try again.
  const int st = state_.load(std::memory_order_relaxed);
  if (st != kRecording && st != kDiskFull) return;
  if (!queue_.try_push(s)) dropped_.fetch_add(1, std::memory_order_relaxed);
}

RecorderStatus Recorder::status() const {
  RecorderStatus s;
  s.state = static_cast<RecorderStatus::State>(state());
  s.path = opt_.path;
  s.samples = samples_.load(std::memory_order_relaxed);
  s.bytes = bytes_.load(std::memory_order_relaxed);
  s.rotations = rotations_.load(std::memory_order_relaxed);
  s.dropped = dropped_.load(std::memory_order_relaxed);
  s.disk_full_dropped = disk_full_dropped_.load(std::memory_order_relaxed);
  s.disk_full_events = disk_full_events_.load(std::memory_order_relaxed);
  if (s.state == RecorderStatus::State::kError || s.state == RecorderStatus::State::kDiskFull) {
    std::lock_guard<std::mutex> lk(error_mutex_);
    s.error = error_;
  }
  return s;
}

void Recorder::set_error(std::string e) {
  std::lock_guard<std::mutex> lk(error_mutex_);
  error_ = std::move(e);
}

void Recorder::fail(const std::string& what, int err) {
  if (state() == kError) return;
  set_error(what + ": " + std::strerror(err));
  state_.store(kError, std::memory_order_release);
  fd_.reset();
}

// The rows in buf_ are lost; the file keeps what it had, whole rows only.
void Recorder::suspend(int err) {
  disk_full_dropped_.fetch_add(buf_rows_, std::memory_order_relaxed);
  reset_buffer();
  retry_at_ = Clock::now() + opt_.retry;
  if (state() == kDiskFull) return;
  set_error((fd_ ? "write " : "open ") + opt_.path + ": " + std::strerror(err));
  disk_full_events_.fetch_add(1, std::memory_order_relaxed);
  state_.store(kDiskFull, std::memory_order_release);
}

void Recorder::reset_buffer() {
  buf_.clear();
  buf_rows_ = 0;
  if (file_bytes_ == 0) buf_ = header_;  // an empty file starts with the header
}

bool Recorder::open_file() {
  // O_NOFOLLOW: a symbolic link planted at PATH (before start, or between a rotation's
  // rename and this open) is refused, never followed to a file of someone else's.
  const int fd = ::open(opt_.path.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC | O_NOFOLLOW, 0644);
  if (fd < 0) {
    const int e = errno;
    if (disk_full(e) && started_) {
      suspend(e);  // a file system too full for a new file: tried again like a write
    } else {
      fail("open " + opt_.path + (e == ELOOP ? " (a symbolic link: not followed)" : ""), e);
    }
    return false;
  }
  fd_.reset(fd);
  file_bytes_ = 0;
  reserve_ = opt_.reserve;
  return true;
}

void Recorder::rotate() {
  // PATH.(k) -> PATH.(k+1), the oldest falls off; then PATH -> PATH.1 (logrotate style).
  const auto name = [this](int k) { return opt_.path + "." + std::to_string(k); };
  ::unlink(name(opt_.max_files).c_str());
  for (int k = opt_.max_files - 1; k >= 1; --k) ::rename(name(k).c_str(), name(k + 1).c_str());
  if (::rename(opt_.path.c_str(), name(1).c_str()) != 0 && errno != ENOENT) {
    fail("rotate " + opt_.path, errno);
    return;
  }
  rotations_.fetch_add(1, std::memory_order_relaxed);
}

// FALLOC_FL_KEEP_SIZE: the blocks are the file's, its size is still that of its whole rows.
// A file system (or a file, say a FIFO) without fallocate is written to and cut instead.
int Recorder::reserve() {
  while (reserve_) {
    if (::fallocate(fd_.get(), FALLOC_FL_KEEP_SIZE, static_cast<off_t>(file_bytes_), static_cast<off_t>(buf_.size())) ==
        0)
      return 0;
    if (errno == EINTR) continue;
    if (disk_full(errno)) return errno;
    reserve_ = false;
  }
  return 0;
}

bool Recorder::flush() {
  if (!fd_ && !open_file()) return state() != kError;  // a file not created on a full disk
  if (const int e = reserve(); e != 0) {
    suspend(e);
    return true;
  }
  std::size_t off = 0;
  int err = 0;
  while (off < buf_.size()) {
    const ssize_t n = ::write(fd_.get(), buf_.data() + off, buf_.size() - off);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) {
      err = n < 0 ? errno : ENOSPC;
      break;
    }
    off += static_cast<std::size_t>(n);
  }
  if (err == 0) {
    file_bytes_ += buf_.size();
    bytes_.fetch_add(buf_.size(), std::memory_order_relaxed);
    samples_.fetch_add(buf_rows_, std::memory_order_relaxed);
    reset_buffer();
    if (state() == kDiskFull) state_.store(kRecording, std::memory_order_release);  // space is back
    return true;
  }
  // Whole rows only: the rows the short write got in stay, what it wrote of the next one is
  // cut off the file again, and the next write goes where that row began. (Cutting all of
  // it would give the space back, and the retry would find room for a row every time.)
  std::size_t keep = 0;
  if (off > 0) {
    const std::size_t nl = buf_.rfind('\n', off - 1);
    keep = nl == std::string::npos ? 0 : nl + 1;
  }
  if (file_bytes_ == 0 && keep < header_.size()) keep = 0;  // never half a header
  if (keep < off) {
    const auto whole = static_cast<off_t>(file_bytes_ + keep);
    if (::ftruncate(fd_.get(), whole) != 0 || ::lseek(fd_.get(), whole, SEEK_SET) != whole) {
      fail("truncate " + opt_.path + " to its last whole row", errno);
      return false;
    }
  }
  if (keep > 0) {
    auto rows = static_cast<std::uint64_t>(std::count(buf_.begin(), buf_.begin() + static_cast<long>(keep), '\n'));
    if (file_bytes_ == 0) rows -= header_lines_;
    file_bytes_ += keep;
    bytes_.fetch_add(keep, std::memory_order_relaxed);
    samples_.fetch_add(rows, std::memory_order_relaxed);
    buf_rows_ -= rows;
  }
  if (!disk_full(err)) {
    fail("write " + opt_.path, err);
    return false;
  }
  suspend(err);
  return true;
}

void Recorder::run(std::stop_token stop) {
  ::pthread_setname_np(::pthread_self(), "gfimu-record");
  hal::Sample s;
  std::string line;
  line.reserve(2048);
  for (;;) {
    if (state() == kError) return;
    if (!queue_.try_pop(s)) {
      if (state() == kRecording && !buf_.empty() && !flush()) return;
      if (stop.stop_requested()) return;
      std::this_thread::sleep_for(kIdle);
      continue;
    }
    if (state() == kDiskFull && Clock::now() < retry_at_) {
      disk_full_dropped_.fetch_add(1, std::memory_order_relaxed);
      continue;
    }
    line.clear();
    append_number(line, s.t);
    for (int i = 0; i < s.n; ++i) {
      line.push_back(',');
      append_number(line, s.y[static_cast<std::size_t>(i)]);
    }
    for (int i = 0; opt_.offsets && i < s.n; ++i) {
      line.push_back(',');
      append_number(line, usable_offset(s.offset[static_cast<std::size_t>(i)]));
    }
    for (std::size_t k = 0; k < opt_.temperatures.size() && k < s.temperature.size(); ++k) {
      line.push_back(',');
      // Rounded to 0.01 degC (the sensor resolves 0.11 degC); empty while unknown.
      if (std::isfinite(s.temperature[k])) append_number(line, std::round(s.temperature[k] * 100.0) / 100.0);
    }
    line.push_back('\n');
    if (file_bytes_ + buf_.size() + line.size() > opt_.max_bytes) {
      if (!flush()) return;
      if (state() == kRecording) {  // a full disk keeps the file until space returns
        fd_.reset();
        file_bytes_ = 0;
        reset_buffer();
        rotate();
        if (state() == kError) return;
        if (!open_file() && state() == kError) return;
      }
    }
    buf_ += line;
    ++buf_rows_;
    // On a full disk each row let through is the retry: written at once, it resumes the
    // recording, or it is counted lost and the next try is a retry interval later.
    if ((state() == kDiskFull || buf_.size() >= kFlushBytes) && !flush()) return;
  }
}

}  // namespace gfimu::daemon
