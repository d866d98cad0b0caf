// gfimu-mqtt's run loop: one gfimud socket client (daemon/client.hpp: WATCH and STATUS)
// feeding an MQTT connection (libmosquitto) that its own thread keeps up, reconnecting
// both with back-off (format.hpp). Publishing never waits for the broker: while it is
// away, or more than kMaxPending messages are unsent, states are dropped and counted, so
// the socket is read at the daemon's pace and gfimud never sees a slow client.
// Threading: run_bridge() on the calling thread plus one MQTT thread it starts and joins.
// Errors: start-up problems (the password file, TLS files) as BridgeError; run_bridge
// returns the exit status.
#pragma once

#include "io/config.hpp"

#include <string>

namespace gfimu::bridge {

// Messages handed to libmosquitto and not yet written (or, QoS 1/2, acknowledged) beyond
// which new ones are dropped: a few seconds of a 100 Hz unit, a bounded amount of memory.
inline constexpr int kMaxPending = 1000;

struct BridgeOptions {
  MqttConfig mqtt;               // the config's mqtt: section
  std::string socket_path;       // gfimud's socket
  std::string config_path;       // for messages
  bool once = false;             // publish one state, its imu and STATUS, then exit
  double status_interval = 5.0;  // s between STATUS refreshes
};

// The unit name a bridge without mqtt.unit uses: the host name, with the characters an
// MQTT topic level cannot hold ('/', '+', '#') replaced by '_'.
std::string default_unit();

// Runs until SIGTERM or SIGINT (then publishes "offline" to the status topic and
// disconnects cleanly: exit 0), or, with `once`, until it has published (0) or failed (1).
int run_bridge(const BridgeOptions& opt);

}  // namespace gfimu::bridge
