#include "sim/sim.hpp"

#include <Eigen/Geometry>

#include <algorithm>
#include <array>
#include <cmath>
#include <memory>
#include <stdexcept>

namespace gfimu::sim {

namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kDeg = kPi / 180.0;

// A smooth angular-rate profile: w(t) and its exact derivative.
struct Rate {
  virtual ~Rate() = default;
  virtual void eval(double t, Vec3& w, Vec3& dw) const = 0;
  // Specific force from linear acceleration (body frame), on top of gravity.
  virtual Vec3 linear(double) const { return Vec3::Zero(); }
};

struct Sines final : Rate {
  // w_i = sum_k amp_ik sin(2 pi f_ik t + ph_ik)
  std::vector<std::array<double, 3>> terms[3];
  void eval(double t, Vec3& w, Vec3& dw) const override {
    for (int i = 0; i < 3; ++i) {
      w(i) = 0;
      dw(i) = 0;
      for (const auto& k : terms[i]) {
        const double om = 2 * kPi * k[1];
        w(i) += k[0] * std::sin(om * t + k[2]);
        dw(i) += k[0] * om * std::cos(om * t + k[2]);
      }
    }
  }
};

// Hand-held-like motion: a sequence of segments (pause, slow drift, swing with reversal,
// fast flick), each a raised-cosine pulse on a random axis, blended smoothly.
struct Hand final : Rate {
  struct Pulse {
    double t0, len;
    Vec3 amp;
    Vec3 acc;  // the hand's linear acceleration during the movement, m/s^2
  };
  std::vector<Pulse> pulses;
  Sines tremor;  // physiological tremor: a hand is never perfectly still
  Sines sway;    // the hand's slow translation, m/s^2 (the Sines 'w' is the acceleration)
  double linear_scale = 1.0;
  // hand-rest: the unit set down over these pauses [begin, end] (s); tremor and sway fade
  // out over the first kFade s of each and back in over its last kFade s (raised cosine).
  struct Rest {
    double begin, end;
  };
  std::vector<Rest> rests;
  static constexpr double kFade = 0.3;
  // The weight of tremor and sway at t (1: held, 0: set down) and its time derivative.
  void held(double t, double& h, double& dh) const {
    h = 1.0;
    dh = 0.0;
    for (const auto& r : rests) {
      if (t <= r.begin || t >= r.end) continue;
      const double fade = std::min(kFade, 0.5 * (r.end - r.begin));
      const double in = t - r.begin, out = r.end - t;
      if (in >= fade && out >= fade) {
        h = 0.0;
        return;
      }
      // Raised cosine, h = (1 + cos(pi u)) / 2, u: the time from the nearer end over the fade.
      const double u = in < fade ? in / fade : out / fade;
      const double du = (in < fade ? 1.0 : -1.0) / fade;
      h = 0.5 + 0.5 * std::cos(kPi * u);
      dh = -0.5 * kPi * std::sin(kPi * u) * du;
      return;
    }
  }
  void eval(double t, Vec3& w, Vec3& dw) const override {
    tremor.eval(t, w, dw);
    if (!rests.empty()) {
      double h, dh;
      held(t, h, dh);
      dw = dw * h + w * dh;
      w *= h;
    }
    for (const auto& p : pulses) {
      if (t < p.t0 || t > p.t0 + p.len) continue;
      // One full sine period: w goes up, reverses and comes back (a swing), smoothed by
      // a sin^2 window so that dw is continuous.
      const double u = (t - p.t0) / p.len;
      const double win = std::sin(kPi * u) * std::sin(kPi * u);
      const double dwin = 2 * std::sin(kPi * u) * std::cos(kPi * u) * kPi / p.len;
      const double s = std::sin(2 * kPi * u);
      const double ds = std::cos(2 * kPi * u) * 2 * kPi / p.len;
      w += p.amp * (win * s);
      dw += p.amp * (dwin * s + win * ds);
    }
  }
  Vec3 linear(double t) const override {
    Vec3 a, unused;
    sway.eval(t, a, unused);
    if (!rests.empty()) {
      double h, dh;
      held(t, h, dh);
      a *= h;
    }
    for (const auto& p : pulses) {
      if (t < p.t0 || t > p.t0 + p.len) continue;
      const double u = (t - p.t0) / p.len;
      a += p.acc * (std::sin(kPi * u) * std::sin(kPi * u) * std::sin(2 * kPi * u));
    }
    return linear_scale * a;
  }
};

// Slow turns over a hand's tremor and sway: pauses and turns at a steady 1-5 deg/s about a
// random axis, each ramped in and out over 0.5 s (cosine), for the still detector: a turn
// this slow is about as hard to tell from a pause as it gets.
struct SlowTurns final : Rate {
  struct Turn {
    double t0, len;
    Vec3 w;
  };
  std::vector<Turn> turns;
  Hand hand;  // tremor and sway only
  static constexpr double kRamp = 0.5;
  void eval(double t, Vec3& w, Vec3& dw) const override {
    hand.eval(t, w, dw);
    for (const auto& p : turns) {
      if (t < p.t0 || t > p.t0 + p.len) continue;
      const double u = std::min({1.0, (t - p.t0) / kRamp, (p.t0 + p.len - t) / kRamp});
      const double sign = (t - p.t0) < kRamp ? 1.0 : (p.t0 + p.len - t) < kRamp ? -1.0 : 0.0;
      w += p.w * (0.5 - 0.5 * std::cos(kPi * u));
      dw += p.w * (sign * 0.5 * kPi / kRamp * std::sin(kPi * u));
    }
  }
  Vec3 linear(double t) const override { return hand.linear(t); }
};

// Three normal draws, one a statement: the evaluation order of a call's arguments is
// unspecified (GCC takes them right to left on x86-64, left to right on ARM), and one seed
// must give the same motion and unit on every target. z, y, x is the x86-64 order, which
// the bundled logs and the measured figures come from.
Vec3 normal3(std::normal_distribution<double>& n, std::mt19937_64& rng) {
  const double z = n(rng);
  const double y = n(rng);
  const double x = n(rng);
  return {x, y, z};
}

Vec3 random_unit(std::mt19937_64& rng) {
  std::normal_distribution<double> n(0, 1);
  return normal3(n, rng).normalized();
}

// quiet: no tremor and no sway (the same draws, so the same turns): a unit on a slowly
// turning mount, the hard case for the still detector.
std::unique_ptr<Rate> make_slow_turns(double seconds, double linear_scale, bool quiet, std::mt19937_64& rng) {
  std::uniform_real_distribution<double> u(0, 1);
  auto s = std::make_unique<SlowTurns>();
  for (auto& axis : s->hand.tremor.terms) {
    for (int k = 0; k < 3; ++k) axis.push_back({(0.4 + 0.6 * u(rng)) * kDeg, 4.0 + 8.0 * u(rng), 2 * kPi * u(rng)});
  }
  for (auto& axis : s->hand.sway.terms) {
    for (int k = 0; k < 3; ++k) axis.push_back({0.05 + 0.1 * u(rng), 0.2 + 1.8 * u(rng), 2 * kPi * u(rng)});
  }
  s->hand.linear_scale = linear_scale;
  double t = 0.5;
  while (t < seconds) {
    t += 1.0 + 2.0 * u(rng);  // a pause
    const double len = 3.0 + 5.0 * u(rng);
    s->turns.push_back({t, len, random_unit(rng) * ((1.0 + 4.0 * u(rng)) * kDeg)});
    t += len;
  }
  if (quiet) {
    for (auto& axis : s->hand.tremor.terms) axis.clear();
    for (auto& axis : s->hand.sway.terms) axis.clear();
  }
  return s;
}

std::unique_ptr<Rate> make_rate(const std::string& motion, double seconds, double linear_scale, std::mt19937_64& rng) {
  std::uniform_real_distribution<double> u(0, 1);
  if (motion == "static") return std::make_unique<Sines>();
  if (motion == "zrot") {
    auto s = std::make_unique<Sines>();
    // Fig. 4: about +/-100 deg/s about z with reversals, plus a slower component.
    s->terms[2] = {{100 * kDeg, 0.25, 0.0}, {40 * kDeg, 0.07, 0.5}};
    return s;
  }
  if (motion == "table") {
    auto s = std::make_unique<Sines>();
    for (auto& axis : s->terms) axis = {{(60 + 190 * u(rng)) * kDeg, 0.1 + 0.5 * u(rng), 2 * kPi * u(rng)}};
    return s;
  }
  if (motion == "calibration") {
    // Every gimbal of the table turning at its own incommensurate frequencies, so that all
    // 12 entries of z (and gravity in every body axis) vary independently.
    auto s = std::make_unique<Sines>();
    const double f[3][2] = {{0.113, 0.291}, {0.173, 0.377}, {0.137, 0.419}};
    for (int i = 0; i < 3; ++i) {
      s->terms[i] = {{(200 + 80 * u(rng)) * kDeg, f[i][0], 2 * kPi * u(rng)},
                     {(100 + 60 * u(rng)) * kDeg, f[i][1], 2 * kPi * u(rng)}};
    }
    return s;
  }
  if (motion == "hand" || motion == "hand-busy" || motion == "hand-translate" || motion == "hand-rest") {
    // hand-translate: the hand moves the body about more than it turns it (slow turns to
    // 80 deg/s, no flicks, translations of 1-6 m/s^2 and a 0.75 m/s^2 sway), the hard case
    // for a filter that reads the turning of gravity.
    const bool translate = motion == "hand-translate";
    auto h = std::make_unique<Hand>();
    for (auto& axis : h->tremor.terms) {
      for (int k = 0; k < 3; ++k) {  // 4-12 Hz, about 1 deg/s RMS per axis in all
        axis.push_back({(0.4 + 0.6 * u(rng)) * kDeg, 4.0 + 8.0 * u(rng), 2 * kPi * u(rng)});
      }
    }
    for (auto& axis : h->sway.terms) {
      for (int k = 0; k < 3; ++k) {  // 0.2-2 Hz, about 0.15 m/s^2 RMS per axis
        axis.push_back({(0.05 + 0.1 * u(rng)) * (translate ? 5.0 : 1.0), 0.2 + 1.8 * u(rng), 2 * kPi * u(rng)});
      }
    }
    h->linear_scale = linear_scale;
    const bool pauses = motion != "hand-busy";
    const bool rest = motion == "hand-rest";
    double t = 0.5;
    double busy_until = 0.0;  // the end of the last movement so far
    while (t < seconds) {
      const double kind = pauses ? u(rng) : 0.25 + 0.75 * u(rng);
      double len = 0, amp = 0;
      if (kind < 0.25) {  // pause
        const double begin = std::max(t, busy_until);
        // hand-rest: set down from the end of the movement to the next one, three times as
        // long as the hand's pauses (the same draws, so the same movements).
        t += (0.5 + 2.0 * u(rng)) * (rest ? 3.0 : 1.0);
        if (rest && t > begin) h->rests.push_back({begin, t});
        continue;
      } else if (kind < 0.5) {  // slow drift, a few deg/s
        len = 2.0 + 4.0 * u(rng);
        amp = (2 + 15 * u(rng)) * kDeg;
      } else if (kind < 0.85 || translate) {  // swing with reversal
        len = 0.6 + 1.5 * u(rng);
        amp = (translate ? 20 + 60 * u(rng) : 40 + 300 * u(rng)) * kDeg;
      } else {  // fast flick
        len = 0.15 + 0.25 * u(rng);
        amp = (400 + 1000 * u(rng)) * kDeg;
      }
      // The hand translates as it turns: about 1 m/s^2 per 100 deg/s, up to ~15 m/s^2.
      const double acc = translate ? 1.0 + 5.0 * u(rng) : std::min(15.0, amp / kDeg / 100.0) * (0.5 + u(rng));
      h->pulses.push_back({t, len, random_unit(rng) * amp, random_unit(rng) * acc});
      busy_until = std::max(busy_until, t + len);
      // Overlap some segments so that axes mix.
      t += len * (0.5 + 0.6 * u(rng));
    }
    return h;
  }
  if (motion == "slow-turns") return make_slow_turns(seconds, linear_scale, false, rng);
  if (motion == "slow-turns-quiet") return make_slow_turns(seconds, linear_scale, true, rng);
  throw std::invalid_argument("unknown motion '" + motion + "'");
}

}  // namespace

