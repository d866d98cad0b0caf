#include "hal/can/can_backend.hpp"

#include "hal/clock.hpp"

#include <spdlog/spdlog.h>

#include <time.h>

#include <algorithm>
#include <cstring>
#include <system_error>

namespace hal {

namespace {
constexpr std::int64_t kStopSliceNs = 50'000'000;  // wake within 50 ms of a stop request
}  // namespace

CanBackend::CanBackend(std::unique_ptr<CanSocket> sock, EpochAssembler assembler, std::size_t channels,
                       std::optional<CanSyncOptions> sync, CanReopen reopen)
    : sock_(std::move(sock)),
      ifname_(sock_->name()),
      asm_(std::move(assembler)),
      channels_(channels),
      sync_(sync),
      reopen_(std::move(reopen)) {
  if (sync_ && !asm_.uses_counter()) {
    throw BackendError(ifname_ + ": SYNC needs every node to carry the counter (nodes[].counter)");
  }
}

namespace {
// The tail of a rate-limited line: how many were left out before it, or that the next
// ones will be.
std::string limit_note(LogLimiter& l, const char* what) {
  if (const std::uint64_t n = l.take_left_out(); n > 0) return fmt::format(" ({} more {} not logged)", n, what);
  if (l.exhausted()) return fmt::format(" (further {} are counted in STATUS but not logged for a while)", what);
  return {};
}
}  // namespace

void CanBackend::handle_error_frame(const CanFrame& f) {
  error_frames_.fetch_add(1, std::memory_order_relaxed);
  const CanErrorInfo e = classify_error(f);
  const std::int64_t now = mono_ns();
  if (e.bus_off) {
    bus_off_.fetch_add(1, std::memory_order_relaxed);
    if (bus_off_log_.allow(now)) {
      spdlog::error("{}: CAN bus-off; SYNC backs off until frames arrive again{}", ifname_,
                    limit_note(bus_off_log_, "bus-off frames"));
    }
    back_off_sync();
  } else if (error_log_.allow(now)) {
    spdlog::warn("{}: CAN error frame (class 0x{:x}{}{}{}){}", ifname_, f.id, e.controller ? " controller" : "",
                 e.protocol ? " protocol" : "", e.ack ? " no-ack" : "", limit_note(error_log_, "error frames"));
  }
}

void CanBackend::send_sync() {
  const std::int64_t now = clock_ns(CLOCK_MONOTONIC);
  const auto period = static_cast<std::int64_t>(1e9 / sync_->rate_hz);
  if (next_sync_ns_ == 0 || (sync_backoff_ns_ == 0 && now - next_sync_ns_ > 10 * period)) next_sync_ns_ = now;
  if (now < next_sync_ns_) return;
  CanFrame s;
  s.id = sync_->id;
  s.extended = sync_->extended;
  s.dlc = 1;
  s.data[0] = sync_counter_;
  bool sent = false;
  try {
    sock_->send(s);
    sync_sent_.fetch_add(1, std::memory_order_relaxed);
    sent = true;
  } catch (const std::system_error& e) {
    send_errors_.fetch_add(1, std::memory_order_relaxed);
    // A send can be the call that takes the socket's pending ENETDOWN/ENODEV: the link is
    // lost as much as if receive() had seen it.
    if (is_link_error(e.code().value())) throw;
    if (send_errors_.load(std::memory_order_relaxed) == 1) spdlog::warn("{}", e.what());
  }
  sync_counter_ = static_cast<std::uint8_t>(sync_counter_ % 240 + 1);  // CANopen: 1..240
  next_sync_ns_ += period;
  if (!sent) back_off_sync();
  if (sync_backoff_ns_ > 0) next_sync_ns_ = now + sync_backoff_ns_;
}

void CanBackend::link_lost(const std::system_error& e) {
  const int err = e.code().value();
  link_errors_.fetch_add(1, std::memory_order_relaxed);
  link_errno_.store(err, std::memory_order_relaxed);
  const std::int64_t now = mono_ns();
  const bool first = !link_lost_;
  if (first) {
    link_lost_ = true;
    link_lost_ns_ = now;
    link_backoff_ns_ = kCanReopenFirstNs;
  } else {
    link_backoff_ns_ = std::min(2 * link_backoff_ns_, kCanReopenMaxNs);
  }
  next_reopen_ns_ = now + link_backoff_ns_;
  if (reopen_) sock_.reset();  // closed now; re-opened after the back-off
  // One line per outage (rate-limited against a flapping link); the errors of the re-opened
  // sockets while it lasts are debug lines.
  if (first && link_log_.allow(now)) {
    spdlog::error("{}: CAN interface {} ({}); re-opening with back-off from {} ms to {} s until frames arrive{}",
                  ifname_, err == ENETDOWN ? "down" : "gone", e.what(), kCanReopenFirstNs / 1'000'000,
                  kCanReopenMaxNs / 1'000'000'000, limit_note(link_log_, "link losses"));
  } else if (!first) {
    spdlog::debug("{}: still no link ({}); next re-open in {} ms", ifname_, e.what(), link_backoff_ns_ / 1'000'000);
  }
}

bool CanBackend::restore_link(const std::stop_token& stop) {
  for (std::int64_t left; (left = next_reopen_ns_ - mono_ns()) > 0;) {
    if (stop.stop_requested()) return false;
    timespec ts{0, static_cast<long>(std::min(left, kStopSliceNs))};
    ::nanosleep(&ts, nullptr);
  }
  asm_.expire(clock_ns(CLOCK_REALTIME));  // nothing open before the loss completes after it
  dropped_.store(asm_.dropped(), std::memory_order_relaxed);
  if (sock_) return true;  // no reopen function: the same socket, polled again
  try {
    sock_ = reopen_();
    reopens_.fetch_add(1, std::memory_order_relaxed);
    return true;
  } catch (const std::exception& e) {
    link_backoff_ns_ = std::min(2 * link_backoff_ns_, kCanReopenMaxNs);
    next_reopen_ns_ = mono_ns() + link_backoff_ns_;
    spdlog::debug("{}: re-open failed: {}; next try in {} ms", ifname_, e.what(), link_backoff_ns_ / 1'000'000);
    return false;
  }
}

NextResult CanBackend::next(Sample& out, std::stop_token stop) {
  while (!stop.stop_requested()) {
    if (link_lost_ && next_reopen_ns_ != 0 && !restore_link(stop)) continue;
    next_reopen_ns_ = 0;
    CanFrame f;
    std::int64_t t_ns = 0;
    try {
      int wait_ms = 50;
      if (sync_) {
        send_sync();
        wait_ms =
            static_cast<int>(std::clamp<std::int64_t>((next_sync_ns_ - clock_ns(CLOCK_MONOTONIC)) / 1'000'000, 0, 50));
      }
      if (!sock_->receive(f, t_ns, wait_ms)) {
        asm_.expire(clock_ns(CLOCK_REALTIME));
        dropped_.store(asm_.dropped(), std::memory_order_relaxed);
        continue;
      }
    } catch (const std::system_error& e) {
      if (!is_link_error(e.code().value())) throw;
      link_lost(e);
      continue;
    }
    if (link_lost_) {
      spdlog::info("{}: CAN frames received again, {:.1f} s after the link was lost ({} re-opens so far)", ifname_,
                   static_cast<double>(mono_ns() - link_lost_ns_) * 1e-9, reopens_.load(std::memory_order_relaxed));
      link_lost_ = false;
      link_backoff_ns_ = 0;
      link_errno_.store(0, std::memory_order_relaxed);
    }
    if (f.error) {
      handle_error_frame(f);
      continue;
    }
    if (sync_backoff_ns_ > 0) {
      spdlog::info("{}: frames received again; SYNC at full rate", ifname_);
      sync_backoff_ns_ = 0;
    }
    const Epoch* e = asm_.feed(f, t_ns);
    dropped_.store(asm_.dropped(), std::memory_order_relaxed);
    missing_.store(asm_.missing_nodes(), std::memory_order_relaxed);
    if (!e) continue;
    epochs_.fetch_add(1, std::memory_order_relaxed);
    out.t = static_cast<double>(e->t_ns) * 1e-9;
    out.seq = seq_++;
    out.rx_ns = clock_ns(CLOCK_MONOTONIC);
    out.n = static_cast<int>(channels_);
    out.status = 0;
    std::copy(e->y.begin(), e->y.end(), out.y.begin());
    asm_.offsets(*e, out.offset);
    return NextResult::kSample;
  }
  return NextResult::kStopped;
}

std::vector<std::pair<std::string, std::uint64_t>> CanBackend::counters() const {
  return {{"epochs", epochs_.load()},           {"dropped_epochs", dropped_.load()},
          {"missing_nodes", missing_.load()},   {"error_frames", error_frames_.load()},
          {"bus_off", bus_off_.load()},         {"sync_sent", sync_sent_.load()},
          {"send_errors", send_errors_.load()}, {"sync_backoffs", sync_backoffs_.load()},
          {"link_errors", link_errors_.load()}, {"reopens", reopens_.load()}};
}

std::string CanBackend::degraded() const {
  const int err = link_errno_.load(std::memory_order_relaxed);
  if (err == 0) return {};
  return "CAN interface " + ifname_ + (err == ENETDOWN ? " down" : " gone") + " (" + std::strerror(err) +
         "): re-opening with back-off";
}

void CanBackend::back_off_sync() {
  if (!sync_) return;
  const auto period = static_cast<std::int64_t>(1e9 / sync_->rate_hz);
  sync_backoff_ns_ =
      std::clamp<std::int64_t>(sync_backoff_ns_ == 0 ? 10 * period : 2 * sync_backoff_ns_, 1'000'000, 2'000'000'000);
  sync_backoffs_.fetch_add(1, std::memory_order_relaxed);
}

}  // namespace hal
