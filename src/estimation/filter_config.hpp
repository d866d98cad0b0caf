// Tuning of the UKF (section 3). Plain data; defaults are documented in
// config/gfimu.yaml and docs/filter.md, which also say how they were chosen.
#pragma once

namespace gfimu {

struct FilterConfig {
  // Merwe scaled sigma points (Wan & van der Merwe 2000, ref. 6 of the paper).
  double alpha = 0.5;
  double beta = 2.0;
  double kappa = 0.0;
  // Process noise of eq. 4 as white-noise densities, so that the per-step variance is
  // q^2 * dt whatever the sample rate: v_aB ~ N(0, q_a^2 dt), v_dw ~ N(0, q_dw^2 dt).
  double q_a = 2.0;    // (m/s^2)/sqrt(s): how fast a_B may change
  double q_dw = 5.0;   // (rad/s^2)/sqrt(s): how fast dw may change
  double q_w = 0.0;    // (rad/s)/sqrt(s): extra random walk on w beyond eq. 4 (0 = paper)
  // Initial standard deviations around the direct solution (eq. 3).
  double init_std_a = 0.5;   // m/s^2
  double init_std_w = 1.0;   // rad/s
  double init_std_dw = 5.0;  // rad/s^2
  // Timestamps: a gap longer than this re-initialises the filter from eq. 3 (s).
  double max_gap = 0.5;
  // States younger than this after an (re)initialisation carry the INITIALISING flag (s).
  double settle_time = 0.2;
};

}  // namespace gfimu
