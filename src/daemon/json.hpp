// The JSON pieces that the daemon's replies and its clients' messages are written with.
// Threading: pure functions, reentrant; they append to a caller-owned string.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>

namespace gfimu::daemon {

void append_json_number(std::string& out, double v);  // null when not finite
// s as a JSON string that is always valid UTF-8 whatever s holds: '"', '\\' and control
// characters (C0 and DEL) escaped, each byte that is not part of valid UTF-8 replaced by
// U+FFFD. A value longer than max_bytes (bytes of s) is cut at a character boundary at or
// before max_bytes and ends in an escaped ellipsis ("\\u2026"), so the output is at most
// 6 * max_bytes + 8 bytes long. Output outside ASCII is only the valid UTF-8 of s.
void append_json_string(std::string& out, std::string_view s, std::size_t max_bytes = SIZE_MAX);

}  // namespace gfimu::daemon
