#include "estimation/calibration_guide.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>

namespace gfimu {

namespace {

constexpr double kPi = 3.14159265358979323846;

// The 26 directions of the faces, edges and corners of a cube, unit length.
std::vector<Vec3> cube_directions() {
  std::vector<Vec3> d;
  for (int x = -1; x <= 1; ++x) {
    for (int y = -1; y <= 1; ++y) {
      for (int z = -1; z <= 1; ++z) {
        if (x != 0 || y != 0 || z != 0) d.push_back(Vec3(x, y, z).normalized());
      }
    }
  }
  return d;
}

}  // namespace

CalibrationGuide::CalibrationGuide(const std::vector<Sensor>& plan, const GuideOptions& opt)
    : opt_(opt), cube_(cube_directions()) {
  if (plan.size() < 12) throw CalibrationError("the plan has fewer than 12 sensors");
  if (opt.poses < 6) throw CalibrationError("at least 6 poses are needed");
  if (!(opt.pose_seconds > opt.window) || !(opt.window > 0)) {
    throw CalibrationError("pose seconds must be longer than the stillness window");
  }
  if (!(opt.gyro_seconds > 0)) throw CalibrationError("the gyro run's length must be > 0");
  const auto N = static_cast<Eigen::Index>(plan.size());
  axes_.resize(3, N);
  inv_var_.resize(N);
  for (Eigen::Index i = 0; i < N; ++i) {
    const Sensor& s = plan[static_cast<size_t>(i)];
    axes_.col(i) = s.axis.normalized();
    inv_var_(i) = 1.0 / std::pow(s.noise_std > 0.0 ? s.noise_std : 1.0, 2);
  }
  plan_ls_.compute(axes_ * axes_.transpose());
  rate_rows_ = Model(plan).pinv().middleRows(kZSq, 3);
  still_sum_ = Eigen::VectorXd::Zero(N);
  if (opt.method == GuideOptions::Method::kGyro) {
    char buf[200];
    std::snprintf(buf, sizeof buf,
                  "turn the unit by hand through every face, quick turns and slow ones, with short stops, for "
                  "%.0f s",
                  opt.gyro_seconds);
    set(Prompt::kWave, buf);
  } else {
    set(Prompt::kHoldStill, "hold still");
  }
}

Vec3 CalibrationGuide::gravity_dir(const Eigen::VectorXd& mean) const {
  return plan_ls_.solve(axes_ * mean).normalized();
}

int CalibrationGuide::faces_seen() const {
  int n = 0;
  for (unsigned s = seen_; s != 0; s &= s - 1) ++n;
  return n;
}

void CalibrationGuide::set(Prompt p, std::string msg) {
  prompt_ = p;
  message_ = std::move(msg);
}

bool CalibrationGuide::observe(double t, const Eigen::Ref<const Eigen::VectorXd>& y) {
  if (done() || y.size() != axes_.cols() || !y.allFinite()) return false;
  if (!started_) {
    started_ = true;
    t0_ = t;
  }
  t_ = t;
  const std::string before = message_;
  const Prompt prompt_before = prompt_;

  // The window's running sums of y - ref (the first sample), added as a sample comes and
  // taken away as it leaves, summed afresh now and then so that rounding cannot build up.
  const auto N = static_cast<size_t>(y.size());
  if (s1_.size() == 0) {
    ref_ = y;
    s1_ = s2_ = Eigen::VectorXd::Zero(y.size());
  }
  times_.push_back(t);
  for (Eigen::Index i = 0; i < y.size(); ++i) {
    const double d = y(i) - ref_(i);
    values_.push_back(d);
    s1_(i) += d;
    s2_(i) += d * d;
  }
  while (times_.size() > 2 && times_.front() < t - opt_.window) {
    times_.pop_front();
    for (size_t i = 0; i < N; ++i) {
      const double d = values_.front();
      values_.pop_front();
      s1_(static_cast<Eigen::Index>(i)) -= d;
      s2_(static_cast<Eigen::Index>(i)) -= d * d;
    }
  }
  if (++since_sum_ >= 4096) {
    since_sum_ = 0;
    s1_.setZero();
    s2_.setZero();
    for (size_t k = 0; k < values_.size(); ++k) {
      const double d = values_[k];
      s1_(static_cast<Eigen::Index>(k % N)) += d;
      s2_(static_cast<Eigen::Index>(k % N)) += d * d;
    }
  }
  const bool full = times_.back() - times_.front() >= 0.9 * opt_.window && times_.size() >= 8;
  bool still = false;
  if (full) {
    const auto m = static_cast<double>(times_.size());
    const double ratio = ((s2_ - s1_.cwiseAbs2() / m) / (m - 1.0)).cwiseProduct(inv_var_).mean();
    quiet_ = std::min(quiet_, ratio);
    still = ratio < kStillRatio * std::max(1.0, quiet_);
  }
  const Vec3 rate_sq = rate_rows_ * y;
  peak_rate_ = std::max(peak_rate_, std::sqrt(std::max(0.0, rate_sq.sum())));

  if (still && !still_) {
    still_since_ = t;
    still_sum_.setZero();
    still_n_ = 0;
    pose_taken_ = false;
  }
  still_ = still;
  if (still) {
    still_sum_ += y;
    ++still_n_;
    const Vec3 d = gravity_dir(still_sum_ / static_cast<double>(still_n_));
    int best = 0;
    for (int k = 1; k < kDirections; ++k)
      best = d.dot(cube_[static_cast<size_t>(k)]) > d.dot(cube_[static_cast<size_t>(best)]) ? k : best;
    seen_ |= 1u << best;
  }

  if (opt_.method == GuideOptions::Method::kGyro) {
    if (t - t0_ >= opt_.gyro_seconds) set(Prompt::kDone, "recorded: stop moving the unit");
  } else if (still && !pose_taken_ && t - still_since_ >= opt_.pose_seconds) {
    pose_taken_ = true;
    const Vec3 d = gravity_dir(still_sum_ / static_cast<double>(still_n_));
    auto same = std::find_if(dirs_.begin(), dirs_.end(),
                             [&](const Vec3& e) { return std::acos(std::clamp(d.dot(e), -1.0, 1.0)) < kSamePoseRad; });
    if (same != dirs_.end()) {
      set(Prompt::kTurnNewFace,
          "this face is recorded already (pose " + std::to_string(same - dirs_.begin() + 1) + "): turn to a new face");
    } else {
      dirs_.push_back(d);
      if (poses() >= opt_.poses) {
        set(Prompt::kDone, "all " + std::to_string(opt_.poses) + " poses recorded");
      } else {
        set(Prompt::kTurnNewFace,
            "pose " + std::to_string(poses()) + " of " + std::to_string(opt_.poses) + " recorded: turn to a new face");
      }
    }
  } else if (still && !pose_taken_ && prompt_ != Prompt::kHoldStill) {
    set(Prompt::kHoldStill, "hold still");
  }
  return message_ != before || prompt_ != prompt_before;
}

std::string CalibrationGuide::progress() const {
  char buf[160];
  const double elapsed = t_ - t0_;
  if (opt_.method == GuideOptions::Method::kGyro) {
    // Degrees per second: a display for people.
    std::snprintf(buf, sizeof buf, "%5.1f of %.0f s, peak rate %4.0f deg/s, faces seen %d of %d", elapsed,
                  opt_.gyro_seconds, peak_rate_ * 180.0 / kPi, faces_seen(), kDirections);
  } else {
    const double held = still_ && !pose_taken_ ? std::min(t_ - still_since_, opt_.pose_seconds) : 0.0;
    std::snprintf(buf, sizeof buf, "poses %d of %d, still %3.1f of %.1f s%s, %5.1f s", poses(), opt_.poses, held,
                  opt_.pose_seconds, still_ ? "" : " (moving)", elapsed);
  }
  return buf;
}

}  // namespace gfimu
