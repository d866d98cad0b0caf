// What a SIGHUP reload can apply to a running daemon, and what it cannot. A reload builds a
// new Engine (daemon/engine.hpp) from the sensors, calibration, filter, health and
// smoothing keys and swaps it in; everything else (the backend and its mapping of chip
// axes and CAN signals to sensors, the socket, realtime, recording and log_level) was set
// up once at start and takes a restart. The daemon reports the keys of the second kind
// that changed, so an edited but unapplied setting is never silently ignored.
// Threading: pure functions, reentrant. Errors: none (no I/O).
#pragma once

#include "io/config.hpp"

#include <string>
#include <vector>

namespace gfimu::daemon {

// The keys, in the config's own spelling ("backend.nodes[0].axes.x", "socket.path"), that
// differ between the running config and the reloaded one and that a reload does not apply.
// A list whose length changed is one key ("backend.nodes"); a changed backend.type is that
// key alone. Empty when the reload applies everything that changed.
std::vector<std::string> keys_not_applied(const Config& running, const Config& next);

// Makes `running` the config the daemon runs after a reload: `next`'s sensors, calibration,
// filter, health and smoothing; everything else (what keys_not_applied names) stays as it
// was, untouched in place.
void take_reloaded(Config& running, const Config& next);

}  // namespace gfimu::daemon
