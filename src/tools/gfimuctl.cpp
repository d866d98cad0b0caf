// gfimuctl: command-line client of gfimud. Thin main over daemon/client.hpp.
#include "daemon/client.hpp"
#include "daemon/protocol.hpp"
#include "io/config.hpp"
#include "tools/cli.hpp"
#include "tools/guided_recording.hpp"

#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <memory>
#include <optional>
#include <string>
#include <vector>

namespace {
constexpr const char* kUsage =
    "usage: gfimuctl [--socket PATH] [--timeout S] COMMAND\n"
    "  get                              the latest STATE\n"
    "  watch [-n COUNT] [--rate HZ] [--csv] [--shm | --raw]\n"
    "                                   stream STATEs (every sample, or decimated to HZ);\n"
    "                                   --shm reads them from the daemon's shared-memory ring;\n"
    "                                   --raw streams the raw SAMPLEs instead (readings in\n"
    "                                   m/s^2, delays, faults, chip temperatures)\n"
    "  status                           the daemon's STATUS\n"
    "  chips                            STATUS \"chips\" as a table: each chip's temperature\n"
    "  timing                           STATUS \"timing\" as a table: per chip or CAN node, when\n"
    "                                   its readings are taken after the sample's t (us)\n"
    "  config                           geometry and calibration summary (CONFIG)\n"
    "  calibrate --method static|gyro --output LOG [--config CFG] [--poses K]\n"
    "            [--pose-seconds S] [--seconds S]\n"
    "                                   record a field calibration from the raw samples and\n"
    "                                   guide the person holding the unit: static, K still\n"
    "                                   poses (default 12) of S s (default 4); gyro, S s of\n"
    "                                   hand-held motion (default 120); then judge the log.\n"
    "                                   CFG: the daemon's config (/etc/gfimu/gfimu.yaml).\n"
    "                                   Exit 0 when the log is usable for the method.\n"
    "\n"
    "Prints protocol JSON, one object per line (pipe into jq; timing: a table), or CSV rows\n"
    "with --csv: gfimu-replay's estimate columns with seq after t, then the smoothed state\n"
    "(s_seq,s_t,s_ax,...) when the daemon publishes one (empty fields while it has none);\n"
    "with --raw --csv, the core log format (t,<sensors>,delay_<sensors>,t_real,seq), which\n"
    "gfimu-replay reads back.\n"
    "PATH defaults to /run/gfimu/gfimu.sock. --timeout: seconds to wait for a reply\n"
    "(default 5; for watch, the longest gap between states, default 10; 0 = forever).\n"
    "Exit status: 0 ok, 1 daemon not reachable or replied ERROR, 2 usage.\n";

int fail(const std::string& msg) {
  std::fprintf(stderr, "gfimuctl: %s\n", msg.c_str());
  return 1;
}

// gfimuctl calibrate (tools/guided_recording.hpp).
int guided_calibration(const gfimu::cli::Args& args, const std::string& socket) {
  gfimu::tools::GuidedRecordingOptions opt;
  opt.socket = socket;
  const std::string method = args.get("method", "");
  if (method == "gyro") {
    opt.guide.method = gfimu::GuideOptions::Method::kGyro;
  } else if (method != "static") {
    throw gfimu::cli::UsageError("calibrate needs --method static or --method gyro");
  }
  opt.output = args.get("output", "");
  if (opt.output.empty()) throw gfimu::cli::UsageError("calibrate needs --output LOG");
  const double poses = args.number("poses", opt.guide.poses);
  if (!(poses >= 6) || poses > 1000 || poses != std::floor(poses)) {
    throw gfimu::cli::UsageError("--poses must be a whole number of at least 6");
  }
  opt.guide.poses = static_cast<int>(poses);
  opt.guide.pose_seconds = args.number("pose-seconds", opt.guide.pose_seconds);
  if (!(opt.guide.pose_seconds >= 1) || opt.guide.pose_seconds > 60) {
    throw gfimu::cli::UsageError("--pose-seconds must be 1..60");
  }
  opt.guide.gyro_seconds = args.number("seconds", opt.guide.gyro_seconds);
  if (!(opt.guide.gyro_seconds >= 10) || opt.guide.gyro_seconds > 3600) {
    throw gfimu::cli::UsageError("--seconds must be 10..3600");
  }
  const double timeout_s = args.number("timeout", 10.0);
  if (!(timeout_s > 0)) throw gfimu::cli::UsageError("--timeout must be > 0 for calibrate");
  opt.timeout_ms = static_cast<int>(timeout_s * 1000);
  try {
    const gfimu::Config cfg = gfimu::load_config(args.get("config", "/etc/gfimu/gfimu.yaml"));
    return gfimu::tools::run_guided_recording(cfg, opt, stdout);
  } catch (const gfimu::cli::UsageError&) {
    throw;
  } catch (const std::exception& e) {
    return fail(e.what());
  }
}
}  // namespace

