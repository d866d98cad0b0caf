// Calibration without a rotation table: from still poses (the multi-position method of
// accelerometer calibration), and from a hand-held run with a strapped-on reference gyro.
// Pure numbers in, numbers out. Threading: reentrant. Errors: CalibrationError with a
// message that names what the log does not identify.
#pragma once

#include "estimation/calibration.hpp"

#include <Eigen/Dense>

#include <vector>

namespace gfimu {

inline constexpr double kStandardGravity = 9.80665;  // m/s^2

// The stillness and pose tests of find_still and calibrate_static, which the recording
// guide (calibration_guide.hpp) applies live. A window is still when its variance,
// averaged over the sensors in units of each one's noise, is below kStillRatio times the
// log's quiet level (the 10th percentile of that average, or the configured noise_std
// where the log is quieter): a window of 0.5 s at 250 Hz estimates a variance to 13 % per
// sensor, 4 % over 12.
inline constexpr double kStillRatio = 3.0;
// Still parts whose gravity directions (read through the plan) differ by less than this
// are one pose: a second visit of a pose adds nothing the first did not.
inline constexpr double kSamePoseRad = 5.0 * 3.14159265358979323846 / 180.0;

struct StaticOptions {
  double gravity = kStandardGravity;  // |g_B| in every pose, m/s^2
  double window = 0.5;                // s, the moving window of the stillness test
  double min_pose = 1.0;              // s, the shortest still part that counts as a pose
  int min_poses = 6;                  // distinct poses needed
};

// One still part of the log: samples [begin, end) and its mean reading per sensor.
struct StillPose {
  Eigen::Index begin = 0, end = 0;
  Eigen::VectorXd mean;
  Vec3 gravity = Vec3::Zero();  // g_B of the pose, body frame (after calibration)
};

struct StaticCalibration {
  CalibrationResult result;      // A = a_row(plan position, s_i), a_o; condition of [g_k/g 1]
  std::vector<StillPose> poses;  // the distinct poses (still parts in one orientation merged)
  int still_parts = 0;           // still parts found before the merge
  double min_singular = 0.0;     // smallest singular value of [g_k/g 1] / sqrt(K)
};

// The still parts of a log (t: n sample times, Y: n x N): a sample is still when the
// variance of every sensor over the window centred on it stays near that sensor's noise.
// Parts shorter than opt.min_pose are dropped; each part loses half a window at either end.
std::vector<StillPose> find_still(const std::vector<double>& t, const Eigen::MatrixXd& Y,
                                  const std::vector<Sensor>& plan, const StaticOptions& opt);

// Axes, scales and offsets from the still poses of a log: y_i = s_i^T g_k + a_o,i with
// |g_k| = gravity, by Levenberg-Marquardt over {s_i, a_o,i, g_k}. The global rotation
// left free by the poses is fixed by turning the axes onto the plan's (Procrustes). The
// positions stay the plan's.
StaticCalibration calibrate_static(const std::vector<double>& t, const Eigen::MatrixXd& Y,
                                   const std::vector<Sensor>& plan, const StaticOptions& opt = {});

struct GyroOptions {
  double gravity = kStandardGravity;
  double max_offset = 0.5;   // s, the time offsets searched: t_gyro = t + offset
  double derivative = 0.02;  // s, half-width of the Savitzky-Golay window for dw
  int iterations = 30;       // of the Gauss-Newton fit
};

struct GyroCalibration {
  CalibrationResult result;
  double time_offset = 0.0;  // s, t_gyro = t + time_offset
  double correlation = 0.0;  // at the chosen offset
  double gravity_fix = 0.0;  // |M - I| of the a_B' = M a_B + b fixed by the gyro's turns
};

// [A a_o] from a hand-held run with a reference gyro (gt: its clock, gw: rad/s in body
// axes). The gyro's clock offset is found by correlation, its w resampled to the log's
// times and differentiated for dw; the physical rows a_row(r_i, s_i)
// and a_o fitted with a_B eliminated per sample. What that fit leaves free of a_B (its
// scale and offset) is fixed by the orientation integrated from the gyro (the velocity
// stays bounded while gravity's integral grows), the origin by the plan's centroid.
GyroCalibration calibrate_gyro(const std::vector<double>& t, const Eigen::MatrixXd& Y, const std::vector<double>& gt,
                               const std::vector<Vec3>& gw, const std::vector<Sensor>& plan,
                               const GyroOptions& opt = {});

}  // namespace gfimu
