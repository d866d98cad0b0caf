#include "daemon/daemon.hpp"

#include "daemon/engine.hpp"
#include "daemon/pipeline.hpp"
#include "daemon/protocol.hpp"
#include "daemon/recorder.hpp"
#include "daemon/reload.hpp"
#include "daemon/server.hpp"
#include "hal/factory.hpp"
#include "io/config.hpp"

#include <signal.h>
#include <spdlog/sinks/stdout_sinks.h>
#include <spdlog/sinks/systemd_sink.h>
#include <spdlog/spdlog.h>
#include <systemd/sd-daemon.h>

#include <unistd.h>

#include <cstdlib>
#include <deque>
#include <optional>
#include <stdexcept>

#ifndef GFIMU_RELEASE
#define GFIMU_RELEASE "0.0.0"
#endif

namespace gfimu::daemon {

const char* release() { return GFIMU_RELEASE; }

void setup_logging(const std::string& level) {
  const auto lvl = spdlog::level::from_str(level);
  if (lvl == spdlog::level::off && level != "off") throw std::invalid_argument("unknown log level '" + level + "'");
  std::shared_ptr<spdlog::logger> logger;
  if (std::getenv("JOURNAL_STREAM") || std::getenv("INVOCATION_ID")) {
    // journald adds its own time stamp and unit name.
    logger = std::make_shared<spdlog::logger>("gfimud", std::make_shared<spdlog::sinks::systemd_sink_mt>("gfimud"));
  } else {
    logger = std::make_shared<spdlog::logger>("gfimud", std::make_shared<spdlog::sinks::stderr_sink_mt>());
    logger->set_pattern("%Y-%m-%d %H:%M:%S.%e gfimud %l: %v");
  }
  logger->set_level(lvl);
  logger->flush_on(spdlog::level::info);
  spdlog::set_default_logger(logger);
}

namespace {

void append_kv(std::string& out, const char* key, std::uint64_t v) {
  out += ",\"";
  out += key;
  out += "\":";
  out += std::to_string(v);
}

void append_kv(std::string& out, const char* key, std::string_view v, std::size_t max_bytes = SIZE_MAX) {
  out += ",\"";
  out += key;
  out += "\":";
  append_json_string(out, v, max_bytes);
}

std::string join(const std::vector<std::string>& v) {
  std::string out;
  for (const auto& s : v) out += (out.empty() ? "" : ", ") + s;
  return out;
}

void append_kd(std::string& out, const char* key, double v) {
  out += ",\"";
  out += key;
  out += "\":";
  append_json_number(out, v);
}

class Daemon {
 public:
  explicit Daemon(const DaemonOptions& opt) : opt_(opt), cfg_(load_config(opt.config_path)) {
    setup_logging(opt_.log_level.empty() ? cfg_.log_level : opt_.log_level);
  }

