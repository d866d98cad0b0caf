#include "hal/chip/chip_backend.hpp"

#include "hal/clock.hpp"

#include <time.h>

#include <spdlog/spdlog.h>

#include <algorithm>
#include <system_error>

namespace hal {

namespace {
constexpr std::int64_t kStopSliceNs = 50'000'000;  // wake within 50 ms of a stop request
}  // namespace

ChipBackend::ChipBackend(std::vector<ChipNode> nodes, ChipBackendOptions opt) : nodes_(std::move(nodes)), opt_(std::move(opt)) {
  if (nodes_.empty()) throw BackendError(opt_.type + ": no nodes configured");
  for (auto& n : nodes_) n.chip->configure();
}

std::string ChipBackend::source() const {
  std::string s;
  for (const auto& n : nodes_) s += (s.empty() ? "" : " ") + n.chip->name();
  if (opt_.data_ready) s += " drdy " + opt_.data_ready->name();
  return s;
}

bool ChipBackend::wait_trigger(std::int64_t& t_ns, const std::stop_token& stop) {
  if (opt_.data_ready) {
    while (!stop.stop_requested()) {
      if (opt_.data_ready->wait(std::chrono::nanoseconds(kStopSliceNs), t_ns)) {
        counters_.missed_edges.store(opt_.data_ready->missed(), std::memory_order_relaxed);
        return true;
      }
    }
    return false;
  }
  // No data-ready line: a timer at the sample rate; the due time is the sample time. When
  // the thread falls behind, the missed ticks are skipped (and counted), so the sample
  // times stay on the rate's grid.
  const auto period = static_cast<std::int64_t>(1e9 / opt_.rate_hz);
  const std::int64_t now = mono_ns();
  if (next_due_ns_ == 0) next_due_ns_ = now;
  if (now - next_due_ns_ > period) {
    const std::int64_t missed = (now - next_due_ns_) / period;
    next_due_ns_ += missed * period;
    counters_.missed_edges.fetch_add(static_cast<std::uint64_t>(missed), std::memory_order_relaxed);
  }
  while (!stop.stop_requested()) {
    const std::int64_t left = next_due_ns_ - mono_ns();
    if (left <= 0) {
      t_ns = next_due_ns_;
      next_due_ns_ += period;
      return true;
    }
    timespec ts{0, std::min(left, kStopSliceNs)};
    ::nanosleep(&ts, nullptr);
  }
  return false;
}

NextResult ChipBackend::next(Sample& out, std::stop_token stop) {
  for (;;) {
    if (backoff_ns_ > 0) {
      // A bus that keeps failing: pause (waking for stop requests), then re-check every
      // chip before the next read, so a chip that reset is reconfigured.
      counters_.backoffs.fetch_add(1, std::memory_order_relaxed);
      for (std::int64_t left = backoff_ns_; left > 0 && !stop.stop_requested(); left -= kStopSliceNs) {
        timespec ts{0, std::min(left, kStopSliceNs)};
        ::nanosleep(&ts, nullptr);
      }
      if (stop.stop_requested()) return NextResult::kStopped;
      next_check_ns_ = 0;
      next_due_ns_ = 0;  // the timer grid restarts: the pause is not counted as missed ticks
    }
    std::int64_t t_ns = 0;
    if (!wait_trigger(t_ns, stop)) return NextResult::kStopped;
    const std::int64_t now = mono_ns();
    counters_.epochs.fetch_add(1, std::memory_order_relaxed);
    bool ok = true;
    if (now >= next_check_ns_) {
      next_check_ns_ = now + static_cast<std::int64_t>(opt_.recheck_s * 1e9);
      for (auto& n : nodes_) {
        try {
          if (n.chip->verify_and_repair()) counters_.reconfigured.fetch_add(1, std::memory_order_relaxed);
        } catch (const std::system_error&) {
          ok = false;  // a bus error during the check: this epoch is not trusted
          counters_.bus_errors.fetch_add(1, std::memory_order_relaxed);
        }
      }
    }
    out.n = static_cast<int>(opt_.channels);
    for (auto& n : nodes_) {
      std::array<double, 3> v{};
      if (!ok) break;
      if (!n.chip->read_sample(v)) {
        ok = false;
        counters_.bus_errors.fetch_add(1, std::memory_order_relaxed);
        break;
      }
      for (size_t a = 0; a < 3; ++a) {
        if (n.axes[a].channel >= 0) out.y[static_cast<size_t>(n.axes[a].channel)] = n.axes[a].sign * v[a];
      }
    }
    if (!ok) {
      counters_.dropped.fetch_add(1, std::memory_order_relaxed);  // never fuse a stale value
      if (++fail_run_ >= kBackoffAfter) {
        const auto period = static_cast<std::int64_t>(1e9 / opt_.rate_hz);
        backoff_ns_ = backoff_ns_ == 0 ? period : std::min(2 * backoff_ns_, kMaxBackoffNs);
        if (fail_run_ == kBackoffAfter) spdlog::warn("{}: {} failed epochs in a row; backing off", name(), fail_run_);
      }
      continue;
    }
    if (fail_run_ > 0) {
      if (fail_run_ >= kBackoffAfter) spdlog::info("{}: bus reads succeed again after {} failed epochs", name(), fail_run_);
      counters_.recoveries.fetch_add(1, std::memory_order_relaxed);
      fail_run_ = 0;
      backoff_ns_ = 0;
    }
    out.t = static_cast<double>(t_ns) * 1e-9;
    out.seq = seq_++;
    out.rx_ns = now;
    out.status = 0;
    return NextResult::kSample;
  }
}

std::vector<std::pair<std::string, std::uint64_t>> ChipBackend::counters() const {
  return {{"epochs", counters_.epochs.load()},
          {"dropped_epochs", counters_.dropped.load()},
          {"reconfigured", counters_.reconfigured.load()},
          {"missed_edges", counters_.missed_edges.load()},
          {"bus_errors", counters_.bus_errors.load()},
          {"backoffs", counters_.backoffs.load()},
          {"recoveries", counters_.recoveries.load()}};
}

}  // namespace hal
