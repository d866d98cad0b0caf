// The shortest decimal text of a double that reads back exactly: the characters
// std::to_chars(first, last, v) writes (C++17 [charconv.to.chars]: the fewest digits that
// round-trip, the closest of those to v, fixed or scientific notation by whichever is
// shorter, fixed on a tie), at about 60 % of libstdc++'s cost. The estimate CSV writes
// ten such numbers a row; docs/performance.md, "Offline replay".
#pragma once

#include <charconv>
#include <cstdint>
#include <cstring>
#include <string>

#if defined(__SSE2__) && !defined(GFIMU_PORTABLE)
#include <emmintrin.h>
#endif

namespace gfimu {

// Writes v at p and returns the end; p needs room for 32 characters (the longest result,
// "-2.2250738585072014e-308", has 24). Normal values below 2^53 in magnitude take the
// Schubfach digits (shortest.cpp); zeros, subnormals, larger values, infinities and NaNs
// go to std::to_chars itself.
char* write_shortest(char* p, double v);

// Text of a double appended to out: the shortest that reads back exactly (precision 0), or
// with the given number of significant digits.
inline void append_number(std::string& out, double v, int precision = 0) {
  char tmp[40];
  char* end = precision > 0 ? std::to_chars(tmp, tmp + sizeof tmp, v, std::chars_format::general, precision).ptr
                            : write_shortest(tmp, v);
  out.append(tmp, end);
}

// "00" to "99": the two digits of each number below 100, for writers that emit two digits
// a store (this one and the estimate CSV's 10-digit columns).
inline constexpr char kDigitPairs[] =
    "00010203040506070809101112131415161718192021222324252627282930313233343536373839"
    "40414243444546474849505152535455565758596061626364656667686970717273747576777879"
    "8081828384858687888990919293949596979899";

// 10^0 .. 10^19 as integers (the shortest writer's digit counts, the log reader's decimals).
inline constexpr std::uint64_t kPow10Int[] = {1ULL,
                                              10ULL,
                                              100ULL,
                                              1000ULL,
                                              10000ULL,
                                              100000ULL,
                                              1000000ULL,
                                              10000000ULL,
                                              100000000ULL,
                                              1000000000ULL,
                                              10000000000ULL,
                                              100000000000ULL,
                                              1000000000000ULL,
                                              10000000000000ULL,
                                              100000000000000ULL,
                                              1000000000000000ULL,
                                              10000000000000000ULL,
                                              100000000000000000ULL,
                                              1000000000000000000ULL,
                                              10000000000000000000ULL};

// The 8 decimal digits of x < 10^8, leading zeros included, at q[0..8). With SSE2 (and
// without GFIMU_PORTABLE, which builds the scalar pairs on every target) all
// eight at once: x = 10^4 h + l, h and l each spread over four 16-bit lanes, which two
// multiply-highs turn into floor(h / 10^3), floor(h / 10^2), floor(h / 10), h (and the same
// of l); each digit is then q_k - 10 q_(k-1). The constants M and s of
// floor(floor(4h M / 2^16) 2^(16-s) / 2^16) = floor(h / d) were found by an exhaustive
// search over h < 10^4 (d = 1000: 8389, 9; 100: 5243, 5; 10: 3277, 1; 1: 32768, 1), and
// tests/test_shortest.cpp checks every x.
inline void put8_digits(char* q, std::uint32_t x) {
  const std::uint32_t h = x / 10000, l = x % 10000;
#if defined(__SSE2__) && !defined(GFIMU_PORTABLE)
  __m128i v = _mm_cvtsi32_si128(static_cast<int>((h | l << 16) << 2));  // 4h, 4l in lanes 0, 1
  v = _mm_unpacklo_epi16(v, v);
  v = _mm_unpacklo_epi32(v, v);  // lanes 0-3 4h, 4-7 4l
  constexpr auto kTop = static_cast<short>(0x8000);
  const __m128i quot =
      _mm_mulhi_epu16(_mm_mulhi_epu16(v, _mm_setr_epi16(8389, 5243, 3277, kTop, 8389, 5243, 3277, kTop)),
                      _mm_setr_epi16(1 << 7, 1 << 11, kTop, kTop, 1 << 7, 1 << 11, kTop, kTop));
  const __m128i tens = _mm_mullo_epi16(_mm_slli_epi64(quot, 16), _mm_set1_epi16(10));  // 10 q_(k-1), 0 for k = 0
  const __m128i digits = _mm_sub_epi16(quot, tens);
  _mm_storel_epi64(reinterpret_cast<__m128i*>(q), _mm_add_epi8(_mm_packus_epi16(digits, digits), _mm_set1_epi8('0')));
#else
  std::memcpy(q, kDigitPairs + 2 * (h / 100), 2);
  std::memcpy(q + 2, kDigitPairs + 2 * (h % 100), 2);
  std::memcpy(q + 4, kDigitPairs + 2 * (l / 100), 2);
  std::memcpy(q + 6, kDigitPairs + 2 * (l % 100), 2);
#endif
}

}  // namespace gfimu
