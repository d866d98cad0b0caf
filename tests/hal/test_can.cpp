// CAN: DBC-style signal decoding, epoch assembly with missing and late nodes, candump
// parsing (with line numbers), and the SocketCAN backend over a socketpair.
#include "bounded_next.hpp"
#include "hal/can/can_backend.hpp"
#include "hal/can/can_frame.hpp"
#include "hal/can/epoch_assembler.hpp"
#include "hal/candump/candump.hpp"

#include <catch2/catch.hpp>

#include <spdlog/sinks/ostream_sink.h>
#include <spdlog/spdlog.h>

#include <linux/can.h>
#include <linux/can/error.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <cstring>
#include <deque>
#include <fstream>
#include <map>
#include <mutex>
#include <sstream>
#include <system_error>
#include <thread>
#include <utility>

using namespace hal;

TEST_CASE("signals decode as DBC defines them, Intel and Motorola", "[hal][can]") {
  const std::uint8_t d[8] = {0x34, 0x12, 0xFE, 0xFF, 0x80, 0x00, 0xAB, 0xCD};
  CanSignal le{0, 16, true, false, 1.0, 0.0};
  REQUIRE(decode(le, d) == 0x1234);
  CanSignal le_neg{16, 16, true, true, 0.5, 1.0};  // 0xFFFE = -2 -> -2 * 0.5 + 1
  REQUIRE(decode(le_neg, d) == 0.0);
  // Motorola: start is the MSB; bit 7 of byte 6 onwards, 16 bits: 0xABCD.
  CanSignal be{55, 16, false, false, 1.0, 0.0};
  REQUIRE(decode(be, d) == 0xABCD);
  CanSignal be12{39, 12, false, true, 1.0, 0.0};  // byte 4 = 0x80, then the top nibble of byte 5
  REQUIRE(decode(be12, d) == -2048);
  CanSignal nibble{4, 4, true, false, 1.0, 0.0};
  REQUIRE(decode(nibble, d) == 3);

  SECTION("encode is the inverse") {
    for (const CanSignal& s : {le, le_neg, be, be12, nibble, CanSignal{3, 20, false, true, 0.001, -2.0}}) {
      std::uint8_t buf[8] = {};
      const double v = s.is_signed ? -0.5 * s.scale * 100 + s.offset : 9 * s.scale + s.offset;
      encode(s, v, buf);
      REQUIRE(decode(s, buf) == Approx(v).margin(1e-12));
    }
  }
  SECTION("a signal that does not fit is refused") {
    REQUIRE_THROWS_WITH(validate(CanSignal{60, 8, true, false, 1, 0}), Catch::Contains("does not fit"));
    REQUIRE_THROWS_WITH(validate(CanSignal{0, 16, true, false, 0, 0}), Catch::Contains("scale"));
  }
}

namespace {
// Three nodes, two channels each: node k carries sensors 2k and 2k+1 as int16 * 0.001.
std::vector<CanNode> nodes(bool counter) {
  std::vector<CanNode> out;
  for (std::uint32_t k = 0; k < 3; ++k) {
    CanNode n;
    n.id = 0x181 + k;
    for (int c = 0; c < 2; ++c) {
      n.channels.push_back({static_cast<int>(2 * k) + c, c == 1 ? -1.0 : 1.0,
                            CanSignal{16 * c, 16, true, true, 0.001, 0}});
    }
    if (counter) n.counter = CanSignal{48, 8, true, false, 1, 0};
    out.push_back(n);
  }
  return out;
}

CanFrame frame(std::uint32_t id, double a, double b, int counter = -1) {
  CanFrame f;
  f.id = id;
  f.dlc = 8;
  encode(CanSignal{0, 16, true, true, 0.001, 0}, a, f.data.data());
  encode(CanSignal{16, 16, true, true, 0.001, 0}, b, f.data.data());
  if (counter >= 0) f.data[6] = static_cast<std::uint8_t>(counter);
  return f;
}
}  // namespace

