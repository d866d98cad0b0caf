// A register-level ADXL355 behind hal::Device, for unit tests (the datasheet register map
// of hal/chips/adxl355_registers.hpp). Each burst read starting at XDATA3 returns the next
// sample of `samples` (m/s^2, quantised to the configured range) and advances; FIFO_DATA
// pops whole samples. Faults can be injected: a bus error on the next read, a reset (the
// registers go back to their power-on values, as after a brown-out), a wrong ID, a chip
// that is unplugged (MISO floats: every byte reads `floating`, 0x00 or 0xFF, and writes
// are lost).
// Sampling instants: the chip converts at its ODR ticks, and what the SYNC register (0x2B)
// does to them is modelled (datasheet, "External synchronization and interpolation"):
//   EXT_SYNC 00: ticks of the chip's own oscillator, `ppm` off nominal and `phase_ns` after
//     it entered measurement mode, so chips drift against each other; with EXT_CLK the
//     ticks of the common external clock (SyncLines::clock_ppm), which do not drift;
//   EXT_SYNC 01 / 10: the ticks are the SBC's SYNC edges (SyncLines), common to all chips;
//     with 10 the data are interpolated to the edge and DRDY follows it by `drdy_delay_ns`.
// With a `signal`, a data read returns the signal at the chip's latest conversion, so a test
// can tell from the value when it was taken; DRDY edges (drdy_after) mark the conversions,
// where the chip has a data-ready output (Table 12). With a VirtualClock, every transfer
// advances it by its bytes' time on the bus.
#pragma once

#include "hal/chips/adxl355_registers.hpp"
#include "hal/device.hpp"
#include "hal/gpio/data_ready.hpp"

#include <time.h>

#include <array>
#include <cmath>
#include <cstdint>
#include <deque>
#include <functional>
#include <limits>
#include <memory>
#include <optional>
#include <system_error>
#include <vector>

// A clock for tests that run faster than real time: the emulated bus and data-ready lines
// advance it, the backend times its transfers with it.
struct VirtualClock {
  std::int64_t now = 1'000'000'000;
};

// The lines the SBC drives to every chip: SYNC (a pulse every `period_ns` from `t0_ns`)
// and the external clock (off nominal by clock_ppm, the same for all chips).
struct SyncLines {
  std::int64_t t0_ns = 0;
  std::int64_t period_ns = 1'000'000;
  double clock_ppm = 0.0;
};

inline constexpr std::int64_t kNever = std::numeric_limits<std::int64_t>::max();

class Adxl355Emulator final : public hal::Device {
 public:
  struct State {
    std::array<std::uint8_t, 0x30> regs{};
    std::vector<std::array<double, 3>> samples;
    size_t next = 0;
    int fail_reads = 0;                    // the next n register reads fail with EIO
    std::optional<std::uint8_t> floating;  // unplugged: every read gives this byte
    std::uint64_t reads = 0;
    std::uint64_t writes = 0;
    // Sampling instants (see the top of this file).
    double ppm = 0.0;                                       // the chip's oscillator, off nominal
    std::int64_t phase_ns = 0;                              // its first tick after entering measurement mode
    std::int64_t drdy_delay_ns = 0;                         // EXT_SYNC 10: SYNC to DRDY (Table 11)
    std::int64_t measuring_since = -1;                      // clock when it entered measurement mode (-1: standby)
    std::shared_ptr<SyncLines> sync;                        // the SBC's SYNC and clock lines (none: not wired)
    std::shared_ptr<VirtualClock> clock;                    // none: CLOCK_MONOTONIC
    std::int64_t byte_ns = 0;                               // bus time of one byte (with a VirtualClock)
    std::int64_t transfer_overhead_bytes = 1;               // command / address bytes of each transfer
    std::function<std::array<double, 3>(double t)> signal;  // m/s^2 at instant t (s); none: `samples`
    // TEMP2/TEMP1 (0x06-0x07): the 12-bit temperature code while TEMP_OFF is clear (0 with
    // it set, as after power-on); 1885 LSB = 25 degC, -9.05 LSB/degC (datasheet Table 1).
    // Each read that starts at TEMP2 takes the next code of temp_reads first (a sequence
    // that changes between bursts, as a torn or updating value does).
    std::uint16_t temp_raw = 1885;
    std::deque<std::uint16_t> temp_reads;
    std::uint64_t temp_bursts = 0;  // reads that started at TEMP2
  };

  explicit Adxl355Emulator(std::string name, std::shared_ptr<State> st = std::make_shared<State>())
      : name_(std::move(name)), st_(std::move(st)) {
    power_on();
  }
  std::shared_ptr<State> state() { return st_; }

