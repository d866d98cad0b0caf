// Guidance while a person records a field calibration (gfimuctl calibrate): fed the
// samples as they arrive, it says what to do next ("hold still", "turn to a new face")
// and how far the recording is. The stillness test and the pose directions are those of
// calibrate_static (field_calibration.hpp), so the poses it counts are the poses the
// calibration will find in the log.
// Threading: one instance belongs to one thread. Errors: the constructor throws
// CalibrationError for options it cannot follow.
#pragma once

#include "estimation/field_calibration.hpp"

#include <Eigen/Dense>

#include <deque>
#include <string>
#include <vector>

namespace gfimu {

struct GuideOptions {
  enum class Method { kStatic, kGyro } method = Method::kStatic;
  int poses = 12;               // static: distinct still poses to record
  double pose_seconds = 4.0;    // static: seconds still in each
  double window = 0.5;          // s, the stillness window (StaticOptions::window)
  double gyro_seconds = 120.0;  // gyro: length of the hand-held run
};

class CalibrationGuide {
 public:
  enum class Prompt { kHoldStill, kTurnNewFace, kWave, kDone };
  // The directions counted as "faces seen": 6 faces, 12 edges and 8 corners of a cube.
  static constexpr int kDirections = 26;

  CalibrationGuide(const std::vector<Sensor>& plan, const GuideOptions& opt);

  // One sample: t (s, increasing) and its readings (one per sensor of the plan). Returns
  // true when message() changed.
  bool observe(double t, const Eigen::Ref<const Eigen::VectorXd>& y);

  Prompt prompt() const { return prompt_; }
  bool done() const { return prompt_ == Prompt::kDone; }
  // What the person should do now, one sentence.
  const std::string& message() const { return message_; }
  // One status line: poses (static) or seconds and peak rate (gyro), faces seen.
  std::string progress() const;
  int poses() const { return static_cast<int>(dirs_.size()); }
  int faces_seen() const;
  bool still() const { return still_; }

 private:
  void set(Prompt p, std::string msg);
  Vec3 gravity_dir(const Eigen::VectorXd& mean) const;

  GuideOptions opt_;
  Eigen::Matrix3Xd axes_;                 // the plan's unit axes
  Eigen::LDLT<Eigen::Matrix3d> plan_ls_;  // gravity through the plan's axes
  Eigen::VectorXd inv_var_;
  Eigen::Matrix<double, 3, Eigen::Dynamic> rate_rows_;  // the plan's eq. 3 rows of w_i^2
  // The stillness window: its sample times, its readings less ref_ (N a sample, oldest
  // first) and their running sums and sums of squares per sensor.
  std::deque<double> times_, values_;
  Eigen::VectorXd ref_, s1_, s2_;
  int since_sum_ = 0;
  double quiet_ = 1e300;  // the lowest windowed variance ratio seen (the noise's level)
  bool still_ = false;
  double still_since_ = 0.0;
  Eigen::VectorXd still_sum_;
  long still_n_ = 0;
  bool pose_taken_ = false;  // this still period has been counted (or found a repeat)
  std::vector<Vec3> dirs_;
  std::vector<Vec3> cube_;  // the kDirections directions
  unsigned seen_ = 0;       // bit d: direction d of the cube seen while still
  double t0_ = 0.0, t_ = 0.0;
  bool started_ = false;
  double peak_rate_ = 0.0;  // rad/s, from the plan's eq. 3
  Prompt prompt_ = Prompt::kHoldStill;
  std::string message_;
};

}  // namespace gfimu