TEST_CASE("wide signed signals sign-extend without overflow (fuzz-can_frame regression)", "[hal][can][fuzz]") {
  std::uint8_t d[8] = {0, 0, 0, 0, 0, 0, 0, 0x40};  // bit 62 set
  CanSignal s{0, 63, true, true, 1.0, 0.0};
  REQUIRE(decode(s, d) == -std::ldexp(1.0, 62));  // -2^62: the sign bit of a 63-bit value
  d[7] = 0x3F;
  d[0] = 0x01;
  REQUIRE(decode(s, d) == static_cast<double>((std::uint64_t{63} << 56) + 1));  // positive: bit 62 clear
  CanSignal full{0, 64, true, true, 1.0, 0.0};
  std::uint8_t ones[8] = {0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF};
  REQUIRE(decode(full, ones) == -1.0);
  REQUIRE(decode(s, ones) == -1.0);
}

TEST_CASE("epoch assembly by SYNC counter: complete, missing node, late node", "[hal][can][epoch]") {
  EpochAssembler a(nodes(true), 6, 10'000'000);
  REQUIRE(a.feed(frame(0x181, 1, 2, 7), 1000) == nullptr);
  REQUIRE(a.feed(frame(0x182, 3, 4, 7), 1100) == nullptr);
  const Epoch* e = a.feed(frame(0x183, 5, 6, 7), 1200);
  REQUIRE(e != nullptr);
  REQUIRE(e->counter == 7);
  REQUIRE(e->t_ns == 1000);
  REQUIRE(e->y == std::vector<double>{1, -2, 3, -4, 5, -6});
  // Each node's channels are timed by its own frame, after the epoch's first.
  std::array<double, kMaxChannels> offset{};
  a.offsets(*e, offset);
  CHECK(offset[0] == 0.0);
  CHECK(offset[1] == 0.0);
  CHECK(offset[2] == Approx(100e-9));
  CHECK(offset[3] == Approx(100e-9));
  CHECK(offset[5] == Approx(200e-9));
  const auto info = a.node_info();
  REQUIRE(info.size() == 3);
  CHECK(info[1].name == "0x182");
  CHECK(info[1].channels == std::vector<int>{2, 3});

  SECTION("a missing node drops the epoch when the next counter starts") {
    REQUIRE(a.feed(frame(0x181, 1, 1, 8), 2000) == nullptr);
    REQUIRE(a.feed(frame(0x183, 1, 1, 8), 2100) == nullptr);  // 0x182 never answers for 8
    REQUIRE(a.feed(frame(0x181, 9, 9, 9), 3000) == nullptr);
    REQUIRE(a.dropped() == 1);
    REQUIRE(a.missing_nodes() == 1);
    REQUIRE(a.feed(frame(0x182, 9, 9, 9), 3100) == nullptr);
    const Epoch* f = a.feed(frame(0x183, 9, 9, 9), 3200);
    REQUIRE(f != nullptr);
    REQUIRE(f->y == std::vector<double>{9, -9, 9, -9, 9, -9});  // nothing stale from epoch 8
  }
  SECTION("a node that answers after the timeout does not complete the stale epoch") {
    REQUIRE(a.feed(frame(0x181, 1, 1, 8), 2000) == nullptr);
    REQUIRE(a.feed(frame(0x182, 1, 1, 8), 2100) == nullptr);
    a.expire(2000 + 20'000'000);
    REQUIRE(a.dropped() == 1);
    REQUIRE(a.feed(frame(0x183, 1, 1, 8), 2000 + 21'000'000) == nullptr);  // late: starts a new, incomplete epoch
  }
  SECTION("unknown ids are ignored and counted") {
    REQUIRE(a.feed(frame(0x555, 1, 1, 8), 2000) == nullptr);
    REQUIRE(a.unknown_frames() == 1);
  }
}

TEST_CASE("epoch assembly without counters: a node heard twice closes an incomplete epoch", "[hal][can][epoch]") {
  EpochAssembler a(nodes(false), 6, 10'000'000);
  REQUIRE(a.feed(frame(0x181, 1, 1), 0) == nullptr);
  REQUIRE(a.feed(frame(0x182, 1, 1), 10) == nullptr);
  REQUIRE(a.feed(frame(0x181, 2, 2), 20) == nullptr);  // 0x183 missed this round
  REQUIRE(a.dropped() == 1);
  REQUIRE(a.feed(frame(0x182, 2, 2), 30) == nullptr);
  REQUIRE(a.feed(frame(0x183, 2, 2), 40) != nullptr);
  REQUIRE_THROWS(EpochAssembler(
      [] {
        auto n = nodes(true);
        n[1].counter.reset();
        return n;
      }(),
      6, 1));
}

