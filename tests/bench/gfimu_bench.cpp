// gfimu-bench: the cost of one UKF step, a calibration and a replay.
//   BM_UkfStep          one predict + update, N = 12 (fixed-size path), the paper's model
//   BM_UkfStepBaseline  the same step by a straightforward fixed-size Eigen UKF
//                       (baseline_ukf.hpp: 19 sigma points through f and h in y-space)
//   BM_UkfStepGfimu     the same step with gfimu's default model (trapezoid, rotating a_B, adaptive noise,
//                       the 12-state linear_accel filter Ukf<12, 12>)
//   BM_UkfStepGfimu9    the same without linear_accel (9 states, Ukf<12>)
//   BM_UkfStepN         one Estimator step (default model) for N = 12, 15, 24, 48
//   BM_UkfStepDelays    BM_UkfStepN/12 with every Sensor::delay 0 (/0) or node k read
//                       k*333 us late (/1: nine of the twelve sensors interpolated,
//                       estimation/aligner.hpp), the same motion; scripts/bench.sh holds
//                       their ratio to <= 1.10
//   BM_FixedLag         one FixedLagSmoother::push (smoother.hpp) at lag 5, 20, 100, 400
//                       (the records are the Estimator's, taken beforehand)
//   BM_Calibrate        eq. 7 over 2 min at 250 Hz (30k samples)
//   BM_LogParse         LogReader alone over the same log as BM_Replay (parse-only pass)
//   BM_Replay       gfimu-replay's job: CSV in, estimate CSV out, samples/s
//   BM_FormatEstimate   format_estimate(), the text of one estimate CSV row (the 10 exact
//                       columns, 21 of 10 digits, roll/pitch/yaw), as EstimateWriter writes it
//   BM_WriteShortest, BM_ToChars
//                       the shortest round-trip text of one double (base/shortest.hpp)
//                       against std::to_chars, on state-like values (1e-6 .. 1e3, either sign)
//   BM_FormatState      the daemon's STATE line (daemon/protocol.hpp), once per sample
//   BM_SocketFanout     W = 1, 4, 16 Unix stream socket pairs, one thread: one send() of a
//                       STATE line to each, one epoll_wait(), one recv() from each. The
//                       system calls of delivering one state to W socket watchers, with no
//                       wake-up and no scheduling: the floor under the daemon's socket
//                       latency (scripts/bench.sh reports the daemon's p99 against it)
#include "baseline_ukf.hpp"
#include "daemon/protocol.hpp"
#include "daemon/published.hpp"
#include "estimation/calibration.hpp"
#include "estimation/estimator.hpp"
#include "estimation/ukf.hpp"
#include "io/config.hpp"
#include "io/config_writer.hpp"
#include "io/log_csv.hpp"
#include "offline/offline.hpp"
#include "sim/sim.hpp"

#include <benchmark/benchmark.h>

#include <sys/epoll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <charconv>
#include <cmath>
#include <random>

using namespace gfimu;

