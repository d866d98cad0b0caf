// The shortest decimal text of a double that reads back exactly: the characters
// std::to_chars(first, last, v) writes (C++17 [charconv.to.chars]: the fewest digits that
// round-trip, the closest of those to v, fixed or scientific notation by whichever is
// shorter, fixed on a tie), at about 60 % of libstdc++'s cost. The estimate CSV writes
// ten such numbers a row; docs/performance.md, "Offline replay".
#pragma once

namespace gfimu {

// Writes v at p and returns the end; p needs room for 32 characters (the longest result,
// "-2.2250738585072014e-308", has 24). Normal values below 2^53 in magnitude take the
// Schubfach digits (shortest.cpp); zeros, subnormals, larger values, infinities and NaNs
// go to std::to_chars itself.
char* write_shortest(char* p, double v);

}  // namespace gfimu
