#include "daemon/pipeline.hpp"

#include "daemon/protocol.hpp"

#include <linux/futex.h>
#include <pthread.h>
#include <sched.h>
#include <sys/eventfd.h>
#include <sys/mman.h>
#include <sys/syscall.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <ctime>

namespace gfimu::daemon {

std::int64_t monotonic_ns() noexcept {
  timespec ts{};
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return static_cast<std::int64_t>(ts.tv_sec) * 1'000'000'000 + ts.tv_nsec;
}

std::int64_t realtime_ns() noexcept {
  timespec ts{};
  clock_gettime(CLOCK_REALTIME, &ts);
  return static_cast<std::int64_t>(ts.tv_sec) * 1'000'000'000 + ts.tv_nsec;
}

double real_time_of(hal::TimeBase base, double t, std::int64_t rx_ns, std::int64_t mono_ns, std::int64_t real_ns) {
  switch (base) {
    case hal::TimeBase::kRealtime: return t;
    case hal::TimeBase::kMonotonic: return t + static_cast<double>(real_ns - mono_ns) * 1e-9;
    case hal::TimeBase::kLog: break;
  }
  return static_cast<double>(rx_ns + (real_ns - mono_ns)) * 1e-9;
}

const char* backend_state_name(BackendState s) {
  switch (s) {
    case BackendState::kStarting: return "starting";
    case BackendState::kRunning: return "running";
    case BackendState::kStalled: return "stalled";
    case BackendState::kEnded: return "ended";
    case BackendState::kError: return "error";
    case BackendState::kStopped: return "stopped";
  }
  return "unknown";
}

namespace {
// The estimation thread wakes at least this often without samples, so the watchdog sees
// a live loop and stop requests are honoured.
constexpr long kIdleWakeNs = 100'000'000;
// A fan-out to the shared-memory watchers that costs the notifier more CPU than this (16
// watchers: a few tens of us) moves it from SCHED_FIFO back to normal scheduling.
constexpr std::int64_t kShmFanoutRealtimeNs = 500'000;

std::int64_t thread_cpu_ns() noexcept {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return static_cast<std::int64_t>(ts.tv_sec) * 1'000'000'000 + ts.tv_nsec;
}

// The engine's fixed-lag smoother after a step: the smoothed state of the sample lag back,
// if there is one (and it is finite), with that sample's backend counter.
void publish_smoothed(Engine& e, std::uint64_t est_seq, std::uint64_t backend_seq, PublishedSmoothed& out) {
  const std::size_t n = e.backend_seq.size();
  e.backend_seq[est_seq % n] = backend_seq;
  const auto o = e.smoother->push(e.est->record());
  if (!o || !o->x.allFinite() || !o->std.allFinite() || !std::isfinite(o->t)) return;
  out.valid = true;
  out.seq = e.backend_seq[o->seq % n];
  out.t = o->t;
  for (int i = 0; i < 9; ++i) {
    out.x[static_cast<std::size_t>(i)] = o->x(i);
    out.sd[static_cast<std::size_t>(i)] = o->std(i);
  }
}
}  // namespace

Pipeline::Pipeline(std::unique_ptr<hal::Backend> backend, std::unique_ptr<Engine> engine, PipelineOptions opt,
                   Recorder* recorder)
    : backend_(std::move(backend)), opt_(opt), recorder_(recorder), queue_(opt.queue_capacity) {
  const int fd = ::eventfd(0, EFD_NONBLOCK | EFD_CLOEXEC);
  if (fd < 0) throw_errno("eventfd");
  notify_.reset(fd);
  current_ = engine.release();
  active_.store(current_, std::memory_order_release);
  samples_ = std::make_unique<SampleRing>();
  time_base_ = backend_->time_base();
  std::vector<int> first;  // node k's first channel, as STATUS lists the nodes
  for (const auto& n : backend_->nodes()) first.push_back(n.channels.empty() ? -1 : n.channels.front());
  if (!first.empty()) timing_ = std::make_unique<hal::TimingStats>(std::move(first));
}

Pipeline::~Pipeline() {
  stop();
  delete current_;
  delete pending_.exchange(nullptr);
  delete retired_.exchange(nullptr);
}

std::string Pipeline::start() {
  estimation_ = std::jthread([this](std::stop_token st) { estimation_loop(st); });
  backend_thread_ = std::jthread([this](std::stop_token st) { backend_loop(st); });
  shm_notifier_ = std::jthread([this](std::stop_token st) { shm_notify_loop(st); });

  // Real-time settings: each failure is collected so the operator gets one warning that
  // says everything, and the daemon carries on with normal scheduling.
  std::string warn;
  const auto& rt = opt_.realtime;
  if (rt.mlockall && ::mlockall(MCL_CURRENT | MCL_FUTURE) != 0) {
    warn += std::string("mlockall: ") + std::strerror(errno) + "; ";
  }
  if (rt.priority > 0) {
    sched_param sp{};
    sp.sched_priority = rt.priority;
    if (const int e = pthread_setschedparam(estimation_.native_handle(), SCHED_FIFO, &sp); e != 0) {
      warn += "SCHED_FIFO priority " + std::to_string(rt.priority) + ": " + std::strerror(e) + "; ";
    } else {
      // The shared-memory notifier at the lowest real-time priority: no normal thread (a
      // build on the same CPU) delays the watchers' wake-ups, and a real-time watcher
      // still preempts it as soon as its own eventfd is written. It drops back to normal
      // scheduling itself should a fan-out ever be slow (shm_notify_loop).
      sched_param np{};
      np.sched_priority = 1;
      if (const int en = pthread_setschedparam(shm_notifier_.native_handle(), SCHED_FIFO, &np); en != 0) {
        warn += std::string("SCHED_FIFO priority 1 (shared-memory notifier): ") + std::strerror(en) + "; ";
      } else {
        shm_notifier_rt_.store(true, std::memory_order_relaxed);
      }
      // The socket thread just below the estimation thread: a fan-out to the watchers is
      // not delayed by normal threads, and a real-time client below it gets all its copies
      // at once instead of preempting each send(). check_socket_thread() drops it back to
      // normal scheduling should clients ever keep it busy.
      sched_param sp2{};
      sp2.sched_priority = std::max(rt.priority - 1, 1);
      if (const int es = pthread_setschedparam(::pthread_self(), SCHED_FIFO, &sp2); es != 0) {
        warn += "SCHED_FIFO priority " + std::to_string(sp2.sched_priority) + " (socket thread): " + std::strerror(es) +
                "; ";
      } else {
        socket_thread_rt_ = true;
        socket_cpu_mark_ = {monotonic_ns(), thread_cpu_ns()};
      }
    }
  }
  if (rt.cpu >= 0) {
    // The whole sample path on one CPU: backend, estimation, the shared-memory notifier
    // and the calling (socket) thread. Each hand-off is then a local wake-up; one to
    // another CPU costs an inter-processor interrupt and that CPU's exit from idle, which
    // dominated the estimation thread's CPU time and the latency (docs/performance.md,
    // "CPU placement").
    cpu_set_t set;
    CPU_ZERO(&set);
    CPU_SET(static_cast<unsigned>(rt.cpu), &set);
    int e = pthread_setaffinity_np(estimation_.native_handle(), sizeof set, &set);
    if (e == 0) e = pthread_setaffinity_np(backend_thread_.native_handle(), sizeof set, &set);
    if (e == 0) e = pthread_setaffinity_np(shm_notifier_.native_handle(), sizeof set, &set);
    if (e == 0) e = pthread_setaffinity_np(::pthread_self(), sizeof set, &set);
    if (e != 0) warn += "CPU affinity " + std::to_string(rt.cpu) + ": " + std::strerror(e) + "; ";
  }
  if (!warn.empty()) {
    warn.resize(warn.size() - 2);
    warn = "real-time settings not applied (" + warn + "); running with normal scheduling";
  }
  return warn;
}

void Pipeline::stop() {
  backend_thread_.request_stop();
  estimation_.request_stop();
  wake_consumer();
  if (backend_thread_.joinable()) backend_thread_.join();
  if (estimation_.joinable()) estimation_.join();
  shm_notifier_.request_stop();
  wake_shm_notifier();
  if (shm_notifier_.joinable()) shm_notifier_.join();
  const int s = backend_state_.load();
  if (s == static_cast<int>(BackendState::kRunning) || s == static_cast<int>(BackendState::kStarting)) {
    backend_state_.store(static_cast<int>(BackendState::kStopped));
  }
}

void Pipeline::install(std::unique_ptr<Engine> e) {
  reap();
  delete pending_.exchange(e.release(), std::memory_order_acq_rel);  // an unadopted one is replaced
}

void Pipeline::reap() { delete retired_.exchange(nullptr, std::memory_order_acq_rel); }

BackendState Pipeline::backend_state() const {
  const auto s = static_cast<BackendState>(backend_state_.load(std::memory_order_acquire));
  if (s == BackendState::kRunning) {
    const std::int64_t last = last_rx_ns_.load(std::memory_order_relaxed);
    if (monotonic_ns() - last > static_cast<std::int64_t>(opt_.stall_timeout * 1e9)) return BackendState::kStalled;
  }
  return s;
}

std::string Pipeline::backend_error() const {
  if (backend_state_.load(std::memory_order_acquire) == static_cast<int>(BackendState::kError)) return backend_error_;
  return {};
}

void Pipeline::wake_consumer() noexcept {
  pushes_.fetch_add(1, std::memory_order_seq_cst);
  if (consumer_waiting_.load(std::memory_order_seq_cst)) {
    syscall(SYS_futex, reinterpret_cast<std::uint32_t*>(&pushes_), FUTEX_WAKE_PRIVATE, 1, nullptr, nullptr, 0);
  }
}

void Pipeline::signal_published() noexcept {
  const std::uint64_t one = 1;
  // Against want_socket_states(true) and the socket thread's next read of the ring's count,
  // both flag accesses are read-modify-writes: if this one comes first in the flag's
  // modification order, that exchange reads from it (release -> acquire) and the socket
  // thread sees the state just published; otherwise this one reads the flag set.
  [[maybe_unused]] ssize_t n = 0;
  // Non-blocking: the counter cannot overflow in practice (the socket thread drains it).
  if (socket_wanted_.fetch_add(0, std::memory_order_acq_rel) != 0) n = ::write(notify_.get(), &one, sizeof one);
  // Shared-memory watchers: the notifier thread writes each one's eventfd. Against
  // ShmWakeups::add, any() is a read-modify-write: a watcher it misses was handed its
  // eventfd after this state was published, and finds it in the ring itself.
  if (shm_wakeups_.any()) wake_shm_notifier();
}

void Pipeline::wake_shm_notifier() noexcept {
  // The handshake of wake_consumer()/wait_for_sample(): one futex wake, only while the
  // notifier sleeps (it always does between two publishes, unless it fell behind).
  shm_publishes_.fetch_add(1, std::memory_order_seq_cst);
  if (shm_notifier_waiting_.load(std::memory_order_seq_cst)) {
    syscall(SYS_futex, reinterpret_cast<std::uint32_t*>(&shm_publishes_), FUTEX_WAKE_PRIVATE, 1, nullptr, nullptr, 0);
  }
}

void Pipeline::shm_notify_loop(std::stop_token stop) {
  ::pthread_setname_np(::pthread_self(), "gfimu-shm");
  std::uint32_t seen = shm_publishes_.load(std::memory_order_acquire);
  while (!stop.stop_requested()) {
    shm_notifier_waiting_.store(1, std::memory_order_seq_cst);
    if (shm_publishes_.load(std::memory_order_seq_cst) == seen && !stop.stop_requested()) {
      // No timeout: stop() requests the stop and then wakes this unconditionally.
      syscall(SYS_futex, reinterpret_cast<std::uint32_t*>(&shm_publishes_), FUTEX_WAIT_PRIVATE, seen, nullptr, nullptr,
              0);
    }
    shm_notifier_waiting_.store(0, std::memory_order_relaxed);
    const std::uint32_t now = shm_publishes_.load(std::memory_order_acquire);
    if (now == seen) continue;  // spurious, or stop()
    seen = now;
    // Publishes that came while this thread was busy are covered by one write: a watcher
    // reads every state from the ring, not one per wake-up.
    if (!shm_notifier_rt_.load(std::memory_order_relaxed)) {
      shm_wakeups_.notify_all(/*yield=*/true);
      continue;
    }
    // Its own CPU time, not the wall clock: the watchers it wakes preempt it (by design).
    const std::int64_t t0 = thread_cpu_ns();
    shm_wakeups_.notify_all();
    if (thread_cpu_ns() - t0 > kShmFanoutRealtimeNs) {
      // A client can make its eventfd's write slow (by registering it in many epoll
      // instances). At a real-time priority that would starve the normal threads on this
      // CPU, the backend's and the socket's among them: back to normal scheduling for good.
      sched_param sp{};
      pthread_setschedparam(pthread_self(), SCHED_OTHER, &sp);
      shm_notifier_rt_.store(false, std::memory_order_relaxed);
    }
  }
}

bool Pipeline::check_socket_thread() {
  if (!socket_thread_rt_) return false;
  const std::int64_t now = monotonic_ns();
  if (now - socket_cpu_mark_.first < 1'000'000'000) return false;
  const std::int64_t cpu = thread_cpu_ns();
  const bool busy = 2 * (cpu - socket_cpu_mark_.second) > now - socket_cpu_mark_.first;
  socket_cpu_mark_ = {now, cpu};
  if (!busy) return false;
  // Over half a CPU at a real-time priority starves the normal threads on that CPU.
  sched_param sp{};
  pthread_setschedparam(pthread_self(), SCHED_OTHER, &sp);
  socket_thread_rt_ = false;
  return true;
}

void Pipeline::wait_for_sample(std::uint32_t seen) noexcept {
  // Dekker-style handshake with wake_consumer(): either the producer sees the waiting
  // flag and wakes us, or we see its increment of pushes_ and the futex returns at once.
  consumer_waiting_.store(1, std::memory_order_seq_cst);
  if (queue_.empty() && pushes_.load(std::memory_order_seq_cst) == seen) {
    timespec ts{0, kIdleWakeNs};
    syscall(SYS_futex, reinterpret_cast<std::uint32_t*>(&pushes_), FUTEX_WAIT_PRIVATE, seen, &ts, nullptr, 0);
  }
  consumer_waiting_.store(0, std::memory_order_relaxed);
}

void Pipeline::backend_loop(std::stop_token stop) {
  ::pthread_setname_np(::pthread_self(), "gfimu-backend");  // for top -H and scripts/bench.sh
  hal::Sample s;
  try {
    for (;;) {
      const hal::NextResult r = backend_->next(s, stop);
      if (r == hal::NextResult::kStopped) return;
      if (r == hal::NextResult::kEnd) {
        backend_state_.store(static_cast<int>(BackendState::kEnded), std::memory_order_release);
        return;
      }
      last_rx_ns_.store(s.rx_ns, std::memory_order_relaxed);
      if (backend_state_.load(std::memory_order_relaxed) == static_cast<int>(BackendState::kStarting)) {
        backend_state_.store(static_cast<int>(BackendState::kRunning), std::memory_order_release);
      }
      delivered_.fetch_add(1, std::memory_order_relaxed);
      // The per-node offsets for STATUS: O(nodes) here, off the estimation thread; the
      // snapshot goes out once per block (a tenth of the window).
      if (timing_ && timing_->add(s)) timing_snapshot_.store(timing_->snapshot());
      if (recorder_) recorder_->offer(s);
      if (backend_->paced()) {
        // A source on its own clock cannot wait for us: drop and count, like hardware.
        if (!queue_.try_push(s)) dropped_.fetch_add(1, std::memory_order_relaxed);
      } else {
        // A file at full speed: back-pressure instead of dropping.
        while (!queue_.try_push(s)) {
          if (stop.stop_requested()) return;
          timespec ts{0, 50'000};
          nanosleep(&ts, nullptr);
        }
      }
      wake_consumer();
    }
  } catch (const std::exception& e) {
    backend_error_ = e.what();
    backend_state_.store(static_cast<int>(BackendState::kError), std::memory_order_release);
  }
}

void Pipeline::publish_sample(const hal::Sample& s, const PublishedState& p, const EstimatorHealth& h) noexcept {
  PublishedSample& r = sample_;
  r.index = p.index;
  r.seq = s.seq;
  r.t = s.t;
  r.t_real = p.t_real + (s.t - p.t);
  r.n = s.n;
  r.fault_mask = h.faulty_mask | h.excluded_mask;
  r.y = s.y;
  r.offset = s.offset;
  r.temperature = s.temperature;
  samples_->publish(r);
}

void Pipeline::estimation_loop(std::stop_token stop) {
  ::pthread_setname_np(::pthread_self(), "gfimu-estimate");
  hal::Sample s;
  PublishedState p;
  HealthSnapshot h;
  std::uint64_t index = 0;
  EstimatorHealth retired;  // the counters of the calibrations replaced so far
  bool stale = false;
  const auto stall_ns = static_cast<std::int64_t>(opt_.stall_timeout * 1e9);
  while (!stop.stop_requested()) {
    heartbeat_.fetch_add(1, std::memory_order_relaxed);
    // Sample boundary: adopt a new calibration if one is waiting and the previous
    // retired engine has been collected (so we never free memory here).
    if (pending_.load(std::memory_order_relaxed) && !retired_.load(std::memory_order_acquire)) {
      if (Engine* next = pending_.exchange(nullptr, std::memory_order_acq_rel)) {
        // Health counters stay cumulative across calibrations.
        retired += current_->est->health();
        // active_ moves first: once the control thread sees (and frees) the retired
        // engine, active() can no longer return it.
        Engine* old_engine = current_;
        current_ = next;
        active_.store(current_, std::memory_order_release);
        retired_.store(old_engine, std::memory_order_release);
      }
    }
    const std::uint32_t seen = pushes_.load(std::memory_order_seq_cst);
    if (!queue_.try_pop(s)) {
      wait_for_sample(seen);
      // A silent backend: republish the last state once, flagged invalid and stale.
      const int bs = backend_state_.load(std::memory_order_acquire);
      if (index > 0 && !stale && state_is_finite(p) && bs != static_cast<int>(BackendState::kEnded) &&
          bs != static_cast<int>(BackendState::kStopped) && queue_.empty() && monotonic_ns() - p.rx_ns > stall_ns) {
        stale = true;
        p.index = index++;
        p.flags |= kFlagInvalid | kFlagStale | kFlagDegraded;
        p.smoothed.valid = false;
        p.pub_ns = monotonic_ns();
        shm_.ring().publish(p);
        h.stale_published += 1;
        health_.store(h);
        signal_published();
      }
      continue;
    }
    stale = false;
    const auto n = static_cast<std::size_t>(s.n);
    const State st =
        current_->est->step(s.t, std::span<const double>(s.y.data(), n), std::span<const double>(s.offset.data(), n));
    p.index = index;
    p.seq = s.seq;
    p.t = st.t;
    for (int i = 0; i < 9; ++i) {
      p.x[static_cast<std::size_t>(i)] = st.x(i);
      p.sd[static_cast<std::size_t>(i)] = st.std(i);
    }
    p.flags = st.flags;
    if ((st.flags & (kFlagRepaired | kFlagTimeFault | kFlagSensorFault | kFlagDiverged)) ||
        (s.status & (hal::kSampleOverrun | hal::kSampleLooped | hal::kSampleNoDataReady | hal::kSampleGapSkipped))) {
      p.flags |= kFlagDegraded;
    }
    p.nis = st.nis;
    for (int i = 0; i < 3; ++i) {
      p.sign_conf[static_cast<std::size_t>(i)] = st.sign_conf(i);
    }
    for (int i = 0; i < 4; ++i) p.q[static_cast<std::size_t>(i)] = st.q(i);
    p.yaw_std = st.yaw_std;
    p.rx_ns = s.rx_ns;
    p.smoothing = current_->smoother != nullptr;
    p.smoothed.valid = false;
    if (p.smoothing) publish_smoothed(*current_, st.seq, s.seq, p.smoothed);
    p.pub_ns = monotonic_ns();
    p.t_real = real_time_of(time_base_, p.t, s.rx_ns, p.pub_ns, realtime_ns());
    // Never publish a non-finite state (the estimator promises finiteness; this is the
    // belt to its braces): count it instead.
    const bool ok = state_is_finite(p);
    if (ok) {
      // The raw sample first, so that a reader who finds the state finds its sample too.
      if (samples_wanted_.load(std::memory_order_relaxed)) publish_sample(s, p, current_->est->health());
      shm_.ring().publish(p);
      ++index;
    } else {
      ++nonfinite_;
    }
    h.filter = retired;
    h.filter += current_->est->health();
    h.nonfinite_suppressed = nonfinite_;
    h.engine_generation = current_->generation;
    health_.store(h);
    if (ok) signal_published();
  }
}

}  // namespace gfimu::daemon
