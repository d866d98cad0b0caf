#include "offline/offline.hpp"

#include "io/log_csv.hpp"

#include <pthread.h>
#include <time.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdio>
#include <deque>
#include <optional>
#include <thread>
#include <vector>

namespace gfimu {

namespace {

// Replay is pipelined over two threads (the estimator and its annotation cost about as
// much as parsing and formatting together): the calling thread parses rows into a ring of
// batches and formats the estimates that come back, a worker runs the estimator. Batches
// go around in order, counted by parsed >= estimated >= written, parsed - written <= kSlots.
constexpr size_t kBatchRows = 1024;
constexpr std::uint64_t kSlots = 8;
constexpr std::uint64_t kEndBit = 1ull << 63;  // in Pipeline::parsed: no more batches will come

double thread_cpu_s() {
  timespec ts{};
  ::clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}

struct Batch {
  size_t rows = 0;
  std::vector<double> t, y, offset, ref;  // offset: the log's delay_ columns, if it has them
  std::vector<State> out;
};

// --smooth: every State and reference row, and the smoother fed by the estimation thread.
struct Smoothing {
  std::deque<State> states;  // deques: no reallocation of what may be gigabytes
  std::deque<double> refs;
  RtsSmoother rts;
  std::optional<FixedLagSmoother> fixed;
  std::uint64_t count = 0;

