#include "hal/can/can_socket.hpp"

#include "hal/clock.hpp"

#include <linux/can.h>
#include <linux/can/error.h>
#include <linux/can/raw.h>
#include <net/if.h>
#include <poll.h>
#include <sys/ioctl.h>
#include <sys/socket.h>
#include <time.h>

#include <algorithm>
#include <cerrno>
#include <cstring>

namespace hal {

using gfimu::throw_errno;

CanSocket::CanSocket(const std::string& ifname, const std::vector<CanFilterId>& ids) : name_(ifname) {
  fd_.reset(::socket(PF_CAN, SOCK_RAW | SOCK_CLOEXEC, CAN_RAW));
  if (!fd_) throw_errno(name_ + ": socket(PF_CAN, SOCK_RAW, CAN_RAW)");
  if (ifname.size() >= IFNAMSIZ) throw std::system_error(ENAMETOOLONG, std::generic_category(), name_);
  ifreq ifr;
  std::memset(&ifr, 0, sizeof ifr);
  std::strncpy(ifr.ifr_name, ifname.c_str(), IFNAMSIZ - 1);
  if (::ioctl(fd_.get(), SIOCGIFINDEX, &ifr) < 0) throw_errno(name_ + ": no such CAN interface (SIOCGIFINDEX)");
  std::vector<can_filter> filters;
  for (const auto& i : ids) {
    can_filter f;
    f.can_id = i.id | (i.extended ? CAN_EFF_FLAG : 0u);
    f.can_mask = (i.extended ? CAN_EFF_MASK : CAN_SFF_MASK) | CAN_EFF_FLAG | CAN_RTR_FLAG;
    filters.push_back(f);
  }
  if (!filters.empty() && ::setsockopt(fd_.get(), SOL_CAN_RAW, CAN_RAW_FILTER, filters.data(),
                                       static_cast<socklen_t>(filters.size() * sizeof(can_filter))) < 0) {
    throw_errno(name_ + ": CAN_RAW_FILTER");
  }
  const can_err_mask_t err_mask = CAN_ERR_MASK;  // every error class, bus-off included
  if (::setsockopt(fd_.get(), SOL_CAN_RAW, CAN_RAW_ERR_FILTER, &err_mask, sizeof err_mask) < 0) {
    throw_errno(name_ + ": CAN_RAW_ERR_FILTER");
  }
  const int on = 1;
  if (::setsockopt(fd_.get(), SOL_SOCKET, SO_TIMESTAMPNS, &on, sizeof on) < 0) throw_errno(name_ + ": SO_TIMESTAMPNS");
  timestamps_ = true;
  sockaddr_can addr;
  std::memset(&addr, 0, sizeof addr);
  addr.can_family = AF_CAN;
  addr.can_ifindex = ifr.ifr_ifindex;
  if (::bind(fd_.get(), reinterpret_cast<sockaddr*>(&addr), sizeof addr) < 0) throw_errno(name_ + ": bind");
}

CanSocket::CanSocket(gfimu::Fd fd, std::string name) : name_(std::move(name)), fd_(std::move(fd)) {}

bool CanSocket::receive(CanFrame& f, std::int64_t& t_ns, int timeout_ms) {
  pollfd p{fd_.get(), POLLIN, 0};
  const int r = ::poll(&p, 1, timeout_ms);
  if (r < 0) {
    if (errno == EINTR) return false;
    throw_errno(name_ + ": poll");
  }
  if (r == 0) return false;
  can_frame cf;
  iovec iov{&cf, sizeof cf};
  alignas(cmsghdr) char ctrl[CMSG_SPACE(sizeof(timespec))];
  msghdr msg;
  std::memset(&msg, 0, sizeof msg);
  msg.msg_iov = &iov;
  msg.msg_iovlen = 1;
  msg.msg_control = ctrl;
  msg.msg_controllen = sizeof ctrl;
  const ssize_t n = ::recvmsg(fd_.get(), &msg, MSG_DONTWAIT);
  if (n < 0) {
    if (errno == EAGAIN || errno == EINTR) return false;
    throw_errno(name_ + ": recvmsg");
  }
  if (n == 0) throw std::system_error(ECONNRESET, std::generic_category(), name_ + ": closed");
  if (static_cast<size_t>(n) < sizeof cf) return false;  // not a classic CAN frame
  t_ns = 0;
  for (cmsghdr* c = CMSG_FIRSTHDR(&msg); c; c = CMSG_NXTHDR(&msg, c)) {
    if (c->cmsg_level == SOL_SOCKET && c->cmsg_type == SCM_TIMESTAMPNS) {
      timespec ts;
      std::memcpy(&ts, CMSG_DATA(c), sizeof ts);
      t_ns = static_cast<std::int64_t>(ts.tv_sec) * 1'000'000'000 + ts.tv_nsec;
    }
  }
  if (t_ns == 0) t_ns = clock_ns(CLOCK_REALTIME);  // a socketpair: no kernel timestamp
  f.error = (cf.can_id & CAN_ERR_FLAG) != 0;
  f.extended = (cf.can_id & CAN_EFF_FLAG) != 0;
  f.rtr = (cf.can_id & CAN_RTR_FLAG) != 0;
  f.id = f.error ? (cf.can_id & CAN_ERR_MASK) : (cf.can_id & (f.extended ? CAN_EFF_MASK : CAN_SFF_MASK));
  f.dlc = std::min<std::uint8_t>(cf.can_dlc, 8);
  std::memcpy(f.data.data(), cf.data, 8);
  return true;
}

void CanSocket::send(const CanFrame& f) {
  can_frame cf;
  std::memset(&cf, 0, sizeof cf);
  cf.can_id = f.id | (f.extended ? CAN_EFF_FLAG : 0u) | (f.rtr ? CAN_RTR_FLAG : 0u);
  cf.can_dlc = f.dlc;
  std::memcpy(cf.data, f.data.data(), 8);
  const ssize_t n = ::send(fd_.get(), &cf, sizeof cf, MSG_DONTWAIT);
  if (n != static_cast<ssize_t>(sizeof cf)) throw_errno(name_ + ": send");
}

CanErrorInfo classify_error(const CanFrame& f) {
  CanErrorInfo e;
  e.bus_off = (f.id & CAN_ERR_BUSOFF) != 0;
  e.controller = (f.id & CAN_ERR_CRTL) != 0;
  e.protocol = (f.id & CAN_ERR_PROT) != 0;
  e.ack = (f.id & CAN_ERR_ACK) != 0;
  return e;
}

bool is_link_error(int err) { return err == ENETDOWN || err == ENODEV || err == ENXIO; }

}  // namespace hal
