// Backend for accelerometer chips on SPI or I2C (type spi | i2c): one data-ready edge (or,
// without a data-ready line, a timer at the sample rate) triggers a read of every chip;
// the result is one N-vector with one timestamp, mapped to the configured sensor names
// with their signs (epoch assembly).
//   A chip that fails a read drops the whole epoch (counted); a stale value is never fused.
//   Every `recheck` seconds each chip's ID registers, STATUS and configuration table are
//   read back: an ID/STATUS mismatch (an unplugged chip reads 0x00 or 0xFF) is a bus error
//   that drops the epoch and is re-checked on every epoch until it passes; a chip that reset
//   is reconfigured (counted), and that epoch is dropped (its data predate the configuration).
//   With the same re-check, each chip's die temperature is read (Adxl355::read_temperature)
//   and carried in every Sample::temperature until the next; a read that fails leaves it
//   unknown (NaN) until one succeeds.
//   A data-ready line silent for `drdy_timeout` (backend.timeout, at least two periods: a
//   wire off, a chip reset into a state without DRDY) is counted (drdy_timeouts), every
//   chip is re-checked, and the chips are polled by timer at `rate` (samples flagged
//   kSampleNoDataReady, degraded() says why) until an edge arrives again.
// Sample::offset, per chip, is when its reading was taken, after t:
//   - a chip with its own data-ready line (ChipNode::drdy): the edge of the conversion it
//     read, the one nearest t. The chip is read after its newest edge in (t - T/2, t + T/2]
//     (T the sample period), waited for when it has not come yet; an edge that arrives
//     before the read starts replaces it. A chip on its own, slower oscillator eventually
//     has no conversion in that window: the epoch is dropped (drdy_slips), never given a
//     reading twice; a faster one skips a conversion now and then. A line without an edge
//     for drdy_timeout is counted (node_drdy_timeouts, degraded()) and the chip falls back to
//     the rules below until it has edges again;
//   - the chip that drives the common line (ChipNode::drdy_is_trigger), and chips
//     synchronised to a common SYNC edge (ChipBackendOptions::synchronised, the ADXL355's
//     external modes, all converting on that edge): 0, or k periods when the read started
//     k whole periods after t (it read a later conversion);
//   - otherwise (each chip on its own oscillator): the midpoint of the chip's read, on
//     the CLOCK_MONOTONIC of t. The chip holds its newest conversion, so this is the
//     latest instant the reading can be from, at most one ODR period late. With fifo the
//     newest FIFO entry is kept, taken at the chip's latest ODR tick before the
//     FIFO_ENTRIES read that opens the transfer: the transfer's start.
// Threading and errors: see backend.hpp; construction probes every chip and throws
// naming the device.
#pragma once

#include "hal/backend.hpp"
#include "hal/chips/adxl355.hpp"
#include "hal/gpio/data_ready.hpp"
#include "hal/log_limiter.hpp"

#include <array>
#include <atomic>
#include <functional>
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
  std::unique_ptr<DataReadyLine> drdy;  // optional: the chip's own data-ready line
  bool drdy_is_trigger = false;         // the chip's DRDY is ChipBackendOptions::data_ready
};

struct ChipBackendOptions {
  std::string type;                           // "spi" or "i2c", for name()
  double rate_hz = 1000;                      // sample rate without a data-ready line (and while it is silent)
  double recheck_s = 1.0;                     // configuration re-check interval
  std::unique_ptr<DataReadyLine> data_ready;  // optional
  double drdy_timeout_s = 0.5;  // a data-ready line silent this long falls back to the timer (backend.timeout)
  std::size_t channels = 0;
  bool fifo = false;          // the chips are read through their FIFO (Sample::offset: the transfer's start)
  bool synchronised = false;  // the chips convert on a common SYNC edge (Sample::offset 0)
  // The clock the transfers are timed with: CLOCK_MONOTONIC (empty), the clock of the
  // data-ready edges and the timer; a test's emulated bus brings its own.
  std::function<std::int64_t()> clock;
};

struct BackendCounters {
  std::atomic<std::uint64_t> epochs{0};
  std::atomic<std::uint64_t> dropped{0};             // epochs lost to a failed chip read
  std::atomic<std::uint64_t> reconfigured{0};        // chips found reset and reconfigured
  std::atomic<std::uint64_t> missed_edges{0};        // data-ready edges (or timer ticks) missed while busy
  std::atomic<std::uint64_t> bus_errors{0};          // failed transfers (EIO, NACK, SPI error)
  std::atomic<std::uint64_t> backoffs{0};            // pauses after consecutive failed epochs
  std::atomic<std::uint64_t> recoveries{0};          // good epochs after a run of failures
  std::atomic<std::uint64_t> drdy_timeouts{0};       // data-ready line silent for drdy_timeout: timer fallback
  std::atomic<std::uint64_t> node_drdy_timeouts{0};  // a chip's own line silent for drdy_timeout
  std::atomic<std::uint64_t> drdy_slips{0};          // epochs dropped: a chip had no conversion near t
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
  std::vector<NodeInfo> nodes() const override;
  std::vector<double> temperatures() const override;

 private:
  // Waits for the next data-ready edge, or timer tick while there is no line or it is
  // silent; adds kSampleNoDataReady to status for a tick in place of a silent line.
  bool wait_trigger(std::int64_t& t_ns, std::uint32_t& status, const std::stop_token& stop);
  bool wait_tick(std::int64_t& t_ns, const std::stop_token& stop);
  bool wait_edge(std::int64_t& t_ns, const std::stop_token& stop);
  // Node k's edge for the epoch at t (the rules above), before its read: the edge, 0 while
  // its line is silent, -1 when it has no conversion near t (a slip).
  std::int64_t node_edge(std::size_t k, std::int64_t t_ns, std::int64_t period_ns);
  // After the read that started at `start`: an edge that came before it is the reading's.
  std::int64_t node_edge_after_read(std::size_t k, std::int64_t edge, std::int64_t start);

  std::vector<ChipNode> nodes_;
  ChipBackendOptions opt_;
  std::function<std::int64_t()> clock_;
  struct NodeLine {
    std::int64_t pending = 0;    // an edge taken from the line but not yet attributed
    std::int64_t last_edge = 0;  // when the line's last edge was (its clock)
    bool silent = false;         // no edge for drdy_timeout
  };
  std::vector<NodeLine> lines_;       // per node, for those with their own line
  std::atomic<int> silent_nodes_{0};  // how many lines are silent, for degraded()
  BackendCounters counters_;
  std::array<float, kMaxChannels> temperature_ = no_temperatures();  // per node, backend thread
  std::unique_ptr<std::atomic<float>[]> temperature_shared_;         // the same, for temperatures()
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
  LogLimiter node_log_{4, 10'000'000'000};   // the chips' own lines: their transitions
};

}  // namespace hal
