#include "io/atomic_file.hpp"

#include <fcntl.h>  // sync_file_range (_GNU_SOURCE, which g++ defines)
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <condition_variable>
#include <cstdio>
#include <cstring>
#include <mutex>
#include <stdexcept>
#include <thread>
#include <vector>

namespace gfimu {

namespace {
std::string errno_text() { return std::strerror(errno); }

// The directory that holds path ("." for a bare name, "/" for a file in the root).
std::string folder_of(const std::string& path) {
  const auto slash = path.rfind('/');
  if (slash == std::string::npos) return ".";
  return slash == 0 ? "/" : path.substr(0, slash);
}
}  // namespace

// The background fdatasync(2) of a large output. request() never waits: a request made
// while a sync runs is served by one more sync after it. The first error is kept for
// commit(): once fdatasync has reported an error on this file, a later fsync on it need
// not report it again (fsync(2), "error reporting"), so it must not be lost here.
struct AtomicFile::Syncer {
  explicit Syncer(int fd) : fd_(fd), thread_([this] { run(); }) {}
  ~Syncer() { stop(); }
  void request() {
    {
      std::lock_guard<std::mutex> lk(m_);
      pending_ = true;
    }
    cv_.notify_one();
  }
  // Joins the thread (after the sync in progress, if any); returns 0 or the first errno.
  int stop() {
    {
      std::lock_guard<std::mutex> lk(m_);
      stop_ = true;
    }
    cv_.notify_one();
    if (thread_.joinable()) thread_.join();
    return err_;
  }
  int syncs() const {
    std::lock_guard<std::mutex> lk(m_);
    return syncs_;
  }

 private:
  void run() {
    std::unique_lock<std::mutex> lk(m_);
    for (;;) {
      cv_.wait(lk, [this] { return pending_ || stop_; });
      if (stop_) return;  // commit() makes the final fsync itself
      pending_ = false;
      lk.unlock();
      const int e = ::fdatasync(fd_) == 0 ? 0 : errno;
      lk.lock();
      if (e != 0 && err_ == 0) err_ = e;
      ++syncs_;
    }
  }

  int fd_;
  mutable std::mutex m_;
  std::condition_variable cv_;
  bool pending_ = false, stop_ = false;
  int err_ = 0;
  int syncs_ = 0;
  std::thread thread_;  // last: it starts in the constructor and uses the members above
};

AtomicFile::AtomicFile(std::string path, size_t buffer_bytes) : path_(std::move(path)), cap_(buffer_bytes) {
  const auto slash = path_.rfind('/');
  const std::string dir = slash == std::string::npos ? "" : path_.substr(0, slash + 1);
  const std::string base = slash == std::string::npos ? path_ : path_.substr(slash + 1);
  tmp_ = dir + "." + base + ".tmpXXXXXX";
  std::vector<char> t(tmp_.begin(), tmp_.end());
  t.push_back('\0');
  fd_ = ::mkostemp(t.data(), O_CLOEXEC);
  if (fd_ < 0) throw std::runtime_error(path_ + ": cannot create output: " + errno_text());
  tmp_.assign(t.data());
  ::fchmod(fd_, 0644);
  buf_.reserve(cap_);
}

AtomicFile::~AtomicFile() {
  syncer_.reset();  // joins the thread before its descriptor goes
  if (fd_ >= 0) ::close(fd_);
  if (!committed_) ::unlink(tmp_.c_str());
}

void AtomicFile::flush() {
  const char* p = buf_.data();
  size_t left = buf_.size();
  while (left > 0) {
    const ssize_t n = ::write(fd_, p, left);
    if (n < 0) {
      if (errno == EINTR) continue;
      throw std::runtime_error(path_ + ": write failed: " + errno_text());
    }
    p += n;
    left -= static_cast<size_t>(n);
  }
  // Start the write-back of what was just written now, asynchronously, so that the device
  // receives the file while it is being written. Advisory: a failure here changes nothing,
  // commit()'s fsync still decides. Every kSyncStepBytes the background fdatasync also
  // makes the device commit what it has (its write cache flushed).
  const auto len = static_cast<long long>(buf_.size());
  ::sync_file_range(fd_, written_, len, SYNC_FILE_RANGE_WRITE);
  written_ += len;
  buf_.clear();
  if (written_ - sync_requested_ >= kSyncStepBytes) {
    if (!syncer_) syncer_ = std::make_unique<Syncer>(fd_);
    syncer_->request();
    sync_requested_ = written_;
  }
}

int AtomicFile::background_syncs() const { return syncer_ ? syncer_->syncs() : 0; }

void AtomicFile::commit() {
  flush();
  if (syncer_) {
    if (const int e = syncer_->stop()) throw std::runtime_error(path_ + ": fdatasync failed: " + std::strerror(e));
  }
  if (::fsync(fd_) != 0) throw std::runtime_error(path_ + ": fsync failed: " + errno_text());
  if (::close(fd_) != 0) {
    fd_ = -1;
    throw std::runtime_error(path_ + ": close failed: " + errno_text());
  }
  fd_ = -1;
  if (::rename(tmp_.c_str(), path_.c_str()) != 0) throw std::runtime_error(path_ + ": rename failed: " + errno_text());
  committed_ = true;  // the temporary is gone now, whatever the folder's fsync says
  // The rename is durable only once the directory is: without this fsync a power loss
  // can bring the old file back after commit() returned.
  const std::string dir = folder_of(path_);
  const int dfd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (dfd < 0) {
    throw std::runtime_error(path_ + ": cannot open folder " + dir + " to make the rename durable: " + errno_text());
  }
  // EINVAL: a file system that cannot sync directories (fsync(2)); nothing more to do there.
  const int e = ::fsync(dfd) == 0 ? 0 : errno;
  ::close(dfd);
  if (e != 0 && e != EINVAL) {
    throw std::runtime_error(path_ + ": fsync of folder " + dir + " failed: " + std::strerror(e));
  }
  folder_synced_ = e == 0;
}

void write_file_atomically(const std::string& path, std::string_view content) {
  AtomicFile f(path, content.size() + 1);
  f.write(content);
  f.commit();
}

}  // namespace gfimu