std::vector<std::string> motion_names() {
  return {"zrot",       "calibration",      "table", "hand", "hand-busy", "hand-translate", "hand-rest",
          "slow-turns", "slow-turns-quiet", "static"};
}

Trajectory make_motion(const std::string& motion, double seconds, double rate, std::uint64_t seed, double linear_scale,
                       double shift) {
  if (!(seconds > 0) || !(rate > 0)) throw std::invalid_argument("seconds and rate must be > 0");
  std::mt19937_64 rng(seed);
  const auto profile = make_rate(motion, seconds, linear_scale, rng);
  const auto n = static_cast<size_t>(std::llround(seconds * rate));
  Trajectory tr;
  tr.t.resize(n);
  tr.a.resize(n);
  tr.w.resize(n);
  tr.dw.resize(n);
  tr.q.resize(n);
  // Orientation body -> world, integrated with 8 midpoint sub-steps per sample; the
  // specific force of a body at rest on the table is R^T [0 0 g] (gravity rotates with it).
  Eigen::Quaterniond q = Eigen::Quaterniond::Identity();
  const double dt = 1.0 / rate;
  static constexpr int kSub = 8;
  // q turned by the rotation of [t, t + h] (h may be negative), kSub midpoint steps.
  const auto turn = [&profile](Eigen::Quaterniond r, double t, double h) {
    for (int s = 0; s < kSub; ++s) {
      Vec3 wm, dwm;
      profile->eval(t + (s + 0.5) * h / kSub, wm, dwm);
      const Vec3 th = wm * h / kSub;
      const double ang = th.norm();
      if (ang > 0) r = r * Eigen::Quaterniond(Eigen::AngleAxisd(ang, th / ang));
    }
    return r.normalized();
  };
  for (size_t k = 0; k < n; ++k) {
    const double t = static_cast<double>(k) * dt;
    tr.t[k] = t;
    // A shifted trajectory is the same motion seen shift s later: its orientation is this
    // one's carried over the shift, so both stay one motion.
    const double ts = t + shift;
    const Eigen::Quaterniond qs = shift == 0.0 ? q : turn(q, t, shift);
    profile->eval(ts, tr.w[k], tr.dw[k]);
    tr.q[k] = qs;
    tr.a[k] = qs.toRotationMatrix().transpose() * Vec3(0, 0, kGravity) + profile->linear(ts);
    q = turn(q, t, dt);
  }
  return tr;
}

