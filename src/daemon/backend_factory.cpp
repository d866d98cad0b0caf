#include "daemon/backend_factory.hpp"

#include "daemon/replay_backend.hpp"
#include "hal/can/can_backend.hpp"
#include "hal/candump/candump.hpp"
#include "hal/chip/chip_backend.hpp"
#include "hal/i2cdev/i2c_device.hpp"
#include "hal/spidev/spi_device.hpp"

#include <algorithm>
#include <system_error>

namespace gfimu::daemon {

namespace {

std::unique_ptr<hal::Backend> make_chip_backend(const Config& cfg) {
  const auto& b = cfg.backend;
  hal::Adxl355Config chip_cfg;
  chip_cfg.range_g = b.range_g;
  chip_cfg.odr_hz = b.rate;
  chip_cfg.fifo = b.fifo;
  chip_cfg.sync = b.chip_sync;
  chip_cfg.ext_clk = b.ext_clk;
  std::vector<hal::ChipNode> nodes;
  for (const auto& n : b.chips) {
    std::unique_ptr<hal::Device> dev;
    if (b.type == "spi") {
      hal::SpiOptions so;
      so.mode = b.spi_mode;
      so.speed_hz = b.spi_speed_hz;
      so.bits = b.spi_bits;
      dev = std::make_unique<hal::SpiDevice>(n.device, so);
    } else {
      dev = std::make_unique<hal::I2cDevice>(n.device, static_cast<std::uint16_t>(n.address));
    }
    hal::ChipNode node;
    node.chip = hal::Adxl355::probe(std::move(dev), chip_cfg);
    for (size_t a = 0; a < 3; ++a) {
      if (n.axes[a]) node.axes[a] = {n.axes[a]->index, n.axes[a]->sign};
    }
    // A node's own data-ready line; the common line named again says this chip drives it.
    if (!n.drdy_chip.empty()) {
      if (n.drdy_chip == b.drdy_chip && n.drdy_line == b.drdy_line) {
        node.drdy_is_trigger = true;
      } else {
        node.drdy = std::make_unique<hal::DataReady>(n.drdy_chip, n.drdy_line);
      }
    }
    nodes.push_back(std::move(node));
  }
  hal::ChipBackendOptions o;
  o.type = b.type;
  o.rate_hz = b.rate;
  o.recheck_s = b.recheck;
  o.channels = cfg.sensors.size();
  o.fifo = b.fifo;
  // In the external modes every chip converts on the common SYNC edge (docs/hardware.md).
  o.synchronised = b.chip_sync != hal::ChipSync::kInternal;
  // The line counts as silent after backend.timeout, but never within two sample periods
  // (a slow ODR with a short timeout is not a dead line).
  o.drdy_timeout_s = std::max(b.timeout, 2.0 / b.rate);
  if (!b.drdy_chip.empty()) o.data_ready = std::make_unique<hal::DataReady>(b.drdy_chip, b.drdy_line);
  return std::make_unique<hal::ChipBackend>(std::move(nodes), std::move(o));
}

hal::EpochAssembler make_assembler(const Config& cfg) {
  std::vector<hal::CanNode> nodes;
  for (const auto& n : cfg.backend.can_nodes) {
    hal::CanNode node;
    node.id = n.id;
    node.extended = n.extended;
    for (const auto& s : n.signals) {
      hal::CanChannel ch;
      ch.channel = s.target->index;
      ch.sign = s.target->sign;
      ch.signal = s.signal;
      try {
        hal::validate(ch.signal);
      } catch (const std::invalid_argument& e) {
        throw hal::BackendError(cfg.path + ": CAN node 0x" + std::to_string(n.id) + " signal for '" + s.target->sensor +
                                "': " + e.what());
      }
      node.channels.push_back(ch);
    }
    if (n.counter) node.counter = n.counter->signal;
    nodes.push_back(std::move(node));
  }
  return hal::EpochAssembler(std::move(nodes), cfg.sensors.size(),
                             static_cast<std::int64_t>(cfg.backend.epoch_timeout * 1e9));
}

// A paced log's gap longer than this (in wall time) is skipped rather than waited out:
// 10 s, or 20 x backend.timeout when that is longer, so a hole of a few timeouts still
// replays as a silent sensor (STATUS stalled) while a clock jump does not hold the replay.
double max_replay_wait(const hal::BackendConfig& b) { return std::max(10.0, 20.0 * b.timeout); }

}  // namespace

std::unique_ptr<hal::Backend> make_backend(const Config& cfg) {
  const auto& b = cfg.backend;
  if (b.type == "replay") {
    ReplayOptions o;
    o.file = b.file;
    for (const auto& s : cfg.sensors) o.channels.push_back(s.name);
    o.speed = b.speed;
    o.loop = b.loop;
    o.max_wait_s = max_replay_wait(b);
    return std::make_unique<ReplayBackend>(std::move(o));
  }
  if (b.type == "spi" || b.type == "i2c") return make_chip_backend(cfg);
  if (b.type == "can") {
    std::vector<hal::CanFilterId> ids;
    for (const auto& n : b.can_nodes) ids.push_back({n.id, n.extended});
    auto sock = std::make_unique<hal::CanSocket>(b.interface, ids);
    std::optional<hal::CanSyncOptions> sync;
    if (b.sync) sync = hal::CanSyncOptions{b.sync_id, false, b.rate};
    // An interface that goes down or away while running is re-opened by the same name.
    hal::CanReopen reopen = [ifname = b.interface, ids] { return std::make_unique<hal::CanSocket>(ifname, ids); };
    return std::make_unique<hal::CanBackend>(std::move(sock), make_assembler(cfg), cfg.sensors.size(), sync,
                                             std::move(reopen));
  }
  if (b.type == "candump") {
    return std::make_unique<hal::CandumpBackend>(hal::CandumpOptions{b.file, b.speed, b.loop, max_replay_wait(b)},
                                                 make_assembler(cfg), cfg.sensors.size());
  }
  throw hal::BackendError(cfg.path + ": key 'backend.type': '" + b.type + "' is not supported");
}

}  // namespace gfimu::daemon
