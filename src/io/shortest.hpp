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

// "00" to "99": the two digits of each number below 100, for writers that emit two digits
// a store (this one and the estimate CSV's 10-digit columns).
inline constexpr char kDigitPairs[] =
    "00010203040506070809101112131415161718192021222324252627282930313233343536373839"
    "40414243444546474849505152535455565758596061626364656667686970717273747576777879"
    "8081828384858687888990919293949596979899";

}  // namespace gfimu
