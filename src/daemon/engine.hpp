// An Engine is one validated calibration ready to run: the Model, the filter tuning and
// the Estimator built from them, plus the identity reported in STATUS and CONFIG.
// SIGHUP builds a new Engine off the real-time thread (make_engine validates everything)
// and the pipeline swaps it in at a sample boundary.
// Threading: immutable after construction except `est`, which only the estimation thread
// steps. Errors: make_engine throws ConfigError / ModelError with file and key.
#pragma once

#include "estimation/estimator.hpp"
#include "io/config.hpp"
#include "model/model.hpp"

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

namespace gfimu::daemon {

struct Engine {
  Engine(Model m, const FilterConfig& f) : model(std::move(m)), filter(f) {}
  Model model;
  FilterConfig filter;
  std::unique_ptr<Estimator> est;  // built from model (which it may reference) and filter
  // smoothing.lag > 0: the fixed-lag smoother fed with est's records (estimation thread).
  double smoothing_lag = 0.0;
  std::unique_ptr<FixedLagSmoother> smoother;
  std::vector<std::uint64_t> backend_seq;  // by estimator sample count mod max_lag + 1
  std::string file;                        // config file the calibration came from
  std::string hash;                        // calibration_hash(model)
  std::uint64_t generation = 0;            // 1 for the first engine, +1 per successful reload
};

// FNV-1a 64 over the IEEE-754 bytes of [A a_o], row by row (A's 12 entries then the
// offset), as 16 hex digits. Identifies a calibration across reloads and units.
std::string calibration_hash(const Model& m);

std::unique_ptr<Engine> make_engine(const Config& cfg, std::uint64_t generation);

}  // namespace gfimu::daemon