  int run() {
    start_ns_ = monotonic_ns();
    auto engine = make_engine(cfg_, 1);
    spdlog::info("calibration: {} ({} sensors, {}, cond(A) {:.3g}, hash {})", cfg_.path, engine->model.size(),
                 engine->model.from_calibration() ? "calibration block" : "geometry", engine->model.condition_number(),
                 engine->hash);
    names_ = sensor_names(cfg_);
    if (::geteuid() == 0) {
      spdlog::warn("running as root: gfimud needs no privileges beyond its devices and socket; run it as an "
                   "unprivileged user (the systemd unit uses User=gfimu)");
    }
    auto backend = hal::make_backend(cfg_);
    spdlog::info("backend: {} {} (speed {}, loop {})", backend->name(), backend->source(), cfg_.backend.speed,
                 cfg_.backend.loop);

    // Signals are blocked before any thread exists, so only the signalfd sees them.
    block_signals();
    // Room for socket.max_clients (RLIMIT_NOFILE's soft limit raised, or the config refused).
    raise_fd_limit(cfg_.socket.max_clients);
    listener_.emplace(cfg_.socket);
    spdlog::info("socket: {}{}", listener_->path(), listener_->activated() ? " (systemd socket activation)" : "");
    if (!cfg_.recording.path.empty()) {
      RecorderOptions ro;
      ro.path = cfg_.recording.path;
      ro.max_bytes = cfg_.recording.max_bytes;
      ro.max_files = cfg_.recording.max_files;
      ro.names = names_;
      ro.origin = backend->name() + " " + backend->source() + ", config " + cfg_.path;
      recorder_ = std::make_unique<Recorder>(std::move(ro));
      spdlog::info("recording: {} (rotate at {} bytes, keep {})", cfg_.recording.path, cfg_.recording.max_bytes,
                   cfg_.recording.max_files);
    }
    PipelineOptions po;
    po.realtime = cfg_.realtime;
    po.stall_timeout = cfg_.backend.timeout;
    pipeline_ = std::make_unique<Pipeline>(std::move(backend), std::move(engine), po, recorder_.get());

    Server::Hooks hooks;
    hooks.status = [this](std::string& out) { format_status(out); };
    hooks.config = [this](std::string& out) { format_config(out); };
    hooks.reload = [this] { reload(); };
    hooks.tick = [this] { tick(); };
    hooks.want_states = [this](bool on) { pipeline_->want_socket_states(on); };
    ShmExport shm;
    shm.shm = &pipeline_->shm();
    shm.wakeups = &pipeline_->shm_wakeups();
    server_ = std::make_unique<Server>(*listener_, cfg_.socket.max_clients, pipeline_->states(),
                                       pipeline_->notify_fd(), std::move(hooks), release(), std::move(shm));
    std::uint64_t wd_usec = 0;
    if (sd_watchdog_enabled(0, &wd_usec) > 0) watchdog_ns_ = static_cast<std::int64_t>(wd_usec) * 1000;

    if (const std::string warn = pipeline_->start(); !warn.empty()) spdlog::warn("{}", warn);
    const int sig = server_->run();
    spdlog::info("{}: shutting down", sig == SIGTERM ? "SIGTERM" : "SIGINT");
    sd_notify(0, "STOPPING=1");
    pipeline_->stop();
    server_.reset();
    recorder_.reset();
    listener_.reset();  // removes the socket file
    return 0;
  }

 private:
  // Recent faults for STATUS.events (control thread only), newest last.
  void event(std::string what) {
    if (events_.size() == kMaxEvents) events_.pop_front();
    events_.push_back({static_cast<double>(monotonic_ns() - start_ns_) * 1e-9, std::move(what)});
    ++events_total_;
  }

  // Turns counter increments of the estimator into events (and log lines).
  void health_events(const HealthSnapshot& h) {
    const HealthSnapshot& o = last_health_;
    auto count = [&](std::uint64_t now, std::uint64_t before, const char* what) {
      if (now > before) event(std::string(what) + " (" + std::to_string(now - before) + ")");
    };
    count(h.time_faults, o.time_faults, "time_fault: timestamp not increasing");
    count(h.gaps, o.gaps, "gap: timestamp gap over filter.max_gap, filter re-initialised");
    count(h.out_of_range, o.out_of_range, "out_of_range: sample refused");
    count(h.invalid_samples - h.out_of_range, o.invalid_samples - o.out_of_range, "invalid: non-finite sample refused");
    if (h.divergences > o.divergences) {
      spdlog::warn("filter diverged (NIS test): re-initialised from the direct solution ({} so far)", h.divergences);
      count(h.divergences, o.divergences, "diverged: NIS test failed, filter re-initialised");
    }
    if (h.faulty_mask != o.faulty_mask || h.excluded_mask != o.excluded_mask) {
      const std::string now = sensor_list(h.faulty_mask);
      spdlog::warn("sensor health: faulty [{}], excluded [{}]", now, sensor_list(h.excluded_mask));
      event("sensors faulty: [" + now + "], excluded: [" + sensor_list(h.excluded_mask) + "]");
    }
    last_health_ = h;
  }

  std::string sensor_list(std::uint64_t mask) const {
    std::string out;
    for (std::size_t i = 0; i < names_.size() && i < static_cast<std::size_t>(kMaxSensors); ++i) {
      if (!((mask >> i) & 1u)) continue;
      if (!out.empty()) out += ',';
      out += names_[i];
    }
    return out;
  }

