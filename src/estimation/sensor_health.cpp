#include "estimation/sensor_health.hpp"

#include <algorithm>
#include <cmath>

namespace gfimu {

SensorHealth::SensorHealth(int n, const HealthConfig& cfg) : n_(std::clamp(n, 0, kMaxSensors)), cfg_(cfg) {}

bool SensorHealth::in_range(std::span<const double> y) const noexcept {
  for (double v : y)
    if (!(std::fabs(v) <= cfg_.max_abs)) return false;  // also false for NaN
  return true;
}

bool SensorHealth::observe(std::span<const double> y) noexcept {
  const int n = std::min(n_, static_cast<int>(y.size()));
  const std::uint64_t before = faulty_;
  const double full_scale = cfg_.full_scale;
  if (have_last_ && faulty_ == 0) {
    // The usual sample: no sensor faulty, every reading moved, none at full scale. Each
    // sensor then takes the healthy path of the loop below (both counters restart), so
    // this does the same in two branch-free passes.
    bool all_moved = true, any_clip = false;
    for (int i = 0; i < n; ++i) {
      const auto k = static_cast<std::size_t>(i);
      all_moved &= y[k] != last_[k];
      any_clip |= full_scale > 0.0 && std::fabs(y[k]) >= full_scale;
    }
    if (all_moved && !any_clip) {
      for (int i = 0; i < n; ++i) {
        const auto k = static_cast<std::size_t>(i);
        last_[k] = y[k];
        same_[k] = 0;
        clipped_[k] = 0;
      }
      return false;
    }
  }
  // A sensor only counts as stuck while another one moves: a still unit read by an ideal
  // (noise-free) source, or a replayed constant, is not a fault of one sensor.
  bool any_changed = false;
  if (have_last_) {
    for (int i = 0; i < n; ++i) any_changed |= y[static_cast<std::size_t>(i)] != last_[static_cast<std::size_t>(i)];
  }
  for (int i = 0; i < n; ++i) {
    const auto k = static_cast<std::size_t>(i);
    const double v = y[k];
    const bool same = have_last_ && v == last_[k];
    const bool clip = full_scale > 0.0 && std::fabs(v) >= full_scale;
    if (!same && !clip && fault_[k] == SensorFault::kNone) {
      // The usual case, a healthy sensor that moved: both counters restart, nothing else
      // can change (what the general path below does with same = clip = false).
      same_[k] = 0;
      clipped_[k] = 0;
      last_[k] = v;
      continue;
    }
    same_[k] = (same && any_changed) ? same_[k] + 1 : (same ? same_[k] : 0);
    clipped_[k] = clip ? clipped_[k] + 1 : 0;
    last_[k] = v;
    const bool stuck_now = cfg_.stuck_samples > 0 && same_[k] >= cfg_.stuck_samples;
    const bool clip_now = cfg_.clip_samples > 0 && clipped_[k] >= cfg_.clip_samples;
    const std::uint64_t bit = std::uint64_t{1} << i;
    if (fault_[k] == SensorFault::kNone) {
      if (clip_now) {
        fault_[k] = SensorFault::kClipping;
        ++clip_events_;
      } else if (stuck_now) {
        fault_[k] = SensorFault::kStuck;
        ++stuck_events_;
      }
      if (fault_[k] != SensorFault::kNone) {
        faulty_ |= bit;
        good_[k] = 0;
      }
    } else {
      good_[k] = (!same && !clip) ? good_[k] + 1 : 0;
      if (good_[k] >= cfg_.recover_samples) {
        fault_[k] = SensorFault::kNone;
        faulty_ &= ~bit;
        same_[k] = 0;
        ++recoveries_;
      }
    }
  }
  have_last_ = true;
  return faulty_ != before;
}

bool NisMonitor::add(double nis) noexcept {
  if (window_ <= 0 || !std::isfinite(nis)) return false;
  if (holdoff_ > 0) {
    --holdoff_;
    return false;
  }
  if (count_ == window_) {
    sum_ -= ring_[static_cast<std::size_t>(next_)];
  } else {
    ++count_;
  }
  ring_[static_cast<std::size_t>(next_)] = nis;
  sum_ += nis;
  next_ = (next_ + 1) % window_;
  if (next_ == 0 && count_ == window_) {  // once per window: no drift from running sums
    sum_ = 0.0;
    for (int i = 0; i < window_; ++i) sum_ += ring_[static_cast<std::size_t>(i)];
  }
  if (count_ < window_) return false;
  if (sum_ <= limit_ * window_) {
    if (next_ == 0) strikes_ = 0;  // a whole clean window since the last trigger
    return false;
  }
  clear();
  holdoff_ = static_cast<long>(window_) * ((1L << std::min(strikes_, 16)) - 1);
  ++strikes_;
  return true;
}

}  // namespace gfimu
