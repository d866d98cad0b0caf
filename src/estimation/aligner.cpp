#include "estimation/aligner.hpp"

#include <algorithm>
#include <stdexcept>
#include <string>

namespace gfimu {

Aligner::Aligner(std::span<const double> delays, double max_gap, double max_abs)
    : n_(static_cast<int>(delays.size())),
      max_gap_(max_gap),
      max_abs_(max_abs),
      delay_(delays.begin(), delays.end()),
      time_(delays.size() * kHistory, 0.0),
      value_(delays.size() * kHistory, 0.0),
      head_(delays.size(), 0),
      count_(delays.size(), 0) {
  for (std::size_t i = 0; i < delays.size(); ++i) {
    if (!(std::fabs(delays[i]) <= kMaxDelay)) {
      throw std::invalid_argument("sensor " + std::to_string(i) + ": delay " + std::to_string(delays[i]) +
                                  " s: must be within +/-" + std::to_string(kMaxDelay) + " s");
    }
    d_ref_ = std::min(d_ref_, delays[i]);
  }
}

void Aligner::push(int i, double T, double v) noexcept {
  const auto base = static_cast<std::size_t>(i) * kHistory;
  auto& head = head_[static_cast<std::size_t>(i)];
  auto& count = count_[static_cast<std::size_t>(i)];
  // The history must be increasing in T; a reading measured at or before the last one
  // (offsets jittering by more than a sample period) starts it again.
  if (count > 0 && !(T > time_[base + static_cast<std::size_t>(head)])) count = 0;
  head = count > 0 ? (head + 1) % kHistory : 0;
  time_[base + static_cast<std::size_t>(head)] = T;
  value_[base + static_cast<std::size_t>(head)] = v;
  count = std::min(count + 1, kHistory);
}

double Aligner::at(int i, double tau, int& clamped) const noexcept {
  const auto base = static_cast<std::size_t>(i) * kHistory;
  const int count = count_[static_cast<std::size_t>(i)];
  int j = head_[static_cast<std::size_t>(i)];
  int later = -1;  // the slot after j, once j is not the newest
  // From the newest back to the last pair at or before tau: one or two steps unless the
  // delay spans several sample periods.
  for (int c = 0; c < count; ++c) {
    const std::size_t sj = base + static_cast<std::size_t>(j);
    if (time_[sj] <= tau) {
      if (time_[sj] == tau) return value_[sj];  // taken at tau: passed through exactly
      if (later < 0) {
        ++clamped;  // taken before tau, and nothing later yet
        return value_[sj];
      }
      // Linear interpolation between (T_a, v_a) and (T_b, v_b); v_a + f (v_b - v_a) keeps
      // a repeated value exactly (the stuck-sensor test relies on it).
      const std::size_t sb = base + static_cast<std::size_t>(later);
      const double f = (tau - time_[sj]) / (time_[sb] - time_[sj]);
      return value_[sj] + f * (value_[sb] - value_[sj]);
    }
    later = j;
    j = (j + kHistory - 1) % kHistory;
  }
  ++clamped;  // every reading held was taken after tau: the oldest is the nearest
  return value_[base + static_cast<std::size_t>(later)];
}

int Aligner::align(double t, std::span<const double> y, std::span<const double> offset,
                   std::span<double> out) noexcept {
  const auto n = static_cast<std::size_t>(n_);
  if (!std::isfinite(t) || y.size() != n || out.size() != n) {
    std::copy_n(y.begin(), std::min(y.size(), out.size()), out.begin());  // refused by the estimator
    return 0;
  }
  if (have_last_ && !(t > t_last_ && t - t_last_ <= max_gap_)) std::fill(count_.begin(), count_.end(), 0);
  have_last_ = true;
  t_last_ = t;
  const bool measured = offset.size() == n;
  const double tau = t + d_ref_;
  int clamped = 0;
  for (std::size_t i = 0; i < n; ++i) {
    const double v = y[i];
    if (!(std::fabs(v) <= max_abs_)) {  // also NaN
      out[i] = v;
      continue;
    }
    // (offset + delay) first: with a zero offset, T of a sensor whose delay is d_ref is
    // exactly tau.
    const double T = t + ((measured ? usable_offset(offset[i]) : 0.0) + delay_[i]);
    push(static_cast<int>(i), T, v);
    out[i] = at(static_cast<int>(i), tau, clamped);
  }
  return clamped;
}

}  // namespace gfimu