  void tick() {
    pipeline_->reap();
    const HealthSnapshot h = pipeline_->health();
    const BackendState bs = pipeline_->backend_state();
    health_events(h);
    if (!ready_ && h.samples > 0) {
      ready_ = true;
      spdlog::info("backend delivering; ready");
      sd_notify(0, "READY=1\nSTATUS=estimating");
    }
    if (bs != last_backend_state_) {
      if (bs == BackendState::kEnded) spdlog::info("backend ended (end of {})", pipeline_->backend().source());
      if (bs == BackendState::kError) spdlog::error("backend failed: {}", pipeline_->backend_error());
      if (bs == BackendState::kStalled) spdlog::warn("backend stalled: no sample for {} s", cfg_.backend.timeout);
      if (bs == BackendState::kRunning && last_backend_state_ == BackendState::kStalled) spdlog::info("backend resumed");
      event(std::string("backend ") + backend_state_name(bs));
      const std::string st = std::string("STATUS=backend ") + backend_state_name(bs);
      sd_notify(0, st.c_str());
      last_backend_state_ = bs;
    }
    // A backend entering or leaving a fallback mode (hal::Backend::degraded()): one event.
    if (std::string d = pipeline_->backend().degraded(); d != last_backend_degraded_) {
      event(d.empty() ? "backend: " + last_backend_degraded_ + ": over" : "backend: " + d);
      last_backend_degraded_ = std::move(d);
    }
    if (recorder_) {
      const RecorderStatus rs = recorder_->status();
      if (rs.state == RecorderStatus::State::kError && !recording_error_logged_) {
        recording_error_logged_ = true;
        spdlog::error("recording stopped: {} (estimation continues)", rs.error);
        event("recording stopped: " + rs.error);
      }
      // A full disk: the counter catches a suspension that ended between two ticks.
      if (rs.disk_full_events > recording_suspensions_seen_) {
        recording_suspensions_seen_ = rs.disk_full_events;
        recording_suspended_ = true;
        spdlog::warn("recording suspended: {}; rows are dropped and counted, and written again once there is space "
                     "(estimation continues)", rs.error.empty() ? "disk full" : rs.error);
        event("recording suspended: " + (rs.error.empty() ? std::string("disk full") : rs.error));
      }
      if (recording_suspended_ && rs.state == RecorderStatus::State::kRecording) {
        recording_suspended_ = false;
        spdlog::info("recording resumed ({} samples not recorded while the disk was full)", rs.disk_full_dropped);
        event("recording resumed (" + std::to_string(rs.disk_full_dropped) + " samples lost to the full disk)");
      }
    }
    // Watchdog from the estimation loop's own heartbeat: a stuck estimator stops the
    // pings and systemd restarts us.
    if (watchdog_ns_ > 0) {
      const std::int64_t now = monotonic_ns();
      const std::uint64_t hb = pipeline_->heartbeat();
      if (hb != last_heartbeat_ && now - last_ping_ns_ >= watchdog_ns_ / 4) {
        sd_notify(0, "WATCHDOG=1");
        last_ping_ns_ = now;
        last_heartbeat_ = hb;
      }
    }
  }

  void reload() {
    sd_notify(0, "RELOADING=1");
    try {
      Config next = load_config(opt_.config_path);
      if (sensor_names(next) != names_) {
        throw ConfigError(next.path + ": key 'sensors': the sensor list changed; restart gfimud to apply it");
      }
      // The generation counts applied reloads: a refused one (make_engine throws) uses none.
      auto e = make_engine(next, generation_ + 1);
      const std::string hash = e->hash;
      std::vector<std::string> skipped = keys_not_applied(cfg_, next);
      pipeline_->install(std::move(e));
      ++generation_;
      ++reloads_;
      take_reloaded(cfg_, next);
      spdlog::info("SIGHUP: calibration reloaded from {} (hash {})", next.path, hash);
      event("reload: calibration " + hash);
      if (!skipped.empty()) {
        const std::string keys = join(skipped);
        spdlog::warn("SIGHUP: changed but not applied (restart gfimud to apply): {}", keys);
        event("reload: not applied (restart to apply): " + keys);
      }
      not_applied_ = std::move(skipped);
    } catch (const std::exception& ex) {
      ++reload_errors_;
      last_reload_error_ = ex.what();
      const Engine* a = pipeline_->active();
      spdlog::error("SIGHUP: keeping calibration {}: {}", a ? a->hash : "?", ex.what());
      event(std::string("reload refused: ") + ex.what());
    }
    sd_notify(0, "READY=1");
  }

