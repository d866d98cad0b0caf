#include "daemon/engine.hpp"

#include <cstdio>
#include <cstring>

namespace gfimu::daemon {

std::string calibration_hash(const Model& m) {
  std::uint64_t h = 0xcbf29ce484222325ull;
  auto feed = [&h](double v) {
    unsigned char b[sizeof(double)];
    std::memcpy(b, &v, sizeof v);
    for (const unsigned char c : b) {
      h ^= c;
      h *= 0x100000001b3ull;
    }
  };
  for (Eigen::Index i = 0; i < m.A().rows(); ++i) {
    for (Eigen::Index j = 0; j < m.A().cols(); ++j) feed(m.A()(i, j));
    feed(m.offset()(i));
  }
  char buf[17];
  std::snprintf(buf, sizeof buf, "%016llx", static_cast<unsigned long long>(h));
  return buf;
}

std::unique_ptr<Engine> make_engine(const Config& cfg, std::uint64_t generation) {
  auto e = std::make_unique<Engine>(build_model(cfg), cfg.filter);
  try {
    e->est = make_estimator(e->model, e->filter, cfg.health);
  } catch (const ModelError& err) {  // build_model checks what the filter needs; this is the backstop
    throw ConfigError(cfg.path + ": key 'sensors': the filter cannot use this model: " + err.what());
  }
  if (cfg.smoothing.lag > 0.0) {
    e->smoothing_lag = cfg.smoothing.lag;
    e->smoother =
        std::make_unique<FixedLagSmoother>(cfg.smoothing.lag, FixedLagSmoother::max_lag_for(cfg.smoothing.lag));
    e->est->set_recording(true);
    e->backend_seq.resize(static_cast<std::size_t>(e->smoother->max_lag()) + 1);
  }
  e->file = cfg.path;
  e->hash = calibration_hash(e->model);
  e->generation = generation;
  return e;
}

}  // namespace gfimu::daemon
