// The pure part of gfimu-mqtt: topic names, the payloads built from gfimud's STATE lines
// (docs/fleet.md, "Topics"), the reconnect back-off and the password file. No sockets, no
// clock, no threads: the tests drive it with strings and numbers.
// Threading: value types and reentrant functions. Errors: BridgeError with a message for
// the user (naming the file); the parsers return false instead of throwing.
#pragma once

#include <array>
#include <cstdint>
#include <stdexcept>
#include <string>
#include <string_view>

namespace gfimu::bridge {

class BridgeError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// The three topics of one unit: PREFIX/UNIT/state, PREFIX/UNIT/imu, PREFIX/UNIT/status.
struct Topics {
  std::string state, imu, status;
};
Topics make_topics(std::string_view prefix, std::string_view unit);

// The retained payload of PREFIX/UNIT/status while the unit is not served: the last will
// (the bridge died or lost the broker), a clean exit, and gfimud not reachable.
inline constexpr std::string_view kOffline = "offline";

// The members of a STATE line that the imu payload needs. A member sent as null (a
// non-finite number, docs/protocol.md) or missing reads as NaN, which the formatter treats
// as "no estimate".
struct StateFields {
  double t = 0.0;
  std::array<double, 3> a{}, w{}, a_std{}, w_std{};
  std::array<double, 4> q{};  // [w x y z] as STATE sends it
  double yaw_std = 0.0;
  std::uint32_t flag_bits = 0;
};
// False when the line is not a STATE with t, a, w and flag_bits.
bool parse_state(std::string_view line, StateFields& out);

// STATE flag bits that make a state unfit for the imu topic: `invalid` (16: the last
// valid values repeated) and `stale` (512: the backend is silent) (docs/protocol.md).
inline constexpr std::uint32_t kImuSkipBits = 16u | 512u;

// The sensor_msgs/Imu-shaped JSON of a state, or false (out untouched) for a state that
// carries no usable estimate (kImuSkipBits, or a non-finite t, a or w). Covariances are
// diagonal, the variances squared from the STATE's standard deviations, in ROS's order
// (row-major 3x3). Where a quantity has no estimate its covariance is -1 in element 0
// (ROS sensor_msgs/Imu): the orientation when q is not finite. The orientation's roll and
// pitch variances are 0 ("not known"): the tilt is held by gravity without a covariance;
// yaw's is yaw_std^2. An unknown std (null) makes that block -1 as well.
bool imu_json(const StateFields& s, std::string_view frame_id, std::string& out);

// The WATCH request for `rate` Hz (0: every state): gfimud decimates on the samples'
// clock, so a rate-limited bridge costs the daemon one send per published state only.
std::string watch_request(double rate);

// Capped exponential back-off between reconnection attempts: base, 2 base, 4 base, ...
// up to cap; each delay shortened by up to `jitter` of itself by the caller's uniform
// u in [0, 1), so that a fleet that lost its broker does not come back in lock step.
// reset() after a connection that worked.
class Backoff {
 public:
  Backoff(double base_s, double cap_s, double jitter = 0.25) : base_(base_s), cap_(cap_s), jitter_(jitter) {}
  double next(double u);
  void reset() { attempt_ = 0; }
  int attempts() const { return attempt_; }

 private:
  double base_, cap_, jitter_;
  int attempt_ = 0;
};

// The password in `path`: its first line, without the newline (\n or \r\n). Refuses a
// file that others may read (mode o+r or o+w), an empty one and one over 4096 bytes, with
// a BridgeError naming the file.
std::string read_password_file(const std::string& path);

}  // namespace gfimu::bridge
