// Text of config files written by the tools. Threading: reentrant. No errors.
#pragma once

#include "model/model.hpp"

#include <Eigen/Dense>

#include <string>
#include <vector>

namespace gfimu {

// "sensors:" block for the given sensors (delay only where it is not 0).
std::string sensors_yaml(const std::vector<Sensor>& sensors);
// "calibration:" block with A (one flow list of 12 per sensor) and offset.
std::string calibration_yaml(const Eigen::MatrixXd& A, const Eigen::VectorXd& offset);
// An existing config's text with its top-level calibration block (if any) replaced by a
// new one. Comments and every other key are kept as written.
std::string replace_calibration(const std::string& config_text, const std::string& calibration_block);

}  // namespace gfimu
