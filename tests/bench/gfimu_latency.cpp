// gfimu-latency: the client side of scripts/bench.sh. Opens W full-rate watchers on a
// running gfimud, reads their STATE lines for a while and prints a table:
//   sample -> client latency (CLOCK_MONOTONIC at recv() minus the STATE's rx_mono, the
//   time the backend delivered the sample; same host, so the clocks are one), the part
//   spent in the daemon before publication (pub_mono - rx_mono), the CPU share of the
//   daemon's estimation thread (/proc/PID/task/TID/stat of the thread named
//   gfimu-estimate), the whole daemon's CPU and its RSS; per state, the latency of its
//   first and of its last copy (the fan-out), and this client's own CPU.
// One thread, epoll, non-blocking sockets. Each ready watcher gets one recv() and its
// arrival time before any line is parsed, so one watcher's parsing is not counted in the
// next one's latency (as with W separate clients). With --shm 1 each watcher is a
// daemon::ShmWatcher instead (the shared-memory ring; latency = now - its rx_ns).
// Errors: a message and exit status 1.
#include "daemon/client.hpp"

#include <sys/epoll.h>
#include <sys/resource.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <unistd.h>

#include <dirent.h>
#include <algorithm>
#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <ctime>
#include <fstream>
#include <limits>
#include <map>
#include <memory>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