TEST_CASE("candump lines parse, and malformed lines name the file and line", "[hal][candump]") {
  const auto r = parse_candump_line("(1436509052.249713) can0 123#DEADBEEF", "x.log", 1);
  REQUIRE(r.t == Approx(1436509052.249713));
  REQUIRE(r.iface == "can0");
  REQUIRE(r.frame.id == 0x123);
  REQUIRE_FALSE(r.frame.extended);
  REQUIRE(r.frame.dlc == 4);
  REQUIRE(r.frame.data[0] == 0xDE);
  REQUIRE(r.frame.data[3] == 0xEF);
  const auto x = parse_candump_line("(0.5) vcan0 12345678#", "x.log", 2);
  REQUIRE(x.frame.extended);
  REQUIRE(x.frame.id == 0x12345678);
  REQUIRE(x.frame.dlc == 0);
  REQUIRE(parse_candump_line("(1.0) can0 20000040#0000000000000000", "x.log", 3).frame.error);
  REQUIRE(parse_candump_line("(1.0) can0 123#R", "x.log", 4).frame.rtr);
  for (const auto& [line, why] :
       std::vector<std::pair<std::string, std::string>>{{"1436509052.249713 can0 123#00", "expected '(timestamp)"},
                                                        {"(14365x) can0 123#00", "bad timestamp"},
                                                        {"(1.0) can0 123DEAD", "missing '#'"},
                                                        {"(1.0) can0 1234#00", "3 or 8 hex digits"},
                                                        {"(1.0) can0 12G#00", "not hexadecimal"},
                                                        {"(1.0) can0 123#ABC", "odd number"},
                                                        {"(1.0) can0 123#000000000000000000", "more than 8"},
                                                        {"(1.0) can0 123##1DEAD", "CAN FD"},
                                                        {"(1.0) can0", "missing 'id#data'"}}) {
    INFO(line);
    REQUIRE_THROWS_WITH(parse_candump_line(line, "bad.log", 17),
                        Catch::StartsWith("bad.log:17: ") && Catch::Contains(why));
  }
}

TEST_CASE("the candump backend replays a log through the epoch assembler", "[hal][candump]") {
  char path[] = "/tmp/gfimu-candump-XXXXXX";
  const int fd = ::mkstemp(path);
  ::close(fd);
  {
    std::ofstream f(path);
    f << "# recorded with candump -l\n";
    for (int k = 0; k < 3; ++k) {
      for (std::uint32_t n = 0; n < 3; ++n) {
        char buf[128];
        const CanFrame fr = frame(0x181 + n, k + 0.1 * n, -k, k);
        std::snprintf(buf, sizeof buf, "(%d.%06d) can0 %03X#", 100 + k, 1000 * static_cast<int>(n), fr.id);
        f << buf;
        for (int b = 0; b < 8; ++b) {
          std::snprintf(buf, sizeof buf, "%02X", fr.data[static_cast<size_t>(b)]);
          f << buf;
        }
        f << "\n";
      }
    }
    f << "(103.000000) can0 20000004#0000000000000000\n";  // an error frame
    f << "(103.5) can0 181#zz\n";
  }
  CandumpBackend b(CandumpOptions{path, 0.0, false}, EpochAssembler(nodes(true), 6, 10'000'000), 6);
  CHECK(b.time_base() == TimeBase::kLog);  // the log's timestamps
  std::stop_source stop;
  Sample s;
  for (int k = 0; k < 3; ++k) {
    REQUIRE(b.next(s, stop.get_token()) == NextResult::kSample);
    REQUIRE(s.t == Approx(100 + k));
    REQUIRE(s.y[0] == Approx(k).margin(1e-3));
    REQUIRE(s.y[4] == Approx(k + 0.2).margin(1e-3));
    REQUIRE(s.y[5] == Approx(k).margin(1e-3));  // -(-k)
    // The nodes' frames came 1 ms apart: their readings are timed so.
    CHECK(s.offset[1] == 0.0);
    CHECK(s.offset[2] == Approx(1e-3).margin(1e-9));
    CHECK(s.offset[5] == Approx(2e-3).margin(1e-9));
  }
  CHECK(b.nodes().size() == 3);
  REQUIRE_THROWS_WITH(b.next(s, stop.get_token()), Catch::Contains(std::string(path) + ":12: "));
  ::unlink(path);
}

