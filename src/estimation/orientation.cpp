#include "estimation/orientation.hpp"

#include <algorithm>
#include <cmath>

namespace gfimu {

namespace {
constexpr double kG = 9.80665;
}

void Orientation::reset(const Vec3& a_B) {
  // The rotation that takes the measured "up" (a_B of a body at rest) to world z.
  q_ = a_B.norm() > 0 ? Eigen::Quaterniond::FromTwoVectors(a_B.normalized(), Vec3::UnitZ())
                      : Eigen::Quaterniond::Identity();
  q_.normalize();
  yaw_std_ = 0.0;
}

void Orientation::update(double dt, const Vec3& w, const Vec3& w_std, const Vec3& a_B) {
  Vec3 omega = w;
  static_ = std::abs(a_B.norm() - kG) < cfg_.static_accel && w.norm() < cfg_.static_rate;
  if (static_) {
    // Mahony-style correction: v is "up" predicted in the body frame, a_hat the measured
    // one; a rate k (a_hat x v) turns v towards a_hat (dv/dt = v x w for a world vector).
    const Vec3 v = q_.conjugate() * Vec3::UnitZ();
    omega += cfg_.tilt_gain * a_B.normalized().cross(v);
  }
  const Vec3 th = omega * dt;
  const double ang = th.norm();
  if (ang > 0) q_ = q_ * Eigen::Quaterniond(Eigen::AngleAxisd(ang, th / ang));
  q_.normalize();
  // Heading: the uncertainty of w about the world vertical integrates into yaw. The
  // filter's w errors are correlated over long stretches, so they add linearly (a bound),
  // not as a random walk.
  const Vec3 up_b = q_.conjugate() * Vec3::UnitZ();
  yaw_std_ += up_b.cwiseProduct(w_std).norm() * dt;
}

Vec3 Orientation::rpy() const { return rpy_from_q(Eigen::Vector4d(q_.w(), q_.x(), q_.y(), q_.z())); }

Vec3 rpy_from_q(const Eigen::Vector4d& q_wxyz) {
  const Eigen::Matrix3d R = Eigen::Quaterniond(q_wxyz(0), q_wxyz(1), q_wxyz(2), q_wxyz(3)).toRotationMatrix();
  const double pitch = std::asin(std::clamp(-R(2, 0), -1.0, 1.0));
  const double roll = std::atan2(R(2, 1), R(2, 2));
  const double yaw = std::atan2(R(1, 0), R(0, 0));
  return Vec3(roll, pitch, yaw);
}

}  // namespace gfimu
