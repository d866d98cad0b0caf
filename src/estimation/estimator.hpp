// The estimator seen by the daemon and the offline tools: timestamps in, State out.
// It wraps Ukf<12> or Ukf<Dynamic> (chosen by N) with 9 states or, under
// filter.linear_accel, 12, aligns the sensors' sample instants (aligner.hpp), handles dt
// from each sample's own timestamp, (re)initialisation from eq. 3 and the per-sample flags.
//
// Threading: one instance belongs to one thread. Errors: make_estimator() throws
// ModelError; step() never throws, never allocates and never returns a non-finite State.
#pragma once

#include "estimation/filter_config.hpp"
#include "estimation/sensor_health.hpp"
#include "estimation/smoother.hpp"
#include "estimation/ukf.hpp"
#include "model/model.hpp"

#include <cstdint>
#include <memory>
#include <span>

namespace gfimu {

// Bits of State::flags.
enum StateFlag : std::uint32_t {
  kFlagInitialising = 1u << 0,  // within settle_time of an (re)initialisation
  kFlagReset = 1u << 1,         // this sample re-initialised the filter
  kFlagRepaired = 1u << 2,      // a factorisation was repaired in this step
  kFlagTimeFault = 1u << 3,     // timestamp not increasing: no prediction was made
  kFlagInvalid = 1u << 4,       // the sample was not usable; x is the last valid state
  kFlagSensorFault = 1u << 5,   // a sensor is stuck or clipping (excluded when N > 12)
  kFlagDiverged = 1u << 6,      // the NIS test found the filter inconsistent: re-initialised
  kFlagLowRate = 1u << 7,       // |w| below filter.observability_rate: the centripetal terms
                                // carry little information, w comes mostly from integrating dw
  // Bits 8 and 9 are the daemon's (daemon/published.hpp).
  kFlagStill = 1u << 10,  // the still detector found the unit still (filter.zero_rate or
                          // filter.offset_tracking on; docs/filter.md, "Still periods")
};

struct State {
  double t = 0.0;
  std::uint64_t seq = 0;
  XVec x = XVec::Zero();    // [a_B (m/s^2), w (rad/s), dw (rad/s^2)]
  XVec std = XVec::Zero();  // square roots of diag(P)
  std::uint32_t flags = 0;
  double nis = 0.0;
  // P(the sign of w_i is right): Phi(|w_i| / (filter.sign_std_scale std(w_i))).
  Vec3 sign_conf = Vec3::Constant(0.5);
  // Orientation body -> world integrated from w with gravity-aided tilt correction
  // (estimation/orientation.hpp): quaternion [w x y z] (roll/pitch/yaw: rpy_from_q(q)),
  // and the bound on the heading drift (rad).
  Eigen::Vector4d q = Eigen::Vector4d(1, 0, 0, 0);
  double yaw_std = 0.0;
  double dt = 0.0;  // the time step of this sample's prediction (s); 0 when it made none
};

// P(the sign of w_i is right) for each axis: Phi(|w_i| / (std_scale sd(w_i))), 1 where
// sd is 0. x and sd in the published order [a, w, dw].
Vec3 sign_confidence(const XVec& x, const XVec& sd, double std_scale);

class Estimator {
 public:
  virtual ~Estimator() = default;
  // One sample: y has one entry per sensor, in Model order; offset, one per sensor or
  // none (all 0), says when each value was taken, in s after t (hal::Sample::offset).
  // Under filter.align the values are interpolated to one instant first (aligner.hpp), and
  // State::t is that instant: t + min(0, the smallest Sensor::delay).
  virtual State step(double t, std::span<const double> y, std::span<const double> offset) = 0;
  State step(double t, std::span<const double> y) { return step(t, y, {}); }
  virtual const EstimatorHealth& health() const = 0;
  virtual int size() const = 0;
  // The smoother's input (smoother.hpp): while recording is on (off by default), each
  // step fills record() with the published filter's prediction, update and F.
  virtual void set_recording(bool on) = 0;
  virtual const StepRecord& record() const = 0;
};

std::unique_ptr<Estimator> make_estimator(const Model& model, const FilterConfig& cfg,
                                          const HealthConfig& health = HealthConfig{});

}  // namespace gfimu
