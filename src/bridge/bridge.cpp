#include "bridge/bridge.hpp"

#include "bridge/format.hpp"
#include "daemon/client.hpp"

#include <mosquitto.h>
#include <spdlog/spdlog.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <chrono>
#include <csignal>
#include <cstring>
#include <mutex>
#include <random>
#include <thread>

namespace gfimu::bridge {

namespace {

std::atomic<bool> g_stop{false};
extern "C" void on_signal(int /*sig*/) { g_stop.store(true); }

using Clock = std::chrono::steady_clock;

double seconds_since(Clock::time_point t) { return std::chrono::duration<double>(Clock::now() - t).count(); }

// Sleeps up to s seconds in 50 ms steps, returning early once `stop` is set.
void nap(double s, const std::atomic<bool>& stop) {
  const auto end = Clock::now() + std::chrono::duration<double>(s);
  while (!stop.load() && Clock::now() < end) std::this_thread::sleep_for(std::chrono::milliseconds(50));
}

// One MQTT connection and the thread that keeps it up. mosquitto_threaded_set() makes
// publish() from the caller's thread only queue the packet and wake this thread's loop.
class Mqtt {
 public:
  Mqtt(const MqttConfig& cfg, const std::string& unit, const Topics& topics, bool retry)
      : cfg_(cfg), port_(cfg.port != 0 ? cfg.port : (cfg.tls ? 8883 : 1883)), retry_(retry) {
    mosquitto_lib_init();
    const std::string id = "gfimu-mqtt-" + unit;
    m_ = mosquitto_new(id.c_str(), true, this);
    if (!m_) {
      const int err = errno;
      mosquitto_lib_cleanup();
      throw BridgeError(std::string("mosquitto_new: ") + std::strerror(err));
    }
    // A refused setting (a password file others may read, a missing certificate) leaves
    // nothing behind.
    try {
      configure(cfg, topics);
      thread_ = std::thread([this] { loop(); });
    } catch (...) {
      mosquitto_destroy(m_);
      mosquitto_lib_cleanup();
      throw;
    }
  }
  ~Mqtt() {
    stop_.store(true);
    mosquitto_disconnect(m_);
    if (thread_.joinable()) thread_.join();
    mosquitto_destroy(m_);
    mosquitto_lib_cleanup();
  }
  Mqtt(const Mqtt&) = delete;
  Mqtt& operator=(const Mqtt&) = delete;

