// gfimud: the gfimu estimation daemon. Thin main: options, then run_daemon().
#include "daemon/daemon.hpp"
#include "tools/cli.hpp"

#include <cstdio>

namespace {
constexpr const char* kUsage =
    "usage: gfimud --config CFG [--log-level trace|debug|info|warn|error|critical|off]\n"
    "\n"
    "Runs the gfimu estimator on the configured backend and serves the estimates on a\n"
    "Unix socket (newline-delimited JSON, see docs/protocol.md; client: gfimuctl).\n"
    "Runs in the foreground. Logs to journald under systemd, to stderr otherwise.\n"
    "SIGHUP reloads the calibration; SIGTERM/SIGINT stop it cleanly.\n";
}

int main(int argc, char** argv) {
  try {
    const gfimu::cli::Args args(argc, argv, {"config", "log-level"}, {"help", "version"});
    if (args.has("help")) {
      std::fputs(kUsage, stdout);
      return 0;
    }
    if (args.has("version")) {
      std::printf("gfimud %s\n", gfimu::daemon::release());
      return 0;
    }
    if (!args.positional().empty()) throw gfimu::cli::UsageError("unexpected argument '" + args.positional()[0] + "'");
    gfimu::daemon::DaemonOptions opt;
    opt.config_path = args.required("config");
    opt.log_level = args.get("log-level");
    return gfimu::daemon::run_daemon(opt);
  } catch (const gfimu::cli::UsageError& e) {
    std::fprintf(stderr, "gfimud: %s\n%s", e.what(), kUsage);
    return 2;
  }
}