TEST_CASE("the SocketCAN backend sends SYNC and assembles the nodes' answers (socketpair)", "[hal][can]") {
  int sv[2];
  REQUIRE(::socketpair(AF_UNIX, SOCK_SEQPACKET, 0, sv) == 0);
  auto sock = std::make_unique<CanSocket>(gfimu::Fd(sv[0]), "pair0");
  CanBackend backend(std::move(sock), EpochAssembler(nodes(true), 6, 50'000'000), 6, CanSyncOptions{0x80, false, 200});
  // The node side: answers each SYNC with the three nodes' frames carrying its counter.
  std::jthread nodes_thread([fd = sv[1]](std::stop_token st) {
    while (!st.stop_requested()) {
      can_frame sync;
      const ssize_t n = ::recv(fd, &sync, sizeof sync, MSG_DONTWAIT);
      if (n != sizeof sync) {
        std::this_thread::sleep_for(std::chrono::microseconds(200));
        continue;
      }
      if (sync.can_id != 0x80 || sync.can_dlc != 1) continue;
      const int counter = sync.data[0];
      for (std::uint32_t k = 0; k < 3; ++k) {
        const CanFrame f = frame(0x181 + k, counter, k, counter);
        can_frame cf;
        std::memset(&cf, 0, sizeof cf);
        cf.can_id = f.id;
        cf.can_dlc = 8;
        std::memcpy(cf.data, f.data.data(), 8);
        ::send(fd, &cf, sizeof cf, 0);
      }
    }
  });
  // An error frame (bus-off) first: counted, logged, and not taken for data.
  can_frame err;
  std::memset(&err, 0, sizeof err);
  err.can_id = CAN_ERR_FLAG | CAN_ERR_BUSOFF;
  err.can_dlc = 8;
  REQUIRE(::send(sv[1], &err, sizeof err, 0) == sizeof err);
  std::stop_source stop;
  Sample s;
  for (int k = 1; k <= 5; ++k) {
    REQUIRE(backend.next(s, stop.get_token()) == NextResult::kSample);
    REQUIRE(s.y[0] == Approx(k).margin(1e-3));  // the counter runs 1, 2, 3, ...
    REQUIRE(s.y[3] == Approx(-1).margin(1e-3));
    // The nodes answer in order: each frame received after the one before.
    CHECK(s.offset[0] == 0.0);
    CHECK(s.offset[2] >= 0.0);
    CHECK(s.offset[4] >= s.offset[2]);
    CHECK(s.offset[4] < 0.05);
  }
  CHECK(backend.nodes()[2].name == "0x183");
  // t is on CLOCK_REALTIME (the frames' receive time; docs/protocol.md, "Clocks").
  CHECK(backend.time_base() == TimeBase::kRealtime);
  timespec now{};
  ::clock_gettime(CLOCK_REALTIME, &now);
  CHECK(std::abs(static_cast<double>(now.tv_sec) + static_cast<double>(now.tv_nsec) * 1e-9 - s.t) < 1.0);
  nodes_thread.request_stop();
  nodes_thread.join();
  ::close(sv[1]);
  std::map<std::string, std::uint64_t> c;
  for (const auto& [name, v] : backend.counters()) c[name] = v;
  REQUIRE(c["sync_sent"] >= 5);
  REQUIRE(c["epochs"] == 5);
  REQUIRE(c["error_frames"] == 1);
  REQUIRE(c["bus_off"] == 1);
  REQUIRE(c["sync_backoffs"] == 1);  // SYNC paused after the bus-off, resumed by the answers
}

// ---- hardware faults: candump logs without data, error-frame storms, links that go away ----

namespace {
std::string temp_file(const std::string& body) {
  char path[] = "/tmp/gfimu-candump-XXXXXX";
  const int fd = ::mkstemp(path);
  ::close(fd);
  std::ofstream(path) << body;
  return path;
}
}  // namespace

