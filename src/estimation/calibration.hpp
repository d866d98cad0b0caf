// Calibration of [A a_o] from a reference motion run (section 4, eq. 5-7).
// Pure numbers in, numbers out. Threading: reentrant. Errors: CalibrationError with a
// message that names the entries of z the run does not identify.
#pragma once

#include "model/model.hpp"

#include <Eigen/Dense>

#include <stdexcept>
#include <string>
#include <vector>

namespace gfimu {

class CalibrationError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// One sensor's physical parameters read back from its row of A (the paper's Fig. 6).
struct RecoveredSensor {
  Vec3 axis = Vec3::Zero();      // unit sensitive axis
  double scale = 0.0;            // |s|: sensitivity relative to the nominal 1
  Vec3 position = Vec3::Zero();  // m, least squares over the 9 geometric entries
  double offset = 0.0;           // a_o, m/s^2
  double residual_rms = 0.0;     // of eq. 6 for this sensor, m/s^2
  double position_error = 0.0;   // |r - r_plan|, m
  double axis_error = 0.0;       // angle between s and s_plan, rad
};

struct CalibrationResult {
  Eigen::MatrixXd A;       // N x 12
  Eigen::VectorXd offset;  // N
  Eigen::VectorXd residual_rms;
  std::vector<RecoveredSensor> sensors;
  double condition = 0.0;  // of the column-scaled reference matrix [Z 1]
  std::string summary;     // the method's own lines for the report (empty: eq. 7's condition)
};

// Y: n x N measurements; Z: n x 12 reference z (eq. 2) for the same samples; plan: the
// construction plan, used only to report the deviations. Reduces eq. 7 to the 13x13 R of
// the column-scaled [Z 1] = Q R and C = Q^T Y, with the rank and condition from an SVD of
// R (rank-revealing). R and C come from the normal equations where cond([Z 1]) <= 100
// (they then lose about eps cond^2, 1e-12 at most), and from Householder QR otherwise.
CalibrationResult calibrate(const Eigen::MatrixXd& Y, const Eigen::MatrixXd& Z, const std::vector<Sensor>& plan);

// Fills res.sensors from res.A, res.offset and res.residual_rms, with the deviations from
// the plan.
void describe_sensors(CalibrationResult& res, const std::vector<Sensor>& plan);

// Invert one row of A (eq. 1 expanded, see a_row()) into axis, scale and position.
RecoveredSensor recover_sensor(const Eigen::Ref<const Eigen::Matrix<double, 1, kZDim>>& row);

}  // namespace gfimu
