// Orientation from the estimated angular rate: a quaternion integrated from w, with a
// gravity-aided tilt correction while the body is quasi-static (the specific force is
// then gravity, so its direction in the body frame gives roll and pitch). Heading is not
// observable without a gyroscope-free heading reference: it is free, and its drift is
// reported as yaw_std, the integrated uncertainty of w about the vertical.
// Pure numbers. Threading: one owner. Errors: none (inputs must be finite).
#pragma once

#include "model/model.hpp"

#include <Eigen/Geometry>

namespace gfimu {

struct OrientationConfig {
  double tilt_gain = 1.0;     // 1/s: how fast the tilt follows gravity when quasi-static
  double static_accel = 0.5;  // m/s^2: | |a_B| - g | below this counts as quasi-static
  double static_rate = 0.5;   // rad/s: |w| below this counts as quasi-static
};

class Orientation {
 public:
  explicit Orientation(OrientationConfig cfg = {}) : cfg_(cfg) {}

  // Level the estimate on the measured specific force (roll, pitch), yaw 0.
  void reset(const Vec3& a_B);
  // One step of dt seconds with the estimated w (rad/s), its std about the body axes, and
  // the estimated specific force a_B (m/s^2).
  void update(double dt, const Vec3& w, const Vec3& w_std, const Vec3& a_B);

  // Body -> world (world z up).
  const Eigen::Quaterniond& q() const { return q_; }
  // Roll, pitch, yaw (rad), ZYX convention: R = Rz(yaw) Ry(pitch) Rx(roll).
  Vec3 rpy() const;
  double yaw_std() const { return yaw_std_; }
  bool quasi_static() const { return static_; }

 private:
  OrientationConfig cfg_;
  Eigen::Quaterniond q_ = Eigen::Quaterniond::Identity();
  double yaw_std_ = 0.0;
  bool static_ = false;
};

// Roll, pitch, yaw (rad, ZYX as Orientation::rpy) of a quaternion [w x y z]. The
// consumers of a State (the estimate CSV, STATE) call it, so that the estimation thread
// does not spend its two atan2 and an asin on every sample.
Vec3 rpy_from_q(const Eigen::Vector4d& q_wxyz);

}  // namespace gfimu
