#include "io/log_csv.hpp"

#include "estimation/aligner.hpp"
#include "estimation/orientation.hpp"

#include <fcntl.h>
#include <unistd.h>

// SSE2 field scanning on x86-64 (_mm_cvtsi128_si64 exists there only); other targets, and
// GFIMU_PORTABLE builds, take the scalar loop.
#if defined(__SSE2__) && defined(__x86_64__) && !defined(GFIMU_PORTABLE)
#include <emmintrin.h>
#endif

#include <algorithm>
#include <array>
#include <cerrno>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>

namespace gfimu {

namespace {
constexpr int kIgnore = -1;
constexpr int kTime = -2;
constexpr int kRefBase = 1000;
constexpr int kDelayBase = 2000;
constexpr size_t kBlock = 1 << 20;

// Exact powers of ten (10^22 is the largest that a double holds exactly).
constexpr double kPow10[] = {1e0,  1e1,  1e2,  1e3,  1e4,  1e5,  1e6,  1e7,  1e8,  1e9,  1e10, 1e11,
                             1e12, 1e13, 1e14, 1e15, 1e16, 1e17, 1e18, 1e19, 1e20, 1e21, 1e22};

// A run of digits at p, accumulated into m; returns its length.
int scan_digits(const char*& p, const char* end, std::uint64_t& m) {
  const char* const d0 = p;
  while (p < end && static_cast<unsigned>(*p - '0') < 10u) m = m * 10 + static_cast<unsigned>(*p++ - '0');
  return static_cast<int>(p - d0);
}

#if defined(__SSE2__) && defined(__x86_64__) && !defined(GFIMU_PORTABLE)
// The length (up to 16) of the run of digits at p, p < end, in one 16-byte load: the bytes
// from end on count as non-digits. The load may reach 16 bytes past p, into the block's
// spare bytes (LogReader::kPad).
int digit_run(const char* p, const char* end) {
  const __m128i x = _mm_sub_epi8(_mm_loadu_si128(reinterpret_cast<const __m128i*>(p)), _mm_set1_epi8('0'));
  const __m128i digit = _mm_cmpeq_epi8(_mm_max_epu8(x, _mm_set1_epi8(9)), _mm_set1_epi8(9));  // x <= 9
  unsigned stop = ~static_cast<unsigned>(_mm_movemask_epi8(digit)) & 0xffffu;
  const auto avail = end - p;
  if (avail < 16) stop |= 0xffffu << avail;
  return __builtin_ctz(stop | 0x10000u);
}

// The value of the n digits (1 <= n <= 15) that end at q: one 16-byte load ending there
// (it may reach 15 bytes before the line, into the block's spare bytes), the bytes before
// the run zeroed, then pairs, quads and halves of eight by multiply-adds (10, 100, 10^4).
std::uint64_t digits_value(const char* q, int n) {
  __m128i x = _mm_sub_epi8(_mm_loadu_si128(reinterpret_cast<const __m128i*>(q - 16)), _mm_set1_epi8('0'));
  const __m128i lane = _mm_setr_epi8(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
  x = _mm_and_si128(x, _mm_cmpgt_epi8(lane, _mm_set1_epi8(static_cast<char>(15 - n))));
  const __m128i zero = _mm_setzero_si128();
  const __m128i ten = _mm_setr_epi16(10, 1, 10, 1, 10, 1, 10, 1);
  const __m128i pairs = _mm_packs_epi32(_mm_madd_epi16(_mm_unpacklo_epi8(x, zero), ten),
                                        _mm_madd_epi16(_mm_unpackhi_epi8(x, zero), ten));       // <= 99
  const __m128i quads = _mm_madd_epi16(pairs, _mm_setr_epi16(100, 1, 100, 1, 100, 1, 100, 1));  // <= 9999
  const __m128i eights = _mm_madd_epi16(_mm_packs_epi32(quads, quads), _mm_setr_epi16(10000, 1, 10000, 1, 0, 0, 0, 0));
  const auto both = static_cast<std::uint64_t>(_mm_cvtsi128_si64(eights));
  return (both & 0xffffffffu) * 100000000u + (both >> 32);
}
#endif

// The common case of a log field, [spaces][-]digits[.digits][spaces or CR] with at most 19
// digits and a mantissa below 2^53, in one pass that also finds the field's end (the ','
// or the end of the line, returned). The value is one exact integer and one correctly
// rounded division by an exact power of ten, so it is the correctly rounded value, as
// from_chars gives (Clinger's fast path). Anything else (exponents, long mantissas,
// inf/nan, stray characters) returns nullptr and goes through std::from_chars, which also
// produces the error messages.
const char* scan_field(const char* p, const char* end, double& out) {
  while (p < end && (*p == ' ' || *p == '\t')) ++p;
  const bool neg = p < end && *p == '-';
  p += neg ? 1 : 0;
  std::uint64_t m = 0;
  const int ni = scan_digits(p, end, m);
  if (ni == 0) return nullptr;
  int frac = 0;
  if (p < end && *p == '.') {
    ++p;
#if defined(__SSE2__) && defined(__x86_64__) && !defined(GFIMU_PORTABLE)
    // The decimals without a loop (whose exit, after 8 to 10 of them, mispredicts).
    const int n = p < end ? digit_run(p, end) : 0;
    if (n > 0 && n < 16) {
      m = m * kPow10Int[n] + digits_value(p + n, n);  // wraps only where ni + frac > 19, refused below
      p += n;
      frac = n;
    } else {
      frac = scan_digits(p, end, m);
    }
#else
    frac = scan_digits(p, end, m);
#endif
    if (frac == 0) return nullptr;
  }
  if (ni + frac > 19 || m > (std::uint64_t{1} << 53)) return nullptr;  // also frac <= 19 < 22
  while (p < end && (*p == ' ' || *p == '\t' || *p == '\r')) ++p;
  if (p != end && *p != ',') return nullptr;
  const double v = static_cast<double>(m) / kPow10[frac];
  out = neg ? -v : v;
  return p;
}

// A field of the log as an error message quotes it: printable ASCII as it is, every other
// byte (and the backslash) as \xHH, and at most kMaxQuotedBytes of it, so that a huge or
// binary field neither floods the message (which STATUS and the journal carry) nor puts
// control sequences or invalid UTF-8 into it.
constexpr size_t kMaxQuotedBytes = 64;
std::string quoted(std::string_view f) {
  std::string out;
  for (size_t i = 0; i < f.size(); ++i) {
    if (i == kMaxQuotedBytes) {
      out += "... (" + std::to_string(f.size()) + " bytes)";
      break;
    }
    const auto c = static_cast<unsigned char>(f[i]);
    if (c >= 0x20 && c < 0x7f && c != '\\') {
      out.push_back(static_cast<char>(c));
    } else {
      static constexpr char kHex[] = "0123456789abcdef";
      out += "\\x";
      out.push_back(kHex[c >> 4]);
      out.push_back(kHex[c & 15]);
    }
  }
  return out;
}

std::string_view trim(std::string_view s) {
  while (!s.empty() && (s.front() == ' ' || s.front() == '\t')) s.remove_prefix(1);
  while (!s.empty() && (s.back() == ' ' || s.back() == '\t' || s.back() == '\r')) s.remove_suffix(1);
  return s;
}
}  // namespace

LogReader::LogReader(std::string path, const std::vector<std::string>& names, bool require_ref)
    : path_(std::move(path)), buf_(kBlock + 2 * kPad), n_sensors_(names.size()) {
  fd_ = ::open(path_.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd_ < 0) throw LogError(path_ + ": cannot open log: " + std::strerror(errno));
  std::string_view line;
  for (;;) {
    if (!next_line(line)) throw LogError(path_ + ": no header line (expected 't,<sensor names>')");
    const auto tl = trim(line);
    if (tl.empty() || tl.front() == '#') continue;
    break;
  }
  header_line_ = line_;
  size_t pos = 0;
  for (;;) {
    const size_t c = line.find(',', pos);
    header_.emplace_back(trim(line.substr(pos, c == std::string_view::npos ? std::string_view::npos : c - pos)));
    if (c == std::string_view::npos) break;
    pos = c + 1;
  }
  target_.assign(header_.size(), kIgnore);
  std::vector<bool> found(names.size(), false), delay_found(names.size(), false);
  std::array<bool, 9> ref_found{};
  bool t_found = false;
  for (size_t i = 0; i < header_.size(); ++i) {
    const auto& h = header_[i];
    if (h == "t") {
      if (t_found) throw LogError(path_ + ":" + std::to_string(line_) + ": column 't' appears twice");
      t_found = true;
      target_[i] = kTime;
      continue;
    }
    for (size_t k = 0; k < names.size(); ++k) {
      if (h == names[k]) {
        if (found[k]) {
          throw LogError(path_ + ":" + std::to_string(line_) + ": column '" + quoted(h) + "' appears twice");
        }
        found[k] = true;
        target_[i] = static_cast<int>(k);
      } else if (target_[i] == kIgnore && h.size() == kDelayPrefix.size() + names[k].size() &&
                 h.starts_with(kDelayPrefix) && h.ends_with(names[k])) {
        if (delay_found[k]) {
          throw LogError(path_ + ":" + std::to_string(line_) + ": column '" + quoted(h) + "' appears twice");
        }
        delay_found[k] = true;
        has_delays_ = true;
        target_[i] = kDelayBase + static_cast<int>(k);
      }
    }
    for (size_t k = 0; k < kRefColumns.size(); ++k) {
      if (h == kRefColumns[k]) {
        ref_found[k] = true;
        target_[i] = kRefBase + static_cast<int>(k);
      }
    }
  }
  if (!t_found) throw LogError(path_ + ":" + std::to_string(line_) + ": header has no 't' column");
  for (size_t k = 0; k < names.size(); ++k) {
    if (!found[k]) {
      throw LogError(path_ + ":" + std::to_string(line_) + ": column '" + names[k] +
                     "': sensor from the config is missing from the header");
    }
  }
  size_t nref = 0;
  for (bool b : ref_found) nref += b ? 1 : 0;
  has_ref_ = nref == kRefColumns.size();
  if (require_ref && !has_ref_) {
    std::string miss;
    for (size_t k = 0; k < kRefColumns.size(); ++k) {
      if (!ref_found[k]) miss += std::string(miss.empty() ? "" : ", ") + kRefColumns[k];
    }
    throw LogError(path_ + ":" + std::to_string(line_) + ": reference columns missing: " + miss);
  }
  data_offset_ = ::lseek(fd_, 0, SEEK_CUR) - static_cast<off_t>(end_ - begin_);
}

LogReader::~LogReader() {
  if (fd_ >= 0) ::close(fd_);
}

void LogReader::fail(const std::string& why) const { throw LogError(path_ + ":" + std::to_string(line_) + ": " + why); }

void LogReader::fail_column(size_t col, const std::string& why) const {
  const std::string name = col < header_.size() ? quoted(header_[col]) : std::to_string(col + 1);
  throw LogError(path_ + ":" + std::to_string(line_) + ": column '" + name + "': " + why);
}

void LogReader::fill() {
  if (begin_ > 0) {
    std::memmove(data(), data() + begin_, end_ - begin_);
    end_ -= begin_;
    begin_ = 0;
  }
  if (end_ == capacity()) buf_.resize(2 * capacity() + 2 * kPad);  // a very long line
  for (;;) {
    const ssize_t n = ::read(fd_, data() + end_, capacity() - end_);
    if (n < 0) {
      if (errno == EINTR) continue;
      throw LogError(path_ + ": read error: " + std::strerror(errno));
    }
    if (n == 0) eof_ = true;
    end_ += static_cast<size_t>(n);
    return;
  }
}

bool LogReader::next_line(std::string_view& line) {
  for (;;) {
    const char* b = data() + begin_;
    const void* nl = std::memchr(b, '\n', end_ - begin_);
    if (nl) {
      const auto len = static_cast<size_t>(static_cast<const char*>(nl) - b);
      line = std::string_view(b, len);
      begin_ += len + 1;
      ++line_;
      return true;
    }
    if (eof_) {
      if (end_ == begin_) return false;
      line = std::string_view(b, end_ - begin_);  // last line without '\n'
      begin_ = end_;
      ++line_;
      return true;
    }
    fill();
  }
}

bool LogReader::next(LogRow& row) {
  std::string_view line;
  for (;;) {
    if (!next_line(line)) return false;
    const auto tl = trim(line);
    if (tl.empty() || tl.front() == '#') continue;
    break;
  }
  row.line = line_;
  row.y.resize(n_sensors_);
  row.offset.assign(n_sensors_, 0.0);  // a sensor without a delay_ column: 0
  const char* p = line.data();
  const char* const end = p + line.size();
  size_t col = 0;
  for (;;) {
    if (col >= target_.size()) {
      fail("expected " + std::to_string(target_.size()) + " fields as in the header (line " +
           std::to_string(header_line_) + "), got more");
    }
    const int tgt = target_[col];
    double v = 0.0;
    const char* fe = tgt != kIgnore ? scan_field(p, end, v) : nullptr;  // the common case
    if (!fe) {  // the general path: find the field's end, trim it, from_chars
      const char* c = static_cast<const char*>(std::memchr(p, ',', static_cast<size_t>(end - p)));
      fe = c ? c : end;
      if (tgt != kIgnore) {
        const char* fb = p;
        while (fb < fe && (*fb == ' ' || *fb == '\t')) ++fb;
        const char* fz = fe;
        while (fz > fb && (fz[-1] == ' ' || fz[-1] == '\t' || fz[-1] == '\r')) --fz;
        const auto r = std::from_chars(fb, fz, v);
        if (fb == fz) fail_column(col, "empty field");
        const std::string_view field(fb, static_cast<size_t>(fz - fb));
        if (r.ec != std::errc() || r.ptr != fz) fail_column(col, "'" + quoted(field) + "' is not a number");
        if (!std::isfinite(v)) fail_column(col, "non-finite value '" + quoted(field) + "'");
      }
    }
    if (tgt == kTime) {
      row.t = v;
    } else if (tgt >= kDelayBase) {
      // A measured offset: what hal::Sample::offset may hold (estimation/aligner.hpp).
      if (!(std::fabs(v) <= kMaxDelay)) {
        char text[64];
        const auto r = std::to_chars(text, text + sizeof text, v);
        fail_column(col, std::string(text, r.ptr) + " s is beyond +/-0.01 s (the instant of the reading after t)");
      }
      row.offset[static_cast<size_t>(tgt - kDelayBase)] = v;
    } else if (tgt >= kRefBase) {
      row.ref[static_cast<size_t>(tgt - kRefBase)] = v;
    } else if (tgt != kIgnore) {
      row.y[static_cast<size_t>(tgt)] = v;
    }
    ++col;
    if (fe == end) break;
    p = fe + 1;
  }
  if (col != target_.size()) {
    fail("expected " + std::to_string(target_.size()) + " fields as in the header (line " +
         std::to_string(header_line_) + "), got " + std::to_string(col));
  }
  return true;
}

void LogReader::rewind() {
  if (::lseek(fd_, data_offset_, SEEK_SET) < 0) throw LogError(path_ + ": cannot rewind: " + std::strerror(errno));
  begin_ = end_ = 0;
  eof_ = false;
  line_ = header_line_;
}

LogData read_log(const std::string& path, const std::vector<std::string>& names, bool require_ref) {
  LogReader reader(path, names, require_ref);
  std::vector<double> y, ref;
  LogData d;
  LogRow row;
  while (reader.next(row)) {
    d.t.push_back(row.t);
    y.insert(y.end(), row.y.begin(), row.y.end());
    if (reader.has_ref()) ref.insert(ref.end(), row.ref.begin(), row.ref.end());
  }
  const auto n = static_cast<Eigen::Index>(d.t.size());
  const auto N = static_cast<Eigen::Index>(names.size());
  d.Y = Eigen::Map<Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(y.data(), n, N);
  if (reader.has_ref()) {
    d.ref = Eigen::Map<Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(ref.data(), n, 9);
  }
  return d;
}

LogWriter::LogWriter(const std::string& path, const std::vector<std::string>& names, bool with_ref,
                     const std::vector<std::string>& comments, int precision, bool with_delays)
    : file_(path), n_(names.size()), with_ref_(with_ref), with_delays_(with_delays), precision_(precision) {
  std::string h;
  for (const auto& c : comments) h += "# " + c + "\n";
  h += "t";
  for (const auto& n : names) h += "," + n;
  if (with_delays) {
    for (const auto& n : names) h += "," + std::string(kDelayPrefix) + n;
  }
  if (with_ref) {
    for (const char* r : kRefColumns) h += std::string(",") + r;
  }
  h += "\n";
  file_.write(h);
}

void LogWriter::row(double t, const double* y, const double* ref, const double* delays) {
  line_.clear();
  append_number(line_, t, precision_ > 0 ? precision_ + 3 : 0);  // keep sub-microsecond times
  for (size_t i = 0; i < n_; ++i) {
    line_ += ',';
    append_number(line_, y[i], precision_);
  }
  if (with_delays_) {
    for (size_t i = 0; i < n_; ++i) {
      line_ += ',';
      append_number(line_, delays ? delays[i] : 0.0);
    }
  }
  if (with_ref_) {
    for (size_t i = 0; i < 9; ++i) {
      line_ += ',';
      append_number(line_, ref[i], precision_);
    }
  }
  line_ += '\n';
  file_.write(line_);
}

EstimateWriter::EstimateWriter(const std::string& path) : file_(path) {
  file_.write(kEstimateColumns);
  file_.write("\n");
}

namespace {
constexpr int kSdDigits = 10;  // the digit stores below write exactly 10

// The decimal exponent e of v in [1e-13, 1e16): for v >= 1 the largest e <= 15 with
// v >= 10^e; below 1 the largest e >= -13 with v 10^-e >= 1, that product rounded (both
// tests monotone in e and in v). This walk defines e; put_sd takes it from kSdOctaves.
constexpr int sd_exponent_walk(double v) {
  int e = 0;
  if (v >= 1.0) {
    while (e < 15 && v >= kPow10[e + 1]) ++e;
  } else {
    while (e > -13 && !(v * kPow10[-e] >= 1.0)) --e;
  }
  return e;
}

// An octave [2^b, 2^(b+1)) holds at most one power of ten, so over it e is the walk's e0
// at 2^b or e0 + 1, and the walk's next test decides which: v mul >= thr (mul = 1 for
// v >= 1, where the product is exact; thr = inf where e0 is already the largest).
struct SdOctave {
  double mul, thr;
  int e0;
};
constexpr int kSdOctaveMin = -44, kSdOctaveMax = 53;  // the octaves of [1e-13, 1e16)
constexpr auto kSdOctaves = [] {
  std::array<SdOctave, kSdOctaveMax - kSdOctaveMin + 1> t{};
  for (int b = kSdOctaveMin; b <= kSdOctaveMax; ++b) {
    double v = 1.0;  // 2^b, exactly
    for (int i = 0; i < b; ++i) v *= 2.0;
    for (int i = 0; i > b; --i) v *= 0.5;
    const int e = sd_exponent_walk(v);
    SdOctave& o = t[static_cast<size_t>(b - kSdOctaveMin)];
    o.e0 = e;
    if (b >= 0) {
      o.mul = 1.0;
      o.thr = e < 15 ? kPow10[e + 1] : std::numeric_limits<double>::infinity();
    } else {
      o.mul = kPow10[-(e + 1)];  // e <= -1 below 1
      o.thr = 1.0;
    }
  }
  return t;
}();

// put_sd's exponent field for e = -13 .. 15 ("e-13" .. "e+15"), stored as one 4-byte copy.
constexpr int kSdExpMin = -13, kSdExpMax = 15;
constexpr auto kSdExponents = [] {
  std::array<std::array<char, 4>, kSdExpMax - kSdExpMin + 1> t{};
  for (int e = kSdExpMin; e <= kSdExpMax; ++e) {
    const int ae = e < 0 ? -e : e;
    t[static_cast<size_t>(e - kSdExpMin)] = {'e', e < 0 ? '-' : '+', static_cast<char>('0' + ae / 10),
                                             static_cast<char>('0' + ae % 10)};
  }
  return t;
}();

// A value (standard deviation, probability, quaternion, angle) with 10 significant digits
// in scientific notation, the form of to_chars(scientific, 9), without its cost: one
// correctly rounded scaling by an exact power of ten, so the last digit can differ from
// correct rounding only when the value lies within an ulp of a half (relative error below
// 6e-10 either way, inside the 1e-9 to which the daemon's output is compared with
// replay's). Magnitudes outside [1e-13, 1e16) take to_chars; zeros and negative values
// stay on the fast path.
char* put_sd(char* p, double v) {
  constexpr long long kLo = 1000000000LL, kHi = 10000000000LL;  // 10^(digits-1), 10^digits
  if (v == 0.0) {                                               // both zeros, as to_chars writes them
    if (std::signbit(v)) *p++ = '-';
    std::memcpy(p, "0.000000000e+00", 15);
    return p + 15;
  }
  const double mag = std::fabs(v);
  if (!(mag >= 1e-13 && mag < 1e16))
    return std::to_chars(p, p + 32, v, std::chars_format::scientific, kSdDigits - 1).ptr;
  *p = '-';  // quaternion, angles, ... : the sign without a branch (half of them are negative)
  p += v < 0.0 ? 1 : 0;
  v = mag;
  // e without a walk or a branch: v lies in the octave of its binary exponent, in
  // [-44, 53] for these magnitudes (1e-13 > 2^-44, 1e16 < 2^54).
  std::uint64_t bits;
  std::memcpy(&bits, &v, sizeof bits);
  const SdOctave& o = kSdOctaves[static_cast<std::size_t>(((bits >> 52) & 0x7ff) - (1023 + kSdOctaveMin))];
  int e = o.e0 + (v * o.mul >= o.thr ? 1 : 0);
  const auto scaled = [v](int ex) {  // v * 10^(digits - 1 - ex), rounded once, half away from 0
    const int k = kSdDigits - 1 - ex;
    const double x = k >= 0 ? v * kPow10[k] : v / kPow10[-k];
    auto m = static_cast<long long>(x);  // x < 2^53, so x - m is exact
    if (x - static_cast<double>(m) >= 0.5) ++m;
    return m;
  };
  long long m = scaled(e);
  if (m >= kHi && e < 15) m = scaled(++e);
  if (m < kLo && e > -13) m = scaled(--e);
  if (m >= kHi || m < kLo) return std::to_chars(p, p + 32, v, std::chars_format::scientific, kSdDigits - 1).ptr;
  // d.ddddddddd: the first two digits around the point, then the other eight at once,
  // stored where they belong.
  const auto um = static_cast<std::uint64_t>(m);
  const auto top = static_cast<std::uint32_t>(um / 100000000);  // 10 .. 99
  p[0] = kDigitPairs[2 * top];
  p[1] = '.';
  p[2] = kDigitPairs[2 * top + 1];
  put8_digits(p + 3, static_cast<std::uint32_t>(um % 100000000));
  p += 1 + kSdDigits;
  std::memcpy(p, kSdExponents[static_cast<size_t>(e - kSdExpMin)].data(), 4);  // e in [-13, 15] here
  return p + 4;
}
}  // namespace

char* format_estimate(char* line, const State& s) {
  // The time and the 9 state columns (the contract) are the shortest text that reads back
  // exactly; the standard deviations carry 10 significant digits.
  char* p = write_shortest(line, s.t);
  for (int i = 0; i < kXDim; ++i) {
    *p++ = ',';
    p = write_shortest(p, s.x(i));
  }
  for (int i = 0; i < kXDim; ++i) {
    *p++ = ',';
    p = put_sd(p, s.std(i));
  }
  *p++ = ',';
  p = std::to_chars(p, p + 16, s.flags).ptr;
  for (int i = 0; i < 3; ++i) {
    *p++ = ',';
    p = put_sd(p, s.sign_conf(i));
  }
  for (int i = 0; i < 4; ++i) {
    *p++ = ',';
    p = put_sd(p, s.q(i));
  }
  const Vec3 rpy = rpy_from_q(s.q);  // here, not on the estimation thread
  for (int i = 0; i < 3; ++i) {
    *p++ = ',';
    p = put_sd(p, rpy(i));
  }
  *p++ = ',';
  p = put_sd(p, s.yaw_std);
  *p++ = ',';
  p = put_sd(p, s.nis);
  *p++ = '\n';
  return p;
}

void EstimateWriter::write(const State& s) {
  char line[kEstimateRowMax];
  file_.write(std::string_view(line, static_cast<size_t>(format_estimate(line, s) - line)));
}

}  // namespace gfimu
