#include "io/config_writer.hpp"

#include "io/log_csv.hpp"

#include <sstream>

namespace gfimu {

namespace {
void vec(std::string& out, const double* v, int n) {
  out += '[';
  for (int i = 0; i < n; ++i) {
    if (i) out += ", ";
    append_number(out, v[i]);
  }
  out += ']';
}
}  // namespace

std::string sensors_yaml(const std::vector<Sensor>& sensors) {
  std::string out = "sensors:\n";
  for (const auto& s : sensors) {
    out += "  - name: " + s.name + "\n    position: ";
    vec(out, s.position.data(), 3);
    out += "\n    axis: ";
    vec(out, s.axis.data(), 3);
    out += "\n    noise_std: ";
    append_number(out, s.noise_std);
    if (s.delay != 0.0) {  // the default (0) is left out
      out += "\n    delay: ";
      append_number(out, s.delay);
    }
    out += '\n';
  }
  return out;
}

std::string calibration_yaml(const Eigen::MatrixXd& A, const Eigen::VectorXd& offset) {
  std::string out = "calibration:\n  A:\n";
  for (Eigen::Index i = 0; i < A.rows(); ++i) {
    Eigen::Matrix<double, 1, kZDim> row = A.row(i);
    out += "    - ";
    vec(out, row.data(), kZDim);
    out += '\n';
  }
  out += "  offset: ";
  vec(out, offset.data(), static_cast<int>(offset.size()));
  out += '\n';
  return out;
}

std::string replace_calibration(const std::string& text, const std::string& block) {
  std::istringstream in(text);
  std::string line, out;
  bool skipping = false;
  while (std::getline(in, line)) {
    const bool top_level = !line.empty() && line[0] != ' ' && line[0] != '\t' && line[0] != '#';
    if (top_level) skipping = line.rfind("calibration:", 0) == 0;
    if (!skipping) out += line + '\n';
  }
  while (out.size() >= 2 && out[out.size() - 1] == '\n' && out[out.size() - 2] == '\n') out.pop_back();
  return out + block;
}

}  // namespace gfimu
