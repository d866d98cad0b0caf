#include "hal/can/can_backend.hpp"

#include "hal/clock.hpp"

#include <spdlog/spdlog.h>

#include <time.h>

#include <algorithm>
#include <system_error>

namespace hal {

CanBackend::CanBackend(std::unique_ptr<CanSocket> sock, EpochAssembler assembler, std::size_t channels,
                       std::optional<CanSyncOptions> sync)
    : sock_(std::move(sock)), asm_(std::move(assembler)), channels_(channels), sync_(sync) {
  if (sync_ && !asm_.uses_counter()) {
    throw BackendError(sock_->name() + ": SYNC needs every node to carry the counter (nodes[].counter)");
  }
}

void CanBackend::handle_error_frame(const CanFrame& f) {
  error_frames_.fetch_add(1, std::memory_order_relaxed);
  const CanErrorInfo e = classify_error(f);
  if (e.bus_off) {
    bus_off_.fetch_add(1, std::memory_order_relaxed);
    spdlog::error("{}: CAN bus-off; SYNC backs off until frames arrive again", sock_->name());
    back_off_sync();
  } else {
    spdlog::warn("{}: CAN error frame (class 0x{:x}{}{}{})", sock_->name(), f.id, e.controller ? " controller" : "",
                 e.protocol ? " protocol" : "", e.ack ? " no-ack" : "");
  }
}

NextResult CanBackend::next(Sample& out, std::stop_token stop) {
  while (!stop.stop_requested()) {
    int wait_ms = 50;
    if (sync_) {
      const std::int64_t now = clock_ns(CLOCK_MONOTONIC);
      const auto period = static_cast<std::int64_t>(1e9 / sync_->rate_hz);
      if (next_sync_ns_ == 0 || (sync_backoff_ns_ == 0 && now - next_sync_ns_ > 10 * period)) next_sync_ns_ = now;
      if (now >= next_sync_ns_) {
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
          if (send_errors_.fetch_add(1, std::memory_order_relaxed) == 0) spdlog::warn("{}", e.what());
        }
        sync_counter_ = static_cast<std::uint8_t>(sync_counter_ % 240 + 1);  // CANopen: 1..240
        next_sync_ns_ += period;
        if (!sent) back_off_sync();
        if (sync_backoff_ns_ > 0) next_sync_ns_ = now + sync_backoff_ns_;
      }
      wait_ms = static_cast<int>(std::clamp<std::int64_t>((next_sync_ns_ - clock_ns(CLOCK_MONOTONIC)) / 1'000'000, 0, 50));
    }
    CanFrame f;
    std::int64_t t_ns = 0;
    if (!sock_->receive(f, t_ns, wait_ms)) {
      asm_.expire(clock_ns(CLOCK_REALTIME));
      dropped_.store(asm_.dropped(), std::memory_order_relaxed);
      continue;
    }
    if (f.error) {
      handle_error_frame(f);
      continue;
    }
    if (sync_backoff_ns_ > 0) {
      spdlog::info("{}: frames received again; SYNC at full rate", sock_->name());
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
    return NextResult::kSample;
  }
  return NextResult::kStopped;
}

std::vector<std::pair<std::string, std::uint64_t>> CanBackend::counters() const {
  return {{"epochs", epochs_.load()},         {"dropped_epochs", dropped_.load()},
          {"missing_nodes", missing_.load()}, {"error_frames", error_frames_.load()},
          {"bus_off", bus_off_.load()},       {"sync_sent", sync_sent_.load()},
          {"send_errors", send_errors_.load()}, {"sync_backoffs", sync_backoffs_.load()}};
}

void CanBackend::back_off_sync() {
  if (!sync_) return;
  const auto period = static_cast<std::int64_t>(1e9 / sync_->rate_hz);
  sync_backoff_ns_ = std::clamp<std::int64_t>(sync_backoff_ns_ == 0 ? 10 * period : 2 * sync_backoff_ns_, 1'000'000,
                                              2'000'000'000);
  sync_backoffs_.fetch_add(1, std::memory_order_relaxed);
}

}  // namespace hal
