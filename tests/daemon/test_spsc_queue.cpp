#include "daemon/spsc_queue.hpp"

#include <catch2/catch.hpp>

#include <cstdint>
#include <thread>

using gfimu::daemon::SpscQueue;

TEST_CASE("the SPSC queue keeps FIFO order and refuses to overfill", "[daemon][queue]") {
  SpscQueue<int> q(4);
  REQUIRE(q.capacity() == 4);
  int v = -1;
  SECTION("empty queue pops nothing") {
    CHECK(q.empty());
    CHECK_FALSE(q.try_pop(v));
    CHECK(v == -1);
  }
  SECTION("a full queue refuses the fifth push and keeps the first four") {
    for (int i = 0; i < 4; ++i) REQUIRE(q.try_push(i));
    CHECK_FALSE(q.try_push(99));
    CHECK(q.size_approx() == 4);
    for (int i = 0; i < 4; ++i) {
      REQUIRE(q.try_pop(v));
      CHECK(v == i);
    }
    CHECK_FALSE(q.try_pop(v));
  }
  SECTION("indices wrap around the ring") {
    for (int round = 0; round < 10; ++round) {
      REQUIRE(q.try_push(round * 2));
      REQUIRE(q.try_push(round * 2 + 1));
      REQUIRE(q.try_pop(v));
      CHECK(v == round * 2);
      REQUIRE(q.try_pop(v));
      CHECK(v == round * 2 + 1);
    }
    CHECK(q.empty());
  }
}

TEST_CASE("the SPSC queue hands every element across threads exactly once, in order", "[daemon][queue]") {
  struct Item {
    std::uint64_t seq;
    std::uint64_t check;  // seq * 3: a torn copy would break it
  };
  SpscQueue<Item> q(64);
  constexpr std::uint64_t kN = 200000;
  std::thread producer([&] {
    for (std::uint64_t i = 0; i < kN;) {
      if (q.try_push(Item{i, i * 3})) ++i;
    }
  });
  std::uint64_t expected = 0, bad = 0;
  Item it{};
  while (expected < kN) {
    if (!q.try_pop(it)) continue;
    if (it.seq != expected || it.check != it.seq * 3) ++bad;
    ++expected;
  }
  producer.join();
  CHECK(bad == 0);
  CHECK(expected == kN);
  CHECK(q.empty());
}

TEST_CASE("a zero-capacity SPSC queue is a construction error", "[daemon][queue]") {
  CHECK_THROWS_AS(SpscQueue<int>(0), std::invalid_argument);
}