  // STATUS, always valid JSON and at most kMaxStatusBytes: every text it echoes from an
  // input (error messages quoting a log or a config, paths, names) is escaped and cut at
  // kMaxEchoBytes; should the whole still be too long, it goes again without the events
  // and with texts cut shorter, and as a last resort as its counters alone.
  void format_status(std::string& out) const {
    const std::size_t start = out.size();
    format_status(out, kMaxEchoBytes, true);
    if (out.size() - start <= kMaxStatusBytes) return;
    out.resize(start);
    format_status(out, 32, false);
    if (out.size() - start <= kMaxStatusBytes) return;
    out.resize(start);
    const HealthSnapshot h = pipeline_->health();
    out += "{\"class\":\"STATUS\"";
    append_kv(out, "release", release());
    append_kv(out, "samples", h.samples);
    append_kv(out, "dropped", pipeline_->dropped());
    append_kv(out, "backend_state", backend_state_name(pipeline_->backend_state()));
    out += ",\"shortened\":true";
    out += ready_ ? ",\"ready\":true}\n" : ",\"ready\":false}\n";
  }

  // tm: the bound of each echoed text; with_events: the events list (else only its count).
  void format_status(std::string& out, std::size_t tm, bool with_events) const {
    const HealthSnapshot h = pipeline_->health();
    const Engine* e = pipeline_->active();
    const ServerStats& ss = server_->stats();
    out += "{\"class\":\"STATUS\"";
    append_kv(out, "release", release());
    append_kd(out, "uptime", static_cast<double>(monotonic_ns() - start_ns_) * 1e-9);
    append_kv(out, "samples", h.samples);
    append_kv(out, "dropped", pipeline_->dropped());
    append_kv(out, "backend", pipeline_->backend().name(), tm);
    const BackendState bs = pipeline_->backend_state();
    append_kv(out, "backend_state", backend_state_name(bs));
    // degraded: states are not live (backend stalled or failed) or a sensor is faulty.
    std::string why;
    if (bs == BackendState::kStalled || bs == BackendState::kError) why += std::string("backend ") + backend_state_name(bs);
    if (h.faulty_mask) why += (why.empty() ? "" : "; ") + std::string("faulty sensors ") + sensor_list(h.faulty_mask);
    // A backend in a fallback mode (data-ready line silent, CAN link lost) says why.
    if (const std::string r = pipeline_->backend().degraded(); !r.empty()) why += (why.empty() ? "" : "; ") + r;
    append_kv(out, "health", !ready_ ? "starting" : why.empty() ? "ok" : "degraded", tm);
    if (!why.empty()) append_kv(out, "health_reason", why, tm);
    append_kv(out, "backend_source", pipeline_->backend().source(), tm);
    append_kv(out, "backend_delivered", pipeline_->delivered());
    if (const std::string err = pipeline_->backend_error(); !err.empty()) append_kv(out, "backend_error", err, tm);
    // Backend counters: dropped epochs, reconfigured chips, CAN error frames and bus-off ...
    out += ",\"backend_counters\":{";
    bool first = true;
    for (const auto& [name, value] : pipeline_->backend().counters()) {
      if (!first) out += ',';
      first = false;
      append_json_string(out, name);
      out += ':' + std::to_string(value);
    }
    out += '}';
    out += ",\"filter\":{\"resets\":" + std::to_string(h.resets) +
           ",\"cholesky_recoveries\":" + std::to_string(h.cholesky_recoveries) +
           ",\"time_faults\":" + std::to_string(h.time_faults) + ",\"gaps\":" + std::to_string(h.gaps) +
           ",\"invalid_samples\":" + std::to_string(h.invalid_samples) +
           ",\"out_of_range\":" + std::to_string(h.out_of_range) +
           ",\"divergences\":" + std::to_string(h.divergences) +
           ",\"sensor_faults\":" + std::to_string(h.sensor_faults) +
           ",\"sensor_recoveries\":" + std::to_string(h.sensor_recoveries) +
           ",\"stale_published\":" + std::to_string(h.stale_published) +
           ",\"nonfinite_suppressed\":" + std::to_string(h.nonfinite_suppressed);
    out += ",\"faulty_sensors\":[";
    for (std::size_t i = 0, k = 0; i < names_.size() && i < static_cast<std::size_t>(kMaxSensors); ++i) {
      if (!((h.faulty_mask >> i) & 1u)) continue;
      if (k++) out += ',';
      append_json_string(out, names_[i], tm);
    }
    out += "],\"excluded_sensors\":[";
    for (std::size_t i = 0, k = 0; i < names_.size() && i < static_cast<std::size_t>(kMaxSensors); ++i) {
      if (!((h.excluded_mask >> i) & 1u)) continue;
      if (k++) out += ',';
      append_json_string(out, names_[i], tm);
    }
    out += "]}";
    append_kv(out, "events_total", events_total_);
    out += ",\"events\":[";
    for (std::size_t i = 0; with_events && i < events_.size(); ++i) {
      out += i ? ",{\"uptime\":" : "{\"uptime\":";
      append_json_number(out, events_[i].uptime);
      append_kv(out, "event", events_[i].what, tm);
      out += '}';
    }
    out += ']';
    out += ",\"calibration\":{\"file\":";
    append_json_string(out, e ? e->file : "", tm);
    append_kv(out, "hash", e ? e->hash : "", tm);
    append_kv(out, "source", e && e->model.from_calibration() ? "calibration" : "geometry", tm);
    append_kv(out, "generation", e ? e->generation : 0);
    append_kv(out, "reloads", reloads_);
    append_kv(out, "reload_errors", reload_errors_);
    if (!last_reload_error_.empty()) append_kv(out, "last_reload_error", last_reload_error_, tm);
    // What the last applied reload changed in the file but could not apply (a restart does).
    out += ",\"not_applied\":[";
    for (std::size_t i = 0; i < not_applied_.size() && i < kMaxNotApplied; ++i) {
      if (i) out += ',';
      append_json_string(out, not_applied_[i], tm);
    }
    if (not_applied_.size() > kMaxNotApplied) {
      out += ",\"... " + std::to_string(not_applied_.size() - kMaxNotApplied) + " more\"";
    }
    out += "]}";
    append_kv(out, "clients", static_cast<std::uint64_t>(ss.clients));
    out += ",\"client_stats\":{\"total\":" + std::to_string(ss.clients_total) +
           ",\"rejected\":" + std::to_string(ss.clients_rejected) +
           ",\"idle_closed\":" + std::to_string(ss.clients_idle_closed) +
           ",\"accept_backoffs\":" + std::to_string(ss.accept_backoffs) +
           ",\"overflowed\":" + std::to_string(ss.clients_overflowed) +
           ",\"messages_dropped\":" + std::to_string(ss.messages_dropped) +
           ",\"bad_requests\":" + std::to_string(ss.bad_requests) +
           ",\"oversized_requests\":" + std::to_string(ss.oversized_requests) +
           ",\"states_skipped\":" + std::to_string(ss.states_skipped) +
           ",\"rate_limited\":" + std::to_string(ss.rate_limited) +
           ",\"shm_handed\":" + std::to_string(ss.shm_handed) + "}";
    out += ",\"recording\":{\"state\":";
    if (!recorder_) {
      out += "\"off\"}";
    } else {
      const RecorderStatus rs = recorder_->status();
      out += rs.state == RecorderStatus::State::kRecording ? "\"recording\"" :
             rs.state == RecorderStatus::State::kDiskFull  ? "\"disk_full\"" :
             rs.state == RecorderStatus::State::kError     ? "\"error\"" :
                                                            "\"stopped\"";
      append_kv(out, "path", rs.path, tm);
      append_kv(out, "samples", rs.samples);
      append_kv(out, "bytes", rs.bytes);
      append_kv(out, "rotations", rs.rotations);
      append_kv(out, "dropped", rs.dropped);
      append_kv(out, "disk_full_dropped", rs.disk_full_dropped);
      append_kv(out, "disk_full_events", rs.disk_full_events);
      if (!rs.error.empty()) append_kv(out, "error", rs.error, tm);
      out += "}";
    }
    out += ready_ ? ",\"ready\":true}\n" : ",\"ready\":false}\n";
  }