  void add(const State& s, const StepRecord& r, const double* ref) {
    states.push_back(s);
    if (ref) refs.insert(refs.end(), ref, ref + 9);
    if (!fixed) {
      rts.add(r);
    } else if (const auto o = fixed->push(r)) {
      set(*o);
    }
  }
  void set(const SmoothedState& o) {
    State& s = states[o.seq];
    s.x = o.x;
    s.std = o.std;
    s.sign_conf = sign_confidence(s.x, s.std, 1.0);  // without filter.sign_std_scale, as smoothed rows always were
    ++count;
  }
};

struct Pipeline {
  std::array<Batch, kSlots> slots;
  std::atomic<std::uint64_t> parsed{0};  // batch count, | kEndBit at the end or on abort
  std::atomic<std::uint64_t> estimated{0};
};

}  // namespace

ReplayStats replay_log(const Config& cfg, const Model& model, const std::string& input, const std::string& output,
                       const ReplayOptions& opt) {
  LogReader reader(input, sensor_names(cfg));
  EstimateWriter writer(output);
  auto est = make_estimator(model, cfg.filter);
  const auto N = static_cast<size_t>(model.size());
  const double warmup = opt.warmup;
  ReplayStats st;
  st.has_ref = reader.has_ref();
  const bool delays = reader.has_delays();
  std::array<double, 9> sq{};
  // Smoothing: the worker keeps every State (and reference row) and feeds the smoother;
  // the rows are written once the whole log has been filtered.
  Smoothing sm;
  if (opt.smooth) {
    est->set_recording(true);
    if (opt.lag > 0.0) sm.fixed.emplace(opt.lag, FixedLagSmoother::max_lag_for(opt.lag));
  }
  // The sign confidence and the orientation are worked out in step(), on the estimation
  // thread: that evens out the two threads' work (docs/performance.md, "Offline replay").

  Pipeline pl;
  for (auto& b : pl.slots) {
    b.t.resize(kBatchRows);
    b.y.resize(kBatchRows * N);
    b.offset.resize(delays ? kBatchRows * N : 0);
    b.ref.resize(st.has_ref ? kBatchRows * 9 : 0);
    b.out.resize(kBatchRows);
  }
  // The estimation thread: step() never throws, so neither does this.
  const double io_cpu0 = thread_cpu_s();
  std::thread worker([&] {
    ::pthread_setname_np(::pthread_self(), "gfimu-estimate");
    double t0 = NAN;
    for (std::uint64_t k = 0;; ++k) {
      for (std::uint64_t p = pl.parsed.load(std::memory_order_acquire); (p & ~kEndBit) == k;
           p = pl.parsed.load(std::memory_order_acquire)) {
        if (p & kEndBit) {
          st.estimate_cpu_s = thread_cpu_s();
          return;
        }
        pl.parsed.wait(p, std::memory_order_acquire);
      }
      Batch& b = pl.slots[k % kSlots];
      for (size_t i = 0; i < b.rows; ++i) {
        const double t = b.t[i];
        // The measured offsets as the daemon passes hal::Sample::offset, so that a recording
        // gives the daemon's states.
        const std::span<const double> offset =
            delays ? std::span<const double>(&b.offset[i * N], N) : std::span<const double>();
        b.out[i] = est->step(t, std::span<const double>(&b.y[i * N], N), offset);
        if (std::isnan(t0)) t0 = t;
        if (st.has_ref && t >= t0 + warmup) {
          for (size_t j = 0; j < 9; ++j) {
            const double e = b.out[i].x(static_cast<Eigen::Index>(j)) - b.ref[i * 9 + j];
            sq[j] += e * e;
          }
          ++st.scored;
        }
        if (opt.smooth) sm.add(b.out[i], est->record(), st.has_ref ? &b.ref[i * 9] : nullptr);
      }
      st.samples += b.rows;
      pl.estimated.store(k + 1, std::memory_order_release);
      pl.estimated.notify_one();
    }
  });
  const auto stop_worker = [&] {
    pl.parsed.fetch_or(kEndBit, std::memory_order_release);
    pl.parsed.notify_one();
    worker.join();
  };

  try {
    LogRow row;
    std::uint64_t parsed = 0, written = 0;
    bool eof = false;
    for (;;) {
      const std::uint64_t done = pl.estimated.load(std::memory_order_acquire);
      if (written < done) {  // format what the estimator finished
        Batch& b = pl.slots[written % kSlots];
        if (!opt.smooth) {
          for (size_t i = 0; i < b.rows; ++i) writer.write(b.out[i]);
        }
        ++written;
        continue;
      }
      if (!eof && parsed - written < kSlots) {  // parse the next batch
        Batch& b = pl.slots[parsed % kSlots];
        b.rows = 0;
        while (b.rows < kBatchRows && reader.next(row)) {
          b.t[b.rows] = row.t;
          std::copy(row.y.begin(), row.y.end(), b.y.begin() + static_cast<std::ptrdiff_t>(b.rows * N));
          if (delays) {
            std::copy(row.offset.begin(), row.offset.end(), b.offset.begin() + static_cast<std::ptrdiff_t>(b.rows * N));
          }
          if (st.has_ref)
            std::copy(row.ref.begin(), row.ref.end(), b.ref.begin() + static_cast<std::ptrdiff_t>(b.rows * 9));
          ++b.rows;
        }
        eof = b.rows < kBatchRows;
        if (b.rows > 0) {
          pl.parsed.store(++parsed, std::memory_order_release);
          pl.parsed.notify_one();
        }
        continue;
      }
      if (eof && written == parsed) break;
      pl.estimated.wait(done, std::memory_order_acquire);
    }
    stop_worker();
    st.io_cpu_s = thread_cpu_s() - io_cpu0;
  } catch (...) {
    stop_worker();
    throw;
  }
  if (st.scored > 0) {
    for (size_t i = 0; i < 9; ++i) st.rms_filter[i] = std::sqrt(sq[i] / static_cast<double>(st.scored));
  }
  st.rms = st.rms_filter;
  if (opt.smooth) {
    // The smoothed states in the filter's rows: t, state and sd; p_sign follows them, the
    // flags, orientation and nis stay the filter's.
    if (!sm.fixed) {
      const std::vector<SmoothedState> s = sm.rts.smooth();
      for (const SmoothedState& x : s) sm.set(x);
    }
    std::array<double, 9> sq_s{};
    std::uint64_t scored = 0;
    for (size_t k = 0; k < sm.states.size(); ++k) {
      const State& s = sm.states[k];
      if (st.has_ref && s.t >= sm.states.front().t + warmup) {
        for (size_t j = 0; j < 9; ++j) {
          const double e = s.x(static_cast<Eigen::Index>(j)) - sm.refs[k * 9 + j];
          sq_s[j] += e * e;
        }
        ++scored;
      }
      writer.write(s);
    }
    st.smoothed = sm.count;
    if (scored > 0) {
      for (size_t i = 0; i < 9; ++i) st.rms[i] = std::sqrt(sq_s[i] / static_cast<double>(scored));
    }
  }
  writer.commit();
  st.health = est->health();
  return st;
}

CalibrationResult calibrate_log(const Config& cfg, const std::string& input) {
  const LogData d = read_log(input, sensor_names(cfg), true);
  Eigen::MatrixXd Z(d.ref.rows(), kZDim);
  for (Eigen::Index k = 0; k < d.ref.rows(); ++k) {
    const Vec3 a = d.ref.row(k).segment<3>(0).transpose();
    const Vec3 w = d.ref.row(k).segment<3>(3).transpose();
    const Vec3 dw = d.ref.row(k).segment<3>(6).transpose();
    Z.row(k) = z_of(a, w, dw).transpose();  // eq. 2 from the reference state
  }
  try {
    return calibrate(d.Y, Z, cfg.sensors);
  } catch (const CalibrationError& e) {
    throw CalibrationError(input + ": " + e.what());
  }
}

StaticCalibration calibrate_static_log(const Config& cfg, const std::string& input, const StaticOptions& opt) {
  const LogData d = read_log(input, sensor_names(cfg), false);
  try {
    return calibrate_static(d.t, d.Y, cfg.sensors, opt);
  } catch (const CalibrationError& e) {
    throw CalibrationError(input + ": " + e.what());
  }
}

GyroCalibration calibrate_gyro_log(const Config& cfg, const std::string& input, const std::string& gyro,
                                   const GyroOptions& opt) {
  const LogData d = read_log(input, sensor_names(cfg), false);
  // The gyro's CSV has the log format with wx, wy, wz as its columns.
  const LogData g = read_log(gyro, {"wx", "wy", "wz"}, false);
  std::vector<Vec3> w(g.t.size());
  for (size_t k = 0; k < w.size(); ++k) w[k] = g.Y.row(static_cast<Eigen::Index>(k)).transpose();
  try {
    return calibrate_gyro(d.t, d.Y, g.t, w, cfg.sensors, opt);
  } catch (const CalibrationError& e) {
    throw CalibrationError(input + " with " + gyro + ": " + e.what());
  }
}

CalibrationVerdict calibration_verdict(const Config& cfg, const std::string& log, bool gyro) {
  CalibrationVerdict v;
  char buf[320];
  const LogData d = read_log(log, sensor_names(cfg), false);
  const double seconds = d.t.size() > 1 ? d.t.back() - d.t.front() : 0.0;
  try {
    if (!gyro) {
      const StaticCalibration sc = calibrate_static(d.t, d.Y, cfg.sensors);
      double worst = 0.0;  // residual over noise, the worst sensor
      for (size_t i = 0; i < cfg.sensors.size(); ++i) {
        const double noise = cfg.sensors[i].noise_std > 0 ? cfg.sensors[i].noise_std : 1.0;
        worst = std::max(worst, sc.result.residual_rms(static_cast<Eigen::Index>(i)) / noise);
      }
      std::snprintf(buf, sizeof buf,
                    "%zu poses found (%d still parts) in %.1f s; spread of their directions %.3f (12 poses over "
                    "the sphere give about 0.58); worst residual %.2f x the sensor's noise\n",
                    sc.poses.size(), sc.still_parts, seconds, sc.min_singular, worst);
      v.text = buf;
      v.usable = true;
      v.good = sc.poses.size() >= 12 && sc.min_singular >= 0.35 && worst < 2.0;
    } else {
      // z from the plan's eq. 3: what the gyro will give, up to the plan's errors.
      const Model plan(cfg.sensors);
      Eigen::MatrixXd Z(d.Y.rows(), kZDim);
      double peak = 0.0;
      for (Eigen::Index k = 0; k < d.Y.rows(); ++k) {
        const ZVec z = plan.direct(d.Y.row(k).transpose());
        Z.row(k) = z.transpose();
        peak = std::max(peak, std::sqrt(std::max(0.0, z(kZSq) + z(kZSq + 1) + z(kZSq + 2))));
      }
      const CalibrationResult fit = calibrate(d.Y, Z, cfg.sensors);
      // Degrees per second: a display for people.
      std::snprintf(buf, sizeof buf,
                    "%.1f s of motion, peak rate %.0f deg/s; condition of [Z 1] %.3g (eq. 7, z from the plan)\n",
                    seconds, peak * 57.29577951308232, fit.condition);
      v.text = buf;
      v.usable = true;
      v.good = seconds >= 110.0 && fit.condition < 1e3;
    }
  } catch (const CalibrationError& e) {
    v.text += std::string(e.what()) + "\n";
  }
  v.text += v.good     ? "verdict: good\n"
            : v.usable ? "verdict: usable, but record again for a better calibration\n"
                       : "verdict: not usable: record again\n";
  return v;
}

bool log_has_reference(const Config& cfg, const std::string& input) {
  const LogReader reader(input, sensor_names(cfg));
  return reader.has_ref();
}

std::string calibration_report(const Config& cfg, const CalibrationResult& res) {
  constexpr double kRad2Deg = 57.29577951308232;
  std::string out;
  char buf[256];
  if (res.summary.empty()) {
    std::snprintf(buf, sizeof buf, "calibration: condition number of [Z 1] %.3g\n", res.condition);
    out += buf;
  } else {
    out += res.summary;
  }
  out +=
      "sensor   resid m/s^2  offset m/s^2  scale     axis (unit)                 position mm              "
      "  d_pos mm  d_axis deg\n";
  for (size_t i = 0; i < res.sensors.size(); ++i) {
    const auto& s = res.sensors[i];
    std::snprintf(buf, sizeof buf,
                  "%-8s %11.4f  %12.4f  %8.5f  [%7.4f %7.4f %7.4f]  [%7.2f %7.2f %7.2f]  %8.3f  %10.3f\n",
                  cfg.sensors[i].name.c_str(), s.residual_rms, s.offset, s.scale, s.axis.x(), s.axis.y(), s.axis.z(),
                  s.position.x() * 1e3, s.position.y() * 1e3, s.position.z() * 1e3, s.position_error * 1e3,
                  s.axis_error * kRad2Deg);
    out += buf;
  }
  return out;
}

}  // namespace gfimu