TEST_CASE("a looping candump log without one usable frame is an error naming the file, not a busy loop",
          "[hal][candump][fault]") {
  const auto [what, body] = GENERATE(table<std::string, std::string>({
      {"comments only", "# recorded with candump -l\n# nothing else\n"},
      {"unknown ids only", "(1.0) can0 555#0000000000000000\n(1.1) can0 556#00\n"},
      {"error frames only", "(1.0) can0 20000004#0000000000000000\n(1.1) can0 20000004#0000000000000000\n"},
      {"blank lines", "\n\n\n"},
  }));
  INFO(what);
  const std::string path = temp_file(body);
  for (const double speed : {0.0, 1.0}) {
    CandumpBackend b(CandumpOptions{path, speed, true}, EpochAssembler(nodes(true), 6, 10'000'000), 6);
    Sample s;
    const BoundedNext r = next_bounded(b, s, 2.0);
    CHECK(r.seconds < 1.0);
    REQUIRE_THAT(r.error, Catch::Contains(path) && Catch::Contains("no usable frame"));
  }
  // Without loop the end of such a file is the end of the backend, as for any log.
  CandumpBackend once(CandumpOptions{path, 0.0, false}, EpochAssembler(nodes(true), 6, 10'000'000), 6);
  Sample s;
  CHECK(next_bounded(once, s, 2.0).result == NextResult::kEnd);
  ::unlink(path.c_str());
}

namespace {
// Counts the lines gfimud's logger writes while it lives (the default spdlog logger is
// swapped for one writing to a string stream, and restored).
class LogCapture {
 public:
  LogCapture() : old_(spdlog::default_logger()) {
    auto sink = std::make_shared<spdlog::sinks::ostream_sink_mt>(out_);
    spdlog::set_default_logger(std::make_shared<spdlog::logger>("capture", sink));
    spdlog::set_level(spdlog::level::debug);
  }
  ~LogCapture() { spdlog::set_default_logger(old_); }
  LogCapture(const LogCapture&) = delete;
  LogCapture& operator=(const LogCapture&) = delete;
  std::size_t lines(spdlog::level::level_enum min_level = spdlog::level::info) {
    spdlog::default_logger()->flush();
    std::istringstream in(out_.str());
    std::size_t n = 0;
    for (std::string l; std::getline(in, l);) {
      for (int lv = min_level; lv <= spdlog::level::critical; ++lv) {
        const auto name = spdlog::level::to_string_view(static_cast<spdlog::level::level_enum>(lv));
        if (l.find(std::string("[") + std::string(name.data(), name.size()) + "]") != std::string::npos) {
          ++n;
          break;
        }
      }
    }
    return n;
  }
  std::string text() const { return out_.str(); }

 private:
  std::ostringstream out_;
  std::shared_ptr<spdlog::logger> old_;
};

void send_frame(int fd, std::uint32_t can_id, const std::uint8_t* data, std::uint8_t dlc) {
  can_frame cf;
  std::memset(&cf, 0, sizeof cf);
  cf.can_id = can_id;
  cf.can_dlc = dlc;
  if (data) std::memcpy(cf.data, data, dlc);
  REQUIRE(::send(fd, &cf, sizeof cf, 0) == sizeof cf);
}
}  // namespace

TEST_CASE("an error-frame storm is counted in full but logged at a bounded rate", "[hal][can][fault]") {
  int sv[2];
  REQUIRE(::socketpair(AF_UNIX, SOCK_SEQPACKET, 0, sv) == 0);
  int buf = 1 << 22;
  ::setsockopt(sv[0], SOL_SOCKET, SO_RCVBUF, &buf, sizeof buf);
  ::setsockopt(sv[1], SOL_SOCKET, SO_SNDBUF, &buf, sizeof buf);
  LogCapture log;
  CanBackend backend(std::make_unique<CanSocket>(gfimu::Fd(sv[0]), "pair0"), EpochAssembler(nodes(true), 6, 50'000'000),
                     6, std::nullopt);
  std::stop_source stop;
  Sample s;
  constexpr int kStorm = 2000;
  std::jthread storm([fd = sv[1]] {
    for (int k = 0; k < kStorm; ++k) {
      const std::uint32_t cls = (k % 2) ? CAN_ERR_PROT : CAN_ERR_CRTL;
      send_frame(fd, CAN_ERR_FLAG | cls, nullptr, 8);
      if (k % 100 == 99) send_frame(fd, CAN_ERR_FLAG | CAN_ERR_BUSOFF, nullptr, 8);
    }
    for (std::uint32_t n = 0; n < 3; ++n) {
      const CanFrame f = frame(0x181 + n, 1, 2, 7);
      send_frame(fd, f.id, f.data.data(), 8);
    }
  });
  REQUIRE(backend.next(s, stop.get_token()) == NextResult::kSample);
  storm.join();
  ::close(sv[1]);
  CHECK(backend_counter(backend, "error_frames") == kStorm + kStorm / 100);
  CHECK(backend_counter(backend, "bus_off") == kStorm / 100);
  INFO(log.text().substr(0, 2000));
  CHECK(log.lines() <= 12);  // a few lines, each saying how many frames it stands for
  CHECK_THAT(log.text(), Catch::Contains("not logged"));
}

