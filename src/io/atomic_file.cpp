#include "io/atomic_file.hpp"

#include <fcntl.h>  // sync_file_range (_GNU_SOURCE, which g++ defines)
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <stdexcept>
#include <vector>

namespace gfimu {

namespace {
std::string errno_text() { return std::strerror(errno); }
}  // namespace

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
  // Start the write-back of what was just written now, asynchronously, so that the fsync
  // in commit() finds little left to do (a 150 MB replay output otherwise waits ~0.2 s).
  // Advisory: a failure here changes nothing, commit()'s fsync still decides.
  const auto len = static_cast<long long>(buf_.size());
  ::sync_file_range(fd_, written_, len, SYNC_FILE_RANGE_WRITE);
  written_ += len;
  buf_.clear();
}

void AtomicFile::commit() {
  flush();
  if (::fsync(fd_) != 0) throw std::runtime_error(path_ + ": fsync failed: " + errno_text());
  if (::close(fd_) != 0) {
    fd_ = -1;
    throw std::runtime_error(path_ + ": close failed: " + errno_text());
  }
  fd_ = -1;
  if (::rename(tmp_.c_str(), path_.c_str()) != 0) throw std::runtime_error(path_ + ": rename failed: " + errno_text());
  committed_ = true;
}

void write_file_atomically(const std::string& path, std::string_view content) {
  AtomicFile f(path, content.size() + 1);
  f.write(content);
  f.commit();
}

}  // namespace gfimu
