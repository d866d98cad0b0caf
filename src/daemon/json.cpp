#include "daemon/json.hpp"

#include "base/shortest.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>

namespace gfimu::daemon {

void append_json_number(std::string& out, double v) {
  if (!std::isfinite(v)) {
    out += "null";
    return;
  }
  append_number(out, v);
}

namespace {
// The length of the valid UTF-8 sequence at s[i], or 0 when the byte there does not start
// one (RFC 3629: no overlong forms, no surrogates, nothing above U+10FFFF).
std::size_t utf8_length(std::string_view s, std::size_t i) {
  const auto b = [&](std::size_t k) { return static_cast<unsigned char>(s[i + k]); };
  const auto cont = [&](std::size_t k) { return i + k < s.size() && (b(k) & 0xC0u) == 0x80u; };
  const unsigned c = b(0);
  if (c < 0x80u) return 1;
  if (c >= 0xC2u && c <= 0xDFu) return cont(1) ? 2 : 0;
  if (c >= 0xE0u && c <= 0xEFu) {
    if (!cont(1) || !cont(2)) return 0;
    if (c == 0xE0u && b(1) < 0xA0u) return 0;  // overlong
    if (c == 0xEDu && b(1) > 0x9Fu) return 0;  // UTF-16 surrogates
    return 3;
  }
  if (c >= 0xF0u && c <= 0xF4u) {
    if (!cont(1) || !cont(2) || !cont(3)) return 0;
    if (c == 0xF0u && b(1) < 0x90u) return 0;  // overlong
    if (c == 0xF4u && b(1) > 0x8Fu) return 0;  // above U+10FFFF
    return 4;
  }
  return 0;
}
}  // namespace

void append_json_string(std::string& out, std::string_view s, std::size_t max_bytes) {
  out.push_back('"');
  std::size_t i = 0;
  while (i < s.size()) {
    const std::size_t len = utf8_length(s, i);
    if (i + std::max<std::size_t>(len, 1) > max_bytes) {
      out += "\\u2026";  // an ellipsis: the value goes on
      break;
    }
    if (len == 0) {
      out += "\\ufffd";  // the replacement character, for a byte that is not UTF-8
      ++i;
      continue;
    }
    if (len > 1) {
      out.append(s.data() + i, len);
      i += len;
      continue;
    }
    const char c = s[i++];
    switch (c) {
      case '"': out += "\\\""; break;
      case '\\': out += "\\\\"; break;
      case '\n': out += "\\n"; break;
      case '\r': out += "\\r"; break;
      case '\t': out += "\\t"; break;
      default:
        if (static_cast<unsigned char>(c) < 0x20 || c == 0x7f) {
          char buf[8];
          std::snprintf(buf, sizeof buf, "\\u%04x", static_cast<unsigned>(static_cast<unsigned char>(c)));
          out += buf;
        } else {
          out.push_back(c);
        }
    }
  }
  out.push_back('"');
}

}  // namespace gfimu::daemon