int main(int argc, char** argv) {
  using namespace gfimu::daemon;
  // -n is the one short option (as in watch -n COUNT).
  std::vector<std::string> store(argv, argv + argc);
  for (auto& a : store) {
    if (a == "-n") a = "--count";
  }
  std::vector<char*> av;
  for (auto& a : store) av.push_back(a.data());
  try {
    const gfimu::cli::Args args(static_cast<int>(av.size()), av.data(),
                                {"socket", "count", "rate", "timeout", "method", "output", "config", "poses",
                                 "pose-seconds", "seconds"},
                                {"help", "csv", "shm", "raw"});
    if (args.has("help")) {
      std::fputs(kUsage, stdout);
      return 0;
    }
    if (args.positional().size() != 1) throw gfimu::cli::UsageError("need exactly one command");
    const std::string cmd = args.positional()[0];
    const std::string path = args.get("socket", "/run/gfimu/gfimu.sock");
    const bool calibrate = cmd == "calibrate";
    for (const char* k : {"method", "output", "config", "poses", "pose-seconds", "seconds"}) {
      if (!calibrate && args.has(k)) throw gfimu::cli::UsageError(std::string("--") + k + " applies to calibrate only");
    }
    if (calibrate) return guided_calibration(args, path);
    const bool watch = cmd == "watch";
    const double count_d = args.number("count", 0);
    const double rate = args.number("rate", 0);
    const double timeout_s = args.number("timeout", watch ? 10.0 : 5.0);
    if (count_d < 0 || count_d != std::floor(count_d)) throw gfimu::cli::UsageError("-n must be a whole number >= 0");
    if (!(rate >= 0) || rate > 100000) throw gfimu::cli::UsageError("--rate must be 0..100000 Hz");
    if (!(timeout_s >= 0)) throw gfimu::cli::UsageError("--timeout must be >= 0");
    if (!watch && (args.has("count") || args.has("rate") || args.has("csv") || args.has("shm") || args.has("raw"))) {
      throw gfimu::cli::UsageError("-n, --rate, --csv, --shm and --raw apply to watch only");
    }
    const bool raw = args.has("raw");
    if (raw && args.has("shm"))
      throw gfimu::cli::UsageError("--raw and --shm: the shared-memory ring holds states only");
    std::string request, want;
    if (cmd == "get") {
      request = R"({"class":"POLL"})";
      want = "STATE";
    } else if (cmd == "status" || cmd == "timing" || cmd == "chips") {
      request = R"({"class":"STATUS"})";
      want = "STATUS";
    } else if (cmd == "config") {
      request = R"({"class":"CONFIG"})";
      want = "CONFIG";
    } else if (watch) {
      request = R"({"class":"WATCH","enable":true,"rate":)" + std::to_string(rate) + (raw ? R"(,"raw":true})" : "}");
      want = raw ? "SAMPLE" : "STATE";
    } else {
      throw gfimu::cli::UsageError("unknown command '" + cmd + "'");
    }
    const int timeout_ms = timeout_s > 0 ? static_cast<int>(timeout_s * 1000) : -1;
    const auto count = static_cast<unsigned long long>(count_d);
    const bool csv = args.has("csv");

    // The CSV header comes with the first STATE, which shows whether the daemon smooths.
    bool header = false, smoothed = false;
    unsigned long long got = 0;
    std::string row;
    const std::string no_state = "no " + want + " from gfimud within " + args.get("timeout", watch ? "10" : "5") + " s";
    // watch --shm: the same STATE text, formatted here from the shared ring (protocol.hpp).
    std::unique_ptr<ShmWatcher> shm;
    std::unique_ptr<Client> client;
    std::vector<std::string> sensors;  // watch --raw --csv: the log's sensor columns
    if (args.has("shm")) {
      shm = std::make_unique<ShmWatcher>(path, timeout_ms, rate);
    } else {
      client = std::make_unique<Client>(path);
      if (raw && csv) {
        // The sensors' names for the log header, from CONFIG.
        client->send_line(R"({"class":"CONFIG"})");
        for (;;) {
          const auto cfg = client->read_line(timeout_ms);
          if (!cfg) return fail("no CONFIG from gfimud within " + args.get("timeout", "10") + " s");
          const std::string cls = message_class(*cfg);
          if (cls == "ERROR") return fail("gfimud: " + string_member(*cfg, "message"));
          if (cls != "CONFIG") continue;
          sensors = config_sensor_names(*cfg);
          break;
        }
        if (sensors.empty()) return fail("the CONFIG of gfimud names no sensors");
      }
      client->send_line(request);
    }
    for (;;) {
      std::optional<std::string> line;
      if (shm) {
        PublishedState p;
        if (!shm->next(p, timeout_ms)) return fail(no_state);
        line.emplace();
        format_state(*line, p);
        line->pop_back();  // the newline
      } else {
        line = client->read_line(timeout_ms);
        if (!line) return fail(no_state);
        const std::string cls = message_class(*line);
        if (cls == "ERROR") return fail("gfimud: " + string_member(*line, "message"));
        if (cls == "WATCH" && raw && line->find("\"raw\":true") == std::string::npos) {
          return fail("gfimud does not send raw samples (protocol 1.4)");
        }
        if (cls != want) continue;  // VERSION, the WATCH acknowledgement
      }
      if (cmd == "timing") {
        double window = 0;
        const auto rows = parse_status_timing(*line, &window);
        if (!rows) return fail("the STATUS of gfimud has no \"timing\" (protocol 1.3)");
        if (rows->empty()) {
          std::fputs("no nodes: the backend has no chips or CAN nodes (a log replay)\n", stdout);
        } else {
          std::fputs(format_timing_table(*rows, window).c_str(), stdout);
        }
      } else if (cmd == "chips") {
        const auto rows = parse_status_chips(*line);
        if (!rows) return fail("the STATUS of gfimud has no \"chips\" (protocol 1.4)");
        if (rows->empty()) std::fputs("no chip temperatures: the backend has no SPI or I2C chips\n", stdout);
        for (const auto& r : *rows) {
          if (r.temperature) {
            std::printf("%s  %.2f degC\n", r.name.c_str(), *r.temperature);
          } else {
            std::printf("%s  - (not read yet)\n", r.name.c_str());
          }
        }
      } else if (csv && raw) {
        if (!header) {
          std::fputs(sample_csv_header(sensors).c_str(), stdout);
          header = true;
        }
        row.clear();
        if (sample_csv_row(*line, sensors.size(), row)) std::fputs(row.c_str(), stdout);
      } else if (csv) {
        if (!header) {
          smoothed = state_has_smoothed(*line);
          std::fputs(state_csv_header(smoothed).c_str(), stdout);
          header = true;
        }
        row.clear();
        if (state_csv_row(*line, row, smoothed)) std::fputs(row.c_str(), stdout);
      } else {
        std::fwrite(line->data(), 1, line->size(), stdout);
        std::fputc('\n', stdout);
      }
      ++got;
      if (!watch || (count > 0 && got >= count)) break;
      std::fflush(stdout);
    }
    std::fflush(stdout);
    return 0;
  } catch (const gfimu::cli::UsageError& e) {
    std::fprintf(stderr, "gfimuctl: %s\n%s", e.what(), kUsage);
    return 2;
  } catch (const ClientError& e) {
    return fail(e.what());
  }
}
