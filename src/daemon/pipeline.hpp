// The sample pipeline: a backend thread (hal::Backend::next) feeding a bounded SPSC
// queue, and the estimation thread stepping the Estimator and publishing each State to
// a seqlock ring in shared memory (shm.hpp), then poking an eventfd for the socket thread
// and, while a shared-memory watcher exists, waking the shared-memory notifier thread,
// which writes each watcher's own eventfd (ShmWakeups). While a client watches raw
// samples (want_samples), each sample goes to a second seqlock ring (samples()) under
// its state's index, just before the state; otherwise that costs one relaxed load.
//
// The estimation thread never blocks on I/O, a client, a lock or an allocation: it waits
// for samples on a futex with a timeout, publishes with plain atomic stores, and signals
// with a non-blocking eventfd write and a futex wake. A new calibration arrives as a
// pointer swapped in at a sample boundary; the old one is freed by the control thread,
// not the RT thread. What a client can make expensive (the writes to the watchers'
// eventfds, each as slow as the epoll instances its owner registered it in) is done by
// the notifier thread, never by the estimation thread.
//
// Threading: start/stop/install/reap from one control thread (the socket thread); the
// getters from any thread. Errors: the constructor and start() throw std::system_error;
// backend faults while running are reported by backend_state()/backend_error().
#pragma once

#include "base/fd.hpp"
#include "daemon/engine.hpp"
#include "daemon/published.hpp"
#include "daemon/recorder.hpp"
#include "daemon/seqlock.hpp"
#include "daemon/shm.hpp"
#include "daemon/spsc_queue.hpp"
#include "hal/backend.hpp"
#include "hal/timing/timing_stats.hpp"
#include "io/config.hpp"

#include <atomic>
#include <memory>
#include <string>
#include <thread>
#include <utility>

namespace gfimu::daemon {

enum class BackendState { kStarting, kRunning, kStalled, kEnded, kError, kStopped };
const char* backend_state_name(BackendState s);

struct PipelineOptions {
  std::size_t queue_capacity = 1024;
  RealtimeConfig realtime;
  double stall_timeout = 0.5;  // s without a sample before the backend counts as stalled
};

class Pipeline {
 public:
  Pipeline(std::unique_ptr<hal::Backend> backend, std::unique_ptr<Engine> engine, PipelineOptions opt,
           Recorder* recorder = nullptr);
  ~Pipeline();
  Pipeline(const Pipeline&) = delete;
  Pipeline& operator=(const Pipeline&) = delete;

  // Starts the backend, estimation and shared-memory notifier threads. Returns an empty
  // string, or the one warning to log when the real-time settings could not all be applied
  // (the threads then run normally). realtime.cpu pins the three and the calling thread
  // (the socket thread); realtime.priority P makes the estimation thread SCHED_FIFO P, the
  // socket thread SCHED_FIFO max(P - 1, 1) and the notifier SCHED_FIFO 1.
  std::string start();
  // Called by the socket thread about once a second (its timer): true when it has just
  // moved itself back to normal scheduling because it used over half a CPU in the last
  // second at its real-time priority.
  bool check_socket_thread();
  void stop();

  // SIGHUP: hand over a validated engine; the estimation thread adopts it before its
  // next sample. reap() frees engines the estimation thread has retired.
  void install(std::unique_ptr<Engine> e);
  void reap();
  // The engine that produced the latest state (owned by the pipeline).
  const Engine* active() const { return active_.load(std::memory_order_acquire); }

