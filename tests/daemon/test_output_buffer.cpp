// OutputBuffer: a client's queued output holds at most its limit, whatever the pattern of
// appends and partial sends, and gives the bytes back in order.
#include "daemon/server.hpp"

#include <catch2/catch.hpp>

#include <cstdint>
#include <random>
#include <string>

using gfimu::daemon::OutputBuffer;

namespace {
std::string drain(OutputBuffer& b, std::size_t n) {  // what a send() of n bytes would take
  const char* d[2];
  std::size_t len[2];
  const int k = b.spans(d, len);
  std::string out;
  for (int i = 0; i < k && out.size() < n; ++i) out.append(d[i], std::min(len[i], n - out.size()));
  b.consume(out.size());
  return out;
}
}  // namespace

TEST_CASE("an output buffer never allocates more than its limit and keeps the bytes in order", "[server]") {
  constexpr std::size_t kLimit = 64 * 1024, kKeep = 4096;
  OutputBuffer b(kLimit, kKeep);
  std::mt19937 rng(7);
  std::string expected;  // the bytes queued, oldest first
  std::uint64_t next = 0, refused = 0, wrapped = 0;
  for (int step = 0; step < 200000; ++step) {
    if (rng() % 3 != 0) {  // append a message of 1..3000 bytes
      std::string msg(1 + rng() % 3000, '\0');
      for (char& ch : msg) ch = static_cast<char>('a' + next++ % 26);
      if (b.append(msg)) {
        expected += msg;
      } else {
        ++refused;
        REQUIRE(expected.size() + msg.size() > kLimit);
      }
    } else {  // a partial send
      const std::string got = drain(b, rng() % 5000);
      REQUIRE(got == expected.substr(0, got.size()));
      expected.erase(0, got.size());
    }
    const char* d[2];
    std::size_t len[2];
    if (b.spans(d, len) == 2) ++wrapped;
    REQUIRE(b.size() == expected.size());
    REQUIRE(b.capacity() <= kLimit);
  }
  CHECK(refused > 0);
  CHECK(wrapped > 0);
}

TEST_CASE("an emptied output buffer over its keep size is released", "[server]") {
  OutputBuffer b(256 * 1024, 16 * 1024);
  REQUIRE(b.append(std::string(100 * 1024, 'x')));
  CHECK(b.capacity() == 100 * 1024);                      // what the first message needs
  REQUIRE_FALSE(b.append(std::string(157 * 1024, 'y')));  // 100 + 157 KiB: over the limit
  CHECK(b.size() == 100 * 1024);
  b.consume(100 * 1024);
  CHECK(b.capacity() == 0);
  REQUIRE(b.append("small"));
  b.consume(5);
  CHECK(b.capacity() == 4096);  // within the keep size: kept for the next message
  REQUIRE(b.append(""));
  CHECK(b.size() == 0);
}