namespace {

std::int64_t mono_ns() {
  timespec ts{};
  ::clock_gettime(CLOCK_MONOTONIC, &ts);
  return static_cast<std::int64_t>(ts.tv_sec) * 1'000'000'000 + ts.tv_nsec;
}

[[noreturn]] void die(const std::string& what) {
  std::fprintf(stderr, "gfimu-latency: %s\n", what.c_str());
  std::exit(1);
}

struct Watcher {
  std::unique_ptr<gfimu::daemon::ShmWatcher> shm;  // --shm 1
  int fd = -1;
  std::string buf;
  std::int64_t arrived_ns = 0;  // when the last recv() returned
  std::uint64_t first_seq = 0, last_seq = 0, received = 0;
};

// The value after "key": in a STATE line, as a double.
bool field(std::string_view line, std::string_view key, double& v) {
  const auto k = line.find(key);
  if (k == std::string_view::npos) return false;
  const char* b = line.data() + k + key.size();
  return std::from_chars(b, line.data() + line.size(), v).ec == std::errc();
}

// utime + stime (clock ticks) from a /proc .../stat file.
long long stat_ticks(const std::string& path) {
  std::ifstream f(path);
  std::string s((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
  const auto r = s.rfind(')');
  if (r == std::string::npos) die("cannot read " + path);
  std::vector<std::string> tok;
  size_t p = r + 2;
  while (p < s.size()) {
    const size_t q = s.find(' ', p);
    tok.push_back(s.substr(p, q - p));
    if (q == std::string::npos) break;
    p = q + 1;
  }
  if (tok.size() < 13) die("short " + path);
  return std::stoll(tok[11]) + std::stoll(tok[12]);  // fields 14 and 15 of proc(5)
}

// Time on the CPU in seconds from a /proc .../schedstat file (proc(5): the scheduler's
// sum_exec_runtime in ns). Exact, unlike the tick-sampled utime + stime of stat, which at
// 100 ticks/s can misattribute a thread that wakes once a millisecond. -1 if the kernel
// has no schedstat (CONFIG_SCHED_INFO off).
double schedstat_s(const std::string& path) {
  std::ifstream f(path);
  long long ns = -1;
  if (!(f >> ns)) return -1.0;
  return static_cast<double>(ns) * 1e-9;
}

std::string estimation_tid(int pid) {
  const std::string dir = "/proc/" + std::to_string(pid) + "/task";
  DIR* d = ::opendir(dir.c_str());
  if (!d) die("no process " + std::to_string(pid));
  std::string found;
  while (dirent* e = ::readdir(d)) {
    if (e->d_name[0] == '.') continue;
    std::ifstream c(dir + "/" + e->d_name + "/comm");
    std::string name;
    std::getline(c, name);
    if (name == "gfimu-estimate") found = e->d_name;
  }
  ::closedir(d);
  if (found.empty()) die("pid " + std::to_string(pid) + " has no thread named gfimu-estimate");
  return found;
}

double rss_mib(int pid) {
  std::ifstream f("/proc/" + std::to_string(pid) + "/status");
  for (std::string l; std::getline(f, l);) {
    if (l.rfind("VmRSS:", 0) == 0) return std::stod(l.substr(6)) / 1024.0;
  }
  return 0.0;
}

double pct(std::vector<double>& v, double p) {
  if (v.empty()) return 0.0;
  const auto k = static_cast<size_t>(p * static_cast<double>(v.size() - 1) + 0.5);
  std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(k), v.end());
  return v[k];
}

}  // namespace

int main(int argc, char** argv) {
  std::map<std::string, std::string> opt{{"watchers", "16"}, {"seconds", "10"}, {"warmup", "1"}};
  for (int i = 1; i + 1 < argc; i += 2) {
    if (std::strncmp(argv[i], "--", 2) != 0) die(std::string("unexpected argument ") + argv[i]);
    opt[argv[i] + 2] = argv[i + 1];
  }
  if (!opt.count("socket") || !opt.count("pid")) {
    std::fputs("usage: gfimu-latency --socket PATH --pid PID [--watchers 16] [--seconds 10] [--warmup 1] [--shm 1]\n",
               stderr);
    return 2;
  }
  // --shm 1: shared-memory watchers that share this thread's one wake-up (the first
  // watcher's fd() in epoll; on a wake every watcher reads its own mapping; the others'
  // eventfds are written too, but nobody waits on them). --shm 2: each watcher's fd() in
  // epoll, so each wake-up (its own eventfd) is taken per watcher.
  // --shm 3: no wake-up; the thread spins over the watchers' try_next() (a core of its own:
  // the publishing path without the scheduler).
  const int shm_mode = opt.count("shm") ? std::stoi(opt["shm"]) : 0;
  const bool use_shm = shm_mode != 0;
  const int pid = std::stoi(opt["pid"]);
  const int nw = std::stoi(opt["watchers"]);
  const double secs = std::stod(opt["seconds"]), warm = std::stod(opt["warmup"]);

  const int ep = ::epoll_create1(EPOLL_CLOEXEC);
  if (ep < 0) die(std::string("epoll: ") + std::strerror(errno));
  std::vector<Watcher> ws(static_cast<size_t>(nw));
  for (size_t i = 0; i < ws.size(); ++i) {
    auto& w = ws[i];
    if (use_shm) {
      // A shared-memory watcher: its own connection and SHM reply, its own epoll over its
      // own eventfd (what an application would put into its poll loop).
      try {
        w.shm = std::make_unique<gfimu::daemon::ShmWatcher>(opt["socket"], 5000);
      } catch (const std::exception& e) {
        die(e.what());
      }
      if (i == 0 || shm_mode == 2) {  // (mode 3 registers too; it never waits)
        epoll_event ev{};
        ev.events = EPOLLIN;
        ev.data.u64 = i;
        ::epoll_ctl(ep, EPOLL_CTL_ADD, w.shm->fd(), &ev);
      }
      continue;
    }
    w.fd = ::socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC | SOCK_NONBLOCK, 0);
    sockaddr_un a{};
    a.sun_family = AF_UNIX;
    std::snprintf(a.sun_path, sizeof a.sun_path, "%s", opt["socket"].c_str());
    if (::connect(w.fd, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0) {
      die(opt["socket"] + ": connect: " + std::strerror(errno));
    }
    const char watch[] = "{\"class\":\"WATCH\",\"enable\":true}\n";
    if (::send(w.fd, watch, sizeof watch - 1, MSG_NOSIGNAL) != static_cast<ssize_t>(sizeof watch - 1)) die("send");
    epoll_event ev{};
    ev.events = EPOLLIN;
    ev.data.u64 = i;
    ::epoll_ctl(ep, EPOLL_CTL_ADD, w.fd, &ev);
  }

  std::vector<double> lat, inner;
  // Room for a 1 kHz run, touched now: a page fault in the middle of a batch (about one
  // every 512 copies otherwise) would delay the copies after it and count as latency.
  const auto prefault = [](std::vector<double>& v, size_t n) {
    v.resize(n);
    v.clear();  // keeps the capacity and its pages
  };
  prefault(lat, static_cast<size_t>(secs * 1000 * nw * 1.2));
  prefault(inner, lat.capacity());
  bool measuring = false;
  const std::int64_t t_start = mono_ns();
  const std::int64_t t_measure = t_start + static_cast<std::int64_t>(warm * 1e9);
  const std::int64_t t_end = t_measure + static_cast<std::int64_t>(secs * 1e9);
  const std::string tid = estimation_tid(pid);
  const std::string est_stat = "/proc/" + std::to_string(pid) + "/task/" + tid + "/stat";
  const std::string proc_stat = "/proc/" + std::to_string(pid) + "/stat";
  const std::string est_sched = "/proc/" + std::to_string(pid) + "/task/" + tid + "/schedstat";
  long long est0 = 0, proc0 = 0;
  double est_run0 = 0.0;
  std::int64_t w0 = 0;
  // A shared-memory watcher's states: latency from the state's own rx_ns.
  gfimu::daemon::PublishedState shm_state;
  // Per state, the latency of its first and of its last copy among the watchers: the spread
  // between the two is the fan-out.
  // (+inf / -inf: no copy of that state yet.)
  std::vector<double> first_copy, last_copy;
  prefault(first_copy, static_cast<size_t>(secs * 1000 * 1.2) + 1000);
  prefault(last_copy, first_copy.capacity());
  constexpr double kInf = std::numeric_limits<double>::infinity();
  std::uint64_t seq0 = ~std::uint64_t{0};
  // One copy of state seq received by w while measuring: l = sample -> client, in = sample
  // -> published (s).
  const auto record = [&](Watcher& w, std::uint64_t seq, double l, double in) {
    lat.push_back(l);
    inner.push_back(in);
    if (w.received++ == 0) w.first_seq = seq;
    w.last_seq = seq;
    if (seq0 == ~std::uint64_t{0}) seq0 = seq;
    if (seq < seq0) return;
    const auto k = static_cast<size_t>(seq - seq0);
    if (k >= first_copy.size()) {
      first_copy.resize(k + 1, kInf);
      last_copy.resize(k + 1, -kInf);
    }
    first_copy[k] = std::min(first_copy[k], l);
    last_copy[k] = std::max(last_copy[k], l);
  };
  const auto record_shm = [&](Watcher& w) {
    const std::int64_t now = mono_ns();
    if (!measuring) return;
    record(w, shm_state.seq, static_cast<double>(now - shm_state.rx_ns) * 1e-9,
           static_cast<double>(shm_state.pub_ns - shm_state.rx_ns) * 1e-9);
  };
  const auto take_shm = [&](Watcher& w) {
    while (w.shm->try_next(shm_state)) record_shm(w);
  };
  char rbuf[1 << 16];
  epoll_event evs[64];
  std::vector<std::uint64_t> arrived;
  arrived.reserve(64);
  rusage ru0{};
  for (;;) {
    const std::int64_t now0 = mono_ns();
    if (!measuring && now0 >= t_measure) {
      measuring = true;
      est0 = stat_ticks(est_stat);
      est_run0 = schedstat_s(est_sched);
      proc0 = stat_ticks(proc_stat);
      w0 = now0;
      ::getrusage(RUSAGE_SELF, &ru0);
      for (auto& w : ws) w.received = 0, w.first_seq = 0;
    }
    if (now0 >= t_end) break;
    if (shm_mode == 3) {  // busy-polling: no wake-up at all, every watcher's ring in turn
      for (auto& w : ws) take_shm(w);
      continue;
    }
    const int n = ::epoll_wait(ep, evs, 64, 100);
    for (int e = 0; e < n; ++e) {
      auto& wk = ws[evs[e].data.u64];
      if (wk.shm) {
        try {
          if (shm_mode == 1) {
            for (auto& w : ws) take_shm(w);
          } else {
            take_shm(wk);
          }
          // next(p, 0) takes the pending wake-up (fd() stops being readable); a state that
          // came meanwhile is recorded, not lost.
          while (wk.shm->next(shm_state, 0)) record_shm(wk);
        } catch (const std::exception& ex) {
          die(ex.what());
        }
        continue;
      }
      // One recv() per readiness (level-triggered: what is left is reported again) and the
      // arrival time taken at once; the lines are parsed after the whole batch, so one
      // watcher's parsing does not count in the next watcher's latency.
      auto& w = wk;
      const ssize_t r = ::recv(w.fd, rbuf, sizeof rbuf, 0);
      if (r < 0 && (errno == EAGAIN || errno == EWOULDBLOCK || errno == EINTR)) continue;
      if (r <= 0) die("the daemon closed a watcher");
      w.arrived_ns = mono_ns();
      w.buf.append(rbuf, static_cast<size_t>(r));
      arrived.push_back(evs[e].data.u64);
    }
    for (const auto i : arrived) {
      auto& w = ws[i];
      size_t pos = 0;
      for (size_t nl; (nl = w.buf.find('\n', pos)) != std::string::npos; pos = nl + 1) {
        const std::string_view line(w.buf.data() + pos, nl - pos);
        double rx = 0, pub = 0, seq = 0;
        if (line.find("\"class\":\"STATE\"") == std::string_view::npos) continue;
        if (!field(line, "\"rx_mono\":", rx) || !field(line, "\"pub_mono\":", pub) || !field(line, "\"seq\":", seq)) {
          continue;
        }
        if (measuring)
          record(w, static_cast<std::uint64_t>(seq), static_cast<double>(w.arrived_ns) * 1e-9 - rx, pub - rx);
      }
      w.buf.erase(0, pos);
    }
    arrived.clear();
  }
  const double wall = static_cast<double>(mono_ns() - w0) * 1e-9;
  rusage ru1{};
  ::getrusage(RUSAGE_SELF, &ru1);
  const auto tv = [](const timeval& t) {
    return static_cast<double>(t.tv_sec) + static_cast<double>(t.tv_usec) * 1e-6;
  };
  const double client_cpu = tv(ru1.ru_utime) + tv(ru1.ru_stime) - tv(ru0.ru_utime) - tv(ru0.ru_stime);
  const auto drop_unset = [](std::vector<double>& v) {
    v.erase(std::remove_if(v.begin(), v.end(), [](double x) { return !std::isfinite(x); }), v.end());
  };
  drop_unset(first_copy);
  drop_unset(last_copy);
  const double tick = static_cast<double>(::sysconf(_SC_CLK_TCK));
  const double est_cpu = static_cast<double>(stat_ticks(est_stat) - est0) / tick;
  const double proc_cpu = static_cast<double>(stat_ticks(proc_stat) - proc0) / tick;
  const double est_run1 = schedstat_s(est_sched);
  std::uint64_t missing = 0, samples = 0;
  for (const auto& w : ws) {
    if (w.received == 0) continue;
    missing += (w.last_seq - w.first_seq + 1) - w.received;
    samples = std::max<std::uint64_t>(samples, w.last_seq - w.first_seq + 1);
  }
  const size_t nmsg = lat.size();
  const double p50 = pct(lat, 0.50) * 1e6, p99 = pct(lat, 0.99) * 1e6, mx = pct(lat, 1.0) * 1e6;
  const double i50 = pct(inner, 0.50) * 1e6, i99 = pct(inner, 0.99) * 1e6;
  std::printf("gfimud benchmark: %d full-rate %s watchers (C++ client, epoll), %.0f s after %.0f s warm-up, %ld CPUs\n",
              nw, use_shm ? "shared-memory" : "socket", secs, warm, ::sysconf(_SC_NPROCESSORS_ONLN));
  std::printf("| metric | value |\n|---|---|\n");
  std::printf("| samples published | %llu (%.0f /s) |\n", static_cast<unsigned long long>(samples),
              static_cast<double>(samples) / wall);
  std::printf("| STATE messages received | %zu (missing in sequence: %llu) |\n", nmsg,
              static_cast<unsigned long long>(missing));
  std::printf("| latency sample -> client p50 | %.0f us |\n", p50);
  std::printf("| latency sample -> client p99 | %.0f us |\n", p99);
  std::printf("| latency sample -> client max | %.0f us |\n", mx);
  std::printf("| first copy of each state p50 / p99 | %.0f / %.0f us |\n", pct(first_copy, 0.50) * 1e6,
              pct(first_copy, 0.99) * 1e6);
  std::printf("| last copy of each state p50 / p99 | %.0f / %.0f us |\n", pct(last_copy, 0.50) * 1e6,
              pct(last_copy, 0.99) * 1e6);
  std::printf("| sample -> published in the daemon p50 / p99 | %.1f / %.1f us |\n", i50, i99);
  if (est_run0 >= 0.0 && est_run1 >= 0.0) {
    const double run = est_run1 - est_run0;
    std::printf("| estimation thread CPU (schedstat, exact) | %.2f %% of one core (%.1f us/sample) |\n",
                100.0 * run / wall, samples ? run / static_cast<double>(samples) * 1e6 : 0.0);
  }
  std::printf("| estimation thread CPU (stat, tick-sampled) | %.2f %% of one core (%.1f us/sample) |\n",
              100.0 * est_cpu / wall, samples ? est_cpu / static_cast<double>(samples) * 1e6 : 0.0);
  std::printf("| daemon CPU, all threads | %.1f %% of one core (%.1f us/sample) |\n", 100.0 * proc_cpu / wall,
              samples ? proc_cpu / static_cast<double>(samples) * 1e6 : 0.0);
  std::printf("| daemon RSS | %.1f MiB |\n", rss_mib(pid));
  std::printf("| client CPU (this process, all watchers) | %.1f %% of one core (%.1f us/sample) |\n",
              100.0 * client_cpu / wall, samples ? client_cpu / static_cast<double>(samples) * 1e6 : 0.0);
  return 0;
}
