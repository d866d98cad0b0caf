// libFuzzer target: the socket request parser. Contract: parse_request never throws; an
// invalid request has a message; a WATCH rate is finite and within its limits; an ERROR
// reply built from the message is one line of valid text.
#include "daemon/protocol.hpp"

#include <cmath>
#include <string>

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view line(reinterpret_cast<const char*>(data), size);
  const gfimu::daemon::Request r = gfimu::daemon::parse_request(line);
  using K = gfimu::daemon::Request::Kind;
  if (r.kind == K::kInvalid && r.error.empty()) __builtin_trap();
  if (r.kind == K::kWatch && !(std::isfinite(r.rate) && r.rate >= 0 && r.rate <= gfimu::daemon::kMaxWatchRate))
    __builtin_trap();
  std::string out;
  gfimu::daemon::format_error(out, r.error);
  if (out.empty() || out.back() != '\n' || out.find('\n') != out.size() - 1) __builtin_trap();
  return 0;
}
