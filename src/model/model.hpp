// GF-IMU measurement model: eq. 1-3 of Schopp et al., "Sensor Fusion Algorithm and
// Calibration for a Gyroscope-free IMU" (Eurosensors XXIII).
//
// Pure numbers: no files, no YAML, no clocks. Construction throws ModelError on a
// degenerate placement; everything else is noexcept and allocation-free after
// construction. Objects are immutable once built and safe to share between threads.
#pragma once

#include "base/limits.hpp"

#include <Eigen/Dense>

#include <stdexcept>
#include <string>
#include <vector>

namespace gfimu {

// Index constants into z (eq. 2): z = [a_B, dw, wx^2, wy^2, wz^2, wx*wy, wx*wz, wy*wz].
inline constexpr int kZDim = 12;
inline constexpr int kZA = 0;      // a_B, 3 entries
inline constexpr int kZDw = 3;     // angular acceleration, 3 entries
inline constexpr int kZSq = 6;     // wx^2, wy^2, wz^2
inline constexpr int kZCross = 9;  // wx*wy, wx*wz, wy*wz

using Vec3 = Eigen::Vector3d;
using ZVec = Eigen::Matrix<double, kZDim, 1>;
using ZMat = Eigen::Matrix<double, kZDim, kZDim>;

// Human-readable names of the 12 entries of z, for messages and reports.
const char* z_entry_name(int i);

class ModelError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// One single-axis accelerometer (eq. 1): position r (m) in the body frame, sensitive
// axis s (unit vector), white noise std (m/s^2), and the delay (s) of its readings: a
// value of a sample at t was taken at t + delay, plus the offset the backend measured
// (estimation/aligner.hpp). Not part of eq. 1: A does not depend on it.
struct Sensor {
  std::string name;
  Vec3 position = Vec3::Zero();
  Vec3 axis = Vec3::UnitX();
  double noise_std = 0.0;
  double delay = 0.0;
};

// The 12 coefficients of one row of A for a sensor at r with axis s (eq. 1 expanded):
//   s.(a + dw x r + w x (w x r)) = s.a + (r x s).dw + sum_ij c_ij w_i w_j
// with w x (w x r) = w (w.r) - r |w|^2.
Eigen::Matrix<double, 1, kZDim> a_row(const Vec3& r, const Vec3& s);

// z(a_B, w, dw) of eq. 2.
inline ZVec z_of(const Vec3& a, const Vec3& w, const Vec3& dw) {
  ZVec z;
  z << a, dw, w.x() * w.x(), w.y() * w.y(), w.z() * w.z(), w.x() * w.y(), w.x() * w.z(), w.y() * w.z();
  return z;
}

// A validated measurement model y = A z + a_o + n (eq. 2 plus the observation noise of
// section 3). A has full column rank; the direct solution of eq. 3 is precomputed as a
// left pseudo-inverse (weighted by the sensor noise when N > 12), with the covariance of
// the z it gives. The UKF's update uses both (ukf.hpp): this is the one place they are formed.
class Model {
 public:
  // Largest condition number of the noise-whitened A accepted: the information matrix
  // A^T R^-1 A then has one of at most 1e12 and its Cholesky factor keeps 4 digits.
  static constexpr double kMaxCondition = 1e6;

  // A from geometry (eq. 1), zero offsets. Throws ModelError on a degenerate placement.
  explicit Model(std::vector<Sensor> sensors);
  // An explicit [A a_o] (calibration block) for the given sensors (names and noise).
  Model(std::vector<Sensor> sensors, Eigen::MatrixXd A, Eigen::VectorXd offset);

  int size() const { return static_cast<int>(A_.rows()); }
  const std::vector<Sensor>& sensors() const { return sensors_; }
  const Eigen::MatrixXd& A() const { return A_; }
  const Eigen::VectorXd& offset() const { return offset_; }
  const Eigen::VectorXd& noise_var() const { return noise_var_; }
  // Of the noise-whitened A, R^-1/2 A (equal to that of A when all sensors are alike).
  double condition_number() const { return cond_; }
  bool from_calibration() const { return from_calibration_; }

  // Direct solution (eq. 3): z = A^+ (y - a_o), weighted least squares for N > 12.
  ZVec direct(const Eigen::Ref<const Eigen::VectorXd>& y) const;
  // The 12xN matrix of eq. 3 (A^-1, or (A^T R^-1 A)^-1 A^T R^-1).
  const Eigen::Matrix<double, kZDim, Eigen::Dynamic>& pinv() const { return pinv_; }
  // The covariance of direct()'s z from the sensor noise R: A^+ R A^+^T = (A^T R^-1 A)^-1.
  const ZMat& direct_cov() const { return direct_cov_; }

  // Predicted measurement y = A z + a_o.
  Eigen::VectorXd predict(const ZVec& z) const { return A_ * z + offset_; }

 private:
  void validate_and_factor();

  std::vector<Sensor> sensors_;
  Eigen::MatrixXd A_;
  Eigen::VectorXd offset_;
  Eigen::VectorXd noise_var_;
  Eigen::Matrix<double, kZDim, Eigen::Dynamic> pinv_;
  ZMat direct_cov_ = ZMat::Zero();
  double cond_ = 0.0;
  bool from_calibration_ = false;
};

// w from the quadratic entries of z, with the sign fixed so that the largest component is
// positive (the quadratic terms cannot tell w from -w; section 3).
Vec3 omega_from_z(const ZVec& z);

}  // namespace gfimu
