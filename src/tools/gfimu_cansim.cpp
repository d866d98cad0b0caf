// gfimu-cansim: simulated CAN accelerometer nodes for testing a CAN setup without hardware.
#include "hal/can/can_frame.hpp"
#include "hal/can/can_socket.hpp"
#include "io/config.hpp"
#include "sim/sim.hpp"
#include "tools/cli.hpp"

#include <csignal>
#include <cstdio>
#include <exception>
#include <random>

namespace {
constexpr const char* kUsage =
    "usage: gfimu-cansim --config CFG [--interface IF] [--motion M] [--seconds S] [--seed N] [--count N]\n"
    "\n"
    "Plays the CAN nodes of CFG's backend section (type: can) on interface IF (default:\n"
    "backend.interface, e.g. vcan0): the unit of CFG's sensors moves as gfimu-sim --motion M\n"
    "(default table); each SYNC frame received (backend.sync.id) advances one sample at\n"
    "backend.rate and every node answers with its frame, the SYNC counter echoed in the\n"
    "node's counter signal. Without SYNC in the config, it sends all nodes' frames at\n"
    "backend.rate on its own. Stops after --count samples (default: the whole motion) or on\n"
    "SIGINT/SIGTERM. Noise: each sensor's noise_std. Reference values go to stdout as a log\n"
    "CSV (t = sample index / rate) when --ref is given.\n";

volatile std::sig_atomic_t g_stop = 0;
void on_signal(int) { g_stop = 1; }
}  // namespace

int main(int argc, char** argv) {
  using namespace gfimu;
  try {
    const cli::Args args(argc, argv, {"config", "interface", "motion", "seconds", "seed", "count"}, {"help", "ref"});
    if (args.has("help")) {
      std::fputs(kUsage, stdout);
      return 0;
    }
    const Config cfg = load_config(args.required("config"));
    const auto& b = cfg.backend;
    if (b.type != "can") throw std::runtime_error(cfg.path + ": key 'backend.type': gfimu-cansim needs type: can");
    const std::string ifname = args.get("interface", b.interface);
    const double seconds = args.number("seconds", 60);
    const auto tr = sim::make_motion(args.get("motion", "table"), seconds, b.rate,
                                     static_cast<std::uint64_t>(args.number("seed", 1)));
    std::mt19937_64 rng(static_cast<std::uint64_t>(args.number("seed", 1)) + 99);
    const auto y = sim::measure(cfg.sensors, tr, std::vector<double>(cfg.sensors.size(), 0.0), rng);
    const size_t N = cfg.sensors.size();
    const auto count = static_cast<size_t>(args.number("count", static_cast<double>(tr.t.size())));

    std::vector<hal::CanFilterId> ids;
    if (b.sync) ids.push_back({b.sync_id, false});
    hal::CanSocket sock(ifname, ids);
    std::signal(SIGINT, on_signal);
    std::signal(SIGTERM, on_signal);
    if (args.has("ref")) {
      std::printf("t");
      for (const auto& s : cfg.sensors) std::printf(",%s", s.name.c_str());
      std::printf("\n");
    }
    size_t k = 0;
    const auto period_ms = static_cast<int>(1000.0 / b.rate);
    while (!g_stop && k < count && k < tr.t.size()) {
      std::uint8_t counter = 0;
      if (b.sync) {
        hal::CanFrame f;
        std::int64_t t_ns = 0;
        if (!sock.receive(f, t_ns, 100)) continue;
        if (f.error || f.id != b.sync_id || f.dlc < 1) continue;
        counter = f.data[0];
      } else {
        hal::CanFrame dummy;
        std::int64_t t_ns = 0;
        sock.receive(dummy, t_ns, std::max(1, period_ms));  // paces the loop
      }
      for (const auto& node : b.can_nodes) {
        hal::CanFrame f;
        f.id = node.id;
        f.extended = node.extended;
        f.dlc = 8;
        for (const auto& s : node.signals) {
          // The node reports what its axis sees; the config's sign maps it to the sensor.
          hal::encode(s.signal, s.target->sign * y[k * N + static_cast<size_t>(s.target->index)], f.data.data());
        }
        if (node.counter) {
          hal::encode(node.counter->signal, counter, f.data.data());  // unsigned, scale 1 (config.cpp)
        }
        sock.send(f);
      }
      if (args.has("ref")) {
        std::printf("%.9g", static_cast<double>(k) / b.rate);
        for (size_t i = 0; i < N; ++i) std::printf(",%.9g", y[k * N + i]);
        std::printf("\n");
      }
      ++k;
    }
    std::fprintf(stderr, "gfimu-cansim: sent %zu samples on %s\n", k, ifname.c_str());
    return 0;
  } catch (const cli::UsageError& e) {
    std::fprintf(stderr, "gfimu-cansim: %s\n%s", e.what(), kUsage);
    return 2;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "gfimu-cansim: error: %s\n", e.what());
    return 1;
  }
}
