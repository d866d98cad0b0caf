#include "hal/timing/timing_stats.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace hal {

namespace {
std::size_t slot_of(std::int64_t b) {
  return static_cast<std::size_t>(((b % TimingStats::kBlocks) + TimingStats::kBlocks) % TimingStats::kBlocks);
}
}  // namespace

TimingStats::TimingStats(std::vector<int> node_channel, double window_s)
    : channel_(std::move(node_channel)), block_s_(window_s / kBlocks) {
  if (channel_.size() > static_cast<std::size_t>(kMaxChannels)) throw std::invalid_argument("too many nodes");
  if (!(window_s > 0) || !std::isfinite(window_s)) throw std::invalid_argument("the window must be > 0 s");
  for (const int c : channel_) {
    if (c < -1 || c >= kMaxChannels) throw std::invalid_argument("node channel out of range");
  }
  acc_.assign(static_cast<std::size_t>(kBlocks) * channel_.size(), Acc{});
  ref_.assign(channel_.size(), 0.0);
  have_ref_.assign(channel_.size(), false);
}

void TimingStats::clear_block(std::int64_t b) noexcept {
  std::fill_n(acc_.begin() + static_cast<std::ptrdiff_t>(slot_of(b) * channel_.size()),
              static_cast<std::ptrdiff_t>(channel_.size()), Acc{});
}

bool TimingStats::add(const Sample& s) noexcept {
  if (!std::isfinite(s.t)) return false;
  const double bf = std::floor(s.t / block_s_);
  if (!(std::abs(bf) < 9e15)) return false;
  const auto b = static_cast<std::int64_t>(bf);
  bool opened = false;
  if (!started_ || b < current_ || b - current_ >= kBlocks) {
    std::fill(acc_.begin(), acc_.end(), Acc{});
    started_ = true;
    current_ = b;
    opened = true;
  } else if (b > current_) {
    while (current_ < b) clear_block(++current_);
    opened = true;
  }
  const std::size_t slot = slot_of(b) * channel_.size();
  for (std::size_t k = 0; k < channel_.size(); ++k) {
    const int c = channel_[k];
    if (c < 0 || c >= s.n) continue;
    const double o = s.offset[static_cast<std::size_t>(c)];
    if (!std::isfinite(o)) continue;
    if (!have_ref_[k]) {
      ref_[k] = o;
      have_ref_[k] = true;
    }
    const double d = o - ref_[k];
    Acc& a = acc_[slot + k];
    if (a.n == 0) {
      a.min = a.max = d;
    } else {
      a.min = std::min(a.min, d);
      a.max = std::max(a.max, d);
    }
    ++a.n;
    a.sum += d;
    a.sumsq += d * d;
  }
  return opened;
}

TimingSnapshot TimingStats::snapshot() const noexcept {
  TimingSnapshot out;
  out.window = block_s_ * kBlocks;
  out.nodes = static_cast<int>(channel_.size());
  for (std::size_t k = 0; k < channel_.size(); ++k) {
    Acc all;
    for (std::size_t b = 0; b < static_cast<std::size_t>(kBlocks); ++b) {
      const Acc& a = acc_[b * channel_.size() + k];
      if (a.n == 0) continue;
      all.min = all.n == 0 ? a.min : std::min(all.min, a.min);
      all.max = all.n == 0 ? a.max : std::max(all.max, a.max);
      all.n += a.n;
      all.sum += a.sum;
      all.sumsq += a.sumsq;
    }
    NodeTiming& t = out.node[k];
    t.samples = all.n;
    if (all.n == 0) continue;
    const auto n = static_cast<double>(all.n);
    const double m = all.sum / n;
    t.mean = ref_[k] + m;
    t.std = std::sqrt(std::max(0.0, all.sumsq / n - m * m));
    t.spread = all.max - all.min;
  }
  return out;
}

}  // namespace hal