double pose_motion_seconds(const PoseMotion& pm) {
  return pm.poses * pm.pose_seconds + (pm.poses - 1) * pm.move_seconds;
}

Trajectory make_poses(const PoseMotion& pm, double rate, std::uint64_t seed, double shift) {
  if (pm.poses < 1 || !(pm.pose_seconds > 0) || !(pm.move_seconds > 0) || !(rate > 0)) {
    throw std::invalid_argument("poses: need >= 1 pose and pose_seconds, move_seconds, rate > 0");
  }
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(0, 1);
  // The lattice's frame, then one turn about gravity per pose.
  const Vec3 axis = random_unit(rng);
  const Eigen::Quaterniond frame(Eigen::AngleAxisd(2 * kPi * u(rng), axis));
  std::vector<Eigen::Quaterniond> pose(static_cast<size_t>(pm.poses));
  const double golden = kPi * (3.0 - std::sqrt(5.0));
  for (int k = 0; k < pm.poses; ++k) {
    const double z = 1.0 - (2.0 * k + 1.0) / pm.poses;
    const double rho = std::sqrt(std::max(0.0, 1.0 - z * z));
    const Vec3 d = frame * Vec3(rho * std::cos(golden * k), rho * std::sin(golden * k), z);  // g_B direction
    // R^T e_z = d: the body's d points up.
    pose[static_cast<size_t>(k)] = Eigen::Quaterniond(Eigen::AngleAxisd(2 * kPi * u(rng), Vec3::UnitZ())) *
                                   Eigen::Quaterniond::FromTwoVectors(d, Vec3::UnitZ());
  }
  const auto n = static_cast<size_t>(std::llround(pose_motion_seconds(pm) * rate));
  Trajectory tr;
  tr.t.resize(n);
  tr.a.resize(n);
  tr.w.resize(n);
  tr.dw.resize(n);
  tr.q.resize(n);
  const double period = pm.pose_seconds + pm.move_seconds;
  for (size_t i = 0; i < n; ++i) {
    tr.t[i] = static_cast<double>(i) / rate;
    const double t = tr.t[i] + shift;
    const int k = std::clamp(static_cast<int>(std::floor(t / period)), 0, pm.poses - 1);
    const double tau = t - k * period;
    Eigen::Quaterniond q = pose[static_cast<size_t>(k)];
    tr.w[i].setZero();
    tr.dw[i].setZero();
    if (t >= 0 && k < pm.poses - 1 && tau > pm.pose_seconds) {
      // phi(v) = theta (v - sin(2 pi v) / (2 pi)): phi' and phi'' vanish at both ends.
      Eigen::Quaterniond delta = pose[static_cast<size_t>(k)].conjugate() * pose[static_cast<size_t>(k) + 1];
      if (delta.w() < 0) delta.coeffs() = -delta.coeffs();
      const Eigen::AngleAxisd aa(delta);
      const double v = (tau - pm.pose_seconds) / pm.move_seconds, T = pm.move_seconds;
      const double phi = aa.angle() * (v - std::sin(2 * kPi * v) / (2 * kPi));
      q = q * Eigen::Quaterniond(Eigen::AngleAxisd(phi, aa.axis()));
      tr.w[i] = aa.axis() * (aa.angle() * (1 - std::cos(2 * kPi * v)) / T);
      tr.dw[i] = aa.axis() * (aa.angle() * 2 * kPi * std::sin(2 * kPi * v) / (T * T));
    }
    tr.q[i] = q.normalized();
    tr.a[i] = tr.q[i].toRotationMatrix().transpose() * Vec3(0, 0, kGravity);
  }
  return tr;
}