  void format_config(std::string& out) const {
    const Engine* e = pipeline_->active();
    const Model& m = e->model;
    out += "{\"class\":\"CONFIG\"";
    append_kv(out, "file", e->file);
    append_kv(out, "n", static_cast<std::uint64_t>(m.size()));
    out += ",\"sensors\":[";
    for (std::size_t i = 0; i < m.sensors().size(); ++i) {
      const Sensor& s = m.sensors()[i];
      if (i) out.push_back(',');
      out += "{\"name\":";
      append_json_string(out, s.name);
      out += ",\"position\":[";
      for (int k = 0; k < 3; ++k) {
        if (k) out.push_back(',');
        append_json_number(out, s.position(k));
      }
      out += "],\"axis\":[";
      for (int k = 0; k < 3; ++k) {
        if (k) out.push_back(',');
        append_json_number(out, s.axis(k));
      }
      out += "]";
      append_kd(out, "noise_std", s.noise_std);
      append_kd(out, "offset", m.offset()(static_cast<Eigen::Index>(i)));
      out += "}";
    }
    out += "],\"calibration\":{";
    out += "\"source\":";
    append_json_string(out, m.from_calibration() ? "calibration" : "geometry");
    append_kv(out, "hash", e->hash);
    append_kd(out, "condition_number", m.condition_number());
    append_kv(out, "generation", e->generation);
    out += ",\"A\":[";
    for (Eigen::Index i = 0; i < m.A().rows(); ++i) {
      if (i) out.push_back(',');
      out.push_back('[');
      for (Eigen::Index j = 0; j < m.A().cols(); ++j) {
        if (j) out.push_back(',');
        append_json_number(out, m.A()(i, j));
      }
      out.push_back(']');
    }
    out += "]}";
    const FilterConfig& f = e->filter;
    out += ",\"filter\":{\"alpha\":";
    append_json_number(out, f.alpha);
    append_kd(out, "beta", f.beta);
    append_kd(out, "kappa", f.kappa);
    append_kd(out, "q_a_B", f.q_a);
    append_kd(out, "q_w", f.q_w);
    append_kd(out, "q_dw", f.q_dw);
    append_kd(out, "max_gap", f.max_gap);
    append_kd(out, "settle_time", f.settle_time);
    out += "},\"smoothing\":{\"lag\":";
    append_json_number(out, e->smoothing_lag);
    out += "},\"backend\":{\"type\":";
    append_json_string(out, cfg_.backend.type);
    append_kv(out, "file", cfg_.backend.file);
    append_kd(out, "speed", cfg_.backend.speed);
    out += cfg_.backend.loop ? ",\"loop\":true}}\n" : ",\"loop\":false}}\n";
  }

