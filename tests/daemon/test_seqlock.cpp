#include "daemon/seqlock.hpp"

#include <catch2/catch.hpp>

#include <array>
#include <atomic>
#include <cstdint>
#include <thread>

using gfimu::daemon::SeqLock;
using gfimu::daemon::SeqRing;

namespace {
struct Wide {
  std::uint64_t index = 0;
  std::array<std::uint64_t, 20> v{};  // every word equals index: a torn read mixes them
};
bool consistent(const Wide& w) {
  for (const auto x : w.v) {
    if (x != w.index) return false;
  }
  return true;
}
}  // namespace

TEST_CASE("a seqlock returns what was stored, with an even version", "[daemon][seqlock]") {
  SeqLock<Wide> s;
  Wide out;
  CHECK(s.load(out) == 0);
  CHECK(out.index == 0);
  Wide in;
  in.index = 7;
  in.v.fill(7);
  s.store(in);
  const auto ver = s.load(out);
  CHECK(ver == 2);
  CHECK(out.index == 7);
  CHECK(consistent(out));
}

TEST_CASE("seqlock readers never see a torn value while a writer hammers it", "[daemon][seqlock]") {
  SeqLock<Wide> s;
  std::atomic<bool> done{false};
  std::thread writer([&] {
    Wide w;
    for (std::uint64_t i = 1; i <= 200000; ++i) {
      w.index = i;
      w.v.fill(i);
      s.store(w);
    }
    done = true;
  });
  std::uint64_t torn = 0, reads = 0, last = 0, backwards = 0;
  Wide r;
  while (!done.load()) {
    s.load(r);
    ++reads;
    if (!consistent(r)) ++torn;
    if (r.index < last) ++backwards;
    last = r.index;
  }
  writer.join();
  s.load(r);
  CHECK(torn == 0);
  CHECK(backwards == 0);
  CHECK(r.index == 200000);
  CHECK(reads > 0);
}

TEST_CASE("a seq ring serves recent values by index and refuses overwritten ones", "[daemon][seqlock]") {
  SeqRing<Wide, 8> ring;
  Wide out;
  CHECK_FALSE(ring.latest(out));
  CHECK_FALSE(ring.read(0, out));
  for (std::uint64_t i = 0; i < 20; ++i) {
    Wide w;
    w.index = i;
    w.v.fill(i);
    ring.publish(w);
  }
  CHECK(ring.count() == 20);
  REQUIRE(ring.latest(out));
  CHECK(out.index == 19);
  SECTION("the last 8 are readable") {
    for (std::uint64_t i = 12; i < 20; ++i) {
      REQUIRE(ring.read(i, out));
      CHECK(out.index == i);
      CHECK(consistent(out));
    }
  }
  SECTION("older and future indices are refused") {
    CHECK_FALSE(ring.read(11, out));
    CHECK_FALSE(ring.read(0, out));
    CHECK_FALSE(ring.read(20, out));
  }
}