std::vector<Sensor> perturb(const std::vector<Sensor>& plan, double pos_std, double ang_std, std::mt19937_64& rng) {
  std::normal_distribution<double> n(0, 1);
  std::vector<Sensor> out = plan;
  for (auto& s : out) {
    s.position += normal3(n, rng) * pos_std;
    Vec3 v = random_unit(rng);
    v = (v - v.dot(s.axis) * s.axis).normalized();
    const double ang = n(rng) * ang_std;
    s.axis = (std::cos(ang) * s.axis + std::sin(ang) * v).normalized();
  }
  return out;
}

std::vector<double> measure(const std::vector<Sensor>& unit, const Trajectory& tr, const std::vector<double>& offset,
                            std::mt19937_64& rng) {
  return measure(unit, std::vector<const Trajectory*>(unit.size(), &tr), offset, rng);
}

std::vector<double> measure(const std::vector<Sensor>& unit, const std::vector<const Trajectory*>& per_sensor,
                            const std::vector<double>& offset, std::mt19937_64& rng) {
  if (per_sensor.size() != unit.size()) throw std::invalid_argument("measure: one trajectory per sensor");
  std::normal_distribution<double> n(0, 1);
  const size_t N = unit.size();
  const size_t K = N > 0 ? per_sensor[0]->t.size() : 0;
  for (const Trajectory* tr : per_sensor) {
    if (tr->t.size() != K) throw std::invalid_argument("measure: the trajectories differ in length");
  }
  std::vector<double> y(K * N);
  for (size_t k = 0; k < K; ++k) {
    for (size_t i = 0; i < N; ++i) {
      const auto& s = unit[i];
      const Trajectory& tr = *per_sensor[i];
      // eq. 1: a_S = s^T (a_B + dw x r + w x (w x r)) + a_o
      const Vec3 acc = tr.a[k] + tr.dw[k].cross(s.position) + tr.w[k].cross(tr.w[k].cross(s.position));
      y[k * N + i] = s.axis.dot(acc) + (i < offset.size() ? offset[i] : 0.0) + s.noise_std * n(rng);
    }
  }
  return y;
}

}  // namespace gfimu::sim
