// Output files that appear whole or not at all: data goes to a temporary file in the
// destination's directory, and commit() fsyncs and renames it over the destination.
// Destroying an uncommitted AtomicFile removes the temporary, so a failed run leaves any
// existing output untouched. Errors: std::runtime_error naming the path and errno text.
#pragma once

#include <string>
#include <string_view>

namespace gfimu {

class AtomicFile {
 public:
  explicit AtomicFile(std::string path, size_t buffer_bytes = 1 << 20);
  ~AtomicFile();
  AtomicFile(const AtomicFile&) = delete;
  AtomicFile& operator=(const AtomicFile&) = delete;

  void write(std::string_view s) {
    if (buf_.size() + s.size() > cap_) flush();
    buf_.append(s.data(), s.size());
  }
  void commit();
  const std::string& path() const { return path_; }

 private:
  void flush();
  std::string path_;
  std::string tmp_;
  int fd_ = -1;
  size_t cap_;
  std::string buf_;
  long long written_ = 0;  // bytes handed to write(2) so far
  bool committed_ = false;
};

// Writes a whole text file atomically.
void write_file_atomically(const std::string& path, std::string_view content);

}  // namespace gfimu
