// A SocketCAN raw socket (Documentation/networking/can.rst): AF_CAN/CAN_RAW bound to one
// interface, with a receive filter for the configured ids, error frames enabled
// (CAN_RAW_ERR_FILTER) and kernel receive timestamps (SO_TIMESTAMPNS, CLOCK_REALTIME).
// It can also wrap an already connected fd (a socketpair in unit tests), which carries
// struct can_frame records without timestamps.
// receive() and send() are virtual so that a unit test can stand in for a link that goes
// down or away (ENETDOWN, ENODEV) without a kernel.
// Threading: one owner thread. Errors: construction, receive() and send() throw
// std::system_error naming the interface, with the errno as its code (is_link_error()
// tells an interface that went down or away); receive() returns false on timeout.
#pragma once

#include "base/fd.hpp"
#include "hal/can/can_frame.hpp"

#include <cstdint>
#include <string>
#include <vector>

namespace hal {

struct CanFilterId {
  std::uint32_t id;
  bool extended;
};

class CanSocket {
 public:
  CanSocket(const std::string& ifname, const std::vector<CanFilterId>& ids);
  CanSocket(gfimu::Fd fd, std::string name);  // an already connected fd (tests)
  virtual ~CanSocket() = default;
  CanSocket(const CanSocket&) = delete;
  CanSocket& operator=(const CanSocket&) = delete;

  // Waits up to timeout_ms for a frame; t_ns is the kernel receive time when available.
  virtual bool receive(CanFrame& f, std::int64_t& t_ns, int timeout_ms);
  virtual void send(const CanFrame& f);
  const std::string& name() const { return name_; }
  int fd() const { return fd_.get(); }

 private:
  std::string name_;
  gfimu::Fd fd_;
  bool timestamps_ = false;
};

// Error-frame classes of a received error frame (linux/can/error.h), for STATUS.
struct CanErrorInfo {
  bool bus_off = false;
  bool controller = false;  // error passive / warning, overflows
  bool protocol = false;
  bool ack = false;
};
CanErrorInfo classify_error(const CanFrame& f);

// An errno that means the interface went down (ENETDOWN: `ip link set down`, a controller
// that stopped) or away (ENODEV: the adapter was unplugged and the socket unbound; ENXIO:
// sending on a socket whose interface is gone). The socket is then re-opened, not failed.
bool is_link_error(int err);

}  // namespace hal
