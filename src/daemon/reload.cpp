#include "daemon/reload.hpp"

#include <optional>

namespace gfimu::daemon {

namespace {

class Diff {
 public:
  template <typename T>
  void cmp(const std::string& key, const T& a, const T& b) {
    if (!(a == b)) keys.push_back(key);
  }
  // A chip axis or a CAN signal's sensor: "-S3" is the sensor and the sign.
  void target(const std::string& key, const std::optional<hal::ChannelTarget>& a,
              const std::optional<hal::ChannelTarget>& b) {
    const bool same = a.has_value() == b.has_value() && (!a || (a->sensor == b->sensor && a->sign == b->sign));
    if (!same) keys.push_back(key);
  }
  void signal(const std::string& key, const hal::CanSignalConfig& a, const hal::CanSignalConfig& b) {
    target(key + ".sensor", a.target, b.target);
    cmp(key + ".start", a.signal.start, b.signal.start);
    cmp(key + ".length", a.signal.length, b.signal.length);
    cmp(key + ".byte_order", a.signal.little_endian, b.signal.little_endian);
    cmp(key + ".signed", a.signal.is_signed, b.signal.is_signed);
    cmp(key + ".scale", a.signal.scale, b.signal.scale);
    cmp(key + ".offset", a.signal.offset, b.signal.offset);
  }
  std::vector<std::string> keys;
};

void backend(Diff& d, const hal::BackendConfig& a, const hal::BackendConfig& b) {
  if (a.type != b.type) {
    d.keys.emplace_back("backend.type");
    return;
  }
  d.cmp("backend.file", a.file, b.file);
  d.cmp("backend.speed", a.speed, b.speed);
  d.cmp("backend.loop", a.loop, b.loop);
  d.cmp("backend.timeout", a.timeout, b.timeout);
  d.cmp("backend.rate", a.rate, b.rate);
  d.cmp("backend.range_g", a.range_g, b.range_g);
  d.cmp("backend.fifo", a.fifo, b.fifo);
  d.cmp("backend.sync", a.chip_sync, b.chip_sync);
  d.cmp("backend.ext_clk", a.ext_clk, b.ext_clk);
  d.cmp("backend.recheck", a.recheck, b.recheck);
  d.cmp("backend.data_ready.chip", a.drdy_chip, b.drdy_chip);
  d.cmp("backend.data_ready.line", a.drdy_line, b.drdy_line);
  d.cmp("backend.spi.mode", a.spi_mode, b.spi_mode);
  d.cmp("backend.spi.speed_hz", a.spi_speed_hz, b.spi_speed_hz);
  d.cmp("backend.spi.bits", a.spi_bits, b.spi_bits);
  d.cmp("backend.interface", a.interface, b.interface);
  d.cmp("backend.sync", a.sync, b.sync);
  d.cmp("backend.sync.id", a.sync_id, b.sync_id);
  d.cmp("backend.epoch_timeout", a.epoch_timeout, b.epoch_timeout);
  // backend.nodes: chips (spi, i2c) or CAN nodes (can, candump); the type says which.
  if (a.chips.size() != b.chips.size() || a.can_nodes.size() != b.can_nodes.size()) {
    d.keys.emplace_back("backend.nodes");
    return;
  }
  static const char* const kAxis[3] = {"x", "y", "z"};
  for (std::size_t i = 0; i < a.chips.size(); ++i) {
    const std::string key = "backend.nodes[" + std::to_string(i) + "]";
    const hal::ChipNodeConfig &x = a.chips[i], &y = b.chips[i];
    d.cmp(key + ".device", x.device, y.device);
    d.cmp(key + ".address", x.address, y.address);
    d.cmp(key + ".drdy.chip", x.drdy_chip, y.drdy_chip);
    d.cmp(key + ".drdy.line", x.drdy_line, y.drdy_line);
    for (std::size_t k = 0; k < 3; ++k) d.target(key + ".axes." + kAxis[k], x.axes[k], y.axes[k]);
  }
  for (std::size_t i = 0; i < a.can_nodes.size(); ++i) {
    const std::string key = "backend.nodes[" + std::to_string(i) + "]";
    const hal::CanNodeConfig &x = a.can_nodes[i], &y = b.can_nodes[i];
    d.cmp(key + ".id", x.id, y.id);
    d.cmp(key + ".extended", x.extended, y.extended);
    if (x.signals.size() != y.signals.size()) {
      d.keys.push_back(key + ".signals");
    } else {
      for (std::size_t k = 0; k < x.signals.size(); ++k) {
        d.signal(key + ".signals[" + std::to_string(k) + "]", x.signals[k], y.signals[k]);
      }
    }
    if (x.counter.has_value() != y.counter.has_value()) {
      d.keys.push_back(key + ".counter");
    } else if (x.counter) {
      d.signal(key + ".counter", *x.counter, *y.counter);
    }
  }
}

}  // namespace

std::vector<std::string> keys_not_applied(const Config& running, const Config& next) {
  Diff d;
  backend(d, running.backend, next.backend);
  d.cmp("socket.path", running.socket.path, next.socket.path);
  d.cmp("socket.mode", running.socket.mode, next.socket.mode);
  d.cmp("socket.group", running.socket.group, next.socket.group);
  d.cmp("socket.max_clients", running.socket.max_clients, next.socket.max_clients);
  d.cmp("realtime.priority", running.realtime.priority, next.realtime.priority);
  d.cmp("realtime.cpu", running.realtime.cpu, next.realtime.cpu);
  d.cmp("realtime.mlockall", running.realtime.mlockall, next.realtime.mlockall);
  d.cmp("recording.path", running.recording.path, next.recording.path);
  d.cmp("recording.max_bytes", running.recording.max_bytes, next.recording.max_bytes);
  d.cmp("recording.max_files", running.recording.max_files, next.recording.max_files);
  d.cmp("log_level", running.log_level, next.log_level);
  return std::move(d.keys);
}

void take_reloaded(Config& running, const Config& next) {
  running.path = next.path;
  running.sensors = next.sensors;
  running.calibration = next.calibration;
  running.filter = next.filter;
  running.health = next.health;
  running.smoothing = next.smoothing;
}

}  // namespace gfimu::daemon
