#include "daemon/replay_backend.hpp"

#include "hal/clock.hpp"
#include "io/log_csv.hpp"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <ctime>

namespace gfimu::daemon {

namespace {

using hal::mono_ns;

// Wake at least this often while pacing, so a stop request is seen quickly.
constexpr std::int64_t kMaxSleepNs = 50'000'000;

std::string left_out_note(std::uint64_t n) {
  return n ? " (" + std::to_string(n) + " more not logged)" : std::string();
}

}  // namespace

ReplayBackend::ReplayBackend(ReplayOptions opt) : opt_(std::move(opt)), row_(std::make_unique<LogRow>()) {
  if (opt_.channels.size() > static_cast<std::size_t>(hal::kMaxChannels)) {
    throw hal::BackendError(opt_.file + ": " + std::to_string(opt_.channels.size()) + " channels, at most " +
                            std::to_string(hal::kMaxChannels) + " are supported");
  }
  if (!(opt_.speed >= 0.0) || !std::isfinite(opt_.speed))
    throw hal::BackendError(opt_.file + ": replay speed must be >= 0");
  if (!(opt_.max_wait_s > 0.0)) throw hal::BackendError(opt_.file + ": replay max_wait_s must be > 0");
  try {
    reader_ = std::make_unique<LogReader>(opt_.file, opt_.channels);
  } catch (const std::exception& e) {
    throw hal::BackendError(e.what());
  }
}

ReplayBackend::~ReplayBackend() = default;

bool ReplayBackend::read_row() {
  try {
    return reader_->next(*row_);
  } catch (const std::exception& e) {
    throw hal::BackendError(e.what());
  }
}

bool ReplayBackend::sleep_until(std::int64_t due_ns, const std::stop_token& stop) {
  for (;;) {
    if (stop.stop_requested()) return false;
    const std::int64_t now = mono_ns();
    if (now >= due_ns) return true;
    const std::int64_t until = std::min(due_ns, now + kMaxSleepNs);
    timespec ts{};
    ts.tv_sec = static_cast<time_t>(until / 1'000'000'000);
    ts.tv_nsec = static_cast<long>(until % 1'000'000'000);
    // Absolute sleeps do not accumulate drift over a long file.
    while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, nullptr) == EINTR) {
    }
  }
}

hal::NextResult ReplayBackend::next(hal::Sample& out, std::stop_token stop) {
  if (stop.stop_requested()) return hal::NextResult::kStopped;
  std::uint32_t status = 0;
  if (!read_row()) {
    if (!opt_.loop || !started_) return hal::NextResult::kEnd;
    reader_->rewind();
    if (!read_row()) return hal::NextResult::kEnd;
    // Continue the time axis: one pass plus one sample period later.
    t_offset_ += (t_last_ - t_first_) + (period_ > 0.0 ? period_ : 0.0);
    status |= hal::kSampleLooped;
  }
  const double t = row_->t + t_offset_;
  if (!started_) {
    started_ = true;
    t_first_ = row_->t;
    t0_ = t;
    wall0_ns_ = mono_ns();
  } else {
    const double step = t - t_prev_;
    if (opt_.speed > 0.0 && step / opt_.speed > opt_.max_wait_s) {
      // Not waited out: deliver now with its own t, and pace the rest from this row.
      status |= hal::kSampleGapSkipped;
      skipped_gaps_.fetch_add(1, std::memory_order_relaxed);
      if (gap_log_.allow(mono_ns())) {
        spdlog::warn("{}: t jumps by {} s after t = {} (more than {} s of waiting at speed {}): not waited out{}",
                     opt_.file, step, t_prev_, opt_.max_wait_s, opt_.speed, left_out_note(gap_log_.take_left_out()));
      }
      t0_ = t;
      wall0_ns_ = mono_ns();
    } else if (opt_.speed > 0.0 && step < 0.0) {
      backward_steps_.fetch_add(1, std::memory_order_relaxed);
      t0_ = t;
      wall0_ns_ = mono_ns();
    } else if (period_ == 0.0 && t_offset_ == 0.0 && row_->t > t_last_) {
      period_ = row_->t - t_last_;
    }
  }
  t_last_ = row_->t;
  t_prev_ = t;

  if (opt_.speed > 0.0) {
    const double wall_s = (t - t0_) / opt_.speed;
    const auto due = wall0_ns_ + static_cast<std::int64_t>(std::llround(wall_s * 1e9));
    if (mono_ns() > due + 100'000'000) status |= hal::kSampleOverrun;  // > 100 ms late
    if (!sleep_until(due, stop)) return hal::NextResult::kStopped;
  }

  out.t = t;
  out.seq = seq_++;
  out.n = static_cast<int>(opt_.channels.size());
  out.status = status;
  for (std::size_t i = 0; i < opt_.channels.size(); ++i) {
    const double v = row_->y[i];
    if (!std::isfinite(v)) out.status |= hal::kSampleBadValue;
    out.y[i] = v;
    out.offset[i] = row_->offset[i];  // the log's delay_ column (0 without one)
  }
  out.rx_ns = mono_ns();
  return hal::NextResult::kSample;
}

bool ReplayBackend::measures_offsets() const { return reader_->has_delays(); }

std::vector<std::pair<std::string, std::uint64_t>> ReplayBackend::counters() const {
  return {{"skipped_gaps", skipped_gaps_.load()}, {"backward_steps", backward_steps_.load()}};
}

}  // namespace gfimu::daemon
