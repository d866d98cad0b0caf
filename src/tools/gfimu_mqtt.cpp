// gfimu-mqtt: publishes a gfimud's estimates to an MQTT broker. Thin main over
// bridge/bridge.hpp: options, the config's mqtt: section, then run_bridge().
#include "bridge/bridge.hpp"
#include "bridge/format.hpp"
#include "daemon/release.hpp"
#include "io/config.hpp"
#include "tools/cli.hpp"

#include <spdlog/spdlog.h>

#include <cstdio>

namespace {
constexpr const char* kUsage =
    "usage: gfimu-mqtt [--config CFG] [--socket PATH] [--unit NAME] [--once]\n"
    "\n"
    "Reads the estimates of a running gfimud from its Unix socket and publishes them to\n"
    "an MQTT broker, as set in the config's mqtt: section (host, port, unit, topic_prefix,\n"
    "rate, qos, tls, username, password_file, keepalive):\n"
    "  PREFIX/UNIT/state    each STATE as gfimud sends it (JSON), at mqtt.rate Hz\n"
    "  PREFIX/UNIT/imu      the same state shaped as sensor_msgs/Imu (JSON)\n"
    "  PREFIX/UNIT/status   gfimud's STATUS every 5 s (retained); \"offline\" (retained)\n"
    "                       when the bridge stops, dies (last will) or has no gfimud\n"
    "Reconnects to the broker and to gfimud with capped exponential back-off; while the\n"
    "broker is away, states are dropped (counted), never queued, and the socket is read.\n"
    "  --config CFG    default /etc/gfimu/gfimu.yaml; its socket.path is the socket\n"
    "  --socket PATH   gfimud's socket (default: socket.path from the config)\n"
    "  --unit NAME     overrides mqtt.unit (default: the host name)\n"
    "  --once          publish one state, its imu and STATUS, then exit\n"
    "SIGTERM/SIGINT publish \"offline\" and disconnect cleanly.\n"
    "Exit status: 0 stopped by a signal (or --once published), 1 configuration error or\n"
    "(--once) gfimud or the broker not reachable or refusing, 2 usage.\n";
}  // namespace

int main(int argc, char** argv) {
  try {
    const gfimu::cli::Args args(argc, argv, {"config", "socket", "unit"}, {"help", "version", "once"});
    if (args.has("help")) {
      std::fputs(kUsage, stdout);
      return 0;
    }
    if (args.has("version")) {
      std::printf("gfimu-mqtt %s\n", gfimu::daemon::release());
      return 0;
    }
    if (!args.positional().empty()) throw gfimu::cli::UsageError("unexpected argument '" + args.positional()[0] + "'");
    spdlog::set_pattern("gfimu-mqtt: %l: %v");
    const gfimu::Config cfg = gfimu::load_config(args.get("config", "/etc/gfimu/gfimu.yaml"));
    gfimu::bridge::BridgeOptions opt;
    opt.mqtt = cfg.mqtt;
    opt.config_path = cfg.path;
    opt.socket_path = args.get("socket", cfg.socket.path);
    opt.once = args.has("once");
    if (args.has("unit")) {
      opt.mqtt.unit = args.get("unit");
      for (const char ch : opt.mqtt.unit) {
        if (ch == '/' || ch == '+' || ch == '#') throw gfimu::cli::UsageError("--unit: no '/', '+' or '#'");
      }
      if (opt.mqtt.unit.empty()) throw gfimu::cli::UsageError("--unit: must not be empty");
    }
    return gfimu::bridge::run_bridge(opt);
  } catch (const gfimu::cli::UsageError& e) {
    std::fprintf(stderr, "gfimu-mqtt: %s\n%s", e.what(), kUsage);
    return 2;
  } catch (const gfimu::ConfigError& e) {
    std::fprintf(stderr, "gfimu-mqtt: %s\n", e.what());
    return 1;
  } catch (const gfimu::bridge::BridgeError& e) {
    std::fprintf(stderr, "gfimu-mqtt: %s\n", e.what());
    return 1;
  }
}
