#include "estimation/field_calibration.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <numeric>
#include <string>

namespace gfimu {

namespace {

constexpr double kPi = 3.14159265358979323846;
// The quietest tenth of a log with still poses varies as the noise does; far above it, the
// log has none.
constexpr double kMaxQuietRatio = 25.0;
// A plan axis this close to a body axis, or to across it, counts as along it or across it
// (the gyro method's per-axis origins, calibrate_gyro).
constexpr double kAlignedRad = 5.0 * kPi / 180.0;
// Smallest singular value of [g_k/g 1]/sqrt(K) accepted: 12 poses spread over the sphere
// give about 0.58, poses on one great circle (or a cone) give 0.
constexpr double kMinPoseSingular = 0.15;

double noise_of(const Sensor& s) { return s.noise_std > 0.0 ? s.noise_std : 1.0; }

// One Levenberg-Marquardt iteration (Marquardt 1963): the step dx of
// (H + mu diag H) dx = grad is tried; candidate(dx) evaluates it and returns its cost. The
// first step whose cost is not above `cost` is kept (accept(), `cost` becomes its cost) and
// divides mu by 3; a worse one multiplies mu by 4, at most `tries` times. False when no
// step was kept: the fit has stalled.
template <class Candidate, class Accept>
bool lm_iteration(const Eigen::MatrixXd& H, const Eigen::VectorXd& grad, double& cost, double& mu, int tries,
                  Candidate&& candidate, Accept&& accept) {
  const Eigen::VectorXd floor = Eigen::VectorXd::Constant(H.rows(), 1e-12 * H.diagonal().maxCoeff());
  for (int t = 0; t < tries; ++t) {
    Eigen::MatrixXd Hd = H;
    Hd.diagonal() += mu * H.diagonal() + floor;
    const double c2 = candidate(Hd.ldlt().solve(grad));
    if (c2 <= cost) {
      accept();
      cost = c2;
      mu = std::max(1e-9, mu / 3.0);
      return true;
    }
    mu *= 4.0;
  }
  return false;
}

Eigen::Matrix3Xd plan_axes(const std::vector<Sensor>& plan) {
  Eigen::Matrix3Xd S(3, static_cast<Eigen::Index>(plan.size()));
  for (size_t i = 0; i < plan.size(); ++i) S.col(static_cast<Eigen::Index>(i)) = plan[i].axis.normalized();
  return S;
}

// The rotation R that minimises sum |R a_i - b_i|^2 over unit vectors (Kabsch).
Eigen::Matrix3d procrustes(const Eigen::Matrix3Xd& a, const Eigen::Matrix3Xd& b) {
  const Eigen::Matrix3d H = a * b.transpose();
  const Eigen::JacobiSVD<Eigen::Matrix3d> svd(H, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Matrix3d D = Eigen::Matrix3d::Identity();
  D(2, 2) = (svd.matrixV() * svd.matrixU().transpose()).determinant() < 0 ? -1.0 : 1.0;
  return svd.matrixV() * D * svd.matrixU().transpose();
}

// Two unit vectors perpendicular to the unit g, the tangent plane of the sphere |g| = 1.
Eigen::Matrix<double, 3, 2> tangent(const Vec3& g) {
  const Vec3 e = std::abs(g.x()) < 0.9 ? Vec3::UnitX() : Vec3::UnitY();
  Eigen::Matrix<double, 3, 2> B;
  B.col(0) = g.cross(e).normalized();
  B.col(1) = g.cross(B.col(0));
  return B;
}

// Smallest singular value of [g_k 1] / sqrt(K) for unit g_k.
double pose_singular(const std::vector<Vec3>& dirs) {
  const auto K = static_cast<Eigen::Index>(dirs.size());
  Eigen::MatrixXd M(K, 4);
  for (Eigen::Index k = 0; k < K; ++k) M.row(k) << dirs[static_cast<size_t>(k)].transpose(), 1.0;
  M /= std::sqrt(static_cast<double>(K));
  const Eigen::JacobiSVD<Eigen::MatrixXd> svd(M);
  return svd.singularValues()(3);
}

}  // namespace

std::vector<StillPose> find_still(const std::vector<double>& t, const Eigen::MatrixXd& Y,
                                  const std::vector<Sensor>& plan, const StaticOptions& opt) {
  const Eigen::Index n = Y.rows();
  const Eigen::Index N = Y.cols();
  std::vector<StillPose> out;
  if (n < 8 || static_cast<Eigen::Index>(t.size()) != n) return out;
  const double dt = (t.back() - t.front()) / static_cast<double>(n - 1);
  if (!(dt > 0.0)) throw CalibrationError("the log's times do not increase");
  const Eigen::Index h = std::max<Eigen::Index>(2, std::llround(0.5 * opt.window / dt));
  if (n < 2 * h + 2) return out;
  // Windowed variance from running sums of y - y_0 (kept small against cancellation).
  Eigen::MatrixXd S1 = Eigen::MatrixXd::Zero(n + 1, N), S2 = Eigen::MatrixXd::Zero(n + 1, N);
  for (Eigen::Index k = 0; k < n; ++k) {
    const Eigen::RowVectorXd d = Y.row(k) - Y.row(0);
    S1.row(k + 1) = S1.row(k) + d;
    S2.row(k + 1) = S2.row(k) + d.cwiseProduct(d);
  }
  Eigen::RowVectorXd inv_var(N);
  for (Eigen::Index i = 0; i < N; ++i) inv_var(i) = 1.0 / std::pow(noise_of(plan[static_cast<size_t>(i)]), 2);
  const auto m = static_cast<double>(2 * h + 1);
  std::vector<double> ratio(static_cast<size_t>(n), INFINITY);
  for (Eigen::Index k = h; k < n - h; ++k) {
    const Eigen::RowVectorXd s1 = S1.row(k + h + 1) - S1.row(k - h);
    const Eigen::RowVectorXd s2 = S2.row(k + h + 1) - S2.row(k - h);
    const Eigen::RowVectorXd var = (s2 - s1.cwiseProduct(s1) / m) / (m - 1.0);
    ratio[static_cast<size_t>(k)] = var.cwiseProduct(inv_var).mean();
  }
  std::vector<double> sorted(ratio.begin() + h, ratio.end() - h);
  std::nth_element(sorted.begin(), sorted.begin() + static_cast<std::ptrdiff_t>(sorted.size() / 10), sorted.end());
  const double quiet = sorted[sorted.size() / 10];
  if (!(quiet <= kMaxQuietRatio)) return out;
  const double limit = kStillRatio * std::max(1.0, quiet);
  const auto min_len = static_cast<Eigen::Index>(std::ceil(opt.min_pose / dt));
  for (Eigen::Index k = 0; k < n;) {
    if (!(ratio[static_cast<size_t>(k)] < limit)) {
      ++k;
      continue;
    }
    Eigen::Index e = k;
    while (e < n && ratio[static_cast<size_t>(e)] < limit) ++e;
    StillPose p;
    p.begin = k + h;  // the window of a sample near the edge still saw some of the motion
    p.end = e - h;
    if (p.end - p.begin >= min_len) {
      p.mean = Y.middleRows(p.begin, p.end - p.begin).colwise().mean().transpose();
      out.push_back(std::move(p));
    }
    k = e;
  }
  return out;
}

StaticCalibration calibrate_static(const std::vector<double>& t, const Eigen::MatrixXd& Y,
                                   const std::vector<Sensor>& plan, const StaticOptions& opt) {
  const Eigen::Index N = Y.cols();
  if (static_cast<size_t>(N) != plan.size()) throw CalibrationError("the log and the plan differ in sensors");
  if (!Y.allFinite()) throw CalibrationError("the log contains NaN or Inf");
  if (!(opt.gravity > 0.0)) throw CalibrationError("gravity must be > 0");
  StaticCalibration out;
  std::vector<StillPose> parts = find_still(t, Y, plan, opt);
  out.still_parts = static_cast<int>(parts.size());

  // Merge parts in one orientation: gravity read through the plan's axes.
  const Eigen::Matrix3Xd Sp = plan_axes(plan);
  const Eigen::Matrix3d plan_gram = Sp * Sp.transpose();
  const Eigen::LDLT<Eigen::Matrix3d> plan_ls(plan_gram);
  std::vector<StillPose> poses;
  std::vector<Vec3> dirs;
  std::vector<Eigen::Index> count;
  for (auto& p : parts) {
    const Vec3 d = plan_ls.solve(Sp * p.mean).normalized();
    const auto len = p.end - p.begin;
    bool merged = false;
    for (size_t k = 0; k < poses.size() && !merged; ++k) {
      if (std::acos(std::clamp(d.dot(dirs[k]), -1.0, 1.0)) < kSamePoseRad) {
        const auto c = static_cast<double>(count[k]);
        poses[k].mean = (poses[k].mean * c + p.mean * static_cast<double>(len)) / (c + static_cast<double>(len));
        count[k] += len;
        merged = true;
      }
    }
    if (!merged) {
      poses.push_back(p);
      dirs.push_back(d);
      count.push_back(len);
    }
  }
  const auto K = static_cast<Eigen::Index>(poses.size());
  if (K < opt.min_poses) {
    throw CalibrationError(std::to_string(K) + " still poses found (" + std::to_string(parts.size()) +
                           " still parts), " + std::to_string(opt.min_poses) +
                           " needed: hold the unit still for a few seconds in each of at least " +
                           std::to_string(opt.min_poses) + " orientations that point each axis up and down");
  }
  out.min_singular = pose_singular(dirs);
  if (out.min_singular < kMinPoseSingular) {
    char buf[320];
    std::snprintf(buf, sizeof buf,
                  "the %lld poses do not identify axes and offsets: the smallest singular value of the pose "
                  "directions [g_k/g 1]/sqrt(K) is %.3f (at least %.2f needed); turn gravity into opposite "
                  "directions along all three axes",
                  static_cast<long long>(K), out.min_singular, kMinPoseSingular);
    throw CalibrationError(buf);
  }

  // Levenberg-Marquardt over x = [s_i (3N), a_o (N), tangent steps of g_k (2K)], residual
  // (ybar_ki - s_i^T g_k - a_o,i) sqrt(n_k) / sigma_i: the pose means weighted by their
  // standard errors.
  const double g = opt.gravity;
  Eigen::Matrix3Xd S = Sp;
  Eigen::VectorXd o = Eigen::VectorXd::Zero(N);
  std::vector<Vec3> G = dirs;  // unit directions
  Eigen::MatrixXd W(K, N);
  for (Eigen::Index k = 0; k < K; ++k) {
    for (Eigen::Index i = 0; i < N; ++i) {
      W(k, i) = std::sqrt(static_cast<double>(count[static_cast<size_t>(k)])) / noise_of(plan[static_cast<size_t>(i)]);
    }
  }
  const auto residual = [&](const Eigen::Matrix3Xd& s, const Eigen::VectorXd& off, const std::vector<Vec3>& gd) {
    Eigen::VectorXd r(K * N);
    for (Eigen::Index k = 0; k < K; ++k) {
      for (Eigen::Index i = 0; i < N; ++i) {
        r(k * N + i) =
            (poses[static_cast<size_t>(k)].mean(i) - g * s.col(i).dot(gd[static_cast<size_t>(k)]) - off(i)) * W(k, i);
      }
    }
    return r;
  };
  const Eigen::Index P = 4 * N + 2 * K;
  Eigen::VectorXd r = residual(S, o, G);
  double cost = r.squaredNorm();
  double lambda = 1e-3;
  for (int it = 0; it < 100; ++it) {
    Eigen::MatrixXd J = Eigen::MatrixXd::Zero(K * N, P);
    std::vector<Eigen::Matrix<double, 3, 2>> B(static_cast<size_t>(K));
    for (Eigen::Index k = 0; k < K; ++k) {
      B[static_cast<size_t>(k)] = tangent(G[static_cast<size_t>(k)]);
      for (Eigen::Index i = 0; i < N; ++i) {
        const Eigen::Index row = k * N + i;
        const double w = W(k, i);
        J.block<1, 3>(row, 3 * i) = -w * g * G[static_cast<size_t>(k)].transpose();
        J(row, 3 * N + i) = -w;
        J.block<1, 2>(row, 4 * N + 2 * k) = -w * g * S.col(i).transpose() * B[static_cast<size_t>(k)];
      }
    }
    Eigen::Matrix3Xd S2 = S;
    Eigen::VectorXd o2 = o;
    std::vector<Vec3> G2 = G;
    Eigen::VectorXd r2;
    const auto candidate = [&](const Eigen::VectorXd& dx) {
      for (Eigen::Index i = 0; i < N; ++i) S2.col(i) = S.col(i) + dx.segment<3>(3 * i);
      o2 = o + dx.segment(3 * N, N);
      for (Eigen::Index k = 0; k < K; ++k) {
        G2[static_cast<size_t>(k)] =
            (G[static_cast<size_t>(k)] + B[static_cast<size_t>(k)] * dx.segment<2>(4 * N + 2 * k)).normalized();
      }
      r2 = residual(S2, o2, G2);
      return r2.squaredNorm();
    };
    const auto accept = [&] {
      S = S2;
      o = o2;
      G = G2;
      r = r2;
    };
    const double before = cost;
    if (!lm_iteration(J.transpose() * J, -(J.transpose() * r), cost, lambda, 20, candidate, accept)) break;
    if (before - cost <= 1e-12 * (1.0 + cost)) break;  // converged
  }

  // The poses fix every axis relative to the others and to gravity, not their common
  // rotation: turn the unit axes onto the plan's (the frame the positions are given in).
  Eigen::Matrix3Xd unit_axes(3, N);
  for (Eigen::Index i = 0; i < N; ++i) unit_axes.col(i) = S.col(i).normalized();
  const Eigen::Matrix3d R = procrustes(unit_axes, Sp);
  S = R * S;
  for (auto& d : G) d = R * d;

  CalibrationResult& res = out.result;
  res.A.resize(N, kZDim);
  res.offset = o;
  for (Eigen::Index i = 0; i < N; ++i) res.A.row(i) = a_row(plan[static_cast<size_t>(i)].position, S.col(i));
  // Residual per sensor over every still sample (the noise floor when the fit is right).
  Eigen::VectorXd ss = Eigen::VectorXd::Zero(N);
  double used = 0;
  for (const auto& p : parts) {
    const Vec3 d = plan_ls.solve(Sp * p.mean).normalized();
    size_t best = 0;
    for (size_t k = 1; k < dirs.size(); ++k) best = d.dot(dirs[k]) > d.dot(dirs[best]) ? k : best;
    const Eigen::VectorXd pred = g * (S.transpose() * G[best]) + o;
    for (Eigen::Index k = p.begin; k < p.end; ++k) ss += (Y.row(k).transpose() - pred).cwiseAbs2();
    used += static_cast<double>(p.end - p.begin);
  }
  res.residual_rms = (ss / used).cwiseSqrt();
  res.condition = 1.0 / out.min_singular;
  describe_sensors(res, plan);
  for (Eigen::Index k = 0; k < K; ++k) poses[static_cast<size_t>(k)].gravity = g * G[static_cast<size_t>(k)];
  out.poses = std::move(poses);
  char buf[256];
  std::snprintf(buf, sizeof buf,
                "static calibration: %lld poses (%d still parts, %.1f s still), |g| %.5f m/s^2, smallest singular "
                "value of [g_k/g 1]/sqrt(K) %.3f; positions are the plan's\n",
                static_cast<long long>(K), out.still_parts,
                used * (t.back() - t.front()) / static_cast<double>(t.size() - 1), g, out.min_singular);
  res.summary = buf;
  return out;
}

namespace {

// Pearson correlation of a(k) with b at t_k + d (b linearly interpolated on its own
// times), over the samples that fall inside b's span.
double correlation_at(const std::vector<double>& t, const Eigen::VectorXd& a, const std::vector<double>& bt,
                      const Eigen::VectorXd& b, double d) {
  double sa = 0, sb = 0, saa = 0, sbb = 0, sab = 0, m = 0;
  size_t j = 0;
  for (size_t k = 0; k < t.size(); ++k) {
    const double x = t[k] + d;
    if (x < bt.front() || x > bt.back()) continue;
    while (j + 2 < bt.size() && bt[j + 1] < x) ++j;
    const double u = (x - bt[j]) / (bt[j + 1] - bt[j]);
    const double bv = b(static_cast<Eigen::Index>(j)) * (1.0 - u) + b(static_cast<Eigen::Index>(j + 1)) * u;
    const double av = a(static_cast<Eigen::Index>(k));
    sa += av;
    sb += bv;
    saa += av * av;
    sbb += bv * bv;
    sab += av * bv;
    m += 1;
  }
  if (m < 10) return -1.0;
  const double va = saa - sa * sa / m, vb = sbb - sb * sb / m;
  return va > 0 && vb > 0 ? (sab - sa * sb / m) / std::sqrt(va * vb) : -1.0;
}

// The offset d in [lo, hi] (grid step) that maximises correlation_at, refined on a grid a
// tenth as fine and then by a parabola through the best point and its neighbours.
double best_offset(const std::vector<double>& t, const Eigen::VectorXd& a, const std::vector<double>& bt,
                   const Eigen::VectorXd& b, double lo, double hi, double step, double& corr) {
  double centre = 0.0;
  for (int pass = 0; pass < 2; ++pass) {
    const int steps = static_cast<int>(std::floor((hi - lo) / step + 1e-9));
    std::vector<double> c(static_cast<size_t>(steps + 1));
    int best = 0;
    for (int s = 0; s <= steps; ++s) {
      c[static_cast<size_t>(s)] = correlation_at(t, a, bt, b, lo + s * step);
      if (c[static_cast<size_t>(s)] > c[static_cast<size_t>(best)]) best = s;
    }
    centre = lo + best * step;
    corr = c[static_cast<size_t>(best)];
    if (best > 0 && best < steps) {
      const auto at = static_cast<size_t>(best);
      const double cm = c[at - 1], c0 = c[at], cp = c[at + 1];
      const double den = cm - 2 * c0 + cp;
      if (den < 0) centre += 0.5 * step * (cm - cp) / den;
    }
    lo = centre - step;
    hi = centre + step;
    step /= 10.0;
  }
  return centre;
}

// w and dw at time x from a local cubic fit to the gyro samples within +/-h (a
// Savitzky-Golay filter on non-uniform times). False where fewer than 6 samples fall in.
bool local_cubic(const std::vector<double>& gt, const std::vector<Vec3>& gw, double x, double h, size_t& j, Vec3& w,
                 Vec3& dw) {
  while (j < gt.size() && gt[j] < x - h) ++j;
  Eigen::Matrix4d M = Eigen::Matrix4d::Zero();
  Eigen::Matrix<double, 4, 3> B = Eigen::Matrix<double, 4, 3>::Zero();
  int m = 0;
  for (size_t i = j; i < gt.size() && gt[i] <= x + h; ++i, ++m) {
    const double u = (gt[i] - x) / h;
    const Eigen::Vector4d p(1.0, u, u * u, u * u * u);
    M += p * p.transpose();
    B += p * gw[i].transpose();
  }
  if (m < 6) return false;
  const Eigen::LDLT<Eigen::Matrix4d> ldlt(M);
  if (ldlt.info() != Eigen::Success) return false;
  const Eigen::Matrix<double, 4, 3> c = ldlt.solve(B);
  w = c.row(0).transpose();
  dw = c.row(1).transpose() / h;
  return w.allFinite() && dw.allFinite();
}

// The 9 rotational entries of z (eq. 2) from w and dw.
Eigen::Matrix<double, 9, 1> rotational(const Vec3& w, const Vec3& dw) {
  Eigen::Matrix<double, 9, 1> q;
  q << dw, w.x() * w.x(), w.y() * w.y(), w.z() * w.z(), w.x() * w.y(), w.x() * w.z(), w.y() * w.z();
  return q;
}

}  // namespace

GyroCalibration calibrate_gyro(const std::vector<double>& t, const Eigen::MatrixXd& Y, const std::vector<double>& gt,
                               const std::vector<Vec3>& gw, const std::vector<Sensor>& plan, const GyroOptions& opt) {
  const Eigen::Index n = Y.rows();
  const Eigen::Index N = Y.cols();
  if (static_cast<size_t>(N) != plan.size()) throw CalibrationError("the log and the plan differ in sensors");
  if (!Y.allFinite()) throw CalibrationError("the log contains NaN or Inf");
  if (gt.size() < 16 || gt.size() != gw.size()) throw CalibrationError("the gyro log has fewer than 16 samples");
  for (size_t i = 1; i < gt.size(); ++i) {
    if (!(gt[i] > gt[i - 1])) throw CalibrationError("the gyro log's times do not increase");
  }
  if (n < 100) throw CalibrationError("the log has fewer than 100 samples");
  const double dt = (t.back() - t.front()) / static_cast<double>(n - 1);
  const double gdt = (gt.back() - gt.front()) / static_cast<double>(gt.size() - 1);
  GyroCalibration out;

  // The clock offset: |w|^2 of the gyro against the sum of the quadratic entries of z the
  // plan's A reads from the accelerometers (offsets and plan errors scale and shift it,
  // which the correlation ignores).
  const Model plan_model(plan);
  const Eigen::RowVectorXd quad = plan_model.pinv().middleRows(kZSq, 3).colwise().sum();
  const Eigen::VectorXd acc_sq = Y * quad.transpose();
  Eigen::VectorXd gyro_sq(static_cast<Eigen::Index>(gt.size()));
  for (size_t i = 0; i < gt.size(); ++i) gyro_sq(static_cast<Eigen::Index>(i)) = gw[i].squaredNorm();
  out.time_offset = best_offset(t, acc_sq, gt, gyro_sq, -opt.max_offset, opt.max_offset, dt, out.correlation);
  if (!(out.correlation > 0.5)) {
    char buf[200];
    std::snprintf(buf, sizeof buf,
                  "the gyro does not match the log: the best correlation of |w|^2 over +/-%.2f s of clock "
                  "offset is %.2f",
                  opt.max_offset, out.correlation);
    throw CalibrationError(buf);
  }

  // w and dw at the log's times.
  const double h = std::max(opt.derivative, 3.0 * gdt);
  std::vector<Eigen::Index> rows;
  std::vector<Vec3> w, dw;
  size_t j = 0;
  for (Eigen::Index k = 0; k < n; ++k) {
    Vec3 wk, dwk;
    if (local_cubic(gt, gw, t[static_cast<size_t>(k)] + out.time_offset, h, j, wk, dwk)) {
      rows.push_back(k);
      w.push_back(wk);
      dw.push_back(dwk);
    }
  }
  const auto m = static_cast<Eigen::Index>(rows.size());
  if (m < 100) throw CalibrationError("the gyro log overlaps fewer than 100 samples of the log");
  Eigen::MatrixXd Yv(m, N);
  Eigen::MatrixXd Q(m, 9);
  for (Eigen::Index k = 0; k < m; ++k) {
    Yv.row(k) = Y.row(rows[static_cast<size_t>(k)]);
    Q.row(k) = rotational(w[static_cast<size_t>(k)], dw[static_cast<size_t>(k)]).transpose();
  }

  // The rows are physical, y_i = s_i^T (a_B + M r_i) + a_o,i with M = [dw]x + [w]x[w]x
  // (eq. 1), and a_B is unknown per sample. Gauss-Newton over theta_i = (s_i, r_i, a_o,i)
  // with a_B eliminated: a_B is its weighted least-squares value for the current theta, and
  // the normal equations are reduced by the Schur complement of its 3 x 3 blocks (as in
  // bundle adjustment). The gauge (origin, scale and offset of a_B) is left to the damping
  // and fixed below.
  std::vector<Eigen::Matrix3d> Mk(static_cast<size_t>(m));
  const auto cross = [](const Vec3& v) {
    Eigen::Matrix3d X;
    X << 0, -v.z(), v.y(), v.z(), 0, -v.x(), -v.y(), v.x(), 0;
    return X;
  };
  for (Eigen::Index k = 0; k < m; ++k) {
    const Eigen::Matrix3d W = cross(w[static_cast<size_t>(k)]);
    Mk[static_cast<size_t>(k)] = cross(dw[static_cast<size_t>(k)]) + W * W;
  }
  Eigen::Matrix3Xd S = plan_axes(plan);
  Eigen::Matrix3Xd R(3, N);
  for (Eigen::Index i = 0; i < N; ++i) R.col(i) = plan[static_cast<size_t>(i)].position;
  Eigen::VectorXd o = Eigen::VectorXd::Zero(N);
  Eigen::VectorXd wgt(N);
  for (Eigen::Index i = 0; i < N; ++i) wgt(i) = 1.0 / std::pow(noise_of(plan[static_cast<size_t>(i)]), 2);
  const auto rows_of = [&](const Eigen::Matrix3Xd& s, const Eigen::Matrix3Xd& r) {
    Eigen::MatrixXd A(N, kZDim);
    for (Eigen::Index i = 0; i < N; ++i) A.row(i) = a_row(r.col(i), s.col(i));
    return A;
  };
  // a_B (m x 3) for the given rows, and the weighted cost.
  const auto specific_force = [&](const Eigen::Matrix3Xd& s, const Eigen::Matrix3Xd& r, const Eigen::VectorXd& off,
                                  double* cost) {
    const Eigen::Matrix3d Haa = s * wgt.asDiagonal() * s.transpose();
    const Eigen::LDLT<Eigen::Matrix3d> ldlt(Haa);
    Eigen::MatrixXd a(m, 3);
    double c = 0;
    for (Eigen::Index k = 0; k < m; ++k) {
      const Eigen::Matrix3d& M = Mk[static_cast<size_t>(k)];
      Eigen::VectorXd e(N);
      for (Eigen::Index i = 0; i < N; ++i) e(i) = Yv(k, i) - s.col(i).dot(M * r.col(i)) - off(i);
      const Vec3 ak = ldlt.solve(s * wgt.asDiagonal() * e);
      a.row(k) = ak.transpose();
      if (cost) c += (e - s.transpose() * ak).cwiseAbs2().dot(wgt);
    }
    if (cost) *cost = c;
    return a;
  };
  const Eigen::Index P = 7 * N;
  double cost = 0;
  Eigen::MatrixXd a = specific_force(S, R, o, &cost);
  double mu = 1e-4;
  for (int it = 0; it < opt.iterations; ++it) {
    Eigen::MatrixXd H = Eigen::MatrixXd::Zero(P, P);
    Eigen::VectorXd grad = Eigen::VectorXd::Zero(P);
    const Eigen::Matrix3d Haa = S * wgt.asDiagonal() * S.transpose();
    const Eigen::Matrix3d Lc = Eigen::LLT<Eigen::Matrix3d>(Haa.inverse()).matrixL();
    Eigen::MatrixXd Bk(P, 3);
    for (Eigen::Index k = 0; k < m; ++k) {
      const Eigen::Matrix3d& M = Mk[static_cast<size_t>(k)];
      const Vec3 ak = a.row(k).transpose();
      for (Eigen::Index i = 0; i < N; ++i) {
        Eigen::Matrix<double, 7, 1> jac;
        jac << ak + M * R.col(i), M.transpose() * S.col(i), 1.0;
        const double e = Yv(k, i) - S.col(i).dot(ak + M * R.col(i)) - o(i);
        H.block<7, 7>(7 * i, 7 * i).noalias() += wgt(i) * jac * jac.transpose();
        grad.segment<7>(7 * i) += wgt(i) * e * jac;
        Bk.middleRows<7>(7 * i).noalias() = wgt(i) * jac * S.col(i).transpose();
      }
      H.selfadjointView<Eigen::Lower>().rankUpdate(Bk * Lc, -1.0);
    }
    H = H.selfadjointView<Eigen::Lower>();
    Eigen::Matrix3Xd S2 = S, R2 = R;
    Eigen::VectorXd o2 = o;
    Eigen::MatrixXd a2;
    const auto candidate = [&](const Eigen::VectorXd& dx) {
      for (Eigen::Index i = 0; i < N; ++i) {
        S2.col(i) = S.col(i) + dx.segment<3>(7 * i);
        R2.col(i) = R.col(i) + dx.segment<3>(7 * i + 3);
        o2(i) = o(i) + dx(7 * i + 6);
      }
      double c2 = 0;
      a2 = specific_force(S2, R2, o2, &c2);
      return c2;
    };
    const auto accept = [&] {
      S = S2;
      R = R2;
      o = o2;
      a = std::move(a2);
    };
    const double before = cost;
    if (!lm_iteration(H, grad, cost, mu, 12, candidate, accept)) break;
    if (before - cost <= 1e-10 * cost) break;  // converged
  }

  // The fit leaves a_B free up to a'_k = M a_k + b + e_k where the rows can follow: a common
  // scale (and per axis for axes along the body axes), an offset, and, for sensors whose
  // axes are along the body axes, an origin per axis: component j of e_k = (M_k c_j)_j,
  // which moves the positions of the sensors along axis j by c_j. The gyro's orientation
  // fixes them: with R the body's turn since the start (integrated from w),
  // R a' = dv/dt + G with G the gravity of the start frame, |G| = g, so
  // v(t) = v_0 + sum R a' dt - G t stays a hand's speed while G t grows by g a second.
  // Least squares over the unknowns [M, b, v_0, C, G] with |G| = g: G is the eigenvector of
  // the smallest eigenvalue of the 3 x 3 Schur complement of the others.
  constexpr int kU = 27, kB = 9, kV0 = 12, kC = 15, kG = 24;
  Eigen::Matrix<double, kU, kU> Nrm = Eigen::Matrix<double, kU, kU>::Zero();
  {
    Eigen::Quaterniond q = Eigen::Quaterniond::Identity();
    Eigen::Matrix<double, 3, kU> D = Eigen::Matrix<double, 3, kU>::Zero();
    D.block<3, 3>(0, kV0).setIdentity();
    const double t0 = t[static_cast<size_t>(rows.front())];
    for (Eigen::Index k = 0; k + 1 < m; ++k) {
      const double h_k = t[static_cast<size_t>(rows[static_cast<size_t>(k + 1)])] -
                         t[static_cast<size_t>(rows[static_cast<size_t>(k)])];
      const Vec3& w0 = w[static_cast<size_t>(k)];
      const Vec3& w1 = w[static_cast<size_t>(k + 1)];
      const Eigen::Matrix3d R0 = q.toRotationMatrix();
      // Midpoint rate with the coning term of two samples.
      const Vec3 th = 0.5 * (w0 + w1) * h_k + w0.cross(w1) * (h_k * h_k / 12.0);
      if (th.norm() > 0) q = q * Eigen::Quaterniond(Eigen::AngleAxisd(th.norm(), th.normalized()));
      q.normalize();
      const Eigen::Matrix3d R1 = q.toRotationMatrix();
      const Vec3 a0 = a.row(k).transpose(), a1 = a.row(k + 1).transpose();
      const Eigen::Matrix3d& M0 = Mk[static_cast<size_t>(k)];
      const Eigen::Matrix3d& M1 = Mk[static_cast<size_t>(k + 1)];
      for (int i = 0; i < 3; ++i) {
        for (int l = 0; l < 3; ++l) {
          for (int c = 0; c < 3; ++c) {
            D(i, 3 * l + c) += 0.5 * h_k * (R0(i, l) * a0(c) + R1(i, l) * a1(c));
            // d v_i / d C(c, l): component l of e is sum_c M(l, c) C(c, l).
            D(i, kC + 3 * c + l) += 0.5 * h_k * (R0(i, l) * M0(l, c) + R1(i, l) * M1(l, c));
          }
        }
      }
      D.block<3, 3>(0, kB) += 0.5 * h_k * (R0 + R1);
      D.block<3, 3>(0, kG) =
          -(t[static_cast<size_t>(rows[static_cast<size_t>(k + 1)])] - t0) * Eigen::Matrix3d::Identity();
      Nrm.noalias() += D.transpose() * D;
    }
  }
  // C's column j is free only where the rows let it be: when every axis of the plan is
  // along body axis j or across it (an axis-aligned unit); elsewhere it stays 0.
  std::vector<int> keep;
  for (int u = 0; u < kG; ++u) {
    if (u < kC || u >= kC + 9) {
      keep.push_back(u);
      continue;
    }
    const int axis = (u - kC) % 3;  // C(c, axis) at kC + 3 c + axis
    const bool aligned = std::all_of(plan.begin(), plan.end(), [&](const Sensor& sn) {
      const double c = std::abs(sn.axis.normalized()(axis));
      return c > std::cos(kAlignedRad) || c < std::sin(kAlignedRad);
    });
    if (aligned) keep.push_back(u);
  }
  const auto ny = static_cast<Eigen::Index>(keep.size());
  Eigen::MatrixXd Nyy_m(ny, ny), Nyg(ny, 3);
  for (Eigen::Index r = 0; r < ny; ++r) {
    for (Eigen::Index c = 0; c < ny; ++c) Nyy_m(r, c) = Nrm(keep[static_cast<size_t>(r)], keep[static_cast<size_t>(c)]);
    Nyg.row(r) = Nrm.block<1, 3>(keep[static_cast<size_t>(r)], kG);
  }
  const Eigen::LDLT<Eigen::MatrixXd> Nyy(Nyy_m);
  const Eigen::Matrix3d Ks = Nrm.bottomRightCorner<3, 3>() - Nyg.transpose() * Nyy.solve(Nyg);
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(Ks);
  Vec3 G = opt.gravity * eig.eigenvectors().col(0);
  const Eigen::VectorXd ys = -Nyy.solve(Nyg * G);
  Eigen::Matrix<double, kG, 1> yv = Eigen::Matrix<double, kG, 1>::Zero();
  for (Eigen::Index r = 0; r < ny; ++r) yv(keep[static_cast<size_t>(r)]) = ys(r);
  if (yv(0) + yv(4) + yv(8) < 0) {
    G = -G;
    yv = -yv;
  }
  Eigen::Matrix3d Mg;
  Mg << yv(0), yv(1), yv(2), yv(3), yv(4), yv(5), yv(6), yv(7), yv(8);
  const Vec3 b = yv.segment<3>(kB);
  Eigen::Matrix3d C;
  C << yv(kC + 0), yv(kC + 1), yv(kC + 2), yv(kC + 3), yv(kC + 4), yv(kC + 5), yv(kC + 6), yv(kC + 7), yv(kC + 8);
  if (!Mg.allFinite() || !C.allFinite() || !(std::abs(Mg.determinant() - 1.0) < 0.5)) {
    throw CalibrationError(
        "the gyro's turns do not fix the scale and offset of a_B (the unit must turn through "
        "several orientations)");
  }
  out.gravity_fix = (Mg - Eigen::Matrix3d::Identity()).norm();
  // The rows again for a_B' = M a + b, held fixed: Gauss-Newton per sensor over (s, r, a_o).
  Eigen::MatrixXd af = (a * Mg.transpose()).rowwise() + b.transpose();
  for (Eigen::Index k = 0; k < m; ++k) {
    const Eigen::Matrix3d& M = Mk[static_cast<size_t>(k)];
    for (int l = 0; l < 3; ++l) af(k, l) += M.row(l).dot(C.col(l));
  }
  const Eigen::Matrix3d m_inv_t = Mg.inverse().transpose();
  for (Eigen::Index i = 0; i < N; ++i) {
    Eigen::Matrix<double, 7, 1> th;
    th << m_inv_t * S.col(i), R.col(i), o(i) - (m_inv_t * S.col(i)).dot(b);
    for (int it = 0; it < 8; ++it) {
      Eigen::Matrix<double, 7, 7> H = Eigen::Matrix<double, 7, 7>::Zero();
      Eigen::Matrix<double, 7, 1> gr = Eigen::Matrix<double, 7, 1>::Zero();
      const Vec3 si = th.head<3>(), ri = th.segment<3>(3);
      for (Eigen::Index k = 0; k < m; ++k) {
        const Eigen::Matrix3d& M = Mk[static_cast<size_t>(k)];
        const Vec3 u = af.row(k).transpose() + M * ri;
        Eigen::Matrix<double, 7, 1> jac;
        jac << u, M.transpose() * si, 1.0;
        const double e = Yv(k, i) - si.dot(u) - th(6);
        H.noalias() += jac * jac.transpose();
        gr += e * jac;
      }
      const Eigen::Matrix<double, 7, 1> step = H.ldlt().solve(gr);
      th += step;
      if (step.norm() < 1e-12) break;
    }
    S.col(i) = th.head<3>();
    R.col(i) = th.segment<3>(3);
    o(i) = th(6);
  }
  // The origin: the plan's centroid of the sensor positions.
  Vec3 centroid = Vec3::Zero();
  for (const auto& s : plan) centroid += s.position;
  R.colwise() -= R.rowwise().mean() - centroid / static_cast<double>(N);

  CalibrationResult& res = out.result;
  res.A = rows_of(S, R);
  res.offset = o;
  Eigen::MatrixXd Z(m, kZDim);
  Z.leftCols(3) = specific_force(S, R, o, nullptr);
  Z.rightCols(9) = Q;
  const Eigen::MatrixXd E = (Yv - Z * res.A.transpose()).rowwise() - o.transpose();
  res.residual_rms = (E.colwise().squaredNorm() / static_cast<double>(m)).cwiseSqrt().transpose();
  // eq. 7 with this a_B: its identifiability check refuses a run that does not excite
  // every entry of z, and its condition number is reported.
  const CalibrationResult fit = calibrate(Yv, Z, plan);
  res.condition = fit.condition;
  describe_sensors(res, plan);
  char buf[320];
  std::snprintf(buf, sizeof buf,
                "gyro calibration: clock offset %+.4f ms (t_gyro = t + offset; correlation %.4f), %lld samples, "
                "a_B fixed by the gyro's turns: |M - I| %.4f, offset [%.4f %.4f %.4f] m/s^2; condition of [Z 1] "
                "%.3g\n",
                out.time_offset * 1e3, out.correlation, static_cast<long long>(m), out.gravity_fix, b.x(), b.y(), b.z(),
                fit.condition);
  res.summary = buf;
  return out;
}

}  // namespace gfimu
