// Log CSV format (the contract of every tool that reads a log):
//   '#' comment lines, then a header
//   "t,<sensor names>[,delay_<sensor name>...][,ref_ax..ref_dwz][,anything]", then one row
//   per sample. Columns are matched by name, in any order; extra columns are ignored. The
//   optional delay_<sensor> columns hold the instant each value was taken, in s after the
//   row's t, as the backend measured it (hal::Sample::offset; |v| <= 0.01 s, a missing
//   column reads as 0). SI units: s, m/s^2, rad/s, rad/s^2.
// Errors: LogError, whose message is "FILE:LINE: column 'NAME': reason" (LINE is the
// file's own 1-based line number, comments and header counted).
// Threading: one reader per thread.
#pragma once

#include "base/shortest.hpp"
#include "estimation/estimator.hpp"
#include "io/atomic_file.hpp"

#include <sys/types.h>
#include <Eigen/Dense>

#include <array>
#include <charconv>
#include <cstdint>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

namespace gfimu {

class LogError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// The prefix of a sensor's measured-offset column: delay_<sensor name>.
inline constexpr std::string_view kDelayPrefix = "delay_";

inline const std::array<const char*, 9> kRefColumns = {"ref_ax", "ref_ay",  "ref_az",  "ref_wx", "ref_wy",
                                                       "ref_wz", "ref_dwx", "ref_dwy", "ref_dwz"};

struct LogRow {
  double t = 0.0;
  std::vector<double> y;        // one per requested sensor, in the requested order
  std::vector<double> offset;   // the same: its delay_ column, 0 without one (s)
  std::array<double, 9> ref{};  // [a, w, dw] reference, if the log has it
  std::uint64_t line = 0;
};

class LogReader {
 public:
  // names: the sensors to extract, in model order. Every one must be a header column.
  LogReader(std::string path, const std::vector<std::string>& names, bool require_ref = false);
  ~LogReader();
  LogReader(const LogReader&) = delete;
  LogReader& operator=(const LogReader&) = delete;

  // The next data row; false at the end of the file. Throws LogError on a bad row.
  bool next(LogRow& row);
  // Start again after the header (for looping replay).
  void rewind();
  bool has_ref() const { return has_ref_; }
  // Whether the header has a delay_ column for one of the requested sensors.
  bool has_delays() const { return has_delays_; }
  const std::string& path() const { return path_; }

 private:
  bool next_line(std::string_view& line);
  void fill();
  [[noreturn]] void fail(const std::string& why) const;
  [[noreturn]] void fail_column(size_t col, const std::string& why) const;

  std::string path_;
  int fd_ = -1;
  // The block read from the file, at buf_.data() + kPad: kPad spare bytes either side let
  // the field scanner load 16 bytes around any position of a line (log_csv.cpp).
  static constexpr size_t kPad = 16;
  char* data() { return buf_.data() + kPad; }
  size_t capacity() const { return buf_.size() - 2 * kPad; }
  std::vector<char> buf_;
  size_t begin_ = 0, end_ = 0;  // the unread bytes, data() + [begin_, end_)
  bool eof_ = false;
  std::uint64_t line_ = 0;
  std::uint64_t header_line_ = 0;
  off_t data_offset_ = 0;
  std::vector<std::string> header_;
  // For each header column: -1 ignore, -2 t, 0..N-1 sensor, 1000+k reference k, 2000+k
  // the delay of sensor k.
  std::vector<int> target_;
  size_t n_sensors_ = 0;
  bool has_ref_ = false;
  bool has_delays_ = false;
};

struct LogData {
  std::vector<double> t;
  Eigen::MatrixXd Y;    // samples x sensors
  Eigen::MatrixXd ref;  // samples x 9, empty without reference columns
};
LogData read_log(const std::string& path, const std::vector<std::string>& names, bool require_ref);

// Writes a log CSV (the format above) atomically.
class LogWriter {
 public:
  // precision: significant digits per value (0: shortest exact round trip). with_delays:
  // a delay_ column per sensor after the sensors' (always written exactly).
  LogWriter(const std::string& path, const std::vector<std::string>& names, bool with_ref,
            const std::vector<std::string>& comments = {}, int precision = 0, bool with_delays = false);
  void row(double t, const double* y, const double* ref = nullptr, const double* delays = nullptr);
  void commit() { file_.commit(); }

 private:
  AtomicFile file_;
  size_t n_;
  bool with_ref_;
  bool with_delays_;
  int precision_;
  std::string line_;
};

// The estimate CSV's columns (its header without the newline). gfimuctl watch --csv prints
// the same columns (daemon/client.cpp).
inline constexpr std::string_view kEstimateColumns =
    "t,ax,ay,az,wx,wy,wz,dwx,dwy,dwz,sd_ax,sd_ay,sd_az,sd_wx,sd_wy,sd_wz,sd_dwx,sd_dwy,sd_dwz,flags,p_sign_wx,"
    "p_sign_wy,p_sign_wz,qw,qx,qy,qz,roll,pitch,yaw,yaw_std,nis";
// Its first columns, the time and the state with its standard deviations.
inline constexpr std::string_view kEstimateStateColumns = kEstimateColumns.substr(0, kEstimateColumns.find(",flags"));

// Writes estimates: t,ax,ay,az,wx,wy,wz,dwx,dwy,dwz (shortest exact round trip), then sd_*
// (one std per state, 10 significant digits), flags.
// One estimate CSV row of s, newline included, at line (kEstimateRowMax characters of
// room); returns its end. Worst case: 32 fields of at most 32 characters each plus
// separators.
inline constexpr size_t kEstimateRowMax = 1024;
char* format_estimate(char* line, const State& s);

class EstimateWriter {
 public:
  explicit EstimateWriter(const std::string& path);
  void write(const State& s);
  void commit() { file_.commit(); }

 private:
  AtomicFile file_;
};

}  // namespace gfimu
