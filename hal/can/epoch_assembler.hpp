// Assembles one sample (epoch) from the frames of several CAN nodes.
//   With counters (SYNC mode): each node's frame carries the SYNC counter; an epoch is all
//   frames with the same counter. A frame with a new counter closes the open epoch; if a
//   node is missing there, the epoch is dropped and counted.
//   Without counters: an epoch is one frame from every node; a node heard twice before
//   the others closes the open epoch as incomplete.
//   Either way an epoch open longer than `timeout` is dropped. A stale value is never used.
// Used by the SocketCAN and the candump backends alike. Pure logic, no I/O.
// Threading: one owner. Errors: the constructor throws std::invalid_argument.
#pragma once

#include "hal/backend.hpp"
#include "hal/can/can_frame.hpp"
#include "hal/sample.hpp"

#include <array>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

namespace hal {

struct CanChannel {
  int channel = 0;  // sensor index in model order
  double sign = 1.0;
  CanSignal signal;
};

struct CanNode {
  std::uint32_t id = 0;
  bool extended = false;
  std::vector<CanChannel> channels;
  std::optional<CanSignal> counter;  // SYNC counter carried by the node's frame
};

struct Epoch {
  std::int64_t t_ns = 0;             // receive time of the epoch's first frame
  std::uint64_t counter = 0;         // the SYNC counter, when counters are used
  std::vector<double> y;             // one per channel
  std::vector<std::int64_t> node_t;  // per node: its frame's receive time
};

class EpochAssembler {
 public:
  EpochAssembler(std::vector<CanNode> nodes, std::size_t channels, std::int64_t timeout_ns);

  // Feeds one data frame. Returns the complete epoch if this frame completed one (valid
  // until the next call), else nullptr. Frames of unknown ids are ignored (counted).
  const Epoch* feed(const CanFrame& f, std::int64_t t_ns);
  // Drops the open epoch if it has been open longer than the timeout at `now_ns`.
  void expire(std::int64_t now_ns);

  bool uses_counter() const { return use_counter_; }
  std::uint64_t dropped() const { return dropped_; }
  std::uint64_t missing_nodes() const { return missing_nodes_; }
  std::uint64_t unknown_frames() const { return unknown_; }
  const std::vector<CanNode>& nodes() const { return nodes_; }
  // Sample::offset of a complete epoch: each node's channels get its frame's receive time
  // after the epoch's first frame (s).
  void offsets(const Epoch& e, std::array<double, kMaxChannels>& out) const;
  // The nodes as STATUS names them (their id, 0x181) with their channels.
  std::vector<NodeInfo> node_info() const;

 private:
  void drop_open();
  void start(std::int64_t t_ns, std::uint64_t counter);

  std::vector<CanNode> nodes_;
  std::size_t channels_;
  std::int64_t timeout_ns_;
  bool use_counter_ = false;
  bool open_ = false;
  Epoch cur_;
  std::vector<bool> have_;
  std::size_t have_count_ = 0;
  std::uint64_t dropped_ = 0, missing_nodes_ = 0, unknown_ = 0;
};

}  // namespace hal
