#include "model/model.hpp"

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <sstream>
#include <utility>

namespace gfimu {

const char* z_entry_name(int i) {
  static const char* const kNames[kZDim] = {"a_x",  "a_y",  "a_z",  "dw_x",  "dw_y",  "dw_z",
                                            "wx^2", "wy^2", "wz^2", "wx*wy", "wx*wz", "wy*wz"};
  return (i >= 0 && i < kZDim) ? kNames[i] : "?";
}

Eigen::Matrix<double, 1, kZDim> a_row(const Vec3& r, const Vec3& s) {
  Eigen::Matrix<double, 1, kZDim> row;
  const double sr = s.dot(r);
  const Vec3 rxs = r.cross(s);  // s.(dw x r) = dw.(r x s)
  row << s.x(), s.y(), s.z(), rxs.x(), rxs.y(), rxs.z(),
      // s.(w (w.r) - r |w|^2): coefficient of wi^2 is s_i r_i - s.r,
      s.x() * r.x() - sr, s.y() * r.y() - sr, s.z() * r.z() - sr,
      // and of wi*wj (i<j) is s_i r_j + s_j r_i.
      s.x() * r.y() + s.y() * r.x(), s.x() * r.z() + s.z() * r.x(), s.y() * r.z() + s.z() * r.y();
  return row;
}

namespace {

std::string describe_degeneracy(const std::vector<Sensor>& sensors, const Eigen::MatrixXd& A) {
  std::ostringstream why;
  // Rule of thumb of section 2: nodes (distinct positions) must not be coplanar and the
  // axes of the whole set must span 3D.
  std::vector<Vec3> nodes;
  for (const auto& s : sensors) {
    bool seen = false;
    for (const auto& n : nodes) seen = seen || (n - s.position).norm() < 1e-9;
    if (!seen) nodes.push_back(s.position);
  }
  Eigen::Matrix3Xd axes(3, static_cast<Eigen::Index>(sensors.size()));
  for (size_t i = 0; i < sensors.size(); ++i) axes.col(static_cast<Eigen::Index>(i)) = sensors[i].axis;
  Eigen::JacobiSVD<Eigen::Matrix3Xd> ax_svd(axes);
  if (ax_svd.singularValues()(2) < 1e-6 * ax_svd.singularValues()(0)) {
    why << "the sensitive axes do not span 3D (dependent axes); ";
  }
  if (nodes.size() < 4) {
    why << "only " << nodes.size() << " distinct sensor position(s); at least 4 non-coplanar nodes are needed; ";
  } else {
    Eigen::Matrix3Xd d(3, static_cast<Eigen::Index>(nodes.size() - 1));
    for (size_t i = 1; i < nodes.size(); ++i) d.col(static_cast<Eigen::Index>(i - 1)) = nodes[i] - nodes[0];
    Eigen::JacobiSVD<Eigen::Matrix3Xd> svd(d);
    if (svd.singularValues()(2) < 1e-6 * svd.singularValues()(0)) why << "the sensor positions are coplanar; ";
  }
  // Which directions of z are lost: the right singular vector of the smallest singular value.
  Eigen::JacobiSVD<Eigen::MatrixXd> svd(A, Eigen::ComputeFullV);
  const Eigen::VectorXd v = svd.matrixV().col(kZDim - 1);
  why << "unobservable combination of z:";
  for (int i = 0; i < kZDim; ++i) {
    if (std::abs(v(i)) > 0.1) why << ' ' << z_entry_name(i);
  }
  return why.str();
}

// The entries of z that a direction of z-space mixes, for messages.
std::string z_names(const Eigen::VectorXd& v) {
  std::string out;
  for (int i = 0; i < kZDim; ++i) {
    if (std::abs(v(i)) > 0.1) out += std::string(" ") + z_entry_name(i);
  }
  return out;
}

// The sensors that observe the lost direction v of z (|A_i v| well above the rest) but
// whose noise is so much larger than the median that whitening removes them: the cause
// when the unwhitened A is well conditioned. Empty when the geometry itself is at fault.
std::string noisy_observers(const std::vector<Sensor>& sensors, const Eigen::MatrixXd& A, const Eigen::VectorXd& var,
                            const Eigen::VectorXd& v) {
  const Eigen::VectorXd seen = (A * v).cwiseAbs();
  const double most = seen.maxCoeff();
  std::vector<double> sorted(var.data(), var.data() + var.size());
  std::nth_element(sorted.begin(), sorted.begin() + static_cast<std::ptrdiff_t>(sorted.size() / 2), sorted.end());
  const double median = sorted[sorted.size() / 2];
  std::ostringstream out;
  bool any = false;
  for (Eigen::Index i = 0; i < A.rows(); ++i) {
    if (seen(i) >= 0.3 * most && var(i) > 1e4 * median) {
      const auto& s = sensors[static_cast<std::size_t>(i)];
      out << (any ? ", " : "") << "'" << s.name << "' (sensors[" << i << "].noise_std " << s.noise_std << " m/s^2)";
      any = true;
    }
  }
  if (any) out << " against a median noise_std of " << std::sqrt(median) << " m/s^2";
  return out.str();
}

}  // namespace

Model::Model(std::vector<Sensor> sensors) : sensors_(std::move(sensors)) {
  const auto n = static_cast<Eigen::Index>(sensors_.size());
  A_.resize(n, kZDim);
  for (Eigen::Index i = 0; i < n; ++i) {
    auto& s = sensors_[static_cast<size_t>(i)];
    A_.row(i) = a_row(s.position, s.axis);
  }
  offset_ = Eigen::VectorXd::Zero(n);
  validate_and_factor();
}

Model::Model(std::vector<Sensor> sensors, Eigen::MatrixXd A, Eigen::VectorXd offset)
    : sensors_(std::move(sensors)), A_(std::move(A)), offset_(std::move(offset)), from_calibration_(true) {
  if (A_.rows() != static_cast<Eigen::Index>(sensors_.size()) || A_.cols() != kZDim) {
    throw ModelError("calibration A must have one row of 12 per sensor (" + std::to_string(sensors_.size()) +
                     " sensors), got " + std::to_string(A_.rows()) + "x" + std::to_string(A_.cols()));
  }
  if (offset_.size() != A_.rows()) {
    throw ModelError("calibration offset must have " + std::to_string(A_.rows()) + " entries, got " +
                     std::to_string(offset_.size()));
  }
  validate_and_factor();
}

void Model::validate_and_factor() {
  const auto n = A_.rows();
  if (n < kZDim) {
    throw ModelError("at least 12 sensors are needed to observe z (eq. 2), got " + std::to_string(n));
  }
  if (!A_.allFinite() || !offset_.allFinite()) throw ModelError("A or offset contains NaN or Inf");
  noise_var_.resize(n);
  for (Eigen::Index i = 0; i < n; ++i) {
    const double sd = sensors_[static_cast<size_t>(i)].noise_std;
    if (!(sd > 0.0) || !std::isfinite(sd)) {
      throw ModelError("sensor '" + sensors_[static_cast<size_t>(i)].name + "': noise_std must be > 0");
    }
    noise_var_(i) = sd * sd;
  }
  // What the filter needs: the noise-whitened A = R^-1/2 A of full column rank with a
  // condition number whose square (that of the information matrix A^T R^-1 A, which the
  // UKF factors by Cholesky) keeps most of double's 16 digits.
  const Eigen::VectorXd winv = noise_var_.cwiseSqrt().cwiseInverse();
  const Eigen::MatrixXd Aw = winv.asDiagonal() * A_;
  Eigen::JacobiSVD<Eigen::MatrixXd> svd(Aw, Eigen::ComputeFullV);
  const auto& sv = svd.singularValues();
  cond_ = sv(kZDim - 1) > 0.0 ? sv(0) / sv(kZDim - 1) : INFINITY;
  const bool factors = Eigen::LLT<Eigen::MatrixXd>(Aw.transpose() * Aw).info() == Eigen::Success;
  if (!(cond_ <= kMaxCondition) || !factors) {
    std::ostringstream msg;
    const Eigen::VectorXd lost = svd.matrixV().col(kZDim - 1);
    const std::string noisy = noisy_observers(sensors_, A_, noise_var_, lost);
    if (!noisy.empty()) {
      msg << "the noise-whitened A (" << n << "x12) is too ill-conditioned for the filter (condition number " << cond_
          << ", at most " << kMaxCondition << "): the combination of z" << z_names(lost)
          << " is seen only by sensors whose noise_std hides it: " << noisy;
    } else {
      msg << "degenerate sensor placement: the noise-whitened A (" << n
          << "x12) does not have full column rank (condition number " << cond_ << ", at most " << kMaxCondition
          << "): " << describe_degeneracy(sensors_, A_);
    }
    throw ModelError(msg.str());
  }
  // eq. 3; for N > 12 the weighted least-squares solution (A^T R^-1 A)^-1 A^T R^-1.
  Eigen::ColPivHouseholderQR<Eigen::MatrixXd> qr(Aw);
  pinv_ = qr.solve(Eigen::MatrixXd(winv.asDiagonal()));
  direct_cov_ = pinv_ * noise_var_.asDiagonal() * pinv_.transpose();
  direct_cov_ = (0.5 * (direct_cov_ + direct_cov_.transpose())).eval();
}

ZVec Model::direct(const Eigen::Ref<const Eigen::VectorXd>& y) const { return pinv_ * (y - offset_); }

Vec3 omega_from_z(const ZVec& z) {
  Vec3 w(std::sqrt(std::max(0.0, z(kZSq + 0))), std::sqrt(std::max(0.0, z(kZSq + 1))),
         std::sqrt(std::max(0.0, z(kZSq + 2))));
  // Signs relative to the largest component, from the cross terms wx*wy, wx*wz, wy*wz.
  int k = 0;
  w.maxCoeff(&k);
  const double cross[3][3] = {{0, z(kZCross + 0), z(kZCross + 1)},
                              {z(kZCross + 0), 0, z(kZCross + 2)},
                              {z(kZCross + 1), z(kZCross + 2), 0}};
  for (int i = 0; i < 3; ++i) {
    if (i != k && cross[k][i] < 0.0) w(i) = -w(i);
  }
  return w;
}

}  // namespace gfimu