  // Power-on register values (datasheet register map "Reset" column).
  void power_on() {
    auto& r = st_->regs;
    r.fill(0);
    r[0x00] = hal::adxl355::kDevIdAdValue;
    r[0x01] = hal::adxl355::kDevIdMstValue;
    r[0x02] = hal::adxl355::kPartIdValue;
    r[0x03] = 0x01;
    r[0x28] = 0x00;
    r[0x29] = 0x60;
    r[0x2C] = 0x81;
    r[0x2D] = 0x01;  // standby; TEMP_OFF clear (the datasheet's reset value)
    st_->measuring_since = -1;
  }

  double lsb() const {
    const int range = st_->regs[0x2C] & 0x03;
    return hal::adxl355::kUgPerLsb2g * 1e-6 * 9.80665 * static_cast<double>(1 << (range - 1));
  }

  static std::int64_t now(const State& st) {
    if (st.clock) return st.clock->now;
    timespec ts;
    ::clock_gettime(CLOCK_MONOTONIC, &ts);
    return static_cast<std::int64_t>(ts.tv_sec) * 1'000'000'000 + ts.tv_nsec;
  }
  static bool has_data_ready(const State& st) {
    const std::uint8_t sync = st.regs[0x2B];
    const unsigned ext_sync = sync & 0x03u;
    const bool ext_clk = (sync & 0x04u) != 0;
    // Table 12: DRDY pin with EXT_SYNC 00; INT2 with 10 and no EXT_CLK (INT_MAP[7:4] = 0).
    return ext_sync == 0 || (ext_sync == 2 && !ext_clk && (st.regs[0x2A] & 0xF0u) == 0);
  }
  // The conversion ticks: origin + n * period, n >= 0 (ns).
  static bool ticks(const State& st, double& origin, double& period) {
    if (st.measuring_since < 0) return false;
    const std::uint8_t sync = st.regs[0x2B];
    if ((sync & 0x03u) != 0) {
      if (!st.sync) return false;  // waits for a SYNC that never comes
      origin = static_cast<double>(st.sync->t0_ns);
      period = static_cast<double>(st.sync->period_ns);
      return true;
    }
    const double nominal = 1e9 * static_cast<double>(1 << (st.regs[0x28] & 0x0F)) / 4000.0;
    const double ppm = (sync & 0x04u) && st.sync ? st.sync->clock_ppm : st.ppm;
    origin = static_cast<double>(st.measuring_since + st.phase_ns);
    period = nominal / (1.0 + ppm * 1e-6);
    return true;
  }
  // The latest conversion at or before t (kNever: none yet).
  static std::int64_t conversion_at(const State& st, std::int64_t t) {
    double origin = 0, period = 0;
    if (!ticks(st, origin, period) || static_cast<double>(t) < origin) return kNever;
    // Half a nanosecond of slack: a tick is at or before the instant it was rounded to.
    const double n = std::floor((static_cast<double>(t) - origin + 0.5) / period);
    return std::llround(origin + n * period);
  }
  // The first data-ready edge after t (kNever: the chip has no data-ready output).
  static std::int64_t drdy_after(const State& st, std::int64_t t) {
    double origin = 0, period = 0;
    if (!has_data_ready(st) || !ticks(st, origin, period)) return kNever;
    const std::int64_t delay = (st.regs[0x2B] & 0x03u) == 2 ? st.drdy_delay_ns : 0;
    const double n = std::max(0.0, std::floor((static_cast<double>(t - delay) - origin) / period) + 1.0);
    std::int64_t e = std::llround(origin + n * period) + delay;
    if (e <= t) e = std::llround(origin + (n + 1.0) * period) + delay;
    return e;
  }

