// Backend for CAN accelerometer nodes over SocketCAN (type can). Optionally sends a
// CANopen-like SYNC frame (configured id, 1-byte counter 1..240) at the sample rate;
// nodes answer with frames that carry the counter and epochs are assembled by counter
// (EpochAssembler). Error frames are counted by class, bus-off separately, and logged.
// Threading and errors: see backend.hpp.
#pragma once

#include "hal/backend.hpp"
#include "hal/can/can_socket.hpp"
#include "hal/can/epoch_assembler.hpp"

#include <atomic>
#include <memory>
#include <optional>

namespace hal {

struct CanSyncOptions {
  std::uint32_t id = 0x80;
  bool extended = false;
  double rate_hz = 250;
};

class CanBackend final : public Backend {
 public:
  CanBackend(std::unique_ptr<CanSocket> sock, EpochAssembler assembler, std::size_t channels,
             std::optional<CanSyncOptions> sync);

  std::string name() const override { return "can"; }
  std::string source() const override { return sock_->name(); }
  std::size_t channels() const override { return channels_; }
  bool paced() const override { return true; }
  NextResult next(Sample& out, std::stop_token stop) override;
  std::vector<std::pair<std::string, std::uint64_t>> counters() const override;

 private:
  void handle_error_frame(const CanFrame& f);

  std::unique_ptr<CanSocket> sock_;
  EpochAssembler asm_;
  std::size_t channels_;
  std::optional<CanSyncOptions> sync_;
  std::uint8_t sync_counter_ = 1;
  std::int64_t next_sync_ns_ = 0;
  // SYNC back-off while the bus is off or sends fail: doubling up to 2 s, cleared by the
  // next frame received.
  std::int64_t sync_backoff_ns_ = 0;
  void back_off_sync();
  std::uint64_t seq_ = 0;
  std::atomic<std::uint64_t> epochs_{0}, dropped_{0}, missing_{0}, error_frames_{0}, bus_off_{0}, sync_sent_{0}, sync_backoffs_{0},
      send_errors_{0};
};

}  // namespace hal
