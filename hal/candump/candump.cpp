#include "hal/candump/candump.hpp"

#include "hal/clock.hpp"

#include <spdlog/spdlog.h>

#include <time.h>

#include <algorithm>
#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstring>

namespace hal {

namespace {
[[noreturn]] void fail(const std::string& where, std::uint64_t line, const std::string& why) {
  throw CandumpError(where + ":" + std::to_string(line) + ": " + why);
}
int hexval(char c) {
  if (c >= '0' && c <= '9') return c - '0';
  if (c >= 'a' && c <= 'f') return c - 'a' + 10;
  if (c >= 'A' && c <= 'F') return c - 'A' + 10;
  return -1;
}
constexpr std::uint32_t kErrFlag = 0x20000000u;
}  // namespace

CandumpRecord parse_candump_line(std::string_view s, const std::string& where, std::uint64_t ln) {
  while (!s.empty() && (s.back() == '\r' || s.back() == ' ' || s.back() == '\t')) s.remove_suffix(1);
  CandumpRecord r;
  if (s.empty() || s.front() != '(') fail(where, ln, "expected '(timestamp) interface id#data'");
  const auto close = s.find(')');
  if (close == std::string_view::npos) fail(where, ln, "unterminated timestamp");
  const std::string_view ts = s.substr(1, close - 1);
  const auto res = std::from_chars(ts.data(), ts.data() + ts.size(), r.t);
  if (res.ec != std::errc() || res.ptr != ts.data() + ts.size() || !(r.t >= 0)) {
    fail(where, ln, "bad timestamp '" + std::string(ts) + "'");
  }
  std::string_view rest = s.substr(close + 1);
  while (!rest.empty() && rest.front() == ' ') rest.remove_prefix(1);
  const auto sp = rest.find(' ');
  if (sp == 0) fail(where, ln, "missing interface name");
  if (sp == std::string_view::npos) fail(where, ln, "missing 'id#data' after the interface");
  r.iface = std::string(rest.substr(0, sp));
  rest = rest.substr(sp + 1);
  while (!rest.empty() && rest.front() == ' ') rest.remove_prefix(1);
  const auto hash = rest.find('#');
  if (hash == std::string_view::npos) fail(where, ln, "missing '#' between id and data");
  const std::string_view id = rest.substr(0, hash);
  std::string_view data = rest.substr(hash + 1);
  if (id.size() != 3 && id.size() != 8) fail(where, ln, "id '" + std::string(id) + "' must have 3 or 8 hex digits");
  std::uint32_t v = 0;
  for (char c : id) {
    const int h = hexval(c);
    if (h < 0) fail(where, ln, "id '" + std::string(id) + "' is not hexadecimal");
    v = v << 4 | static_cast<std::uint32_t>(h);
  }
  CanFrame& f = r.frame;
  if (id.size() == 8) {
    f.error = (v & kErrFlag) != 0;
    f.extended = !f.error;
    f.id = v & 0x1FFFFFFFu;  // CAN_EFF_MASK, which is also CAN_ERR_MASK
  } else {
    if (v > 0x7FF) fail(where, ln, "standard id above 0x7FF");
    f.id = v;
  }
  if (!data.empty() && data.front() == '#') fail(where, ln, "CAN FD frames are not supported");
  if (!data.empty() && (data.front() == 'R' || data.front() == 'r')) {
    f.rtr = true;
    f.dlc = data.size() > 1 ? static_cast<std::uint8_t>(std::clamp(hexval(data[1]), 0, 8)) : 0;
    return r;
  }
  std::string hex;
  for (char c : data) {
    if (c != '.') hex += c;
  }
  if (hex.size() % 2 != 0) fail(where, ln, "data '" + std::string(data) + "' has an odd number of hex digits");
  if (hex.size() > 16) fail(where, ln, "more than 8 data bytes");
  for (size_t i = 0; i < hex.size(); i += 2) {
    const int hi = hexval(hex[i]), lo = hexval(hex[i + 1]);
    if (hi < 0 || lo < 0) fail(where, ln, "data '" + std::string(data) + "' is not hexadecimal");
    f.data[i / 2] = static_cast<std::uint8_t>(hi << 4 | lo);
  }
  f.dlc = static_cast<std::uint8_t>(hex.size() / 2);
  return r;
}

CandumpBackend::CandumpBackend(CandumpOptions opt, EpochAssembler assembler, std::size_t channels)
    : opt_(std::move(opt)), asm_(std::move(assembler)), channels_(channels) {
  f_ = std::fopen(opt_.file.c_str(), "re");
  if (!f_) throw BackendError(opt_.file + ": cannot open candump log: " + std::strerror(errno));
}

CandumpBackend::~CandumpBackend() {
  if (f_) std::fclose(f_);
}

bool CandumpBackend::read_record(CandumpRecord& r) {
  char buf[512];
  for (;;) {
    if (!std::fgets(buf, sizeof buf, f_)) {
      if (!opt_.loop) return false;
      if (pass_epochs_ == 0) {
        // Looping would spin on this file for ever without delivering a sample.
        throw BackendError(opt_.file + ": loop: a whole pass of the log gave no epoch (" + std::to_string(line_) +
                           " lines, " + std::to_string(pass_frames_) + " frames, " +
                           std::to_string(asm_.unknown_frames()) + " of unknown ids so far, " +
                           std::to_string(error_frames_.load()) +
                           " error frames): no usable frame of the configured nodes to replay");
      }
      pass_epochs_ = 0;
      pass_frames_ = 0;
      std::rewind(f_);
      line_ = 0;
      t_offset_ += (t_last_ - t_first_) + 1e-3;  // time keeps increasing across passes
      continue;
    }
    ++line_;
    std::string_view s(buf);
    while (!s.empty() && (s.back() == '\n' || s.back() == '\r')) s.remove_suffix(1);
    if (s.empty() || s.front() == '#') continue;
    try {
      r = parse_candump_line(s, opt_.file, line_);
    } catch (const CandumpError& e) {
      throw BackendError(e.what());
    }
    ++pass_frames_;
    if (!have_first_) {
      have_first_ = true;
      t_first_ = r.t;
    }
    t_last_ = r.t;
    r.t += t_offset_;
    return true;
  }
}

NextResult CandumpBackend::next(Sample& out, std::stop_token stop) {
  CandumpRecord r;
  while (!stop.stop_requested()) {
    if (!read_record(r)) return NextResult::kEnd;
    if (r.frame.error) {
      error_frames_.fetch_add(1, std::memory_order_relaxed);
      continue;
    }
    const Epoch* e = asm_.feed(r.frame, static_cast<std::int64_t>(std::llround(r.t * 1e9)));
    dropped_.store(asm_.dropped(), std::memory_order_relaxed);
    missing_.store(asm_.missing_nodes(), std::memory_order_relaxed);
    unknown_.store(asm_.unknown_frames(), std::memory_order_relaxed);
    if (!e) continue;
    ++pass_epochs_;
    const double t = static_cast<double>(e->t_ns) * 1e-9;
    std::uint32_t status = 0;
    if (!started_) {
      started_ = true;
      t0_ = t;
      wall0_ns_ = mono_ns();
    } else if (opt_.speed > 0 && ((t - t_prev_) / opt_.speed > opt_.max_wait_s || t < t_prev_)) {
      // A jump forward not waited out (flagged, counted, logged), or backwards: pace from here on.
      if (t > t_prev_) {
        status |= kSampleGapSkipped;
        skipped_gaps_.fetch_add(1, std::memory_order_relaxed);
        if (gap_log_.allow(mono_ns())) {
          const std::uint64_t n = gap_log_.take_left_out();
          spdlog::warn("{}: t jumps by {} s after t = {} (more than {} s of waiting at speed {}): not waited out{}",
                       opt_.file, t - t_prev_, t_prev_, opt_.max_wait_s, opt_.speed,
                       n ? " (" + std::to_string(n) + " more not logged)" : std::string());
        }
      } else {
        backward_steps_.fetch_add(1, std::memory_order_relaxed);
      }
      t0_ = t;
      wall0_ns_ = mono_ns();
    }
    t_prev_ = t;
    if (opt_.speed > 0) {
      const auto due = wall0_ns_ + static_cast<std::int64_t>((t - t0_) / opt_.speed * 1e9);
      for (std::int64_t left; (left = due - mono_ns()) > 0;) {
        if (stop.stop_requested()) return NextResult::kStopped;
        timespec ts{0, static_cast<long>(std::min<std::int64_t>(left, 50'000'000))};
        ::nanosleep(&ts, nullptr);
      }
    }
    out.t = t;
    out.seq = seq_++;
    out.rx_ns = mono_ns();
    out.n = static_cast<int>(channels_);
    out.status = status;
    std::copy(e->y.begin(), e->y.end(), out.y.begin());
    asm_.offsets(*e, out.offset);
    return NextResult::kSample;
  }
  return NextResult::kStopped;
}

std::vector<std::pair<std::string, std::uint64_t>> CandumpBackend::counters() const {
  return {{"dropped_epochs", dropped_.load()},    {"missing_nodes", missing_.load()},
          {"unknown_frames", unknown_.load()},    {"error_frames", error_frames_.load()},
          {"skipped_gaps", skipped_gaps_.load()}, {"backward_steps", backward_steps_.load()}};
}

}  // namespace hal
