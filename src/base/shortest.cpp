// Shortest round-trip digits by Schubfach: R. Giulietti, "The Schubfach way to render
// doubles" (2020), as in its reference implementation for Java. v = c 2^q is scaled once by a
// 126-bit overestimate g of 10^-k (shortest_table.inc, scripts/dev/gen-shortest-table.py), with
// k = floor(log10 2^q), so that the rounding interval R_v of v, 2^q wide, is between 1 and
// 10 units of 10^k wide: it holds at most one multiple of 10^(k+1) (the shorter
// candidate) and at least one of s 10^k, (s + 1) 10^k, of which the closer
// to v wins (ties to the even one, as Ryu and std::to_chars choose).
#include "base/shortest.hpp"

#include <charconv>
#include <cstdint>
#include <cstring>

namespace gfimu {
namespace {

using u64 = std::uint64_t;

struct G {
  u64 g1, g0;
};
constexpr int kTableMin = 1;  // the table holds 10^e for e = 1 .. 325 (k = -e)
constexpr G kG[] = {
#include "base/shortest_table.inc"
};
constexpr int kTableMax = kTableMin + static_cast<int>(sizeof kG / sizeof kG[0]) - 1;
static_assert(kTableMax == 325);

// floor(e log10 2), floor(log10(3/4 2^e)) and floor(e log2 10) in integer arithmetic,
// exact far beyond the exponents of a double (the paper gives their ranges); the test
// covers every binary exponent.
constexpr int flog10pow2(int e) { return static_cast<int>((static_cast<std::int64_t>(e) * 661971961083LL) >> 41); }
constexpr int flog10_three_quarters_pow2(int e) {
  return static_cast<int>((static_cast<std::int64_t>(e) * 661971961083LL - 274743187321LL) >> 41);
}
constexpr int flog2pow10(int e) { return static_cast<int>((static_cast<std::int64_t>(e) * 913124641741LL) >> 38); }

// The high 64 bits of a b from four 32 x 32 -> 64 products, for targets without a 128-bit
// integer (32-bit ARM, i386) and for GFIMU_PORTABLE builds. The middle sum is below 3 2^32,
// so nothing overflows.
constexpr u64 mul_high_portable(u64 a, u64 b) {
  constexpr u64 kLow = 0xffffffffu;
  const u64 a0 = a & kLow, a1 = a >> 32, b0 = b & kLow, b1 = b >> 32;
  const u64 p00 = a0 * b0, p01 = a0 * b1, p10 = a1 * b0, p11 = a1 * b1;
  const u64 mid = (p00 >> 32) + (p01 & kLow) + (p10 & kLow);
  return p11 + (p01 >> 32) + (p10 >> 32) + (mid >> 32);
}
// Checked here in every build, whichever mul_high the target uses: carries out of the
// middle sum, and the extremes.
static_assert(mul_high_portable(~u64{0}, ~u64{0}) == ~u64{0} - 1);
static_assert(mul_high_portable(u64{1} << 63, 2) == 1);
static_assert(mul_high_portable(0xffffffffu, 0xffffffffu) == 0);
static_assert(mul_high_portable(0x1ffffffffULL, 0x1ffffffffULL) == 3);
static_assert(mul_high_portable(0x8000000080000000ULL, 0x8000000080000000ULL) == 0x4000000080000000ULL);
static_assert(mul_high_portable(0xfedcba9876543210ULL, 0x0123456789abcdefULL) == 0x121fa00ad77d742ULL);

#if defined(__SIZEOF_INT128__) && !defined(GFIMU_PORTABLE)
__extension__ using u128 = unsigned __int128;
u64 mul_high(u64 a, u64 b) { return static_cast<u64>((static_cast<u128>(a) * b) >> 64); }
static_assert(static_cast<u64>((static_cast<u128>(0xfedcba9876543210ULL) * 0x0123456789abcdefULL) >> 64) ==
              0x121fa00ad77d742ULL);
#else
constexpr u64 mul_high(u64 a, u64 b) { return mul_high_portable(a, b); }
#endif

// floor(g cp / 2^127), rounded to odd: its low bit is set when bits below were dropped,
// so comparisons with the interval's ends stay exact.
u64 rop(u64 g1, u64 g0, u64 cp) {
  const u64 x1 = mul_high(g0, cp);
  const u64 y0 = g1 * cp;
  const u64 y1 = mul_high(g1, cp);
  const u64 z = (y0 >> 1) + x1;
  const u64 vbp = y1 + (z >> 63);
  constexpr u64 kMask63 = (u64{1} << 63) - 1;
  return vbp | (((z & kMask63) + kMask63) >> 63);
}

// The 17 decimal digits of f < 10^17, leading zeros included, at d[0..17): three
// independent parts (1 + 8 + 8 digits), with no branch. (Storing the digits where they
// belong instead, in loops of variable length that avoid the copy below, measured slower:
// the loop exits mispredict.)
void put17(char* d, u64 f) {
  const u64 top = f / 100000000;
  d[0] = static_cast<char>('0' + top / 100000000);
  put8_digits(d + 1, static_cast<std::uint32_t>(top % 100000000));
  put8_digits(d + 9, static_cast<std::uint32_t>(f % 100000000));
}

// f 10^e with the trailing zeros of f moved into e.
void strip_zeros(u64& f, int& e) {
  while (f % 10000 == 0) {
    f /= 10000;
    e += 4;
  }
  while (f % 10 == 0) {
    f /= 10;
    ++e;
  }
}

// f 10^e (f > 0, no trailing zeros) as std::to_chars writes it: fixed notation unless
// scientific is shorter.
char* write_decimal(char* p, u64 f, int e) {
  // n digits: a first guess from the bit length (log10 2 ~ 1233/4096), one off at most.
  int n = ((64 - __builtin_clzll(f)) * 1233) >> 12;
  if (f >= kPow10Int[n]) ++n;
  // The copies have fixed lengths (the caller's 32 characters of room allow it), so they
  // compile to a few moves instead of calls.
  char digits[48] = {};
  put17(digits, f);
  const char* d = digits + 17 - n;
  const int sci_e = e + n - 1;  // the exponent of the first digit
  const int abs_e = sci_e < 0 ? -sci_e : sci_e;
  const int sci_len = n + (n > 1 ? 1 : 0) + 2 + (abs_e >= 100 ? 3 : 2);
  const int fixed_len = e >= 0 ? n + e : (-e < n ? n + 1 : 2 - e);
  if (fixed_len <= sci_len) {
    if (e >= 0) {  // a whole number: the digits (n <= 16), then e <= 5 zeros
      std::memcpy(p, d, 16);
      std::memcpy(p + n, "00000000", 8);
      return p + n + e;
    }
    if (-e < n) {  // ddd.ddd, at most 16 digits after the point
      const int ip = n + e;
      std::memcpy(p, d, 16);
      p[ip] = '.';
      std::memcpy(p + ip + 1, d + ip, 16);
      return p + n + 1;
    }
    // 0.000ddd, with at most 3 zeros after the point
    std::memcpy(p, "0.000000", 8);
    std::memcpy(p - e - n + 2, d, 17);
    return p + 2 - e;
  }
  *p = d[0];
  p[1] = '.';
  std::memcpy(p + 2, d + 1, 16);
  p += n > 1 ? n + 1 : 1;
  *p++ = 'e';
  *p++ = sci_e < 0 ? '-' : '+';
  if (abs_e >= 100) {
    *p++ = static_cast<char>('0' + abs_e / 100);
    std::memcpy(p, kDigitPairs + 2 * (abs_e % 100), 2);
  } else {
    std::memcpy(p, kDigitPairs + 2 * abs_e, 2);
  }
  return p + 2;
}

}  // namespace

char* write_shortest(char* p, double v) {
  u64 bits;
  std::memcpy(&bits, &v, sizeof bits);
  const int be = static_cast<int>((bits >> 52) & 0x7ff);  // biased exponent
  // Normal and below 2^53 (biased exponent 1 .. 1075); the rest keeps to_chars, whose
  // fixed notation of large whole numbers prints their exact value.
  if (be == 0 || be > 1075) return std::to_chars(p, p + 32, v).ptr;
  *p = '-';  // the sign without a branch (half the values are negative)
  p += bits >> 63;
  constexpr u64 kCMin = u64{1} << 52;
  const u64 c = kCMin | (bits & (kCMin - 1));
  const int q = be - 1075;  // v = c 2^q, -1074 <= q <= 0
  if (-q < 53) {            // a whole number is its own shortest text
    u64 f = c >> -q;
    if (f << -q == c) {
      int e = 0;
      strip_zeros(f, e);
      return write_decimal(p, f, e);
    }
  }
  // The interval R_v = [vl, vr] around v in units of 2^(q-2); its ends belong
  // to it when c is even (round-half-even reads them back as v). The spacing below v is
  // half as wide at a power of two (c = 2^52), except at the smallest normal exponent.
  const u64 out = c & 1;
  const u64 cb = c << 2;
  const u64 cbr = cb + 2;
  u64 cbl;
  int k;
  if (c != kCMin || q == -1074) {
    cbl = cb - 2;
    k = flog10pow2(q);
  } else {
    cbl = cb - 1;
    k = flog10_three_quarters_pow2(q);
  }
  const int h = q + flog2pow10(-k) + 2;  // 1 .. 4
  const G& g = kG[-k - kTableMin];
  const u64 vb = rop(g.g1, g.g0, cb << h);
  const u64 vbl = rop(g.g1, g.g0, cbl << h);
  const u64 vbr = rop(g.g1, g.g0, cbr << h);
  const u64 s = vb >> 2;  // floor(v 10^-k)
  // A multiple of 10^(k+1) in R_v is the one shorter candidate.
  const u64 sp10 = 10 * (s / 10), tp10 = sp10 + 10;
  const bool upin = vbl + out <= sp10 << 2;
  const bool wpin = (tp10 << 2) + out <= vbr;
  if (upin != wpin) {
    u64 f = upin ? sp10 : tp10;
    int e = k;
    strip_zeros(f, e);
    return write_decimal(p, f, e);
  }
  // Otherwise s 10^k or (s + 1) 10^k: the one in R_v, or the closer one. Neither ends in 0
  // here (such a one is a multiple of 10^(k+1) in R_v, taken above), so there are no zeros
  // to strip.
  const u64 t = s + 1;
  const bool uin = vbl + out <= s << 2;
  const bool win = (t << 2) + out <= vbr;
  if (uin != win) return write_decimal(p, uin ? s : t, k);
  const auto cmp = static_cast<std::int64_t>(vb - ((s + t) << 1));
  return write_decimal(p, cmp < 0 || (cmp == 0 && (s & 1) == 0) ? s : t, k);
}

}  // namespace gfimu
