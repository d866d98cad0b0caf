// Backend for CAN accelerometer nodes over SocketCAN (type can). Optionally sends a
// CANopen-like SYNC frame (configured id, 1-byte counter 1..240) at the sample rate;
// nodes answer with frames that carry the counter and epochs are assembled by counter
// (EpochAssembler). Sample::offset: each node's frame's kernel receive time after the
// epoch's t (its first frame's). Error frames are counted by class, bus-off separately, and logged at
// a bounded rate (a storm is counted in full, not logged in full).
//   An interface that goes down or away (ENETDOWN, ENODEV, ENXIO: `ip link set down`, an
//   unplugged USB adapter) is not a backend failure: the socket is closed and re-opened
//   through `reopen`, with a back-off doubling from 100 ms to 2 s, until frames arrive
//   again (counted: link_errors, reopens; degraded() says so meanwhile).
// Threading and errors: see backend.hpp.
#pragma once

#include "hal/backend.hpp"
#include "hal/can/can_socket.hpp"
#include "hal/can/epoch_assembler.hpp"
#include "hal/log_limiter.hpp"

#include <atomic>
#include <functional>
#include <memory>
#include <optional>

namespace hal {

struct CanSyncOptions {
  std::uint32_t id = 0x80;
  bool extended = false;
  double rate_hz = 250;
};

// Opens the socket again after its interface went down or away; throws std::system_error
// while the interface is missing. Empty: the same socket is polled again after the back-off.
using CanReopen = std::function<std::unique_ptr<CanSocket>()>;

inline constexpr std::int64_t kCanReopenFirstNs = 100'000'000;
inline constexpr std::int64_t kCanReopenMaxNs = 2'000'000'000;

class CanBackend final : public Backend {
 public:
  CanBackend(std::unique_ptr<CanSocket> sock, EpochAssembler assembler, std::size_t channels,
             std::optional<CanSyncOptions> sync, CanReopen reopen = {});

  std::string name() const override { return "can"; }
  std::string source() const override { return ifname_; }
  std::size_t channels() const override { return channels_; }
  bool paced() const override { return true; }
  TimeBase time_base() const override { return TimeBase::kRealtime; }  // kernel receive timestamps (SO_TIMESTAMPNS)
  NextResult next(Sample& out, std::stop_token stop) override;
  std::vector<std::pair<std::string, std::uint64_t>> counters() const override;
  std::string degraded() const override;
  std::vector<NodeInfo> nodes() const override { return asm_.node_info(); }

 private:
  void handle_error_frame(const CanFrame& f);
  void send_sync();
  void link_lost(const std::system_error& e);
  // While the link is lost: waits out the back-off, then re-opens. False: not (yet) open.
  bool restore_link(const std::stop_token& stop);

  std::unique_ptr<CanSocket> sock_;  // null while the link is lost and not re-opened
  const std::string ifname_;         // sock_'s name, readable from any thread
  EpochAssembler asm_;
  std::size_t channels_;
  std::optional<CanSyncOptions> sync_;
  CanReopen reopen_;
  std::uint8_t sync_counter_ = 1;
  std::int64_t next_sync_ns_ = 0;
  // SYNC back-off while the bus is off or sends fail: doubling up to 2 s, cleared by the
  // next frame received.
  std::int64_t sync_backoff_ns_ = 0;
  void back_off_sync();
  // Link back-off: doubling from kCanReopenFirstNs to kCanReopenMaxNs while the link stays
  // lost, cleared by the next frame received.
  std::int64_t link_backoff_ns_ = 0;
  std::int64_t next_reopen_ns_ = 0;
  bool link_lost_ = false;
  std::int64_t link_lost_ns_ = 0;
  LogLimiter error_log_{5, 10'000'000'000};  // error frames: 5 lines, then one per 10 s
  LogLimiter bus_off_log_{3, 10'000'000'000};
  LogLimiter link_log_{5, 10'000'000'000};  // link losses: 5 lines, then one per 10 s
  std::uint64_t seq_ = 0;
  std::atomic<int> link_errno_{0};  // the errno of the lost link, 0 while it is up
  std::atomic<std::uint64_t> epochs_{0}, dropped_{0}, missing_{0}, error_frames_{0}, bus_off_{0}, sync_sent_{0},
      sync_backoffs_{0}, send_errors_{0}, link_errors_{0}, reopens_{0};
};

}  // namespace hal
