#include "hal/can/epoch_assembler.hpp"

#include <cstdio>
#include <stdexcept>

namespace hal {

EpochAssembler::EpochAssembler(std::vector<CanNode> nodes, std::size_t channels, std::int64_t timeout_ns)
    : nodes_(std::move(nodes)), channels_(channels), timeout_ns_(timeout_ns) {
  if (nodes_.empty()) throw std::invalid_argument("no CAN nodes");
  use_counter_ = nodes_.front().counter.has_value();
  for (const auto& n : nodes_) {
    if (n.counter.has_value() != use_counter_) {
      throw std::invalid_argument("either every CAN node carries the SYNC counter or none does");
    }
  }
  have_.assign(nodes_.size(), false);
  cur_.y.assign(channels_, 0.0);
  cur_.node_t.assign(nodes_.size(), 0);
}

std::vector<NodeInfo> EpochAssembler::node_info() const {
  std::vector<NodeInfo> out;
  for (const auto& n : nodes_) {
    char id[16];
    std::snprintf(id, sizeof id, n.extended ? "0x%08x" : "0x%03x", static_cast<unsigned>(n.id));
    NodeInfo info{id, {}};
    for (const auto& c : n.channels) info.channels.push_back(c.channel);
    out.push_back(std::move(info));
  }
  return out;
}

void EpochAssembler::offsets(const Epoch& e, std::array<double, kMaxChannels>& out) const {
  for (std::size_t k = 0; k < nodes_.size(); ++k) {
    const double o = static_cast<double>(e.node_t[k] - e.t_ns) * 1e-9;
    for (const auto& c : nodes_[k].channels) {
      if (c.channel >= 0 && c.channel < kMaxChannels) out[static_cast<std::size_t>(c.channel)] = o;
    }
  }
}

void EpochAssembler::start(std::int64_t t_ns, std::uint64_t counter) {
  open_ = true;
  cur_.t_ns = t_ns;
  cur_.counter = counter;
  have_.assign(nodes_.size(), false);
  have_count_ = 0;
}

void EpochAssembler::drop_open() {
  if (!open_) return;
  ++dropped_;
  missing_nodes_ += nodes_.size() - have_count_;
  open_ = false;
}

void EpochAssembler::expire(std::int64_t now_ns) {
  if (open_ && now_ns - cur_.t_ns > timeout_ns_) drop_open();
}

const Epoch* EpochAssembler::feed(const CanFrame& f, std::int64_t t_ns) {
  if (f.error || f.rtr) return nullptr;
  size_t k = 0;
  while (k < nodes_.size() && !(nodes_[k].id == f.id && nodes_[k].extended == f.extended)) ++k;
  if (k == nodes_.size()) {
    ++unknown_;
    return nullptr;
  }
  const CanNode& node = nodes_[k];
  expire(t_ns);
  const std::uint64_t counter = use_counter_ ? extract_raw(*node.counter, f.data.data()) : 0;
  if (open_ && ((use_counter_ && counter != cur_.counter) || (!use_counter_ && have_[k]))) drop_open();
  if (!open_) start(t_ns, counter);
  if (have_[k]) return nullptr;  // a duplicate frame for this epoch
  for (const auto& c : node.channels) cur_.y[static_cast<size_t>(c.channel)] = c.sign * decode(c.signal, f.data.data());
  cur_.node_t[k] = t_ns;
  have_[k] = true;
  if (++have_count_ < nodes_.size()) return nullptr;
  open_ = false;
  return &cur_;
}

}  // namespace hal
