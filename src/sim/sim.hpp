// Simulation of a GF-IMU unit: rigid-body motions and the accelerometer readings of eq. 1,
// evaluated directly from the physics (not through A), with gravity rotating with the body.
// Pure numbers; deterministic for a given seed. Errors: std::invalid_argument.
#pragma once

#include "model/model.hpp"

#include <Eigen/Geometry>

#include <cstdint>
#include <random>
#include <string>
#include <vector>

namespace gfimu::sim {

inline constexpr double kGravity = 9.80665;  // m/s^2

struct Trajectory {
  std::vector<double> t;
  std::vector<Vec3> a;                // specific force at the body origin, body frame (m/s^2)
  std::vector<Vec3> w;                // rad/s, body frame
  std::vector<Vec3> dw;               // rad/s^2, body frame
  std::vector<Eigen::Quaterniond> q;  // orientation body -> world (world z up)
};

// zrot:        the paper's Fig. 4, a rotation about the body z-axis with reversals
// calibration: an overlay of all rotational freedoms of a 3D rotation table (section 4)
// table:       one random sinusoid per axis, 60-250 deg/s, 0.1-0.6 Hz
// hand:        hand-held-like motion: pauses, slow drifts, reversals and fast flicks (up
//              to 1400 deg/s) over a 4-12 Hz tremor of about 1 deg/s
// hand-busy:   the same without pauses
// hand-rest:   hand, with the unit set down in pauses three times as long (1.5-7.5 s):
//              tremor and sway fade out over 0.3 s and back in before the next movement,
//              so the truth there is w = 0
// slow-turns:  pauses and steady turns of 1-5 deg/s (ramped over 0.5 s) over the hand's
//              tremor and sway
// slow-turns-quiet: the same turns with no tremor or sway (a slowly turning mount)
// static:      at rest
std::vector<std::string> motion_names();
// linear_scale multiplies the hand motions' linear acceleration (sway and movements).
// shift (s): the same motion sampled at t_k + shift (t still holds t_k), what a sensor
// read shift late sees; its orientation is the unshifted one carried over the shift.
Trajectory make_motion(const std::string& motion, double seconds, double rate, std::uint64_t seed,
                       double linear_scale = 1.0, double shift = 0.0);

// Still poses, for calibration without a rotation table: `poses` orientations held
// pose_seconds each, their gravity directions spread over the sphere (a Fibonacci lattice
// in a random frame) with a random turn about gravity, joined by turns of move_seconds about
// a fixed body axis whose rate is a raised cosine (w and dw continuous). Exact orientation,
// no integration. shift as make_motion's.
struct PoseMotion {
  int poses = 12;
  double pose_seconds = 4.0;
  double move_seconds = 2.0;
};
double pose_motion_seconds(const PoseMotion& pm);
Trajectory make_poses(const PoseMotion& pm, double rate, std::uint64_t seed, double shift = 0.0);

// A "real" unit that differs from its construction plan: positions moved by N(0, pos_std)
// (m) per axis, axes tilted by N(0, ang_std) (rad) about a random perpendicular.
std::vector<Sensor> perturb(const std::vector<Sensor>& plan, double pos_std, double ang_std, std::mt19937_64& rng);

// eq. 1 for every sensor and sample, plus offsets and N(0, noise_std) noise.
// Returns samples x sensors, row-major.
std::vector<double> measure(const std::vector<Sensor>& unit, const Trajectory& tr, const std::vector<double>& offset,
                            std::mt19937_64& rng);
// The same with sensor i reading per_sensor[i] (the motion shifted by its skew), all of
// one length; the noise draws are those of the other form, so a skew changes nothing else.
std::vector<double> measure(const std::vector<Sensor>& unit, const std::vector<const Trajectory*>& per_sensor,
                            const std::vector<double>& offset, std::mt19937_64& rng);

}  // namespace gfimu::sim