  const StateRing& states() const { return shm_.ring(); }
  // The ring's sealed memfd (shm.hpp) and the shared-memory watchers' eventfds, each
  // written after every publish: what an SHM reply hands a client (its own eventfd).
  const StateShm& shm() const { return shm_; }
  ShmWakeups& shm_wakeups() { return shm_wakeups_; }
  HealthSnapshot health() const {
    HealthSnapshot h;
    health_.load(h);
    return h;
  }
  // Readable after each publish while the socket thread wants states (the default).
  // want_socket_states(false) skips that eventfd write while no socket client watches or
  // waits for a POLL. After turning it back on, the caller must read states().count()
  // itself: a publish that raced the switch may not have written the eventfd (the ordering
  // is in signal_published(); docs/performance.md, "Idle socket thread").
  int notify_fd() const { return notify_.get(); }
  // The raw samples, published beside the states only while want_samples(true) (a client
  // watches raw): otherwise the estimation thread pays one relaxed load for them.
  const SampleRing& samples() const { return *samples_; }
  void want_samples(bool on) { samples_wanted_.store(on, std::memory_order_relaxed); }
  void want_socket_states(bool on) { socket_wanted_.exchange(on ? 1u : 0u, std::memory_order_acq_rel); }
  BackendState backend_state() const;
  std::string backend_error() const;  // after kError
  const hal::Backend& backend() const { return *backend_; }
  std::uint64_t delivered() const { return delivered_.load(std::memory_order_relaxed); }
  std::uint64_t dropped() const { return dropped_.load(std::memory_order_relaxed); }
  std::uint64_t heartbeat() const { return heartbeat_.load(std::memory_order_relaxed); }
  // The per-node sample offsets over the last second (hal/timing/timing_stats.hpp): kept
  // by the backend thread, published every tenth of a second of sample time; nodes = 0 for
  // a backend without nodes.
  hal::TimingSnapshot timing() const {
    hal::TimingSnapshot t;
    timing_snapshot_.load(t);
    return t;
  }

 private:
  void backend_loop(std::stop_token stop);
  void estimation_loop(std::stop_token stop);
  void wake_consumer() noexcept;
  void signal_published() noexcept;
  void publish_sample(const hal::Sample& s, const PublishedState& p, const EstimatorHealth& h) noexcept;
  void wait_for_sample(std::uint32_t seen) noexcept;
  void shm_notify_loop(std::stop_token stop);
  void wake_shm_notifier() noexcept;

  std::unique_ptr<hal::Backend> backend_;
  PipelineOptions opt_;
  Recorder* recorder_;
  SpscQueue<hal::Sample> queue_;
  StateShm shm_;  // the published ring, in a sealed memfd
  SeqLock<HealthSnapshot> health_;
  std::unique_ptr<hal::TimingStats> timing_;  // backend thread only (null: a backend without nodes)
  SeqLock<hal::TimingSnapshot> timing_snapshot_;
  Fd notify_;
  ShmWakeups shm_wakeups_;
  std::atomic<std::uint32_t> socket_wanted_{1};
  std::unique_ptr<SampleRing> samples_;  // ~0.7 MB: on the heap, allocated once
  std::atomic<bool> samples_wanted_{false};
  hal::TimeBase time_base_ = hal::TimeBase::kMonotonic;

  Engine* current_ = nullptr;  // owned; touched by the estimation thread only while it runs
  std::atomic<Engine*> active_{nullptr};
  std::atomic<Engine*> pending_{nullptr};
  std::atomic<Engine*> retired_{nullptr};

  alignas(kCacheLine) std::atomic<std::uint32_t> pushes_{0};  // futex word
  std::atomic<std::uint32_t> consumer_waiting_{0};
  alignas(kCacheLine) std::atomic<std::uint32_t> shm_publishes_{0};  // the notifier's futex word
  std::atomic<std::uint32_t> shm_notifier_waiting_{0};
  std::atomic<bool> shm_notifier_rt_{false};                 // the notifier runs SCHED_FIFO (start())
  bool socket_thread_rt_ = false;                            // the calling thread of start(), and only it
  std::pair<std::int64_t, std::int64_t> socket_cpu_mark_{};  // (monotonic, thread CPU) ns
  std::atomic<std::uint64_t> delivered_{0}, dropped_{0}, heartbeat_{0};
  std::atomic<std::int64_t> last_rx_ns_{0};
  std::atomic<int> backend_state_{static_cast<int>(BackendState::kStarting)};
  std::string backend_error_;    // written once before backend_state_ = kError (release)
  std::uint64_t nonfinite_ = 0;  // estimation thread only
  PublishedSample sample_;       // estimation thread only: publish_sample's staging copy

  std::jthread estimation_;
  std::jthread backend_thread_;
  std::jthread shm_notifier_;
};

std::int64_t monotonic_ns() noexcept;
std::int64_t realtime_ns() noexcept;
// A sample's t on CLOCK_REALTIME (docs/protocol.md, "Clocks"): t itself for a backend on
// CLOCK_REALTIME; t moved by (real - mono), the clocks' offset read at publish, for one on
// CLOCK_MONOTONIC; for a replayed log, whose t is no host clock, the instant the backend
// delivered it (rx_ns, monotonic) moved the same way.
double real_time_of(hal::TimeBase base, double t, std::int64_t rx_ns, std::int64_t mono_ns, std::int64_t real_ns);

}  // namespace gfimu::daemon