namespace {
// A CAN link the test can take down (ENETDOWN: `ip link set down`) or unplug (ENODEV: the
// adapter gone, its sockets unbound), with sockets that behave as SocketCAN's raw sockets
// do then: the error is reported once, by the next receive or send; a socket on an
// interface that was down keeps its binding, one on an unplugged interface never receives
// again, and opening one while the interface is missing fails.
struct FakeLink {
  std::mutex m;
  bool up = true;
  bool present = true;
  int generation = 0;  // bumped by each unplug: older sockets are unbound
  std::deque<can_frame> frames;
  std::atomic<int> opened{0};
};

class FakeCanSocket final : public CanSocket {
 public:
  explicit FakeCanSocket(std::shared_ptr<FakeLink> link)
      : CanSocket(gfimu::Fd(), "fakecan0"), link_(std::move(link)), generation_(link_->generation), was_up_(link_->up) {
    if (!was_up_) pending_ = ENETDOWN;  // bound to a down interface: reported at once
    ++link_->opened;
  }
  bool receive(CanFrame& f, std::int64_t& t_ns, int timeout_ms) override {
    const auto until = std::chrono::steady_clock::now() + std::chrono::milliseconds(timeout_ms);
    for (;;) {
      {
        std::lock_guard<std::mutex> g(link_->m);
        if (link_->generation != generation_ && !unbound_) {
          unbound_ = true;  // NETDEV_UNREGISTER: ENODEV once, then nothing ever again
          pending_ = ENODEV;
        } else if (was_up_ && !link_->up) {
          pending_ = ENETDOWN;  // NETDEV_DOWN
        }
        was_up_ = link_->up;
        if (pending_) throw std::system_error(std::exchange(pending_, 0), std::generic_category(), "fakecan0: recvmsg");
        if (!unbound_ && link_->up && !link_->frames.empty()) {
          const can_frame cf = link_->frames.front();
          link_->frames.pop_front();
          f = CanFrame{};
          f.id = cf.can_id & CAN_SFF_MASK;
          f.dlc = cf.can_dlc;
          std::memcpy(f.data.data(), cf.data, 8);
          t_ns =
              std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::system_clock::now().time_since_epoch())
                  .count();
          return true;
        }
      }
      if (std::chrono::steady_clock::now() >= until) return false;
      std::this_thread::sleep_for(std::chrono::microseconds(200));
    }
  }
  void send(const CanFrame&) override {}

 private:
  std::shared_ptr<FakeLink> link_;
  int generation_;
  bool was_up_;
  bool unbound_ = false;
  int pending_ = 0;
};

// The nodes: while the link is up, one complete epoch (counter k) every 2 ms; frames sent
// while it is down are lost, as on a real bus.
std::jthread fake_nodes(std::shared_ptr<FakeLink> link) {
  return std::jthread([link](std::stop_token st) {
    for (int k = 1; !st.stop_requested(); k = k % 240 + 1) {
      {
        std::lock_guard<std::mutex> g(link->m);
        if (link->up && link->present && link->frames.size() < 300) {
          for (std::uint32_t n = 0; n < 3; ++n) {
            const CanFrame f = frame(0x181 + n, k, n, k);
            can_frame cf;
            std::memset(&cf, 0, sizeof cf);
            cf.can_id = f.id;
            cf.can_dlc = 8;
            std::memcpy(cf.data, f.data.data(), 8);
            link->frames.push_back(cf);
          }
        }
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(2));
    }
  });
}
}  // namespace

