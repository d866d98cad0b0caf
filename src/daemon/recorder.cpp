#include "daemon/recorder.hpp"

#include "io/log_csv.hpp"

#include <fcntl.h>
#include <pthread.h>
#include <sys/stat.h>

#include <chrono>
#include <cstring>
#include <stdexcept>

namespace gfimu::daemon {

namespace {
constexpr std::size_t kFlushBytes = 64 * 1024;  // one write() per this much data
constexpr auto kIdle = std::chrono::milliseconds(20);
}  // namespace

Recorder::Recorder(RecorderOptions opt) : opt_(std::move(opt)), queue_(opt_.queue_capacity) {
  struct stat st{};
  // An existing recording is rotated out, never appended to with a second header.
  if (::stat(opt_.path.c_str(), &st) == 0 && S_ISREG(st.st_mode) && st.st_size > 0) rotate();
  open_file();
  if (state_.load() != static_cast<int>(RecorderStatus::State::kRecording)) {
    throw std::runtime_error("recording: " + error_);
  }
  buf_.reserve(kFlushBytes + 4096);
  thread_ = std::jthread([this](std::stop_token st2) { run(st2); });
}

Recorder::~Recorder() {
  thread_.request_stop();
  if (thread_.joinable()) thread_.join();
}

void Recorder::offer(const hal::Sample& s) noexcept {
  if (state_.load(std::memory_order_relaxed) != static_cast<int>(RecorderStatus::State::kRecording)) return;
  if (!queue_.try_push(s)) dropped_.fetch_add(1, std::memory_order_relaxed);
}

RecorderStatus Recorder::status() const {
  RecorderStatus s;
  s.state = static_cast<RecorderStatus::State>(state_.load(std::memory_order_acquire));
  s.path = opt_.path;
  s.samples = samples_.load(std::memory_order_relaxed);
  s.bytes = bytes_.load(std::memory_order_relaxed);
  s.rotations = rotations_.load(std::memory_order_relaxed);
  s.dropped = dropped_.load(std::memory_order_relaxed);
  if (s.state == RecorderStatus::State::kError) s.error = error_;  // published by the acquire above
  return s;
}

void Recorder::fail(const std::string& what, int err) {
  if (state_.load() == static_cast<int>(RecorderStatus::State::kError)) return;
  error_ = what + ": " + std::strerror(err);
  state_.store(static_cast<int>(RecorderStatus::State::kError), std::memory_order_release);
  fd_.reset();
}

void Recorder::open_file() {
  const int fd = ::open(opt_.path.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) {
    fail("open " + opt_.path, errno);
    return;
  }
  fd_.reset(fd);
  file_bytes_ = 0;
  buf_ += "# gfimud raw recording (core log format): " + opt_.origin + "\nt";
  for (const auto& n : opt_.names) {
    buf_.push_back(',');
    buf_ += n;
  }
  buf_.push_back('\n');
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

bool Recorder::flush() {
  std::size_t off = 0;
  while (off < buf_.size()) {
    const ssize_t n = ::write(fd_.get(), buf_.data() + off, buf_.size() - off);
    if (n < 0) {
      if (errno == EINTR) continue;
      fail("write " + opt_.path, errno);
      buf_.clear();
      return false;
    }
    off += static_cast<std::size_t>(n);
  }
  file_bytes_ += buf_.size();
  bytes_.fetch_add(buf_.size(), std::memory_order_relaxed);
  buf_.clear();
  return true;
}

void Recorder::run(std::stop_token stop) {
  ::pthread_setname_np(::pthread_self(), "gfimu-record");
  hal::Sample s;
  std::string line;
  line.reserve(2048);
  const auto recording = [this] { return state_.load() == static_cast<int>(RecorderStatus::State::kRecording); };
  for (;;) {
    if (!recording()) return;
    if (!queue_.try_pop(s)) {
      if (!buf_.empty() && !flush()) return;
      if (stop.stop_requested()) return;
      std::this_thread::sleep_for(kIdle);
      continue;
    }
    line.clear();
    append_number(line, s.t);
    for (int i = 0; i < s.n; ++i) {
      line.push_back(',');
      append_number(line, s.y[static_cast<std::size_t>(i)]);
    }
    line.push_back('\n');
    if (file_bytes_ + buf_.size() + line.size() > opt_.max_bytes) {
      if (!flush()) return;
      fd_.reset();
      rotate();
      if (!recording()) return;
      open_file();
      if (!recording()) return;
    }
    buf_ += line;
    samples_.fetch_add(1, std::memory_order_relaxed);
    if (buf_.size() >= kFlushBytes && !flush()) return;
  }
}

}  // namespace gfimu::daemon
