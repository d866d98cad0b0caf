// Sensor units shared by the tests: the paper-like unit (Fig. 1: four triaxial nodes about
// 5 cm from the centre, axes along the body axes, 0.05 m/s^2 noise), optionally with more
// nodes, and random irregular units.
#pragma once

#include "model/model.hpp"

#include <random>
#include <string>
#include <vector>

namespace gfimu::test {

inline std::vector<Sensor> paper_unit(int extra_nodes = 0) {
  const double L = 0.05;
  std::vector<Vec3> nodes = {{L, 0, 0}, {-L / 2, L * 0.866, 0}, {-L / 2, -L * 0.866, 0}, {0, 0, L}};
  for (int k = 0; k < extra_nodes; ++k) nodes.push_back({0.01 * k, -0.02, -L + 0.01 * k});
  std::vector<Sensor> out;
  for (const auto& r : nodes) {
    for (int a = 0; a < 3; ++a) out.push_back({"S" + std::to_string(out.size() + 1), r, Vec3::Unit(a), 0.05});
  }
  return out;
}

// Nodes uniform in a cube of half-size L, tilted non-orthogonal triads, random noise.
inline std::vector<Sensor> random_unit(std::mt19937_64& rng, int nodes, double L = 0.05) {
  std::uniform_real_distribution<double> u(-L, L);
  std::normal_distribution<double> n(0, 1);
  std::vector<Sensor> out;
  for (int k = 0; k < nodes; ++k) {
    const Vec3 r(u(rng), u(rng), u(rng));
    for (int a = 0; a < 3; ++a) {
      Sensor s;
      s.name = "S" + std::to_string(out.size() + 1);
      s.position = r;
      s.axis = (Vec3::Unit(a) + 0.3 * Vec3(n(rng), n(rng), n(rng))).normalized();
      s.noise_std = 0.01 + 0.05 * std::abs(n(rng));
      out.push_back(s);
    }
  }
  return out;
}

}  // namespace gfimu::test
