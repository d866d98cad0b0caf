// Backend for accelerometer chips on SPI or I2C (type spi | i2c): one data-ready edge (or,
// without a data-ready line, a timer at the sample rate) triggers a read of every chip;
// the result is one N-vector with one timestamp, mapped to the configured sensor names
// with their signs (epoch assembly).
//   A chip that fails a read drops the whole epoch (counted); a stale value is never fused.
//   Every `recheck` seconds each chip's ID registers, STATUS and configuration table are
//   read back: an ID/STATUS mismatch (an unplugged chip reads 0x00 or 0xFF) is a bus error
//   that drops the epoch and is re-checked on every epoch until it passes; a chip that reset
//   is reconfigured (counted), and that epoch is dropped (its data predate the configuration).
//   A data-ready line silent for `drdy_timeout` (backend.timeout, at least two periods: a
//   wire off, a chip reset into a state without DRDY) is counted (drdy_timeouts), every
//   chip is re-checked, and the chips are polled by timer at `rate` (samples flagged
//   kSampleNoDataReady, degraded() says why) until an edge arrives again.
// Threading and errors: see backend.hpp; construction probes every chip and throws
// naming the device.
#pragma once

#include "hal/backend.hpp"
#include "hal/chips/adxl355.hpp"
#include "hal/gpio/data_ready.hpp"
#include "hal/log_limiter.hpp"

#include <array>
#include <atomic>
#include <memory>
#include <string>
#include <vector>

namespace hal {

// Where one chip axis goes: the sensor (channel) index in model order and a sign.
struct AxisMap {
  int channel = -1;  // -1: axis unused
  double sign = 1.0;
};

struct ChipNode {
  std::unique_ptr<Adxl355> chip;
  std::array<AxisMap, 3> axes;
};

struct ChipBackendOptions {
  std::string type;                           // "spi" or "i2c", for name()
  double rate_hz = 1000;                      // sample rate without a data-ready line (and while it is silent)
  double recheck_s = 1.0;                     // configuration re-check interval
  std::unique_ptr<DataReadyLine> data_ready;  // optional
  double drdy_timeout_s = 0.5;  // a data-ready line silent this long falls back to the timer (backend.timeout)
  std::size_t channels = 0;
};

struct BackendCounters {
  std::atomic<std::uint64_t> epochs{0};
  std::atomic<std::uint64_t> dropped{0};        // epochs lost to a failed chip read
  std::atomic<std::uint64_t> reconfigured{0};   // chips found reset and reconfigured
  std::atomic<std::uint64_t> missed_edges{0};   // data-ready edges (or timer ticks) missed while busy
  std::atomic<std::uint64_t> bus_errors{0};     // failed transfers (EIO, NACK, SPI error)
  std::atomic<std::uint64_t> backoffs{0};       // pauses after consecutive failed epochs
  std::atomic<std::uint64_t> recoveries{0};     // good epochs after a run of failures
  std::atomic<std::uint64_t> drdy_timeouts{0};  // data-ready line silent for drdy_timeout: timer fallback
};

// After kBackoffAfter consecutive failed epochs the backend pauses before the next read,
// doubling from one sample period up to kMaxBackoffNs, re-checks every chip's
// configuration (a chip that browned out is reconfigured), and tries again.
inline constexpr int kBackoffAfter = 3;
inline constexpr std::int64_t kMaxBackoffNs = 1'000'000'000;

class ChipBackend final : public Backend {
 public:
  ChipBackend(std::vector<ChipNode> nodes, ChipBackendOptions opt);

  std::string name() const override { return opt_.type + ":adxl355"; }
  std::string source() const override;
  std::size_t channels() const override { return opt_.channels; }
  bool paced() const override { return true; }
  NextResult next(Sample& out, std::stop_token stop) override;
  std::vector<std::pair<std::string, std::uint64_t>> counters() const override;
  std::string degraded() const override;

 private:
  // Waits for the next data-ready edge, or timer tick while there is no line or it is
  // silent; adds kSampleNoDataReady to status for a tick in place of a silent line.
  bool wait_trigger(std::int64_t& t_ns, std::uint32_t& status, const std::stop_token& stop);
  bool wait_tick(std::int64_t& t_ns, const std::stop_token& stop);
  bool wait_edge(std::int64_t& t_ns, const std::stop_token& stop);

  std::vector<ChipNode> nodes_;
  ChipBackendOptions opt_;
  BackendCounters counters_;
  std::uint64_t seq_ = 0;
  std::int64_t next_due_ns_ = 0;
  std::int64_t next_check_ns_ = 0;
  int fail_run_ = 0;                         // consecutive failed epochs
  std::int64_t backoff_ns_ = 0;              // current pause, 0 while reads succeed
  std::uint64_t timer_missed_ = 0;           // timer ticks skipped (missed_edges = these + the line's)
  std::int64_t last_edge_ns_ = 0;            // when the last data-ready edge was taken (monotonic)
  bool polling_ = false;                     // the data-ready line is silent: polling by timer
  std::atomic<bool> polling_flag_{false};    // polling_, for degraded() on other threads
  LogLimiter check_log_{3, 10'000'000'000};  // failed ID checks: 3 lines, then one per 10 s
  LogLimiter drdy_log_{4, 10'000'000'000};   // a flapping data-ready line: its transitions
};

}  // namespace hal
