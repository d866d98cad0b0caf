// Tuning of the UKF (section 3). Plain data; defaults are documented in
// config/gfimu.yaml and docs/filter.md, which also say how they were chosen.
#pragma once

namespace gfimu {

// The number of states of the filter (ukf.hpp): [w, a_B, dw], and a_lin under
// filter.linear_accel.
constexpr int filter_states(bool linear_accel) { return linear_accel ? 12 : 9; }

struct FilterConfig {
  // Merwe scaled sigma points (Wan & van der Merwe 2000, ref. 6 of the paper).
  double alpha = 0.5;
  double beta = 2.0;
  double kappa = 0.0;
  // Process noise of eq. 4 as white-noise densities, so that the per-step variance is
  // q^2 * dt whatever the sample rate: v_aB ~ N(0, q_a^2 dt), v_dw ~ N(0, q_dw^2 dt).
  // gfimu's defaults come from the grid search of docs/filter.md over hand-held-like and
  // rotation-table logs; paper_defaults() has the paper model's (table-tuned) values.
  double q_a = 0.2;      // (m/s^2)/sqrt(s): how fast a_B (g_B under linear_accel) may change
  double q_dw = 1200.0;  // (rad/s^2)/sqrt(s): how fast dw may change
  double q_w = 0.0;      // (rad/s)/sqrt(s): extra random walk on w beyond eq. 4 (0 = paper)
  // Initial standard deviations around the direct solution (eq. 3).
  double init_std_a = 0.5;   // m/s^2
  double init_std_w = 1.0;   // rad/s
  double init_std_dw = 5.0;  // rad/s^2
  // Beyond the paper (docs/filter.md, "Beyond the paper"); `model: paper` turns all off.
  // a_B rotates with the body: da_B/dt = a_B x w (exact for gravity and any world-fixed
  // specific force), so the turning of gravity in the body frame informs w where the
  // centripetal terms are weak. The paper's eq. 4 keeps a_B constant.
  bool rotating_a = true;
  // The linear (non-gravity) part of a_B as three more states (ukf.hpp): a_B = g_B + a_lin,
  // only g_B rotates with the body, and a_lin reverts to zero with time constant lin_tau
  // (s) and standard deviation lin_std (m/s^2) at rest; its driving noise grows by
  // (1 + |a_lin|^2 / lin_burst^2) while the body accelerates (0: constant). Without it, a
  // translation of the body reads as a turning of gravity and biases w (docs/filter.md).
  // q_a is then the noise of g_B.
  bool linear_accel = true;
  double lin_tau = 0.3;
  double lin_std = 0.7;
  double lin_burst = 1.5;
  // Discretisation of w = integral of dw (docs/filter.md, "Where the paper's filter loses
  // accuracy"). All three share the mean prediction w += dT dw and differ in Q:
  //   kEuler (eq. 4 as published): v_dw enters w with gain dT, Q_ww = q^2 dT^3, so once
  //     the update has measured dw_k the filter integrates w_k = w_{k-1} + dT dw_k
  //     (backward Euler), which runs ahead of the truth by dT/2 times the change of dw:
  //     about 35 deg/s in a 20000 deg/s^2 flick at 286 Hz, while P_ww claims under 1 deg/s.
  //   kTrapezoid: the same rank-one noise with gain dT/2 (Q_ww = q^2 dT^3/4,
  //     Q_w,dw = q^2 dT^2/2): the measured change of dw moves w by the trapezoid rule,
  //     w_k = w_{k-1} + dT (dw_{k-1} + dw_k)/2, and w gets no noise of its own.
  //   kWhiteJerk: dw the integral of continuous white jerk, Q_ww = q^2 dT^3/3: the
  //     trapezoid gain plus an independent w noise of q^2 dT^3/12, which makes w a random
  //     walk when q is large.
  enum class Integration { kEuler, kTrapezoid, kWhiteJerk };
  Integration integration = Integration::kTrapezoid;
  // A re-initialisation by the divergence test keeps the sign of w; the mirrored
  // hypothesis must then fit better by sign_margin (summed NIS over settle_time) to win.
  bool keep_sign = true;
  double sign_margin = 20.0;
  // Innovation-adaptive process noise: the a_B and dw noise densities are scaled by the
  // recent normalised innovations of their entries of z (an exponential average over
  // adapt_tau seconds, clamped to [1, adapt_max]): small while the motion is predictable,
  // large in fast, jerky motion.
  bool adaptive = true;
  bool adapt_dw = true;     // adapt the dw noise too (else only a_B)
  double adapt_tau = 0.03;  // s
  double adapt_max = 100.0;
  // The published sign confidence is Phi(|w_i| / (sign_std_scale sd(w_i))). Near a zero
  // crossing the error of w has heavier tails than the Gaussian posterior (the filter lags
  // a fast reversal, and the quadratic terms are flat there), so Phi(|w|/sd) claims too much;
  // 1.4, fitted on simulated hand-held motion with irregular units, calibrates it
  // (docs/filter.md, "Sign confidence"). The paper's filter keeps 1.
  double sign_std_scale = 1.4;
  // Below this |w| (rad/s; 17 deg/s) a state carries the LOW_RATE observability flag.
  double observability_rate = 0.3;
  // Per-sensor sample instants (aligner.hpp, docs/filter.md "Sample instants"): each
  // sensor's values interpolated to one instant from its Sensor::delay and the offsets the
  // backend measured. Off: every value is taken as read at the sample's t.
  bool align = true;
  // Still periods (still_detector.hpp, docs/filter.md "Still periods"). The detector works
  // on the measurements alone. Its window restarts whenever the latest samples leave the
  // straight line the window's readings follow (their mean over the sensors of dev^2 /
  // noise_var beyond still_var) or gravity bends away from it; otherwise it grows, weighted
  // exponentially over still_window (s). The unit is still once the window is half that
  // long, its readings vary at their noise level about the line (var / noise_var below
  // still_var), gravity fitted through the axis columns of A turns slower than still_rate
  // (rad/s), its norm is within still_g (m/s^2) of g and the mean of P_perp (y - a_o), what
  // is not gravity, is within still_offset (m/s^2) of 0 on every sensor (a steady dw or a
  // steady turn about the vertical shows only there). A hand's tremor (~1 deg/s) reads as
  // 2 or more, a unit set down as 1: still means set down, not held.
  double still_window = 0.4;
  double still_var = 2.0;
  double still_rate = 0.008;
  double still_g = 0.15;
  double still_offset = 0.03;
  // filter.zero_rate: while still, the pseudo-measurement w = 0, dw = 0 with these standard
  // deviations (rad/s, rad/s^2), a linear Kalman update after the UKF's. On simulated
  // hand-held motion set down in its pauses it brings w there from 1.46 to 0.39 deg/s RMS
  // (docs/filter.md, "Still periods").
  bool zero_rate = true;
  double zero_rate_std_w = 0.02;
  double zero_rate_std_dw = 1.0;
  // filter.offset_tracking: while still, the part of a_o outside the span of A's axis
  // columns (the part that corrupts w and dw) is re-estimated from the readings, and
  // follows a random walk of offset_walk ((m/s^2)/sqrt(s)) between still periods. Off by
  // default: its own jitter costs more than a drift of that size gains (docs/filter.md).
  bool offset_tracking = false;
  double offset_walk = 0.001;
  // Timestamps: a gap longer than this re-initialises the filter from eq. 3 (s).
  double max_gap = 0.5;
  // States younger than this after an (re)initialisation carry the INITIALISING flag (s).
  double settle_time = 0.2;
};

// The paper's filter (section 3, eq. 4) with the same noise settings: every extension off.
inline FilterConfig paper_filter(FilterConfig f) {
  f.rotating_a = false;
  f.linear_accel = false;
  f.sign_std_scale = 1.0;
  f.integration = FilterConfig::Integration::kEuler;
  f.keep_sign = false;
  f.adaptive = false;
  f.zero_rate = false;
  f.offset_tracking = false;
  return f;
}

// `filter.model: paper`: the paper's filter with the noise it had as gfimu's default
// before the extensions (tuned on the rotation table, docs/filter.md).
inline FilterConfig paper_defaults() {
  FilterConfig f;
  f.q_a = 2.0;
  f.q_dw = 5.0;
  return paper_filter(f);
}

// Merwe's scaled sigma points for a filter of `states` states need a positive spread,
// states + lambda = alpha^2 (states + kappa): checked by the config parser (with a key
// and a line) and by Ukf's constructor.
inline bool sigma_spread_positive(const FilterConfig& f, int states) {
  return f.alpha * f.alpha * (states + f.kappa) > 0.0;
}

}  // namespace gfimu
