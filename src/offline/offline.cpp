#include "offline/offline.hpp"

#include "io/log_csv.hpp"

#include <cmath>
#include <cstdio>

namespace gfimu {

ReplayStats replay_log(const Config& cfg, const Model& model, const std::string& input, const std::string& output,
                       double warmup) {
  LogReader reader(input, sensor_names(cfg));
  EstimateWriter writer(output);
  auto est = make_estimator(model, cfg.filter, cfg.health);
  ReplayStats st;
  st.has_ref = reader.has_ref();
  std::array<double, 9> sq{};
  LogRow row;
  double t0 = NAN;
  while (reader.next(row)) {
    const State s = est->step(row.t, row.y);
    writer.write(s);
    ++st.samples;
    if (std::isnan(t0)) t0 = row.t;
    if (st.has_ref && row.t >= t0 + warmup) {
      for (int i = 0; i < 9; ++i) {
        const double e = s.x(i) - row.ref[static_cast<size_t>(i)];
        sq[static_cast<size_t>(i)] += e * e;
      }
      ++st.scored;
    }
  }
  writer.commit();
  st.health = est->health();
  if (st.scored > 0) {
    for (size_t i = 0; i < 9; ++i) st.rms[i] = std::sqrt(sq[i] / static_cast<double>(st.scored));
  }
  return st;
}

CalibrationResult calibrate_log(const Config& cfg, const std::string& input) {
  const LogData d = read_log(input, sensor_names(cfg), true);
  Eigen::MatrixXd Z(d.ref.rows(), kZDim);
  for (Eigen::Index k = 0; k < d.ref.rows(); ++k) {
    const Vec3 a = d.ref.row(k).segment<3>(0).transpose();
    const Vec3 w = d.ref.row(k).segment<3>(3).transpose();
    const Vec3 dw = d.ref.row(k).segment<3>(6).transpose();
    Z.row(k) = z_of(a, w, dw).transpose();  // eq. 2 from the reference state
  }
  try {
    return calibrate(d.Y, Z, cfg.sensors);
  } catch (const CalibrationError& e) {
    throw CalibrationError(input + ": " + e.what());
  }
}

std::string calibration_report(const Config& cfg, const CalibrationResult& res) {
  constexpr double kRad2Deg = 57.29577951308232;
  std::string out;
  char buf[256];
  std::snprintf(buf, sizeof buf, "calibration: condition number of [Z 1] %.3g\n", res.condition);
  out += buf;
  out += "sensor   resid m/s^2  offset m/s^2  scale     axis (unit)                 position mm              "
         "  d_pos mm  d_axis deg\n";
  for (size_t i = 0; i < res.sensors.size(); ++i) {
    const auto& s = res.sensors[i];
    std::snprintf(buf, sizeof buf,
                  "%-8s %11.4f  %12.4f  %8.5f  [%7.4f %7.4f %7.4f]  [%7.2f %7.2f %7.2f]  %8.3f  %10.3f\n",
                  cfg.sensors[i].name.c_str(), s.residual_rms, s.offset, s.scale, s.axis.x(), s.axis.y(), s.axis.z(),
                  s.position.x() * 1e3, s.position.y() * 1e3, s.position.z() * 1e3, s.position_error * 1e3,
                  s.axis_error * kRad2Deg);
    out += buf;
  }
  return out;
}

}  // namespace gfimu
