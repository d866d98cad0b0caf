// CAN: DBC-style signal decoding, epoch assembly with missing and late nodes, candump
// parsing (with line numbers), and the SocketCAN backend over a socketpair.
#include "hal/can/can_backend.hpp"
#include "hal/can/can_frame.hpp"
#include "hal/can/epoch_assembler.hpp"
#include "hal/candump/candump.hpp"

#include <catch2/catch.hpp>

#include <linux/can.h>
#include <linux/can/error.h>
#include <sys/socket.h>

#include <cmath>
#include <cstring>
#include <fstream>
#include <map>
#include <thread>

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
      n.channels.push_back({static_cast<int>(2 * k) + c, c == 1 ? -1.0 : 1.0, CanSignal{16 * c, 16, true, true, 0.001, 0}});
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
  REQUIRE_THROWS(EpochAssembler([] {
    auto n = nodes(true);
    n[1].counter.reset();
    return n;
  }(), 6, 1));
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
  for (const auto& [line, why] : std::vector<std::pair<std::string, std::string>>{
           {"1436509052.249713 can0 123#00", "expected '(timestamp)"},
           {"(14365x) can0 123#00", "bad timestamp"},
           {"(1.0) can0 123DEAD", "missing '#'"},
           {"(1.0) can0 1234#00", "3 or 8 hex digits"},
           {"(1.0) can0 12G#00", "not hexadecimal"},
           {"(1.0) can0 123#ABC", "odd number"},
           {"(1.0) can0 123#000000000000000000", "more than 8"},
           {"(1.0) can0 123##1DEAD", "CAN FD"},
           {"(1.0) can0", "missing 'id#data'"}}) {
    INFO(line);
    REQUIRE_THROWS_WITH(parse_candump_line(line, "bad.log", 17), Catch::StartsWith("bad.log:17: ") && Catch::Contains(why));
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
  std::stop_source stop;
  Sample s;
  for (int k = 0; k < 3; ++k) {
    REQUIRE(b.next(s, stop.get_token()) == NextResult::kSample);
    REQUIRE(s.t == Approx(100 + k));
    REQUIRE(s.y[0] == Approx(k).margin(1e-3));
    REQUIRE(s.y[4] == Approx(k + 0.2).margin(1e-3));
    REQUIRE(s.y[5] == Approx(k).margin(1e-3));  // -(-k)
  }
  REQUIRE_THROWS_WITH(b.next(s, stop.get_token()), Catch::Contains(std::string(path) + ":12: "));
  ::unlink(path);
}

TEST_CASE("the SocketCAN backend sends SYNC and assembles the nodes' answers (socketpair)", "[hal][can]") {
  int sv[2];
  REQUIRE(::socketpair(AF_UNIX, SOCK_SEQPACKET, 0, sv) == 0);
  auto sock = std::make_unique<CanSocket>(Fd(sv[0]), "pair0");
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
  }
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
