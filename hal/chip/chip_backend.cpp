#include "hal/chip/chip_backend.hpp"

#include "hal/clock.hpp"

#include <time.h>

#include <spdlog/spdlog.h>

#include <algorithm>
#include <limits>
#include <system_error>

namespace hal {

namespace {
constexpr std::int64_t kStopSliceNs = 50'000'000;  // wake within 50 ms of a stop request

// The tail of a rate-limited line: how many were left out before it, or that the next
// ones will be.
std::string left_out_note(LogLimiter& l) {
  if (const std::uint64_t n = l.take_left_out(); n > 0) return fmt::format(" ({} more like it not logged)", n);
  if (l.exhausted()) return " (further ones are counted in STATUS, not logged for a while)";
  return {};
}
}  // namespace

ChipBackend::ChipBackend(std::vector<ChipNode> nodes, ChipBackendOptions opt)
    : nodes_(std::move(nodes)), opt_(std::move(opt)) {
  if (nodes_.empty()) throw BackendError(opt_.type + ": no nodes configured");
  if (nodes_.size() > static_cast<std::size_t>(kMaxChannels)) {
    throw BackendError(opt_.type + ": " + std::to_string(nodes_.size()) + " chips, more than " +
                       std::to_string(kMaxChannels));
  }
  temperature_shared_ = std::make_unique<std::atomic<float>[]>(nodes_.size());
  for (std::size_t k = 0; k < nodes_.size(); ++k) temperature_shared_[k].store(temperature_[k]);
  clock_ = opt_.clock ? opt_.clock : std::function<std::int64_t()>(&mono_ns);
  lines_.assign(nodes_.size(), NodeLine{});
  for (auto& n : nodes_) {
    if (n.drdy_is_trigger && !opt_.data_ready) {
      throw BackendError(n.chip->name() + ": said to drive the data-ready line, but there is none");
    }
    n.chip->configure();
  }
  // The tables were just written: the first re-check is one interval away, so the first
  // epoch is not slowed by it (its readings would be taken late).
  next_check_ns_ = mono_ns() + static_cast<std::int64_t>(opt_.recheck_s * 1e9);
}

std::string ChipBackend::source() const {
  std::string s;
  for (const auto& n : nodes_) s += (s.empty() ? "" : " ") + n.chip->name();
  if (opt_.data_ready) s += " drdy " + opt_.data_ready->name();
  return s;
}

std::vector<NodeInfo> ChipBackend::nodes() const {
  std::vector<NodeInfo> out;
  for (const auto& n : nodes_) {
    NodeInfo info{n.chip->name(), {}};
    for (const auto& a : n.axes) {
      if (a.channel >= 0) info.channels.push_back(a.channel);
    }
    out.push_back(std::move(info));
  }
  return out;
}

std::int64_t ChipBackend::node_edge(std::size_t k, std::int64_t t_ns, std::int64_t period_ns) {
  DataReadyLine& line = *nodes_[k].drdy;
  NodeLine& l = lines_[k];
  const std::int64_t half = period_ns / 2;
  std::int64_t edge = l.pending;
  l.pending = 0;
  std::int64_t e = 0;
  if (line.wait(std::chrono::nanoseconds(0), e)) edge = e;  // the newest queued
  const std::int64_t now = clock_();
  if (edge > t_ns - half) {
    // Taken: in the window (or, read late, after it).
  } else if (!l.silent && line.wait(std::chrono::nanoseconds(std::max<std::int64_t>(0, t_ns + half - now)), e)) {
    edge = e;  // a chip whose conversion follows t
  } else {
    edge = 0;
  }
  if (edge != 0) l.last_edge = clock_();
  if (l.last_edge == 0) l.last_edge = now;  // the first epoch: silence counts from here
  const bool silent = clock_() - l.last_edge > static_cast<std::int64_t>(opt_.drdy_timeout_s * 1e9);
  if (silent != l.silent) {
    l.silent = silent;
    silent_nodes_.fetch_add(silent ? 1 : -1, std::memory_order_relaxed);
    if (silent) counters_.node_drdy_timeouts.fetch_add(1, std::memory_order_relaxed);
    if (node_log_.allow(mono_ns())) {
      if (silent) {
        spdlog::warn(
            "{}: data-ready line {} of {} silent for {} s; its offsets come from the transfer times until "
            "it has edges again{}",
            name(), line.name(), nodes_[k].chip->name(), opt_.drdy_timeout_s, left_out_note(node_log_));
      } else {
        spdlog::info("{}: data-ready line {} of {} has edges again{}", name(), line.name(), nodes_[k].chip->name(),
                     left_out_note(node_log_));
      }
    }
  }
  if (edge != 0) return edge;
  return l.silent ? 0 : -1;
}

std::int64_t ChipBackend::node_edge_after_read(std::size_t k, std::int64_t edge, std::int64_t start) {
  std::int64_t e = 0;
  if (!nodes_[k].drdy->wait(std::chrono::nanoseconds(0), e)) return edge;
  lines_[k].last_edge = clock_();
  // A conversion before the read started is what was read; one during the read is left
  // for the next epoch (the reading is taken as the older one).
  if (e <= start) return e;
  lines_[k].pending = e;
  return edge;
}

bool ChipBackend::wait_tick(std::int64_t& t_ns, const std::stop_token& stop) {
  // A timer at the sample rate; the due time is the sample time. When the thread falls
  // behind, the missed ticks are skipped (and counted), so the sample times stay on the
  // rate's grid.
  const auto period = static_cast<std::int64_t>(1e9 / opt_.rate_hz);
  const std::int64_t now = mono_ns();
  if (next_due_ns_ == 0) next_due_ns_ = now;
  if (now - next_due_ns_ > period) {
    const std::int64_t missed = (now - next_due_ns_) / period;
    next_due_ns_ += missed * period;
    timer_missed_ += static_cast<std::uint64_t>(missed);
  }
  while (!stop.stop_requested()) {
    const std::int64_t left = next_due_ns_ - mono_ns();
    if (left <= 0) {
      t_ns = next_due_ns_;
      next_due_ns_ += period;
      return true;
    }
    timespec ts{0, static_cast<long>(std::min(left, kStopSliceNs))};
    ::nanosleep(&ts, nullptr);
  }
  return false;
}

bool ChipBackend::wait_edge(std::int64_t& t_ns, const std::stop_token& stop) {
  // Waits for an edge for at most drdy_timeout after the last one; false on silence (or stop).
  const auto timeout = static_cast<std::int64_t>(opt_.drdy_timeout_s * 1e9);
  if (last_edge_ns_ == 0) last_edge_ns_ = mono_ns();
  while (!stop.stop_requested()) {
    const std::int64_t left = last_edge_ns_ + timeout - mono_ns();
    if (left <= 0) return false;
    if (opt_.data_ready->wait(std::chrono::nanoseconds(std::min(left, kStopSliceNs)), t_ns)) {
      last_edge_ns_ = mono_ns();
      return true;
    }
  }
  return false;
}

bool ChipBackend::wait_trigger(std::int64_t& t_ns, std::uint32_t& status, const std::stop_token& stop) {
  if (!opt_.data_ready) {
    const bool ok = wait_tick(t_ns, stop);
    counters_.missed_edges.store(timer_missed_, std::memory_order_relaxed);
    return ok;
  }
  bool ok = false;
  if (!polling_) {
    ok = wait_edge(t_ns, stop);
    if (!ok && !stop.stop_requested()) {
      // The line has been silent for drdy_timeout: a wire off, or a chip that reset into a
      // state without DRDY. Count it, re-check every chip with the next epoch (a chip that
      // reset is reconfigured, which restores its DRDY output) and poll by timer meanwhile.
      polling_ = true;
      polling_flag_.store(true, std::memory_order_relaxed);
      counters_.drdy_timeouts.fetch_add(1, std::memory_order_relaxed);
      if (drdy_log_.allow(mono_ns())) {
        spdlog::warn(
            "{}: data-ready line {} silent for {} s; re-checking the chips and polling at {} Hz until its edges "
            "return{}",
            name(), opt_.data_ready->name(), opt_.drdy_timeout_s, opt_.rate_hz, left_out_note(drdy_log_));
      }
      next_check_ns_ = 0;
      next_due_ns_ = mono_ns() + static_cast<std::int64_t>(1e9 / opt_.rate_hz);
    }
  }
  if (polling_ && !ok) {
    ok = wait_tick(t_ns, stop);
    std::int64_t edge_ns = 0;
    if (ok && opt_.data_ready->wait(std::chrono::nanoseconds(0), edge_ns)) {
      // An edge again: back on the line, with the edge's time as the sample time.
      polling_ = false;
      polling_flag_.store(false, std::memory_order_relaxed);
      last_edge_ns_ = mono_ns();
      t_ns = edge_ns;
      if (drdy_log_.allow(mono_ns())) {
        spdlog::info("{}: data-ready line {} has edges again; polling stopped{}", name(), opt_.data_ready->name(),
                     left_out_note(drdy_log_));
      }
    } else if (ok) {
      status |= kSampleNoDataReady;
    }
  }
  counters_.missed_edges.store(opt_.data_ready->missed() + timer_missed_, std::memory_order_relaxed);
  return ok;
}

NextResult ChipBackend::next(Sample& out, std::stop_token stop) {
  for (;;) {
    if (backoff_ns_ > 0) {
      // A bus that keeps failing: pause (waking for stop requests), then re-check every
      // chip before the next read, so a chip that reset is reconfigured.
      counters_.backoffs.fetch_add(1, std::memory_order_relaxed);
      for (std::int64_t left = backoff_ns_; left > 0 && !stop.stop_requested(); left -= kStopSliceNs) {
        timespec ts{0, static_cast<long>(std::min(left, kStopSliceNs))};
        ::nanosleep(&ts, nullptr);
      }
      if (stop.stop_requested()) return NextResult::kStopped;
      next_check_ns_ = 0;
      next_due_ns_ = 0;  // the timer grid restarts: the pause is not counted as missed ticks
      if (last_edge_ns_ != 0) last_edge_ns_ = mono_ns();  // nor as silence of the data-ready line
    }
    std::int64_t t_ns = 0;
    std::uint32_t status = 0;
    if (!wait_trigger(t_ns, status, stop)) return NextResult::kStopped;
    const std::int64_t now = mono_ns();
    counters_.epochs.fetch_add(1, std::memory_order_relaxed);
    bool ok = true;
    bool reconfigured = false;
    if (now >= next_check_ns_) {
      next_check_ns_ = now + static_cast<std::int64_t>(opt_.recheck_s * 1e9);
      for (std::size_t k = 0; k < nodes_.size(); ++k) {
        ChipNode& n = nodes_[k];
        try {
          if (n.chip->verify_and_repair()) {
            counters_.reconfigured.fetch_add(1, std::memory_order_relaxed);
            reconfigured = true;
          } else {
            // The chip answered its IDs: its temperature (once a recheck, not per sample).
            double c = 0.0;
            temperature_[k] =
                n.chip->read_temperature(c) ? static_cast<float>(c) : std::numeric_limits<float>::quiet_NaN();
            temperature_shared_[k].store(temperature_[k], std::memory_order_relaxed);
          }
        } catch (const std::system_error& e) {
          // A bus error during the check, or a chip that does not answer (IDs read 0x00 or
          // 0xFF): this epoch is not trusted, and every epoch is checked until it passes.
          ok = false;
          next_check_ns_ = 0;
          counters_.bus_errors.fetch_add(1, std::memory_order_relaxed);
          if (check_log_.allow(now)) spdlog::warn("{}{}", e.what(), left_out_note(check_log_));
        }
      }
    }
    out.n = static_cast<int>(opt_.channels);
    const auto period = static_cast<std::int64_t>(1e9 / opt_.rate_hz);
    const bool on_edge = opt_.data_ready && (status & kSampleNoDataReady) == 0 && !polling_;
    bool slipped = false;
    for (std::size_t k = 0; k < nodes_.size(); ++k) {
      ChipNode& n = nodes_[k];
      if (!ok || reconfigured) break;
      std::int64_t edge = n.drdy ? node_edge(k, t_ns, period) : 0;
      if (edge < 0) {  // no conversion near t: no fresh reading of this chip for this epoch
        slipped = true;
        break;
      }
      if (n.drdy && edge == 0) status |= kSampleNoDataReady;
      std::array<double, 3> v{};
      const std::int64_t start = clock_();
      if (!n.chip->read_sample(v)) {
        ok = false;
        counters_.bus_errors.fetch_add(1, std::memory_order_relaxed);
        break;
      }
      const std::int64_t end = clock_();
      if (edge > 0) edge = node_edge_after_read(k, edge, start);
      // When this chip's reading was taken (the rules in chip_backend.hpp).
      std::int64_t taken = 0;
      if (edge != 0) {
        taken = edge;
      } else if ((n.drdy_is_trigger && on_edge) || opt_.synchronised) {
        // The conversion at t, or a later one when the read started a whole period or more
        // after t (a slow epoch: the configuration check, a late wake-up).
        taken = t_ns + (start > t_ns ? (start - t_ns) / period * period : 0);
      } else {
        taken = opt_.fifo ? start : start + (end - start) / 2;
      }
      const double offset = static_cast<double>(taken - t_ns) * 1e-9;
      for (size_t a = 0; a < 3; ++a) {
        if (n.axes[a].channel >= 0) {
          const auto ch = static_cast<size_t>(n.axes[a].channel);
          out.y[ch] = n.axes[a].sign * v[a];
          out.offset[ch] = offset;
        }
      }
    }
    if (ok && slipped) {
      counters_.drdy_slips.fetch_add(1, std::memory_order_relaxed);
      counters_.dropped.fetch_add(1, std::memory_order_relaxed);
      continue;
    }
    if (ok && reconfigured) {
      // A chip just reconfigured has not measured in its configuration yet: drop the
      // epoch (never fuse its reset-state registers), but it is not a bus failure.
      counters_.dropped.fetch_add(1, std::memory_order_relaxed);
      continue;
    }
    if (!ok) {
      counters_.dropped.fetch_add(1, std::memory_order_relaxed);  // never fuse a stale value
      if (++fail_run_ >= kBackoffAfter) {
        backoff_ns_ = backoff_ns_ == 0 ? period : std::min(2 * backoff_ns_, kMaxBackoffNs);
        if (fail_run_ == kBackoffAfter) spdlog::warn("{}: {} failed epochs in a row; backing off", name(), fail_run_);
      }
      continue;
    }
    if (fail_run_ > 0) {
      if (fail_run_ >= kBackoffAfter)
        spdlog::info("{}: bus reads succeed again after {} failed epochs", name(), fail_run_);
      counters_.recoveries.fetch_add(1, std::memory_order_relaxed);
      fail_run_ = 0;
      backoff_ns_ = 0;
    }
    out.t = static_cast<double>(t_ns) * 1e-9;
    out.temperature = temperature_;
    out.seq = seq_++;
    out.rx_ns = now;
    out.status = status;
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
          {"recoveries", counters_.recoveries.load()},
          {"drdy_timeouts", counters_.drdy_timeouts.load()},
          {"node_drdy_timeouts", counters_.node_drdy_timeouts.load()},
          {"drdy_slips", counters_.drdy_slips.load()}};
}

std::vector<double> ChipBackend::temperatures() const {
  std::vector<double> out(nodes_.size());
  for (std::size_t k = 0; k < nodes_.size(); ++k) out[k] = temperature_shared_[k].load(std::memory_order_relaxed);
  return out;
}

std::string ChipBackend::degraded() const {
  std::string why;
  if (polling_flag_.load(std::memory_order_relaxed)) {
    why = fmt::format("data-ready line {} silent: polling the chips at {} Hz", opt_.data_ready->name(), opt_.rate_hz);
  }
  if (const int n = silent_nodes_.load(std::memory_order_relaxed); n > 0) {
    why += fmt::format("{}{} chip data-ready line{} silent: offsets from the transfer times", why.empty() ? "" : "; ",
                       n, n == 1 ? "" : "s");
  }
  return why;
}

}  // namespace hal
