// A SocketCAN raw socket (Documentation/networking/can.rst): AF_CAN/CAN_RAW bound to one
// interface, with a receive filter for the configured ids, error frames enabled
// (CAN_RAW_ERR_FILTER) and kernel receive timestamps (SO_TIMESTAMPNS, CLOCK_REALTIME).
// It can also wrap an already connected fd (a socketpair in unit tests), which carries
// struct can_frame records without timestamps.
// Threading: one owner thread. Errors: construction and send() throw std::system_error
// naming the interface; receive() returns false on timeout.
#pragma once

#include "hal/can/can_frame.hpp"
#include "hal/fd.hpp"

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
  CanSocket(Fd fd, std::string name);  // an already connected fd (tests)

  // Waits up to timeout_ms for a frame; t_ns is the kernel receive time when available.
  bool receive(CanFrame& f, std::int64_t& t_ns, int timeout_ms);
  void send(const CanFrame& f);
  const std::string& name() const { return name_; }
  int fd() const { return fd_.get(); }

 private:
  std::string name_;
  Fd fd_;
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

}  // namespace hal