TEST_CASE("a CAN interface that goes down or is unplugged is re-opened with back-off, not a backend failure",
          "[hal][can][fault]") {
  auto link = std::make_shared<FakeLink>();
  CanReopen reopen = [link]() -> std::unique_ptr<CanSocket> {
    std::lock_guard<std::mutex> g(link->m);
    if (!link->present) throw std::system_error(ENODEV, std::generic_category(), "fakecan0: no such CAN interface");
    return std::make_unique<FakeCanSocket>(link);
  };
  CanBackend backend(std::make_unique<FakeCanSocket>(link), EpochAssembler(nodes(true), 6, 50'000'000), 6, std::nullopt,
                     reopen);
  auto nodes_thread = fake_nodes(link);
  Sample s;
  REQUIRE(next_bounded(backend, s, 2.0).result == NextResult::kSample);
  CHECK(backend.degraded().empty());
  auto set = [&](bool up, bool present, bool unplug) {
    std::lock_guard<std::mutex> g(link->m);
    link->up = up;
    link->present = present;
    if (unplug) ++link->generation;
    if (!up || !present) link->frames.clear();
  };

  SECTION("ip link set down, then up (ENETDOWN)") {
    set(false, true, false);
    const BoundedNext down = next_bounded(backend, s, 0.5);
    CHECK(down.error.empty());  // not a failure
    CHECK(down.result == NextResult::kStopped);
    CHECK(backend_counter(backend, "link_errors") >= 1);
    CHECK_THAT(backend.degraded(), Catch::Contains("fakecan0 down"));
    set(true, true, false);
  }
  SECTION("the adapter unplugged, then plugged in again (ENODEV)") {
    set(false, false, true);
    const BoundedNext gone = next_bounded(backend, s, 0.8);
    CHECK(gone.error.empty());
    CHECK(gone.result == NextResult::kStopped);
    CHECK(backend_counter(backend, "link_errors") == 1);  // reported once; re-opens fail meanwhile
    CHECK_THAT(backend.degraded(), Catch::Contains("fakecan0 gone"));
    set(true, true, false);
  }
  const BoundedNext back = next_bounded(backend, s, 5.0);
  INFO(back.error);
  REQUIRE(back.result == NextResult::kSample);
  CHECK(back.seconds < 3.0);  // the back-off stays short while the outage is short
  CHECK(backend_counter(backend, "reopens") >= 1);
  CHECK(backend.degraded().empty());
  // Frames flow on the re-opened socket: whole, fresh epochs.
  REQUIRE(next_bounded(backend, s, 2.0).result == NextResult::kSample);
  CHECK(s.y[3] == Approx(-1).margin(1e-3));
  nodes_thread.request_stop();
}

TEST_CASE("a forward jump in a paced candump log is skipped, flagged and counted", "[hal][candump][fault]") {
  std::string body;
  for (int k = 0; k < 3; ++k) {
    const double t = k < 2 ? 100.0 + 0.01 * k : 1e6 + 100.02;
    for (std::uint32_t n = 0; n < 3; ++n) {
      const CanFrame fr = frame(0x181 + n, k, 0, k);
      char buf[64];
      std::snprintf(buf, sizeof buf, "(%.6f) can0 %03X#", t, fr.id);
      body += buf;
      for (int b = 0; b < 8; ++b) {
        std::snprintf(buf, sizeof buf, "%02X", fr.data[static_cast<size_t>(b)]);
        body += buf;
      }
      body += "\n";
    }
  }
  const std::string path = temp_file(body);
  CandumpBackend b(CandumpOptions{path, 1.0, false, 2.0}, EpochAssembler(nodes(true), 6, 10'000'000), 6);
  Sample s;
  for (int k = 0; k < 2; ++k) REQUIRE(next_bounded(b, s, 2.0).result == NextResult::kSample);
  const BoundedNext jump = next_bounded(b, s, 3.0);
  REQUIRE(jump.result == NextResult::kSample);
  CHECK(jump.seconds < 1.0);
  CHECK(s.t == Approx(1e6 + 100.02));
  CHECK((s.status & kSampleGapSkipped) != 0);
  CHECK(backend_counter(b, "skipped_gaps") == 1);
  ::unlink(path.c_str());
}