  DaemonOptions opt_;
  Config cfg_;
  std::vector<std::string> names_;
  std::optional<Listener> listener_;
  std::unique_ptr<Recorder> recorder_;
  std::unique_ptr<Pipeline> pipeline_;
  std::unique_ptr<Server> server_;
  std::int64_t start_ns_ = 0;
  std::int64_t watchdog_ns_ = 0;
  std::int64_t last_ping_ns_ = 0;
  std::uint64_t last_heartbeat_ = ~0ull;
  bool ready_ = false;
  bool recording_error_logged_ = false;
  BackendState last_backend_state_ = BackendState::kStarting;
  std::string last_backend_degraded_;  // hal::Backend::degraded() at the last tick
  std::uint64_t generation_ = 1;
  std::uint64_t reloads_ = 0, reload_errors_ = 0;
  std::string last_reload_error_;
  std::vector<std::string> not_applied_;  // keys the last applied reload left as they were
  static constexpr std::size_t kMaxNotApplied = 64;  // listed in STATUS; the log has them all
  std::uint64_t recording_suspensions_seen_ = 0;
  bool recording_suspended_ = false;
  struct Event {
    double uptime;
    std::string what;
  };
  static constexpr std::size_t kMaxEvents = 32;
  std::deque<Event> events_;
  std::uint64_t events_total_ = 0;
  HealthSnapshot last_health_;
};

}  // namespace

int run_daemon(const DaemonOptions& opt) {
  std::unique_ptr<Daemon> d;
  try {
    d = std::make_unique<Daemon>(opt);
  } catch (const std::exception& e) {
    // Before logging is set up: plain stderr, the way systemd shows it either way.
    std::fprintf(stderr, "gfimud: error: %s\n", e.what());
    return 1;
  }
  try {
    return d->run();
  } catch (const std::exception& e) {
    spdlog::critical("{}", e.what());
    return 1;
  }
}

}  // namespace gfimu::daemon
