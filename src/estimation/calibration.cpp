#include "estimation/calibration.hpp"

#include <Eigen/Householder>

#include <algorithm>
#include <cmath>
#include <sstream>

namespace gfimu {

namespace {
constexpr int kCols = kZDim + 1;  // [z 1] of eq. 5
// A column whose part outside the span of the others is below this fraction of its norm
// is not identifiable from the run.
constexpr double kIdentTol = 1e-3;
// The normal equations solve eq. 7 to about eps cond(M)^2 relative: 1e-12 at this bound,
// where the QR reaches about eps cond(M).
constexpr double kNormalEqMaxCond = 100.0;

const char* column_name(int j) { return j < kZDim ? z_entry_name(j) : "offset (constant)"; }

// Names the columns of the (scaled) reference matrix that are (nearly) linear
// combinations of the others. Only called when the fast check failed.
std::vector<int> unidentifiable(const Eigen::MatrixXd& M) {
  std::vector<int> bad;
  for (int j = 0; j < kCols; ++j) {
    const double nj = M.col(j).norm();
    if (!(nj > 0.0)) {
      bad.push_back(j);
      continue;
    }
    Eigen::MatrixXd others(M.rows(), kCols - 1);
    for (int k = 0, c = 0; k < kCols; ++k) {
      if (k != j) others.col(c++) = M.col(k);
    }
    Eigen::ColPivHouseholderQR<Eigen::MatrixXd> qr(others);
    const Eigen::VectorXd r = M.col(j) - others * qr.solve(M.col(j));
    if (r.norm() < kIdentTol * nj) bad.push_back(j);
  }
  return bad;
}

// The scale of a column of [Z 1] with squared norm sq over n rows: its RMS, or 1 for a
// column of zeros.
double column_scale(double sq, double n) {
  const double rms = std::sqrt(sq / n);
  return rms > 0.0 ? rms : 1.0;
}

// eq. 6 as M X = Y with M = [Z 1] (n x 13); columns scaled to unit RMS for conditioning.
// One pass over Z for the norms and one that writes M (the constant column has RMS 1).
Eigen::MatrixXd scaled_reference(const Eigen::MatrixXd& Z, Eigen::Matrix<double, kCols, 1>& scale) {
  const Eigen::Index n = Z.rows();
  Eigen::MatrixXd M(n, kCols);
  for (int j = 0; j < kZDim; ++j) {
    scale(j) = column_scale(Z.col(j).squaredNorm(), static_cast<double>(n));
    M.col(j) = Z.col(j) * (1.0 / scale(j));
  }
  scale(kZDim) = 1.0;
  M.col(kZDim).setOnes();
  return M;
}

}  // namespace

RecoveredSensor recover_sensor(const Eigen::Ref<const Eigen::Matrix<double, 1, kZDim>>& row) {
  RecoveredSensor out;
  const Vec3 s = row.segment<3>(kZA).transpose();
  out.scale = s.norm();
  out.axis = out.scale > 0.0 ? Vec3(s / out.scale) : Vec3::Zero();
  // The 9 geometric entries are linear in r for a given s (see a_row()):
  //   r x s = -[s]x r;  wi^2: (s_i e_i - s).r;  wiwj: s_i r_j + s_j r_i.
  Eigen::Matrix<double, 9, 3> M;
  M.row(0) << 0, s.z(), -s.y();
  M.row(1) << -s.z(), 0, s.x();
  M.row(2) << s.y(), -s.x(), 0;
  for (int i = 0; i < 3; ++i) {
    M.row(3 + i) = -s.transpose();
    M(3 + i, i) += s(i);
  }
  M.row(6) << s.y(), s.x(), 0;
  M.row(7) << s.z(), 0, s.x();
  M.row(8) << 0, s.z(), s.y();
  const Eigen::Matrix<double, 9, 1> b = row.segment<9>(kZDw).transpose();
  out.position = M.colPivHouseholderQr().solve(b);
  return out;
}

// eq. 7 reduced to 13 x 13: M = [Z 1] with unit-RMS columns (M_j = [Z 1]_j / scale_j) and
// M = Q R (R 13 x 13 upper triangular, Q orthonormal columns), C = Q^T Y (13 x N), and the
// squared norm per sensor of the residual of eq. 6, Y - M R^-1 C.
struct Reduced {
  Eigen::Matrix<double, kCols, 1> scale;
  Eigen::Matrix<double, kCols, kCols> R;
  Eigen::Matrix<double, kCols, Eigen::Dynamic> C;
  Eigen::RowVectorXd residual_ss;
};

// The residual is Y's part outside the columns of Q, so its squared norm per sensor is
// |y|^2 - |c|^2 (clamped at 0 against rounding in an exact fit). The subtraction loses about
// eps |y|^2 with the QR's C, 1e-9 (m/s^2)^2 in a 2 min run at 250 Hz, and eps cond |y|^2
// with the normal equations' C, under 1e-7, where the sum of squares of a 0.05 m/s^2 noise
// floor is 75 (m/s^2)^2.
Eigen::RowVectorXd residual_ss(const Eigen::RowVectorXd& yy, const Eigen::Matrix<double, kCols, Eigen::Dynamic>& C) {
  return (yy - C.colwise().squaredNorm()).cwiseMax(0.0);
}

// By the normal equations: G = M^T M = R^T R (Cholesky) and C = R^-T M^T Y, from the
// products [Z 1]^T [Z 1] and [Z 1]^T Y, one pass each over the n rows, scaled afterwards.
// Their rounding is that of the products, about eps cond(M)^2 relative in [A a_o], so
// calibrate() keeps them only for cond(M) <= kNormalEqMaxCond. False if G is not positive
// definite.
bool reduce_normal(const Eigen::MatrixXd& Y, const Eigen::MatrixXd& Z, const Eigen::RowVectorXd& yy, Reduced& r) {
  const auto n = static_cast<double>(Z.rows());
  Eigen::Matrix<double, kCols, kCols> G = Eigen::Matrix<double, kCols, kCols>::Zero();
  G.topLeftCorner<kZDim, kZDim>().selfadjointView<Eigen::Lower>().rankUpdate(Z.transpose());
  G.row(kZDim).head<kZDim>() = Z.colwise().sum();
  G(kZDim, kZDim) = n;
  Eigen::Matrix<double, kCols, Eigen::Dynamic> B(kCols, Y.cols());
  B.topRows<kZDim>().noalias() = Z.transpose() * Y;
  B.row(kZDim) = Y.colwise().sum();
  for (int j = 0; j < kCols; ++j) r.scale(j) = column_scale(G(j, j), n);
  const Eigen::Matrix<double, kCols, 1> inv = r.scale.cwiseInverse();
  const Eigen::Matrix<double, kCols, kCols> Gs =
      inv.asDiagonal() * Eigen::Matrix<double, kCols, kCols>(G.selfadjointView<Eigen::Lower>()) * inv.asDiagonal();
  const Eigen::LLT<Eigen::Matrix<double, kCols, kCols>> llt(Gs);
  if (llt.info() != Eigen::Success) return false;
  r.R = llt.matrixU();
  r.C = llt.matrixL().solve(inv.asDiagonal() * B);
  r.residual_ss = residual_ss(yy, r.C);
  return true;
}

// By Householder QR of M in place (no pivoting: the 13 columns are few, and the pivoting QR
// costs several times more at n = 30k): C is the top 13 rows of Q^T Y.
void reduce_qr(const Eigen::MatrixXd& Y, const Eigen::MatrixXd& Z, const Eigen::RowVectorXd& yy, Reduced& r) {
  Eigen::MatrixXd M = scaled_reference(Z, r.scale);
  const Eigen::HouseholderQR<Eigen::Ref<Eigen::MatrixXd>> qr(M);
  r.R = qr.matrixQR().topRows(kCols).triangularView<Eigen::Upper>();
  Eigen::MatrixXd QtY = Y;
  QtY.applyOnTheLeft(qr.householderQ().adjoint());
  r.C = QtY.topRows(kCols);
  r.residual_ss = residual_ss(yy, r.C);
}

void describe_sensors(CalibrationResult& res, const std::vector<Sensor>& plan) {
  const Eigen::Index N = res.A.rows();
  res.sensors.resize(static_cast<size_t>(N));
  for (Eigen::Index i = 0; i < N; ++i) {
    auto& rs = res.sensors[static_cast<size_t>(i)];
    rs = recover_sensor(res.A.row(i));
    rs.offset = res.offset(i);
    rs.residual_rms = res.residual_rms(i);
    if (static_cast<size_t>(i) < plan.size()) {
      const auto& p = plan[static_cast<size_t>(i)];
      rs.position_error = (rs.position - p.position).norm();
      rs.axis_error = std::acos(std::clamp(rs.axis.dot(p.axis.normalized()), -1.0, 1.0));
    }
  }
}

CalibrationResult calibrate(const Eigen::MatrixXd& Y, const Eigen::MatrixXd& Z, const std::vector<Sensor>& plan) {
  const Eigen::Index n = Y.rows();
  if (Z.rows() != n || Z.cols() != kZDim) throw CalibrationError("reference z must be n x 12");
  if (n < 2 * kCols) {
    throw CalibrationError("calibration run has " + std::to_string(n) + " samples; at least " +
                           std::to_string(2 * kCols) + " are needed");
  }
  if (!Y.allFinite() || !Z.allFinite()) throw CalibrationError("calibration run contains NaN or Inf");

  // M = Q R, so R has the singular values of M, and the SVD of the 13 x 13 R is the
  // rank-revealing step. The normal equations are kept only where M is well conditioned
  // (a calibration motion gives cond(M) of about 4); otherwise, and for every run that
  // fails the checks below, R comes from the QR.
  const Eigen::RowVectorXd yy = Y.colwise().squaredNorm();
  Reduced red;
  bool by_qr = !reduce_normal(Y, Z, yy, red);
  Eigen::JacobiSVD<Eigen::Matrix<double, kCols, kCols>> svd;
  if (!by_qr) {
    svd.compute(red.R, Eigen::ComputeFullV);
    by_qr = !(svd.singularValues()(0) <= kNormalEqMaxCond * svd.singularValues()(kCols - 1));
  }
  if (by_qr) {
    reduce_qr(Y, Z, yy, red);
    svd.compute(red.R, Eigen::ComputeFullV);
  }
  const auto& sv = svd.singularValues();

  // Identifiability from the SVD: rank 13 (singular values above 1e-10 of the largest),
  // and, with unit-RMS columns, the residual of column j against the others,
  // 1/sqrt((M^T M)^-1_jj) with (M^T M)^-1 = V S^-2 V^T (variance inflation factor).
  bool ok = sv(kCols - 1) > 1e-10 * sv(0);
  double condition = INFINITY;
  if (ok) {
    const Eigen::Matrix<double, kCols, 1> ginv_diag =
        (svd.matrixV().array().square().rowwise() / sv.transpose().array().square()).rowwise().sum();
    for (int j = 0; j < kCols && ok; ++j) {
      const double resid = 1.0 / std::sqrt(ginv_diag(j) * static_cast<double>(n));
      ok = resid >= kIdentTol;
    }
    condition = sv(0) / sv(kCols - 1);
  }
  if (!ok) {
    std::ostringstream msg;
    msg << "the calibration run does not excite every entry of z (eq. 7 needs at least 2 distinct values "
           "of each, independent of the others); not identifiable:";
    Eigen::Matrix<double, kCols, 1> unused;
    for (int j : unidentifiable(scaled_reference(Z, unused))) msg << ' ' << column_name(j);
    msg << ". Use a run that rotates about all three axes (for example gfimu-sim --motion calibration)";
    throw CalibrationError(msg.str());
  }

  // eq. 7: [A a_o]^T = R^-1 C for all sensors at once, unscaled.
  Eigen::MatrixXd X = red.R.triangularView<Eigen::Upper>().solve(red.C);  // 13 x N
  for (int j = 0; j < kCols; ++j) X.row(j) /= red.scale(j);

  CalibrationResult res;
  res.A = X.topRows(kZDim).transpose();
  res.offset = X.row(kZDim).transpose();
  res.condition = condition;
  res.residual_rms = (red.residual_ss / static_cast<double>(n)).cwiseSqrt().transpose();
  describe_sensors(res, plan);
  return res;
}

}  // namespace gfimu
