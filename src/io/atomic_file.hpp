// Output files that appear whole or not at all: data goes to a temporary file in the
// destination's directory, and commit() fsyncs and renames it over the destination,
// then fsyncs that directory: the rename is an update of the directory, and only the
// directory's fsync makes it durable, so after a power loss a commit() that returned never
// gives way to the old file again (fsync(2): "calling fsync() on the file does not
// ensure that the entry in the directory containing the file has also reached disk").
// Destroying an uncommitted AtomicFile removes the temporary, so a failed run leaves any
// existing output untouched. Errors: std::runtime_error naming the path and errno text.
//
// Large outputs are made durable while they are written, not all at the end: each time
// kSyncStepBytes more have gone to write(2), a background thread (started at the first
// step, so small files never have one) calls fdatasync(2), and sleeps in it while the
// device writes. commit()'s fsync then has only the last step left. On a disk with a
// write cache (a virtual disk backed by the host's page cache, an SSD) a flush of the
// whole file at the end would hold a 313 MB replay output's fsync for about 0.14 s
// (docs/performance.md, "Offline replay").
#pragma once

#include <memory>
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
  // fdatasync(2) calls the background thread has completed so far (for tests).
  int background_syncs() const;
  // True once commit() has fsynced the destination's directory after the rename (for tests).
  // A directory fsync refused with EINVAL (a file system without one) leaves it false.
  bool folder_synced() const { return folder_synced_; }

  static constexpr long long kSyncStepBytes = 16LL << 20;

 private:
  struct Syncer;
  void flush();
  std::string path_;
  std::string tmp_;
  int fd_ = -1;
  size_t cap_;
  std::string buf_;
  long long written_ = 0;         // bytes handed to write(2) so far
  long long sync_requested_ = 0;  // written_ when the background sync was last asked for
  std::unique_ptr<Syncer> syncer_;
  bool committed_ = false;
  bool folder_synced_ = false;
};

// Writes a whole text file atomically.
void write_file_atomically(const std::string& path, std::string_view content);

}  // namespace gfimu