  // Queues one message; false when it was dropped (no connection, or kMaxPending unsent).
  bool publish(const std::string& topic, std::string_view payload, bool retain) {
    if (!connected_.load() || pending_.load() >= kMaxPending) {
      ++dropped_;
      return false;
    }
    ++pending_;
    const int rc = mosquitto_publish(m_, nullptr, topic.c_str(), static_cast<int>(payload.size()), payload.data(),
                                     cfg_.qos, retain);
    if (rc != MOSQ_ERR_SUCCESS) {
      sub_pending();
      ++dropped_;
      return false;
    }
    ++published_;
    return true;
  }
  // Waits up to s seconds for every queued message to be written (QoS 0) or acknowledged.
  bool flush(double s) const {
    const auto start = Clock::now();
    while (connected_.load() && pending_.load() > 0 && seconds_since(start) < s) {
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    return pending_.load() <= 0;
  }
  bool connected() const { return connected_.load(); }
  // True once after each (re)connection: the caller republishes the retained status.
  bool take_connected_event() { return connected_event_.exchange(false); }
  // Without retry: the connection failed (the reason was logged).
  bool failed() const { return failed_.load(); }
  std::uint64_t take_dropped() { return dropped_.exchange(0); }
  std::uint64_t published() const { return published_.load(); }

 private:
  void configure(const MqttConfig& cfg, const Topics& topics) {
    mosquitto_threaded_set(m_, true);
    mosquitto_connect_callback_set(m_, &Mqtt::on_connect);
    mosquitto_disconnect_callback_set(m_, &Mqtt::on_disconnect);
    mosquitto_publish_callback_set(m_, &Mqtt::on_publish);
    // The broker publishes this, retained, when the bridge vanishes without a DISCONNECT.
    int rc = mosquitto_will_set(m_, topics.status.c_str(), static_cast<int>(kOffline.size()), kOffline.data(), cfg.qos,
                                true);
    if (rc != MOSQ_ERR_SUCCESS) throw BridgeError(std::string("mqtt last will: ") + mosquitto_strerror(rc));
    if (!cfg.username.empty()) {
      const std::string pw = cfg.password_file.empty() ? std::string() : read_password_file(cfg.password_file);
      rc = mosquitto_username_pw_set(m_, cfg.username.c_str(), cfg.password_file.empty() ? nullptr : pw.c_str());
      if (rc != MOSQ_ERR_SUCCESS) throw BridgeError(std::string("mqtt.username: ") + mosquitto_strerror(rc));
    }
    if (cfg.tls) {
      const auto& t = *cfg.tls;
      for (const std::string* f : {&t.ca, &t.cert, &t.key}) {
        if (!f->empty() && ::access(f->c_str(), R_OK) != 0)
          throw BridgeError("mqtt.tls: " + *f + ": " + std::strerror(errno));
      }
      rc = mosquitto_tls_set(m_, t.ca.c_str(), nullptr, t.cert.empty() ? nullptr : t.cert.c_str(),
                             t.key.empty() ? nullptr : t.key.c_str(), nullptr);
      if (rc != MOSQ_ERR_SUCCESS) throw BridgeError("mqtt.tls (" + t.ca + "): " + mosquitto_strerror(rc));
    }
  }

  static void on_connect(mosquitto* /*m*/, void* obj, int rc) {
    auto* self = static_cast<Mqtt*>(obj);
    if (rc != 0) {
      // CONNACK refusal (MQTT 3.1.1 codes: 4 bad user name or password, 5 not authorised).
      self->refusal_ = mosquitto_connack_string(rc);
      return;
    }
    self->pending_.store(0);  // what an earlier connection left queued is gone
    self->connected_.store(true);
    self->connected_event_.store(true);
  }
  static void on_disconnect(mosquitto* /*m*/, void* obj, int /*rc*/) {
    static_cast<Mqtt*>(obj)->connected_.store(false);
  }
  static void on_publish(mosquitto* /*m*/, void* obj, int /*mid*/) { static_cast<Mqtt*>(obj)->sub_pending(); }
  void sub_pending() {
    int p = pending_.load();
    while (p > 0 && !pending_.compare_exchange_weak(p, p - 1)) {
    }
  }

  void loop() {
    Backoff backoff(0.5, 30.0);
    std::minstd_rand rng(static_cast<unsigned>(::getpid()) ^
                         static_cast<unsigned>(Clock::now().time_since_epoch().count()));
    std::uniform_real_distribution<double> u(0.0, 1.0);
    const std::string where = cfg_.host + ":" + std::to_string(port_);
    bool first = true;
    while (!stop_.load()) {
      refusal_.clear();
      int rc = first ? mosquitto_connect(m_, cfg_.host.c_str(), port_, cfg_.keepalive) : mosquitto_reconnect(m_);
      const int err = errno;
      first = false;
      bool was_up = false;
      if (rc == MOSQ_ERR_SUCCESS) {
        while (!stop_.load()) {
          rc = mosquitto_loop(m_, 100, 1);
          if (connected_.load() && !was_up) {
            was_up = true;
            backoff.reset();
            spdlog::info("connected to the MQTT broker {}", where);
          }
          if (rc != MOSQ_ERR_SUCCESS) break;
        }
      }
      connected_.store(false);
      if (stop_.load()) break;
      std::string why = !refusal_.empty()      ? "refused the connection: " + refusal_
                        : rc == MOSQ_ERR_ERRNO ? std::string(std::strerror(err))
                                               : std::string(mosquitto_strerror(rc));
      if (!refusal_.empty() && !cfg_.username.empty()) why += " (check mqtt.username and mqtt.password_file)";
      if (!retry_) {
        spdlog::error("MQTT broker {}: {}", where, why);
        failed_.store(true);
        return;
      }
      const double d = backoff.next(u(rng));
      if (was_up) {
        spdlog::warn("lost the MQTT broker {}: {}; reconnecting in {:.1f} s", where, why, d);
      } else {
        spdlog::error("MQTT broker {}: {}; retrying in {:.1f} s", where, why, d);
      }
      nap(d, stop_);
    }
  }

  MqttConfig cfg_;
  int port_;
  bool retry_;
  mosquitto* m_ = nullptr;
  std::thread thread_;
  std::atomic<bool> stop_{false}, connected_{false}, connected_event_{false}, failed_{false};
  std::atomic<int> pending_{0};
  std::atomic<std::uint64_t> dropped_{0}, published_{0};
  std::string refusal_;  // written and read by the MQTT thread only
};

void install_signals() {
  struct sigaction sa {};
  sa.sa_handler = on_signal;  // no SA_RESTART: poll() returns EINTR and the loop looks
  sigemptyset(&sa.sa_mask);
  sigaction(SIGTERM, &sa, nullptr);
  sigaction(SIGINT, &sa, nullptr);
  std::signal(SIGPIPE, SIG_IGN);
}

// One state: its STATE line verbatim, and the imu message when the state has an estimate.
void publish_state(Mqtt& mqtt, const Topics& topics, const std::string& frame, const std::string& line,
                   std::string& imu) {
  mqtt.publish(topics.state, line, false);
  StateFields f;
  imu.clear();
  if (parse_state(line, f) && imu_json(f, frame, imu)) mqtt.publish(topics.imu, imu, false);
}

int run_once(const BridgeOptions& opt, Mqtt& mqtt, const Topics& topics, const std::string& frame) {
  constexpr int kTimeoutMs = 10000;
  daemon::Client c(opt.socket_path);
  c.send_line(watch_request(opt.mqtt.rate));
  c.send_line(R"({"class":"STATUS"})");
  std::string state, status;
  const auto start = Clock::now();
  while (state.empty() || status.empty()) {
    if (seconds_since(start) * 1000 > kTimeoutMs)
      throw daemon::ClientError("no STATE and STATUS from gfimud within 10 s");
    const auto line = c.read_line(100);
    if (!line) continue;
    const std::string cls = daemon::message_class(*line);
    if (cls == "STATE" && state.empty()) state = *line;
    if (cls == "STATUS") status = *line;
    if (cls == "ERROR") throw daemon::ClientError("gfimud: " + daemon::string_member(*line, "message"));
  }
  while (!mqtt.connected() && !mqtt.failed() && seconds_since(start) * 1000 < 2 * kTimeoutMs) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  if (!mqtt.connected()) {
    if (!mqtt.failed()) spdlog::error("no connection to the MQTT broker {} within 10 s", opt.mqtt.host);
    return 1;
  }
  std::string imu;
  publish_state(mqtt, topics, frame, state, imu);
  mqtt.publish(topics.status, status, true);
  if (!mqtt.flush(5.0)) {
    spdlog::error("the MQTT broker did not take the messages within 5 s");
    return 1;
  }
  std::printf("published %s, %s%s and %s\n", topics.state.c_str(), imu.empty() ? "" : topics.imu.c_str(),
              imu.empty() ? "(no imu: the state has no estimate)" : "", topics.status.c_str());
  return 0;
}

}  // namespace

std::string default_unit() {
  char host[256] = {};
  if (::gethostname(host, sizeof host - 1) != 0 || host[0] == '\0') return "gfimu";
  std::string u(host);
  for (char& ch : u) {
    if (ch == '/' || ch == '+' || ch == '#') ch = '_';
  }
  return u;
}

int run_bridge(const BridgeOptions& opt) {
  const std::string unit = opt.mqtt.unit.empty() ? default_unit() : opt.mqtt.unit;
  const Topics topics = make_topics(opt.mqtt.topic_prefix, unit);
  install_signals();
  Mqtt mqtt(opt.mqtt, unit, topics, !opt.once);
  if (opt.once) {
    try {
      return run_once(opt, mqtt, topics, unit);
    } catch (const daemon::ClientError& e) {
      spdlog::error("{}", e.what());
      return 1;
    }
  }
  spdlog::info("gfimu-mqtt: {} -> {}/{}/{{state,imu,status}} at {}:{} ({} Hz, QoS {}{})", opt.socket_path,
               opt.mqtt.topic_prefix, unit, opt.mqtt.host,
               opt.mqtt.port != 0 ? opt.mqtt.port : (opt.mqtt.tls ? 8883 : 1883), opt.mqtt.rate, opt.mqtt.qos,
               opt.mqtt.tls ? ", TLS" : "");
  Backoff backoff(0.2, 10.0);
  std::minstd_rand rng(static_cast<unsigned>(::getpid()));
  std::uniform_real_distribution<double> u(0.0, 1.0);
  std::string last_status;  // republished (retained) after each broker reconnection
  std::string imu;
  bool daemon_lost_reported = false;
  while (!g_stop.load()) {
    try {
      daemon::Client c(opt.socket_path);
      c.send_line(watch_request(opt.mqtt.rate));
      c.send_line(R"({"class":"STATUS"})");
      auto next_status = Clock::now() + std::chrono::duration<double>(opt.status_interval);
      bool up = false;
      while (!g_stop.load()) {
        if (mqtt.take_connected_event()) {
          if (const auto n = mqtt.take_dropped(); n > 0)
            spdlog::info("{} messages dropped while the broker was away", n);
          if (!last_status.empty()) mqtt.publish(topics.status, last_status, true);
        }
        if (Clock::now() >= next_status) {
          c.send_line(R"({"class":"STATUS"})");
          next_status = Clock::now() + std::chrono::duration<double>(opt.status_interval);
        }
        const auto line = c.read_line(100);
        if (!line) continue;
        if (!up) {
          up = true;
          backoff.reset();
          spdlog::info("reading gfimud on {}", opt.socket_path);
          daemon_lost_reported = false;
        }
        const std::string cls = daemon::message_class(*line);
        if (cls == "STATE") {
          publish_state(mqtt, topics, unit, *line, imu);
        } else if (cls == "STATUS") {
          last_status = *line;
          mqtt.publish(topics.status, last_status, true);
        } else if (cls == "ERROR") {
          spdlog::warn("gfimud: {}", daemon::string_member(*line, "message"));
        }
      }
    } catch (const daemon::ClientError& e) {
      if (g_stop.load()) break;
      const double d = backoff.next(u(rng));
      // Once per outage at warning level; the unit's status says "offline" meanwhile.
      if (!daemon_lost_reported) {
        spdlog::warn("{}; reconnecting with back-off (up to 10 s)", e.what());
        daemon_lost_reported = true;
      }
      last_status.assign(kOffline);
      mqtt.publish(topics.status, last_status, true);
      nap(d, g_stop);
    }
  }
  // Clean exit: the status says "offline" (retained) before the DISCONNECT, which tells
  // the broker not to publish the will.
  if (mqtt.connected()) {
    mqtt.publish(topics.status, kOffline, true);
    mqtt.flush(2.0);
  }
  spdlog::info("stopping: {} messages published", mqtt.published());
  return 0;
}

}  // namespace gfimu::bridge