namespace {

std::vector<Sensor> unit_with_nodes(int nodes) {
  const double L = 0.05;
  std::vector<Vec3> pos = {{L, 0, 0}, {-L / 2, L * 0.866, 0}, {-L / 2, -L * 0.866, 0}, {0, 0, L}};
  std::mt19937_64 rng(1);
  std::uniform_real_distribution<double> u(-L, L);
  while (static_cast<int>(pos.size()) < nodes) pos.push_back({u(rng), u(rng), u(rng)});
  std::vector<Sensor> out;
  for (const auto& r : pos) {
    for (int a = 0; a < 3; ++a) out.push_back({"S" + std::to_string(out.size() + 1), r, Vec3::Unit(a), 0.05});
  }
  return out;
}

struct Data {
  sim::Trajectory tr;
  std::vector<double> y;
};

Data simulate(const std::vector<Sensor>& unit, const std::string& motion, double seconds) {
  Data d;
  d.tr = sim::make_motion(motion, seconds, 250.0, 3);
  std::mt19937_64 rng(4);
  d.y = sim::measure(unit, d.tr, std::vector<double>(unit.size(), 0.0), rng);
  return d;
}

// BM_UkfStep and BM_UkfStepBaseline run the same model, the paper's eq. 4
// (paper_defaults()); BM_UkfStepGfimu is gfimu's default model (trapezoid, rotating a_B,
// adaptive noise, linear_accel: 12 states), whose predict is a full F P F^T.
template <int D = kXDim>
void ukf_step(benchmark::State& state, const FilterConfig& cfg) {
  const auto unit = unit_with_nodes(4);
  const Model model(unit);
  const Data d = simulate(unit, "table", 10.0);
  Ukf<12, D> ukf(model, cfg);
  ukf.init(Eigen::Map<const Ukf<12>::YVec>(d.y.data()));
  const size_t n = d.tr.t.size();
  size_t k = 0;
  for (auto _ : state) {
    k = (k + 1) % n;
    ukf.predict(0.004);
    ukf.update(Eigen::Map<const Ukf<12>::YVec>(&d.y[k * 12]));
    benchmark::DoNotOptimize(ukf.x().data());
  }
}
void BM_UkfStep(benchmark::State& state) { ukf_step(state, paper_defaults()); }
BENCHMARK(BM_UkfStep);
void BM_UkfStepGfimu(benchmark::State& state) { ukf_step<kFMaxDim>(state, FilterConfig{}); }
BENCHMARK(BM_UkfStepGfimu);
void BM_UkfStepGfimu9(benchmark::State& state) {
  FilterConfig cfg;
  cfg.linear_accel = false;
  ukf_step(state, cfg);
}
BENCHMARK(BM_UkfStepGfimu9);

void BM_UkfStepBaseline(benchmark::State& state) {
  const auto unit = unit_with_nodes(4);
  const Model model(unit);
  const Data d = simulate(unit, "table", 10.0);
  Ukf<12> init(model, paper_defaults());
  init.init(Eigen::Map<const Ukf<12>::YVec>(d.y.data()));
  bench::BaselineUkf ukf(model, paper_defaults());
  ukf.set(init.x(), init.P());
  const size_t n = d.tr.t.size();
  size_t k = 0;
  for (auto _ : state) {
    k = (k + 1) % n;
    ukf.predict(0.004);
    ukf.update(Eigen::Map<const Ukf<12>::YVec>(&d.y[k * 12]));
    benchmark::DoNotOptimize(ukf.x().data());
  }
}
BENCHMARK(BM_UkfStepBaseline);

// The Estimator's step (the default filter unless cfg) over a run of `unit` (table unless
// motion), t on a 250 Hz grid.
void estimator_steps(benchmark::State& state, const std::vector<Sensor>& unit, const FilterConfig& cfg = {},
                     const std::string& motion = "table") {
  const Model model(unit);
  const Data d = simulate(unit, motion, 10.0);
  auto est = make_estimator(model, cfg);
  const size_t n = d.tr.t.size();
  size_t k = 0;
  double t = 0;
  for (auto _ : state) {
    k = (k + 1) % n;
    t += 0.004;
    const State s = est->step(t, std::span<const double>(&d.y[k * unit.size()], unit.size()));
    benchmark::DoNotOptimize(s.x.data());
  }
}

void BM_UkfStepN(benchmark::State& state) {
  estimator_steps(state, unit_with_nodes(static_cast<int>(state.range(0)) / 3));
}
BENCHMARK(BM_UkfStepN)->Arg(12)->Arg(15)->Arg(24)->Arg(48);

void BM_UkfStepDelays(benchmark::State& state) {
  auto unit = unit_with_nodes(4);
  if (state.range(0) != 0) {
    for (size_t i = 0; i < unit.size(); ++i) unit[i].delay = static_cast<double>(i / 3) * 333e-6;
  }
  estimator_steps(state, unit);
}
BENCHMARK(BM_UkfStepDelays)->Arg(0)->Arg(1);

// Still periods (docs/filter.md): both features off (first argument 0), the default
// (1, zero_rate: the detector every sample, the zero-rate update while still) and offset
// tracking too (2); at rest (second argument 0: still every sample) or on the table (1).
void BM_UkfStepStill(benchmark::State& state) {
  FilterConfig cfg;
  cfg.zero_rate = state.range(0) >= 1;
  cfg.offset_tracking = state.range(0) >= 2;
  estimator_steps(state, unit_with_nodes(4), cfg, state.range(1) == 0 ? "static" : "table");
}
BENCHMARK(BM_UkfStepStill)->ArgsProduct({{0, 1, 2}, {0, 1}});

void BM_FixedLag(benchmark::State& state) {
  const auto unit = unit_with_nodes(4);
  const Model model(unit);
  const Data d = simulate(unit, "hand", 4.0);
  auto est = make_estimator(model, FilterConfig{});
  est->set_recording(true);
  std::vector<StepRecord> recs;
  for (size_t k = 0; k < d.tr.t.size(); ++k) {
    est->step(d.tr.t[k], std::span<const double>(&d.y[k * 12], 12));
    recs.push_back(est->record());
  }
  FixedLagSmoother fl(static_cast<int>(state.range(0)));
  size_t k = 0;
  for (auto _ : state) {
    k = k + 1 < recs.size() ? k + 1 : 1;  // record 0 starts a segment, once
    auto s = fl.push(recs[k]);
    benchmark::DoNotOptimize(s);
  }
}
BENCHMARK(BM_FixedLag)->Arg(5)->Arg(20)->Arg(100)->Arg(400);

void BM_Calibrate(benchmark::State& state) {
  const auto unit = unit_with_nodes(4);
  const Data d = simulate(unit, "calibration", 120.0);
  const auto n = static_cast<Eigen::Index>(d.tr.t.size());
  const Eigen::MatrixXd Y =
      Eigen::Map<const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(d.y.data(), n, 12);
  Eigen::MatrixXd Z(n, kZDim);
  for (Eigen::Index k = 0; k < n; ++k) {
    const auto j = static_cast<size_t>(k);
    Z.row(k) = z_of(d.tr.a[j], d.tr.w[j], d.tr.dw[j]).transpose();
  }
  for (auto _ : state) {
    const CalibrationResult r = calibrate(Y, Z, unit);
    benchmark::DoNotOptimize(r.A.data());
  }
  state.counters["samples"] = static_cast<double>(n);
}
BENCHMARK(BM_Calibrate)->Unit(benchmark::kMillisecond);

// A 60 s, 250 Hz table-motion log of the paper-like unit in a fresh temporary folder;
// the destructor removes the folder and what the benchmark wrote there.
struct TempLog {
  std::vector<Sensor> unit = unit_with_nodes(4);
  Data d = simulate(unit, "table", 60.0);
  std::vector<std::string> names;
  std::string base;
  TempLog() {
    char dir[] = "/tmp/gfimu-bench-XXXXXX";
    base = ::mkdtemp(dir);
    for (const auto& s : unit) names.push_back(s.name);
    LogWriter w(log(), names, false);
    for (size_t k = 0; k < d.tr.t.size(); ++k) w.row(d.tr.t[k], &d.y[k * 12]);
    w.commit();
  }
  ~TempLog() {
    ::unlink(log().c_str());
    ::unlink((base + "/est.csv").c_str());
    ::rmdir(base.c_str());
  }
  std::string log() const { return base + "/log.csv"; }
};

void BM_Replay(benchmark::State& state) {
  const TempLog tl;
  const Config cfg = parse_config(sensors_yaml(tl.unit), "bench.yaml");
  const Model model = build_model(cfg);
  for (auto _ : state) {
    ReplayStats st = replay_log(cfg, model, tl.log(), tl.base + "/est.csv");
    benchmark::DoNotOptimize(st.samples);
  }
  state.SetItemsProcessed(static_cast<int64_t>(state.iterations()) * static_cast<int64_t>(tl.d.tr.t.size()));
}
BENCHMARK(BM_Replay)->Unit(benchmark::kMillisecond);

void BM_LogParse(benchmark::State& state) {
  const TempLog tl;
  for (auto _ : state) {
    LogReader reader(tl.log(), tl.names);
    LogRow row;
    double sum = 0;
    while (reader.next(row)) sum += row.y[0];
    benchmark::DoNotOptimize(sum);
  }
  state.SetItemsProcessed(static_cast<int64_t>(state.iterations()) * static_cast<int64_t>(tl.d.tr.t.size()));
}
BENCHMARK(BM_LogParse)->Unit(benchmark::kMillisecond);

void BM_FormatEstimate(benchmark::State& state) {
  // The states of a replay (default model, the table motion), written again and again.
  const auto unit = unit_with_nodes(4);
  const Model model(unit);
  const Data d = simulate(unit, "table", 20.0);
  auto est = make_estimator(model, FilterConfig{});
  std::vector<State> states;
  for (size_t k = 0; k < d.tr.t.size() && states.size() < 4096; ++k)
    states.push_back(est->step(d.tr.t[k], std::span<const double>(&d.y[k * 12], 12)));
  char line[kEstimateRowMax];
  size_t chars = 0;
  for (auto _ : state) {
    for (const State& s : states) chars += static_cast<size_t>(format_estimate(line, s) - line);
    benchmark::DoNotOptimize(line);
  }
  benchmark::DoNotOptimize(chars);
  state.SetItemsProcessed(static_cast<int64_t>(state.iterations()) * static_cast<int64_t>(states.size()));
}
BENCHMARK(BM_FormatEstimate)->Unit(benchmark::kMicrosecond);

std::vector<double> state_like_values() {
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> lg(-6.0, 3.0);
  std::vector<double> v(4096);
  for (auto& x : v) x = std::pow(10.0, lg(rng)) * (rng() & 1 ? 1.0 : -1.0);
  return v;
}
template <typename Write>
void format_values(benchmark::State& state, Write write) {
  const std::vector<double> v = state_like_values();
  char buf[64];
  size_t chars = 0;
  for (auto _ : state) {
    for (double x : v) chars += static_cast<size_t>(write(buf, x) - buf);
    benchmark::DoNotOptimize(buf);
  }
  benchmark::DoNotOptimize(chars);
  state.SetItemsProcessed(static_cast<int64_t>(state.iterations()) * static_cast<int64_t>(v.size()));
}
void BM_WriteShortest(benchmark::State& state) { format_values(state, write_shortest); }
BENCHMARK(BM_WriteShortest);
void BM_ToChars(benchmark::State& state) {
  format_values(state, [](char* p, double x) { return std::to_chars(p, p + 32, x).ptr; });
}
BENCHMARK(BM_ToChars);

// A STATE with values like a replay's: full-precision doubles of mixed sign and size.
daemon::PublishedState published_state() {
  std::mt19937_64 rng(11);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  daemon::PublishedState p;
  p.index = p.seq = 123'456;
  p.t = 123.456;
  for (size_t i = 0; i < 9; ++i) p.x[i] = 10.0 * u(rng), p.sd[i] = 0.01 * (1.5 + u(rng));
  p.nis = 11.0 + u(rng);
  for (auto& c : p.sign_conf) c = 0.75 + 0.25 * u(rng);
  const double h = 0.5 * u(rng);
  p.q = {std::cos(h), 0.6 * std::sin(h), 0.0, 0.8 * std::sin(h)};
  p.yaw_std = 0.02;
  p.rx_ns = 1'234'567'890'123;
  p.pub_ns = p.rx_ns + 6'000;
  return p;
}

void BM_FormatState(benchmark::State& state) {
  const daemon::PublishedState p = published_state();
  std::string line;
  for (auto _ : state) {
    line.clear();
    daemon::format_state(line, p);
    benchmark::DoNotOptimize(line.data());
  }
  state.counters["bytes"] = static_cast<double>(line.size());
}
BENCHMARK(BM_FormatState);

void BM_SocketFanout(benchmark::State& state) {
  const auto w = static_cast<size_t>(state.range(0));
  std::string line;
  daemon::format_state(line, published_state());
  std::vector<std::array<int, 2>> pairs(w);
  const int ep = ::epoll_create1(EPOLL_CLOEXEC);
  for (size_t i = 0; i < w; ++i) {
    if (::socketpair(AF_UNIX, SOCK_STREAM | SOCK_NONBLOCK | SOCK_CLOEXEC, 0, pairs[i].data()) != 0 || ep < 0) {
      state.SkipWithError("socketpair/epoll failed");
      return;
    }
    epoll_event ev{};
    ev.events = EPOLLIN;
    ev.data.u64 = i;
    ::epoll_ctl(ep, EPOLL_CTL_ADD, pairs[i][1], &ev);
  }
  std::vector<epoll_event> evs(w);
  char buf[1 << 16];
  size_t got = 0;
  for (auto _ : state) {
    for (const auto& sp : pairs) ::send(sp[0], line.data(), line.size(), MSG_NOSIGNAL | MSG_DONTWAIT);
    const int n = ::epoll_wait(ep, evs.data(), static_cast<int>(w), 0);
    for (int e = 0; e < n; ++e) {
      const ssize_t r = ::recv(pairs[evs[static_cast<size_t>(e)].data.u64][1], buf, sizeof buf, 0);
      got += r > 0 ? static_cast<size_t>(r) : 0;
    }
  }
  if (got != state.iterations() * w * line.size()) state.SkipWithError("a copy did not arrive whole");
  for (const auto& sp : pairs) ::close(sp[0]), ::close(sp[1]);
  ::close(ep);
  state.SetItemsProcessed(static_cast<int64_t>(state.iterations()) * static_cast<int64_t>(w));  // copies delivered
}
BENCHMARK(BM_SocketFanout)->Arg(1)->Arg(4)->Arg(16)->Unit(benchmark::kMicrosecond);

}  // namespace

BENCHMARK_MAIN();
