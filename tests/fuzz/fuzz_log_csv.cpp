// libFuzzer target: the log CSV reader (LogReader / read_log) on arbitrary bytes.
// Contract: either rows come out (finite t and y) or LogError is thrown; nothing else.
#include "fuzz_common.hpp"
#include "io/log_csv.hpp"

#include <cmath>

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const gfimu::fuzz::MemFile f(data, size);
  static const std::vector<std::string> names = {"S1", "S2", "S3"};
  try {
    gfimu::LogReader r(f.path(), names);
    gfimu::LogRow row;
    int rows = 0;
    while (r.next(row) && rows < 100000) {
      if (!std::isfinite(row.t) || row.y.size() != names.size()) __builtin_trap();
      for (double v : row.y)
        if (!std::isfinite(v)) __builtin_trap();
      ++rows;
    }
    r.rewind();
    if (r.next(row) && !std::isfinite(row.t)) __builtin_trap();
  } catch (const gfimu::LogError&) {
  }
  try {
    (void)gfimu::read_log(f.path(), names, true);
  } catch (const gfimu::LogError&) {
  }
  return 0;
}
