#include "daemon/daemon.hpp"

#include "daemon/backend_factory.hpp"
#include "daemon/engine.hpp"
#include "daemon/pipeline.hpp"
#include "daemon/protocol.hpp"
#include "daemon/recorder.hpp"
#include "daemon/reload.hpp"
#include "daemon/server.hpp"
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

namespace gfimu::daemon {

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

std::string join(const std::vector<std::string>& v) {
  std::string out;
  for (const auto& s : v) out += (out.empty() ? "" : ", ") + s;
  return out;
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
      spdlog::warn(
          "running as root: gfimud needs no privileges beyond its devices and socket; run it as an "
          "unprivileged user (the systemd unit uses User=gfimu)");
    }
    auto backend = make_backend(cfg_);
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
      ro.offsets = backend->measures_offsets();
      if (!backend->temperatures().empty()) {
        for (const auto& n : backend->nodes()) ro.temperatures.push_back(n.name);
      }
      recorder_ = std::make_unique<Recorder>(std::move(ro));
      spdlog::info("recording: {} (rotate at {} bytes, keep {})", cfg_.recording.path, cfg_.recording.max_bytes,
                   cfg_.recording.max_files);
    }
    PipelineOptions po;
    po.realtime = cfg_.realtime;
    po.stall_timeout = cfg_.backend.timeout;
    pipeline_ = std::make_unique<Pipeline>(std::move(backend), std::move(engine), po, recorder_.get());

    Server::Hooks hooks;
    hooks.status = [this](std::string& out) { format_status(out, status_report()); };
    hooks.config = [this](std::string& out) { format_config(out, *pipeline_->active(), cfg_.backend); };
    hooks.reload = [this] { reload(); };
    hooks.tick = [this] { tick(); };
    hooks.want_states = [this](bool on) { pipeline_->want_socket_states(on); };
    hooks.want_samples = [this](bool on) { pipeline_->want_samples(on); };
    ShmExport shm;
    shm.shm = &pipeline_->shm();
    shm.wakeups = &pipeline_->shm_wakeups();
    RawExport raw;
    raw.ring = &pipeline_->samples();
    for (const auto& n : pipeline_->backend().nodes()) raw.nodes.push_back(n.name);
    server_ = std::make_unique<Server>(*listener_, cfg_.socket.max_clients, pipeline_->states(), pipeline_->notify_fd(),
                                       std::move(hooks), release(), std::move(shm), std::move(raw));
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
  void health_events(const EstimatorHealth& h) {
    const EstimatorHealth& o = last_health_;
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
      const std::string now = sensor_list(names_, h.faulty_mask);
      spdlog::warn("sensor health: faulty [{}], excluded [{}]", now, sensor_list(names_, h.excluded_mask));
      event("sensors faulty: [" + now + "], excluded: [" + sensor_list(names_, h.excluded_mask) + "]");
    }
    last_health_ = h;
  }

  void tick() {
    pipeline_->reap();
    if (pipeline_->check_socket_thread()) {
      spdlog::warn("socket thread used over half a CPU at real-time priority; it runs with normal scheduling now");
      event("socket thread back to normal scheduling (over half a CPU at real-time priority)");
    }
    const EstimatorHealth h = pipeline_->health().filter;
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
      if (bs == BackendState::kRunning && last_backend_state_ == BackendState::kStalled)
        spdlog::info("backend resumed");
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
        spdlog::warn(
            "recording suspended: {}; rows are dropped and counted, and written again once there is space "
            "(estimation continues)",
            rs.error.empty() ? "disk full" : rs.error);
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

  StatusReport status_report() const {
    StatusReport r;
    r.release = release();
    r.uptime = static_cast<double>(monotonic_ns() - start_ns_) * 1e-9;
    r.ready = ready_;
    r.health = pipeline_->health();
    r.dropped = pipeline_->dropped();
    const hal::Backend& b = pipeline_->backend();
    const BackendState bs = pipeline_->backend_state();
    r.backend = b.name();
    r.backend_state = backend_state_name(bs);
    r.backend_source = b.source();
    r.backend_down = bs == BackendState::kStalled || bs == BackendState::kError;
    r.backend_degraded = b.degraded();
    r.backend_error = pipeline_->backend_error();
    r.backend_delivered = pipeline_->delivered();
    r.backend_counters = b.counters();
    r.nodes = b.nodes();
    r.timing = pipeline_->timing();
    r.temperatures = b.temperatures();
    r.sensors = names_;
    r.events = events_;
    r.events_total = events_total_;
    if (const Engine* e = pipeline_->active()) {
      r.calibration_file = e->file;
      r.calibration_hash = e->hash;
      r.from_calibration = e->model.from_calibration();
      r.generation = e->generation;
    }
    r.reloads = reloads_;
    r.reload_errors = reload_errors_;
    r.last_reload_error = last_reload_error_;
    r.not_applied = not_applied_;
    r.clients = server_->stats();
    if (recorder_) r.recording = recorder_->status();
    return r;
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
  std::uint64_t recording_suspensions_seen_ = 0;
  bool recording_suspended_ = false;
  static constexpr std::size_t kMaxEvents = 32;
  std::deque<StatusEvent> events_;
  std::uint64_t events_total_ = 0;
  EstimatorHealth last_health_;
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
