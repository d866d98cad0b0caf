#include "tools/guided_recording.hpp"

#include "daemon/client.hpp"
#include "daemon/protocol.hpp"
#include "io/atomic_file.hpp"
#include "offline/offline.hpp"

#include <unistd.h>

#include <charconv>
#include <csignal>
#include <cstdio>
#include <stdexcept>

namespace gfimu::tools {

namespace {

volatile std::sig_atomic_t g_stop = 0;
extern "C" void on_stop(int) { g_stop = 1; }

// The numbers of the JSON array member "key":[...] of line, into out; false if it is
// missing or holds anything but numbers (a null: a value that was not finite).
bool number_array(std::string_view line, std::string_view key, std::vector<double>& out) {
  out.clear();
  const std::string pat = "\"" + std::string(key) + "\":[";
  const auto at = line.find(pat);
  if (at == std::string_view::npos) return false;
  const char* p = line.data() + at + pat.size();
  const char* end = line.data() + line.size();
  if (p < end && *p == ']') return true;
  while (p < end) {
    double v = 0;
    const auto r = std::from_chars(p, end, v);
    if (r.ec != std::errc()) return false;
    out.push_back(v);
    p = r.ptr;
    if (p < end && *p == ']') return true;
    if (p >= end || *p != ',') return false;
    ++p;
  }
  return false;
}

}  // namespace

bool parse_sample(std::string_view line, double& t, std::vector<double>& y, std::vector<double>& delay) {
  if (daemon::message_class(line) != "SAMPLE") return false;
  const std::string pat = "\"t\":";
  const auto at = line.find(pat);
  if (at == std::string_view::npos) return false;
  const auto r = std::from_chars(line.data() + at + pat.size(), line.data() + line.size(), t);
  if (r.ec != std::errc()) return false;
  if (!number_array(line, "y", y)) return false;
  if (!number_array(line, "delay", delay)) delay.assign(y.size(), 0.0);
  return delay.size() == y.size();
}

int run_guided_recording(const Config& cfg, const GuidedRecordingOptions& opt, std::FILE* out) {
  CalibrationGuide guide(cfg.sensors, opt.guide);
  const bool gyro = opt.guide.method == GuideOptions::Method::kGyro;
  const bool tty = isatty(fileno(out)) != 0;
  const std::vector<std::string> names = sensor_names(cfg);

  daemon::Client client(opt.socket);
  // The daemon's sensors, in its model order, must be the config's: the log's columns are
  // named after them and the verdict reads them through the config's plan.
  client.send_line(R"({"class":"CONFIG"})");
  std::vector<std::string> served;
  for (;;) {
    const std::optional<std::string> line = client.read_line(opt.timeout_ms);
    if (!line) throw std::runtime_error("no CONFIG from gfimud at " + opt.socket);
    const std::string cls = daemon::message_class(*line);
    if (cls == "ERROR") throw std::runtime_error("gfimud: " + daemon::string_member(*line, "message"));
    if (cls != "CONFIG") continue;  // VERSION
    served = daemon::config_sensor_names(*line);
    break;
  }
  if (served != names) {
    std::string a, b;
    for (const auto& n : served) a += (a.empty() ? "" : ",") + n;
    for (const auto& n : names) b += (b.empty() ? "" : ",") + n;
    throw std::runtime_error("gfimud at " + opt.socket + " serves the sensors [" + a + "], the config has [" + b +
                             "]: give gfimuctl the daemon's config (--config)");
  }
  client.send_line(R"({"class":"WATCH","enable":true,"raw":true})");

  // The log: the core log format with the delays, the rows as gfimud sent them.
  AtomicFile file(opt.output);
  file.write(std::string("# gfimuctl calibrate (core log format): method ") + (gyro ? "gyro" : "static") +
             ", from gfimud at " + opt.socket + "\n" + daemon::sample_csv_header(names));

  struct sigaction sa {};
  sa.sa_handler = on_stop;
  sigaction(SIGINT, &sa, nullptr);
  sigaction(SIGTERM, &sa, nullptr);
  g_stop = 0;

  std::fprintf(out, "%s\n", guide.message().c_str());
  double t = 0, last_progress = -1e300;
  std::vector<double> y, delay;
  std::string row;
  unsigned long long samples = 0;
  while (!guide.done() && g_stop == 0) {
    std::optional<std::string> line;
    try {
      line = client.read_line(opt.timeout_ms);
    } catch (const daemon::ClientError&) {
      if (g_stop != 0) break;
      throw;
    }
    if (!line) {
      if (g_stop != 0) break;
      throw std::runtime_error("no SAMPLE from gfimud at " + opt.socket + " within " +
                               std::to_string(opt.timeout_ms / 1000) + " s (gfimud 1.4 or later streams them)");
    }
    const std::string cls = daemon::message_class(*line);
    if (cls == "ERROR") throw std::runtime_error("gfimud: " + daemon::string_member(*line, "message"));
    if (cls == "WATCH" && line->find("\"raw\":true") == std::string::npos) {
      throw std::runtime_error("gfimud at " + opt.socket + " does not send raw samples (protocol 1.4)");
    }
    // STATEs, the acknowledgement and a sample with a null reading (not finite) are skipped.
    if (!parse_sample(*line, t, y, delay) || y.size() != names.size()) continue;
    row.clear();
    if (!daemon::sample_csv_row(*line, names.size(), row)) continue;
    file.write(row);
    ++samples;
    const Eigen::Map<const Eigen::VectorXd> yk(y.data(), static_cast<Eigen::Index>(y.size()));
    if (guide.observe(t, yk)) std::fprintf(out, "%s%s\n", tty ? "\r\033[K" : "", guide.message().c_str());
    if (t - last_progress >= (tty ? 0.1 : 1.0)) {
      last_progress = t;
      std::fprintf(out, tty ? "\r\033[K%s" : "%s\n", guide.progress().c_str());
      std::fflush(out);
    }
  }
  std::fprintf(out, "%s%s\n", tty ? "\r\033[K" : "", guide.progress().c_str());
  if (samples < 2) throw std::runtime_error("stopped before two samples were recorded: nothing written");
  file.commit();
  std::fprintf(out, "wrote %s: %llu samples%s\n", opt.output.c_str(), samples,
               guide.done() ? "" : " (stopped before the guide was done)");
  const CalibrationVerdict v = calibration_verdict(cfg, opt.output, gyro);
  std::fputs(v.text.c_str(), out);
  if (v.usable) {
    std::fprintf(out, "next: gfimu-calibrate --config CFG --input %s --output CFG_OUT --method %s%s\n",
                 opt.output.c_str(), gyro ? "gyro" : "static", gyro ? " --gyro GYRO_CSV" : "");
  }
  std::fflush(out);
  return v.usable ? 0 : 1;
}

}  // namespace gfimu::tools
