// gfimud's wiring: config -> engine, backend, recorder, pipeline, listener, server,
// logging and systemd notification. The tool's main() only parses options and calls
// run_daemon().
// Threading: run_daemon() owns the calling thread as the socket/control thread.
// Errors: start-up problems are logged and give exit status 1; a running daemon exits 0
// on SIGTERM/SIGINT.
#pragma once

#include "daemon/release.hpp"

#include <string>

namespace gfimu::daemon {

struct DaemonOptions {
  std::string config_path;
  std::string log_level;  // overrides the config's log_level when not empty
};

// Routes spdlog to journald under systemd (JOURNAL_STREAM or INVOCATION_ID set), else
// to stderr. Throws std::invalid_argument on an unknown level.
void setup_logging(const std::string& level);

int run_daemon(const DaemonOptions& opt);

}  // namespace gfimu::daemon
