// libFuzzer target: the candump line parser, line by line. Contract: a record (dlc <= 8,
// id within 11/29 bits) or CandumpError; nothing else escapes.
#include "hal/candump/candump.hpp"

#include <string_view>

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  std::string_view all(reinterpret_cast<const char*>(data), size);
  std::uint64_t line_no = 0;
  while (!all.empty()) {
    const std::size_t nl = all.find('\n');
    const std::string_view line = all.substr(0, nl);
    all = nl == std::string_view::npos ? std::string_view{} : all.substr(nl + 1);
    try {
      const hal::CandumpRecord r = hal::parse_candump_line(line, "fuzz.log", ++line_no);
      if (r.frame.dlc > 8) __builtin_trap();
      if (!r.frame.error && r.frame.id > (r.frame.extended ? 0x1FFFFFFFu : 0x7FFu)) __builtin_trap();
    } catch (const hal::CandumpError&) {
    }
  }
  return 0;
}