  const std::string& name() const override { return name_; }
  void transfer(std::span<const std::uint8_t>, std::span<std::uint8_t>) override {
    throw std::system_error(ENOTSUP, std::generic_category(), name_ + ": raw transfer");
  }
  void read_registers(std::uint8_t reg, std::span<std::uint8_t> out) override {
    ++st_->reads;
    const std::int64_t at = now(*st_);  // the data are latched as the transfer starts
    bus_time(out.size());
    if (st_->fail_reads > 0) {
      --st_->fail_reads;
      throw std::system_error(EIO, std::generic_category(), name_ + ": emulated bus error");
    }
    if (st_->floating) {  // nobody answers: the bus reads its idle level, no error
      for (auto& b : out) b = *st_->floating;
      return;
    }
    if (reg == 0x08 || reg == 0x11) {
      const bool fifo = reg == 0x11;
      std::array<double, 3> v{};
      if (st_->signal) {
        const std::int64_t c = conversion_at(*st_, at);
        if (c != kNever) v = st_->signal(static_cast<double>(c) * 1e-9);
      } else if (st_->next < st_->samples.size()) {
        v = st_->samples[st_->next];
      }
      ++st_->next;
      const bool standby = st_->regs[0x2D] & 0x01;
      for (int a = 0; a < 3; ++a) {
        const auto raw = standby ? 0 : static_cast<std::int32_t>(std::lround(v[static_cast<size_t>(a)] / lsb()));
        const auto u = static_cast<std::uint32_t>(raw) & 0xFFFFFu;
        out[static_cast<size_t>(3 * a)] = static_cast<std::uint8_t>(u >> 12);
        out[static_cast<size_t>(3 * a + 1)] = static_cast<std::uint8_t>(u >> 4);
        out[static_cast<size_t>(3 * a + 2)] =
            static_cast<std::uint8_t>((u & 0xF) << 4 | (fifo && a == 0 ? hal::adxl355::kFifoXMarker : 0));
      }
      return;
    }
    std::uint16_t temp = st_->temp_raw;
    if (reg == 0x06) {
      ++st_->temp_bursts;
      if (!st_->temp_reads.empty()) {
        temp = st_->temp_reads.front();
        st_->temp_reads.pop_front();
      }
    }
    if ((st_->regs[0x2D] & hal::adxl355::kPowerTempOff) != 0) temp = 0;
    if (reg == 0x05) {  // FIFO_ENTRIES: one pending sample (3 axis entries)
      out[0] = 3;
      return;
    }
    for (size_t i = 0; i < out.size(); ++i) {
      const size_t r = (reg + i) % st_->regs.size();
      // STATUS: DATA_RDY while measuring (as the kernel tier's SPI model); other bits 0.
      if (r == 0x06) {
        out[i] = static_cast<std::uint8_t>((temp >> 8) & 0x0F);
      } else if (r == 0x07) {
        out[i] = static_cast<std::uint8_t>(temp & 0xFF);
      } else {
        out[i] = r == 0x04 ? ((st_->regs[0x2D] & 0x01) ? 0x00 : hal::adxl355::kStatusDataRdy) : st_->regs[r];
      }
    }
  }
  void write_register(std::uint8_t reg, std::uint8_t value) override {
    ++st_->writes;
    bus_time(1);
    if (st_->floating) return;
    if (reg == 0x2F && value == hal::adxl355::kResetCode) {
      power_on();
      return;
    }
    if (reg == 0x2D) {
      const bool was_standby = (st_->regs[0x2D] & 0x01) != 0;
      if (was_standby && (value & 0x01) == 0) st_->measuring_since = now(*st_);
      if ((value & 0x01) != 0) st_->measuring_since = -1;
    }
    if (reg < st_->regs.size() && reg > 0x03) st_->regs[reg] = value;
  }

 private:
  void bus_time(std::size_t bytes) {
    if (st_->clock && st_->byte_ns > 0) {
      st_->clock->now +=
          static_cast<std::int64_t>(bytes + static_cast<std::size_t>(st_->transfer_overhead_bytes)) * st_->byte_ns;
    }
  }

  std::string name_;
  std::shared_ptr<State> st_;
};

// A data-ready line on a VirtualClock whose rising edges are next_after(t), the first edge
// after t: a chip's DRDY (Adxl355Emulator::drdy_after) or the SBC's SYNC line. wait() takes
// the edges up to now (the newest, the others counted as missed) or moves the clock on to
// the next one within the timeout, as a GPIO line's event queue behaves in real time.
class VirtualEdges final : public hal::DataReadyLine {
 public:
  VirtualEdges(std::shared_ptr<VirtualClock> clock, std::function<std::int64_t(std::int64_t)> next_after,
               std::string name)
      : clock_(std::move(clock)), next_after_(std::move(next_after)), name_(std::move(name)) {}
  bool wait(std::chrono::nanoseconds timeout, std::int64_t& ts) override {
    std::int64_t e = next_after_(last_);
    if (e <= clock_->now) {  // queued: keep the newest
      for (std::int64_t n; (n = next_after_(e)) <= clock_->now; e = n) ++missed_;
    } else if (e != kNever && e - clock_->now <= timeout.count()) {
      clock_->now = e;
    } else {
      clock_->now += timeout.count();
      return false;
    }
    last_ = ts = e;
    return true;
  }
  std::uint64_t missed() const override { return missed_; }
  const std::string& name() const override { return name_; }

 private:
  std::shared_ptr<VirtualClock> clock_;
  std::function<std::int64_t(std::int64_t)> next_after_;
  std::string name_;
  std::int64_t last_ = 0;
  std::uint64_t missed_ = 0;
};
