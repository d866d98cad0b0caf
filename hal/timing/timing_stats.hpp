// Per-node sampling offsets over a sliding window, for STATUS: the mean, the standard
// deviation and the spread (max - min) of each node's Sample::offset, the instant its
// readings were taken after the sample's t. The window (about 1 s) is kBlocks blocks of
// sample time; a snapshot covers the current block and the kBlocks - 1 before it. A node's
// channels share one instant, so a node is read at its first channel.
// Threading: one owner thread (the daemon's backend thread); a snapshot is a plain value
// that another thread may be handed through a seqlock. Errors: the constructor throws
// std::invalid_argument; add() and snapshot() never throw and never allocate.
#pragma once

#include "hal/sample.hpp"

#include <array>
#include <cstdint>
#include <type_traits>
#include <vector>

namespace hal {

struct NodeTiming {
  std::uint64_t samples = 0;  // in the window
  double mean = 0.0;          // s after the sample's t
  double std = 0.0;           // s
  double spread = 0.0;        // s, max - min
};

struct TimingSnapshot {
  double window = 0.0;  // s of sample time the figures cover (at most)
  int nodes = 0;
  std::array<NodeTiming, kMaxChannels> node{};
};
static_assert(std::is_trivially_copyable_v<TimingSnapshot>);

class TimingStats {
 public:
  static constexpr int kBlocks = 10;

  // node_channel[k]: the first channel of node k, -1 for a node without channels (at most
  // kMaxChannels nodes).
  explicit TimingStats(std::vector<int> node_channel, double window_s = 1.0);

  // One sample. True when it opened a new block: the moment to publish a snapshot. A
  // sample whose t goes backwards or jumps over the whole window starts the window afresh.
  bool add(const Sample& s) noexcept;
  TimingSnapshot snapshot() const noexcept;

 private:
  // Sums of (offset - ref) so that a large common offset does not cost the variance its
  // precision.
  struct Acc {
    std::uint64_t n = 0;
    double sum = 0.0, sumsq = 0.0, min = 0.0, max = 0.0;
  };
  void clear_block(std::int64_t b) noexcept;

  std::vector<int> channel_;
  double block_s_;
  std::int64_t current_ = 0;
  bool started_ = false;
  std::vector<Acc> acc_;     // kBlocks x nodes: block b's node k at [(b mod kBlocks) * nodes + k]
  std::vector<double> ref_;  // per node: its first offset seen
  std::vector<bool> have_ref_;
};

}  // namespace hal
