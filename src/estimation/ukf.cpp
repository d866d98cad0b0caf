#include "estimation/ukf.hpp"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <string>
#include <type_traits>
#include <utility>

#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
#define GFIMU_AVX_KERNELS 1
#include <immintrin.h>
#else
#define GFIMU_AVX_KERNELS 0
#endif

namespace gfimu {

namespace {
using Vec6 = Eigen::Matrix<double, 6, 1>;
using Mat6 = Eigen::Matrix<double, 6, 6>;
using Mat63 = Eigen::Matrix<double, 6, 3>;

// The quadratic entries of z (eq. 2) of a vector v: [vx^2, vy^2, vz^2, vxvy, vxvz, vyvz].
Vec6 quad(const Vec3& v) {
  Vec6 q;
  q << v.x() * v.x(), v.y() * v.y(), v.z() * v.z(), v.x() * v.y(), v.x() * v.z(), v.y() * v.z();
  return q;
}

Eigen::Matrix3d skew(const Vec3& v) {
  Eigen::Matrix3d m;
  m << 0, -v.z(), v.y(), v.z(), 0, -v.x(), -v.y(), v.x(), 0;
  return m;
}

// Column J of L from acc, its unscaled entries from row kStart on: false if the pivot
// acc(J - kStart) is not positive.
template <int J, int kStart, typename Acc>
bool scale_column(const Acc& acc, ZMat& L) {
  const double d = acc(J - kStart);
  if (!(d > 0.0) || !std::isfinite(d)) return false;
  const double ljj = std::sqrt(d);
  L(J, J) = ljj;
  const double inv = 1.0 / ljj;
  for (int i = J + 1; i < kZDim; ++i) L(i, J) = acc(i - kStart) * inv;
  return true;
}

// Lower Cholesky factor of a 12x12 symmetric positive-definite matrix (plain loops: for
// this size they beat Eigen's blocked LLT). False if a pivot is not positive.
// Column J is S(:,J) - sum_k L(:,k) L(J,k), k in increasing order: each entry sees the
// operations of its own dot product in the same order (bit-identical to that form), but
// down the column at once, a fixed-size segment from the even row at or above J that
// vectorises (the one entry above the diagonal it may include is dropped).
template <int J>
bool cholesky_column(const ZMat& S, ZMat& L) {
  constexpr int kStart = J & ~1, kLen = kZDim - kStart;
  Eigen::Matrix<double, kLen, 1> acc = S.col(J).template tail<kLen>();
  for (int k = 0; k < J; ++k) acc -= L.col(k).template tail<kLen>() * L(J, k);
  return scale_column<J, kStart>(acc, L);
}

template <int... J>
bool cholesky_columns(const ZMat& S, ZMat& L, std::integer_sequence<int, J...>) {
  return (cholesky_column<J>(S, L) && ...);  // in order, stopping at the first failure
}

// The 12-state filter's factor: the same L by the LDL^T recurrence. Column J's sum takes
// L(:,k) L(J,k) as a_k (a_k(J) / d_k), a_k being column k before its scaling (kept in A)
// and d_k its pivot. From one pivot to the next the chain of dependent operations is then a
// division and two products, where L(J,k) costs a square root and a division; the square
// roots and the scaled columns of L are off that chain. 1/d_k is kept in invd. Column J of
// A is stored whole from kStart: its entries from kStart to J are partial sums of dropped
// rows, which only ever reach dropped rows again. A carries nothing from one call to the
// next (column J reads column k < J from row kStart(J) >= kStart(k) on, all written by
// then); it is Ukf's member only because a local measured 2 % slower.
template <int J>
bool ldl_column(const ZMat& S, ZMat& L, ZMat& A, double* invd) {
  constexpr int kStart = J & ~1, kLen = kZDim - kStart;
  Eigen::Matrix<double, kLen, 1> acc = S.col(J).template tail<kLen>();
  for (int k = 0; k < J; ++k) acc -= A.col(k).template tail<kLen>() * (A(J, k) * invd[k]);
  if (!scale_column<J, kStart>(acc, L)) return false;
  invd[J] = 1.0 / acc(J - kStart);
  A.col(J).template tail<kLen>() = acc;  // whole, as one vector store per pair
  return true;
}

template <int... J>
bool ldl_columns(const ZMat& S, ZMat& L, ZMat& A, std::integer_sequence<int, J...>) {
  double invd[kZDim];
  return (ldl_column<J>(S, L, A, invd) && ...);
}

// Only the lower triangle of L is written, and the generic code reads only it (here and in
// the forward substitution); the AVX kernel also reads some strictly upper entries of the
// columns before J, so L's strictly upper triangle must be zero (Ukf keeps L_ so).
bool cholesky(const ZMat& S, ZMat& L) {
  return cholesky_columns(S, L, std::make_integer_sequence<int, kZDim>{});
}

// The update's B = L^-1 [Pxz^T nu] (12 x (D + 1), row-major).
template <int D>
using BMat = Eigen::Matrix<double, kZDim, D + 1, Eigen::RowMajor>;

// P(i,J) -= (B^T B)(i,J) for i >= J, mirrored. Each entry is the sum that Eigen's
// B.col(i).dot(B.col(J)) forms, its 12 products added in that reduction's fixed tree
// ((0 + (1 + 2)) + (3 + (4 + 5))) + ((6 + (7 + 8)) + (9 + (10 + 11))) (Redux.h,
// redux_novec_unroller), but for all i at once along B's contiguous rows: bit-identical
// to the per-entry dot products, and vectorised (from the even row at or above J). The
// 12-state filter, which has no earlier output to match, sums in plain order.
template <int J, int D>
void subtract_gram_column(const BMat<D>& B, Eigen::Matrix<double, D, D>& P) {
  static_assert(kZDim == 12, "the summation tree is the one Eigen uses for 12 terms");
  constexpr int kStart = J & ~1, kLen = D - kStart;
  using V = Eigen::Matrix<double, kLen, 1>;
  V g;
  if constexpr (D == kFMaxDim) {
    // 12 states: no earlier output to match, so a plain running sum (a third of the
    // instructions of the tree's temporaries).
    g = B.row(0).template segment<kLen>(kStart).transpose() * B(0, J);
    for (int k = 1; k < kZDim; ++k) g += B.row(k).template segment<kLen>(kStart).transpose() * B(k, J);
  } else {
    const auto a = [&B](int k) -> V { return B.row(k).template segment<kLen>(kStart).transpose() * B(k, J); };
    const auto t3 = [&a](int s) -> V { return a(s) + (a(s + 1) + a(s + 2)); };
    g = (t3(0) + t3(3)) + (t3(6) + t3(9));
  }
  for (int i = J; i < D; ++i) {
    P(i, J) -= g(i - kStart);
    P(J, i) = P(i, J);
  }
}

template <int D, int... J>
void subtract_gram(const BMat<D>& B, Eigen::Matrix<double, D, D>& P, std::integer_sequence<int, J...>) {
  (subtract_gram_column<J, D>(B, P), ...);
}

// The forward substitution B = L^-1 B of the update, row by row (the 12-state filter
// multiplies by one reciprocal a row; the 9-state one divides, to keep its bits).
template <int D>
void forward_substitute(const ZMat& L, BMat<D>& B) {
  for (int i = 0; i < kZDim; ++i) {
    for (int k = 0; k < i; ++k) B.row(i) -= L(i, k) * B.row(k);
    if constexpr (D == kFMaxDim) {
      B.row(i) *= 1.0 / L(i, i);
    } else {
      B.row(i) /= L(i, i);
    }
  }
}

// The 12-state predict's a_B columns of P F^T, one row (T = double), four rows (T = four
// doubles, GCC's vector arithmetic) or a column segment (T = an Eigen vector) at a time:
// written once, so that the generic code, the AVX kernel and its scalar tail give every
// entry the same operations in the same order (Ukf::predict, a_cols).
template <typename T>
__attribute__((always_inline)) inline void a_col_entries(const T (&ca)[3], const T (&cl)[3], const T (&cw)[3],
                                                         double pm1, const Vec3& gd, const Vec3& wd, T (&r)[3]) {
  const T d0 = ca[0] - cl[0], d1 = ca[1] - cl[1], d2 = ca[2] - cl[2];  // C_a - C_l
  r[0] = ca[0] + pm1 * cl[0] + (gd.y() * cw[2] - gd.z() * cw[1]) - (wd.y() * d2 - wd.z() * d1);
  r[1] = ca[1] + pm1 * cl[1] + (gd.z() * cw[0] - gd.x() * cw[2]) - (wd.z() * d0 - wd.x() * d2);
  r[2] = ca[2] + pm1 * cl[2] + (gd.x() * cw[1] - gd.y() * cw[0]) - (wd.x() * d1 - wd.y() * d0);
}

#if GFIMU_AVX_KERNELS
// The same three kernels with 256-bit vectors (AVX, no FMA): every entry gets the IEEE
// operations of the generic code above in the same order (a product, then a difference or
// a sum; the same reductions), only four entries at a time instead of two, so the results
// are bit-identical and do not depend on the machine (tests/test_ukf.cpp compares both
// over whole runs). Segments start at the multiple of 4 at or above the diagonal; the
// entries above it that they include are computed and dropped.
namespace avx {
using V = __m256d;

template <int J>
__attribute__((target("avx"))) bool cholesky_column(const ZMat& S, ZMat& L) {
  // Rows from kStart: the strictly upper entries of L it reads are zero (see cholesky()).
  constexpr int kStart = J & ~3, kVecs = (kZDim - kStart) / 4;
  V acc[kVecs];
  for (int v = 0; v < kVecs; ++v) acc[v] = _mm256_loadu_pd(&S(kStart + 4 * v, J));
  for (int k = 0; k < J; ++k) {
    const V ljk = _mm256_set1_pd(L(J, k));
    for (int v = 0; v < kVecs; ++v) acc[v] = _mm256_sub_pd(acc[v], _mm256_mul_pd(_mm256_loadu_pd(&L(kStart + 4 * v, k)), ljk));
  }
  alignas(32) double col[kZDim];
  for (int v = 0; v < kVecs; ++v) _mm256_store_pd(col + 4 * v, acc[v]);
  return scale_column<J, kStart>([&col](int i) { return col[i]; }, L);
}

template <int... J>
__attribute__((target("avx"))) bool cholesky_columns(const ZMat& S, ZMat& L, std::integer_sequence<int, J...>) {
  return (cholesky_column<J>(S, L) && ...);
}

// ldl_column above, four rows at a time.
template <int J>
__attribute__((target("avx"))) bool ldl_column(const ZMat& S, ZMat& L, ZMat& A, double* invd) {
  constexpr int kStart = J & ~3, kVecs = (kZDim - kStart) / 4;
  V acc[kVecs];
  for (int v = 0; v < kVecs; ++v) acc[v] = _mm256_loadu_pd(&S(kStart + 4 * v, J));
  for (int k = 0; k < J; ++k) {
    const V c = _mm256_set1_pd(A(J, k) * invd[k]);
    for (int v = 0; v < kVecs; ++v) acc[v] = _mm256_sub_pd(acc[v], _mm256_mul_pd(_mm256_loadu_pd(&A(kStart + 4 * v, k)), c));
  }
  for (int v = 0; v < kVecs; ++v) _mm256_storeu_pd(&A(kStart + 4 * v, J), acc[v]);
  if (!scale_column<J, kStart>([&A](int i) { return A(kStart + i, J); }, L)) return false;
  invd[J] = 1.0 / A(J, J);
  return true;
}

template <int... J>
__attribute__((target("avx"))) bool ldl_columns(const ZMat& S, ZMat& L, ZMat& A, std::integer_sequence<int, J...>) {
  double invd[kZDim];
  return (ldl_column<J>(S, L, A, invd) && ...);
}

// Row i of the row-major B (C = D + 1 columns) is held in registers, kVecs vectors and
// kRest scalars, while the rows above it are subtracted in order (row_i -= L(i, k) row_k),
// then scaled and stored once.
template <int D>
__attribute__((target("avx"))) void forward_substitute(const ZMat& L, BMat<D>& B) {
  constexpr int C = D + 1, kVecs = C / 4, kRest = C % 4;
  for (int i = 0; i < kZDim; ++i) {
    double* ri = &B(i, 0);
    V r[kVecs];
    double t[kRest > 0 ? kRest : 1];
    for (int v = 0; v < kVecs; ++v) r[v] = _mm256_loadu_pd(ri + 4 * v);
    for (int c = 0; c < kRest; ++c) t[c] = ri[4 * kVecs + c];
    for (int k = 0; k < i; ++k) {
      const double* rk = &B(k, 0);
      const double l = L(i, k);
      const V lv = _mm256_set1_pd(l);
      for (int v = 0; v < kVecs; ++v) r[v] = _mm256_sub_pd(r[v], _mm256_mul_pd(lv, _mm256_loadu_pd(rk + 4 * v)));
      for (int c = 0; c < kRest; ++c) t[c] -= l * rk[4 * kVecs + c];
    }
    if constexpr (D == kFMaxDim) {
      const double inv = 1.0 / L(i, i);
      const V iv = _mm256_set1_pd(inv);
      for (int v = 0; v < kVecs; ++v) r[v] = _mm256_mul_pd(r[v], iv);
      for (int c = 0; c < kRest; ++c) t[c] *= inv;
    } else {
      const double l = L(i, i);
      const V lv = _mm256_set1_pd(l);
      for (int v = 0; v < kVecs; ++v) r[v] = _mm256_div_pd(r[v], lv);
      for (int c = 0; c < kRest; ++c) t[c] /= l;
    }
    for (int v = 0; v < kVecs; ++v) _mm256_storeu_pd(ri + 4 * v, r[v]);
    for (int c = 0; c < kRest; ++c) ri[4 * kVecs + c] = t[c];
  }
}

// Column J of P - B^T B (subtract_gram_column above): the sums along B's rows from column
// kStart, in plain order (12 states) or in Eigen's 12-term tree (9 states). A segment of
// kLen entries is kVecs vectors and kRest scalars.
template <int J, int D>
struct GramSeg {
  static constexpr int kStart = J & ~3, kLen = D - kStart, kVecs = kLen / 4, kRest = kLen % 4;
  V v[kVecs > 0 ? kVecs : 1];
  double r[kRest > 0 ? kRest : 1];
};

template <int J, int D>
__attribute__((target("avx"))) inline void gram_term(GramSeg<J, D>& s, const BMat<D>& B, int k) {  // B(k, seg) B(k, J)
  using G = GramSeg<J, D>;
  const V bkj = _mm256_set1_pd(B(k, J));
  for (int v = 0; v < G::kVecs; ++v) s.v[v] = _mm256_mul_pd(_mm256_loadu_pd(&B(k, G::kStart + 4 * v)), bkj);
  for (int r = 0; r < G::kRest; ++r) s.r[r] = B(k, G::kStart + 4 * G::kVecs + r) * B(k, J);
}

template <int J, int D>
__attribute__((target("avx"))) inline void gram_add(GramSeg<J, D>& s, const GramSeg<J, D>& x, const GramSeg<J, D>& y) {
  using G = GramSeg<J, D>;
  for (int v = 0; v < G::kVecs; ++v) s.v[v] = _mm256_add_pd(x.v[v], y.v[v]);
  for (int r = 0; r < G::kRest; ++r) s.r[r] = x.r[r] + y.r[r];
}

// t = a(k) + (a(k + 1) + a(k + 2)), the tree's group of three.
template <int J, int D>
__attribute__((target("avx"))) inline void gram_t3(GramSeg<J, D>& t, const BMat<D>& B, int k) {
  GramSeg<J, D> a0, a1, a2, s12;
  gram_term(a0, B, k);
  gram_term(a1, B, k + 1);
  gram_term(a2, B, k + 2);
  gram_add(s12, a1, a2);
  gram_add(t, a0, s12);
}

template <int J, int D>
__attribute__((target("avx"))) void subtract_gram_column(const BMat<D>& B, Eigen::Matrix<double, D, D>& P) {
  using G = GramSeg<J, D>;
  G g;
  if constexpr (D == kFMaxDim) {
    gram_term(g, B, 0);
    for (int k = 1; k < kZDim; ++k) {
      G a;
      gram_term(a, B, k);
      gram_add(g, g, a);
    }
  } else {
    G t0, t3, t6, t9, l, r;
    gram_t3(t0, B, 0);
    gram_t3(t3, B, 3);
    gram_t3(t6, B, 6);
    gram_t3(t9, B, 9);
    gram_add(l, t0, t3);
    gram_add(r, t6, t9);
    gram_add(g, l, r);
  }
  if constexpr (D == kFMaxDim) {
    // Whole segments of the column (kRest = 0): the rows above J subtract 0 and keep their
    // value, which subtract_gram's mirror then overwrites.
    static_assert(G::kRest == 0);
    g.v[0] = _mm256_blend_pd(g.v[0], _mm256_setzero_pd(), (1 << (J - G::kStart)) - 1);
    for (int v = 0; v < G::kVecs; ++v) {
      double* pv = &P(G::kStart + 4 * v, J);
      _mm256_storeu_pd(pv, _mm256_sub_pd(_mm256_loadu_pd(pv), g.v[v]));
    }
  } else {
    alignas(32) double col[D];
    for (int v = 0; v < G::kVecs; ++v) _mm256_store_pd(col + 4 * v, g.v[v]);
    for (int r = 0; r < G::kRest; ++r) col[4 * G::kVecs + r] = g.r[r];
    for (int i = J; i < D; ++i) {
      P(i, J) -= col[i - G::kStart];
      P(J, i) = P(i, J);
    }
  }
}

// The 4 x 4 block whose columns are a, b, c, d becomes its transpose (a, b, c, d its rows).
__attribute__((target("avx"))) inline void transpose4(V& a, V& b, V& c, V& d) {
  const V t0 = _mm256_unpacklo_pd(a, b), t1 = _mm256_unpackhi_pd(a, b);  // a0 b0 a2 b2, a1 b1 a3 b3
  const V t2 = _mm256_unpacklo_pd(c, d), t3 = _mm256_unpackhi_pd(c, d);  // c0 d0 c2 d2, c1 d1 c3 d3
  a = _mm256_permute2f128_pd(t0, t2, 0x20);
  b = _mm256_permute2f128_pd(t1, t3, 0x20);
  c = _mm256_permute2f128_pd(t0, t2, 0x31);
  d = _mm256_permute2f128_pd(t1, t3, 0x31);
}

// mirror_lower() of a 12 x 12 P by 4 x 4 blocks: each block below the diagonal is
// transposed into its mirror above; a diagonal block takes its entries above the diagonal
// from its own transpose, column by column (a blend). Copies only, so the same result.
__attribute__((target("avx"))) inline void mirror_lower12(Eigen::Matrix<double, kFMaxDim, kFMaxDim>& P) {
  double* const p = P.data();
  const auto at = [p](int row, int col) { return p + kFMaxDim * col + row; };
  for (int bj = 0; bj < kFMaxDim; bj += 4) {
    for (int bi = bj; bi < kFMaxDim; bi += 4) {
      V c[4], orig[4];
      for (int k = 0; k < 4; ++k) c[k] = orig[k] = _mm256_loadu_pd(at(bi, bj + k));
      transpose4(c[0], c[1], c[2], c[3]);  // c[k]: row bi + k of the block, i.e. column bi + k above
      if (bi != bj) {
        for (int k = 0; k < 4; ++k) _mm256_storeu_pd(at(bj, bi + k), c[k]);
      } else {
        _mm256_storeu_pd(at(bj, bj + 1), _mm256_blend_pd(orig[1], c[1], 0x1));
        _mm256_storeu_pd(at(bj, bj + 2), _mm256_blend_pd(orig[2], c[2], 0x3));
        _mm256_storeu_pd(at(bj, bj + 3), _mm256_blend_pd(orig[3], c[3], 0x7));
      }
    }
  }
}

// all_finite() of a 12 x 12 matrix, four entries at a time (the same test: the sum of
// 0 * v is 0 exactly when every v is finite).
__attribute__((target("avx"))) inline bool all_finite12(const Eigen::Matrix<double, kFMaxDim, kFMaxDim>& P) {
  const double* const p = P.data();
  const V zero = _mm256_setzero_pd();
  V acc = zero;
  for (int i = 0; i < kFMaxDim * kFMaxDim; i += 4) acc = _mm256_add_pd(acc, _mm256_mul_pd(_mm256_loadu_pd(p + i), zero));
  alignas(32) double s[4];
  _mm256_store_pd(s, acc);
  return (s[0] + s[1]) + (s[2] + s[3]) == 0.0;
}

template <int kFrom>
__attribute__((target("avx"))) void a_cols12(const Eigen::Matrix<double, kFMaxDim, kFMaxDim>& P, double pm1,
                                             const Vec3& gd, const Vec3& wd,
                                             Eigen::Matrix<double, kFMaxDim - kFrom, 3>& R) {
  constexpr int kLen = kFMaxDim - kFrom, kVecs = kLen / 4;
  const auto col = [&P](int c, int row) { return &P(kFrom + row, c); };
  for (int v = 0; v < kVecs; ++v) {
    V ca[3], cl[3], cw[3], r[3];
    for (int k = 0; k < 3; ++k) {
      ca[k] = _mm256_loadu_pd(col(kFA + k, 4 * v));
      cl[k] = _mm256_loadu_pd(col(kFL + k, 4 * v));
      cw[k] = _mm256_loadu_pd(col(kFW + k, 4 * v));
    }
    a_col_entries(ca, cl, cw, pm1, gd, wd, r);
    for (int k = 0; k < 3; ++k) _mm256_storeu_pd(&R(4 * v, k), r[k]);
  }
  for (int i = 4 * kVecs; i < kLen; ++i) {
    double ca[3], cl[3], cw[3], r[3];
    for (int k = 0; k < 3; ++k) {
      ca[k] = *col(kFA + k, i);
      cl[k] = *col(kFL + k, i);
      cw[k] = *col(kFW + k, i);
    }
    a_col_entries(ca, cl, cw, pm1, gd, wd, r);
    for (int k = 0; k < 3; ++k) R(i, k) = r[k];
  }
}

// zhat = proj (y - a_o) for N = 12 (12 x 12, column-major): the sums in the order of
// Eigen's coefficient-based product (lazyProduct), column by column from the first
// product, four rows at a time.
__attribute__((target("avx"))) inline void project12(const double* proj, const double* y, const double* offset,
                                                     double* zhat) {
  V acc[3];
  for (int j = 0; j < 12; ++j) {
    const V r = _mm256_set1_pd(y[j] - offset[j]);
    for (int v = 0; v < 3; ++v) {
      const V t = _mm256_mul_pd(_mm256_loadu_pd(proj + 12 * j + 4 * v), r);
      acc[v] = j == 0 ? t : _mm256_add_pd(t, acc[v]);
    }
  }
  for (int v = 0; v < 3; ++v) _mm256_storeu_pd(zhat + 4 * v, acc[v]);
}

// x += B_x^T b_nu for 12 states: dx from zero, B's rows added in order, then x + dx.
__attribute__((target("avx"))) inline void add_gain12(const BMat<kFMaxDim>& B, double* x) {
  V dx[3] = {_mm256_setzero_pd(), _mm256_setzero_pd(), _mm256_setzero_pd()};
  for (int k = 0; k < kZDim; ++k) {
    const V b = _mm256_set1_pd(B(k, kFMaxDim));
    for (int v = 0; v < 3; ++v) dx[v] = _mm256_add_pd(dx[v], _mm256_mul_pd(_mm256_loadu_pd(&B(k, 4 * v)), b));
  }
  for (int v = 0; v < 3; ++v) _mm256_storeu_pd(x + 4 * v, _mm256_add_pd(_mm256_loadu_pd(x + 4 * v), dx[v]));
}

// Pqq += Rc Rm^T (6 x 4 by 4 x 6): each entry's four products summed in order from the
// first, then added to Pqq, as Eigen's lazyProduct; rows 0-3 and 4-5 of each column.
__attribute__((target("avx"))) inline void add_rank4(const Eigen::Matrix<double, 6, 4>& Rc,
                                                     const Eigen::Matrix<double, 6, 4>& Rm,
                                                     Eigen::Matrix<double, 6, 6>& Pqq) {
  for (int j = 0; j < 6; ++j) {
    V hi = _mm256_mul_pd(_mm256_loadu_pd(&Rc(0, 0)), _mm256_set1_pd(Rm(j, 0)));
    __m128d lo = _mm_mul_pd(_mm_loadu_pd(&Rc(4, 0)), _mm_set1_pd(Rm(j, 0)));
    for (int k = 1; k < 4; ++k) {
      hi = _mm256_add_pd(_mm256_mul_pd(_mm256_loadu_pd(&Rc(0, k)), _mm256_set1_pd(Rm(j, k))), hi);
      lo = _mm_add_pd(_mm_mul_pd(_mm_loadu_pd(&Rc(4, k)), _mm_set1_pd(Rm(j, k))), lo);
    }
    _mm256_storeu_pd(&Pqq(0, j), _mm256_add_pd(_mm256_loadu_pd(&Pqq(0, j)), hi));
    _mm_storeu_pd(&Pqq(4, j), _mm_add_pd(_mm_loadu_pd(&Pqq(4, j)), lo));
  }
}

template <int D, int... J>
__attribute__((target("avx"))) void subtract_gram(const BMat<D>& B, Eigen::Matrix<double, D, D>& P,
                                                  std::integer_sequence<int, J...>) {
  (subtract_gram_column<J, D>(B, P), ...);
  if constexpr (D == kFMaxDim) mirror_lower12(P);
}
}  // namespace avx

// AVX needs the CPU's flag and the OS's saving of the ymm registers; libgcc checks both.
const bool kCpuHasAvx = [] {
  __builtin_cpu_init();  // this runs as a static initialiser, maybe before libgcc's own
  return __builtin_cpu_supports("avx") != 0;
}();
#else
const bool kCpuHasAvx = false;
#endif
std::atomic<bool> g_vector_kernels{kCpuHasAvx};

// S = L L^T; the 12-state filter by the LDL^T recurrence, with A as scratch.
template <int D>
bool factor(const ZMat& S, ZMat& L, ZMat& A) {
  constexpr auto kCols = std::make_integer_sequence<int, kZDim>{};
  if constexpr (D == kFMaxDim) {
#if GFIMU_AVX_KERNELS
    if (vector_kernels()) return avx::ldl_columns(S, L, A, kCols);
#endif
    return ldl_columns(S, L, A, kCols);
  } else {
    (void)A;
#if GFIMU_AVX_KERNELS
    if (vector_kernels()) return avx::cholesky_columns(S, L, kCols);
#endif
    return cholesky(S, L);
  }
}

template <int D>
void substitute(const ZMat& L, BMat<D>& B) {
#if GFIMU_AVX_KERNELS
  if (vector_kernels()) return avx::forward_substitute<D>(L, B);
#endif
  forward_substitute<D>(L, B);
}

template <int D>
void downdate(const BMat<D>& B, Eigen::Matrix<double, D, D>& P) {
#if GFIMU_AVX_KERNELS
  if (vector_kernels()) return avx::subtract_gram(B, P, std::make_integer_sequence<int, D>{});
#endif
  subtract_gram(B, P, std::make_integer_sequence<int, D>{});
}

// P = (P + P^T) / 2, entry by entry over one triangle: the diagonal stays as it is (x + x
// and the halving are exact) and both entries of a pair get the same 0.5 (a + b).
template <typename Mat>
void average_pair(Mat& P, Eigen::Index i, Eigen::Index j) {
  const double v = 0.5 * (P(i, j) + P(j, i));
  P(i, j) = v;
  P(j, i) = v;
}
template <int N, int I, int J, typename Mat>
void symmetrise_from(Mat& P) {  // fixed size: the pairs (I, J), (I + 1, J), ... unrolled
  if constexpr (J < N) {
    if constexpr (I < N) {
      average_pair(P, I, J);
      symmetrise_from<N, I + 1, J>(P);
    } else {
      symmetrise_from<N, J + 2, J + 1>(P);
    }
  }
}
template <typename Mat>
void symmetrise(Mat& P) {
  if constexpr (Mat::RowsAtCompileTime != Eigen::Dynamic) {
    symmetrise_from<Mat::RowsAtCompileTime, 1, 0>(P);
  } else {
    for (Eigen::Index j = 0; j < P.cols(); ++j) {
      for (Eigen::Index i = j + 1; i < P.rows(); ++i) average_pair(P, i, j);
    }
  }
}

// The strictly upper triangle of P from its lower one.
template <typename Mat>
void mirror_lower(Mat& P) {
  for (Eigen::Index j = 0; j < P.cols(); ++j) {
    for (Eigen::Index i = j + 1; i < P.rows(); ++i) P(j, i) = P(i, j);
  }
}

// m.allFinite() without its per-entry branches: 0 * v is +-0 for every finite v and NaN
// for an infinite or NaN one, so the sum of the products is 0 exactly when all are finite
// (a sum of zeros cannot overflow). Vectorised: a quarter of the instructions for 12 x 12.
template <typename M>
bool all_finite(const M& m) {
  return (m.array() * 0.0).sum() == 0.0;
}

// mirror_lower() and all_finite() of the filter's P, by the AVX kernels where it is 12 x 12.
template <typename Mat>
void mirror_cov(Mat& P) {
#if GFIMU_AVX_KERNELS
  if constexpr (std::is_same_v<Mat, Eigen::Matrix<double, kFMaxDim, kFMaxDim>>) {
    if (vector_kernels()) return avx::mirror_lower12(P);
  }
#endif
  mirror_lower(P);
}

template <typename Mat>
bool finite_cov(const Mat& P) {
#if GFIMU_AVX_KERNELS
  if constexpr (std::is_same_v<Mat, Eigen::Matrix<double, kFMaxDim, kFMaxDim>>) {
    if (vector_kernels()) return avx::all_finite12(P);
  }
#endif
  return all_finite(P);
}

// chol(A) of a 3x3 symmetric matrix: the operations of Eigen's LLT<Matrix3d>
// (llt_inplace::unblocked, LLT.h) in its order, without its copies and L1 norm. False
// where LLT fails (a pivot <= 0); L then holds the partial factor as LLT's would.
bool cholesky3(const Eigen::Matrix3d& A, Eigen::Matrix3d& L) {
  L << A(0, 0), 0, 0, A(1, 0), A(1, 1), 0, A(2, 0), A(2, 1), A(2, 2);
  double x = L(0, 0);
  if (x <= 0.0) return false;
  L(0, 0) = x = std::sqrt(x);
  L(1, 0) /= x;
  L(2, 0) /= x;
  x = L(1, 1) - L(1, 0) * L(1, 0);
  if (x <= 0.0) return false;
  L(1, 1) = x = std::sqrt(x);
  L(2, 1) -= L(2, 0) * L(1, 0);
  L(2, 1) /= x;
  x = L(2, 2) - (L(2, 0) * L(2, 0) + L(2, 1) * L(2, 1));
  if (x <= 0.0) return false;
  L(2, 2) = std::sqrt(x);
  return true;
}

// Permutation between [w, a, dw] (filter) and [a, w, dw] (published): swap the first two
// 3-blocks.
constexpr int kPerm[9] = {3, 4, 5, 0, 1, 2, 6, 7, 8};
}  // namespace

bool cpu_has_avx() { return kCpuHasAvx; }
bool set_vector_kernels(bool on) {
  g_vector_kernels.store(on && kCpuHasAvx, std::memory_order_relaxed);
  return vector_kernels();
}
bool vector_kernels() { return g_vector_kernels.load(std::memory_order_relaxed); }

XVec to_published(const XVec& xf) {
  XVec x;
  for (int i = 0; i < kXDim; ++i) x(i) = xf(kPerm[i]);
  return x;
}
XMat to_published(const XMat& Pf) {
  XMat P;
  for (int i = 0; i < kXDim; ++i) {
    for (int j = 0; j < kXDim; ++j) P(i, j) = Pf(kPerm[i], kPerm[j]);
  }
  return P;
}
XVec to_filter(const XVec& x) { return to_published(x); }  // the permutation is an involution

template <int N, int D>
Ukf<N, D>::Ukf(const Model& model, const FilterConfig& cfg) : cfg_(cfg) {
  const int n = model.size();
  if ((N != Eigen::Dynamic && n != N) || n > kMaxN) {
    throw ModelError("Ukf<" + std::to_string(N) + "> cannot run a model with " + std::to_string(n) + " sensors");
  }
  A_ = model.A();
  offset_ = model.offset();
  // z-space measurement (precomputed per model): Rz = (A^T R^-1 A)^-1 and the
  // noise-weighted projection of eq. 3, Rz A^T R^-1.
  const Eigen::VectorXd rinv = model.noise_var().cwiseInverse();
  const Eigen::MatrixXd info = model.A().transpose() * rinv.asDiagonal() * model.A();
  Eigen::LLT<Eigen::MatrixXd> llt(info);
  if (llt.info() != Eigen::Success) throw ModelError("A^T R^-1 A is not positive definite");
  Rz_ = llt.solve(Eigen::MatrixXd::Identity(kZDim, kZDim));
  symmetrise(Rz_);
  proj_ = Rz_ * model.A().transpose() * rinv.asDiagonal();

  // Merwe scaled sigma-point weights.
  constexpr double kN = D;
  if (!sigma_spread_positive(cfg_, D)) {
    throw ModelError("filter: alpha^2 (" + std::to_string(D) + " + kappa) must be > 0");
  }
  lambda_ = cfg_.alpha * cfg_.alpha * (kN + cfg_.kappa) - kN;
  gamma2_ = kN + lambda_;
  wc0_ = lambda_ / (kN + lambda_) + (1.0 - cfg_.alpha * cfg_.alpha + cfg_.beta);
  wi_ = 1.0 / (2.0 * (kN + lambda_));

  P0_.setZero();
  P0_.diagonal().template segment<3>(kFW).setConstant(cfg_.init_std_w * cfg_.init_std_w);
  P0_.diagonal().template segment<3>(kFA).setConstant(cfg_.init_std_a * cfg_.init_std_a);
  P0_.diagonal().template segment<3>(kFDw).setConstant(cfg_.init_std_dw * cfg_.init_std_dw);
  if constexpr (D == kFMaxDim) {
    if (!(cfg_.lin_tau > 0.0) || !(cfg_.lin_std > 0.0)) {
      throw ModelError("filter.linear_accel: tau and std must be > 0");
    }
    // a_lin starts at its stationary distribution; a_B's own uncertainty includes it.
    P0_.diagonal().template segment<3>(kFL).setConstant(cfg_.lin_std * cfg_.lin_std);
  }
  P_ = P0_;
}

template <int N, int D>
void Ukf<N, D>::init(const YVec& y) {
  const ZVec z = proj_ * (y - offset_);  // eq. 3, noise-weighted for N > 12
  x_.template segment<3>(kFW) = omega_from_z(z);
  x_.template segment<3>(kFA) = z.template segment<3>(kZA);
  x_.template segment<3>(kFDw) = z.template segment<3>(kZDw);
  if constexpr (D == kFMaxDim) x_.template segment<3>(kFL).setZero();
  P_ = P0_;
  if (!x_.allFinite()) x_.setZero();
}

template <int N, int D>
void Ukf<N, D>::mirror_w() {
  x_.template segment<3>(kFW) = -x_.template segment<3>(kFW);
  // P' = S P S with S = diag(-1 on w, 1): flip the w rows and columns.
  P_.template topRows<3>() *= -1.0;
  P_.template leftCols<3>() *= -1.0;
}

template <int N, int D>
void Ukf<N, D>::reset_from(const YVec& y) {
  ++counters_.resets;
  init(y);
}

template <int N, int D>
void Ukf<N, D>::predict(double dt) {
  double ql = 0.0;  // variance of v_lin (D = 12)
  if constexpr (D == kFMaxDim) {
    // filter.linear_accel: g_B = a_B - a_lin rotates (under rotating_a), a_lin decays.
    //   a_B' = g + dT g x w + phi a_lin,  a_lin' = phi a_lin,  phi = exp(-dT / tau)
    // Jacobian rows of a_B: F_aw = dT [g]x, F_aa = I - dT [w]x, F_al = (phi - 1) I + dT [w]x.
    const Vec3 w = x_.template segment<3>(kFW);
    const Vec3 l = x_.template segment<3>(kFL);
    const Vec3 g = x_.template segment<3>(kFA) - l;
    if (lin_memo_.stale(dt)) {  // ukf.hpp, DtMemo
      lin_phi_ = std::exp(-dt / cfg_.lin_tau);
      lin_var_ = -std::expm1(-2.0 * dt / cfg_.lin_tau);  // 1 - phi^2
    }
    const double phi = lin_phi_;
    x_.template segment<3>(kFA) = (cfg_.rotating_a ? Vec3(g + dt * g.cross(w)) : g) + phi * l;
    x_.template segment<3>(kFL) = phi * l;
    x_.template segment<3>(kFW) += dt * x_.template segment<3>(kFDw);
    // F P F^T by blocks, rows then columns, as below. With C_w, C_a, C_l the w, a_B and
    // a_lin columns of P, the a_B columns of P F^T are
    //   C_a F_aa^T + C_w F_aw^T + C_l F_al^T = C_a + (phi - 1) C_l + dT (C_w [g]x^T - (C_a - C_l) [w]x^T),
    // and M [v]x^T = [c2 vy - c1 vz, c0 vz - c2 vx, c1 vx - c0 vy] column by column: two
    // such products instead of three 3x3 ones. The rows come from the columns of the
    // symmetric P before the step.
    //
    // Only the lower triangle of F P F^T is formed, and mirrored after Q (below): the row
    // step updates the w rows at the w and dw columns only, the column step the a_B
    // columns from row kFA and the a_lin columns in their diagonal block; every other
    // entry it would touch is above the diagonal.
    const double pm1 = phi - 1.0;
    const Vec3 gd = cfg_.rotating_a ? Vec3(dt * g) : Vec3::Zero(), wd = cfg_.rotating_a ? Vec3(dt * w) : Vec3::Zero();
    // R = the a_B columns of P F^T from row From down: segments of whole columns, vectorised.
    const auto a_cols = [&](auto from, Eigen::Matrix<double, D - decltype(from)::value, 3>& R) {
      constexpr int kFrom = decltype(from)::value, kLen = D - kFrom;
      using Col = Eigen::Matrix<double, kLen, 1>;
      const auto seg = [&](int c) -> Col { return P_.col(c).template segment<kLen>(kFrom); };
      const Col ca[3] = {seg(kFA), seg(kFA + 1), seg(kFA + 2)}, cl[3] = {seg(kFL), seg(kFL + 1), seg(kFL + 2)},
                cw[3] = {seg(kFW), seg(kFW + 1), seg(kFW + 2)};
      Col r[3];
      a_col_entries(ca, cl, cw, pm1, gd, wd, r);
      for (int k = 0; k < 3; ++k) R.col(k) = r[k];
    };
#if GFIMU_AVX_KERNELS
    const auto a_cols_of = [&](auto from, Eigen::Matrix<double, D - decltype(from)::value, 3>& R) {
      if (vector_kernels()) {
        avx::a_cols12<decltype(from)::value>(P_, pm1, gd, wd, R);
      } else {
        a_cols(from, R);
      }
    };
#else
    const auto& a_cols_of = a_cols;
#endif
    Eigen::Matrix<double, D, 3> Ra;
    Eigen::Matrix<double, D - kFA, 3> Ca;
    a_cols_of(std::integral_constant<int, 0>{}, Ra);
    P_.template block<3, 3>(kFW, kFW) += dt * P_.template block<3, 3>(kFDw, kFW);
    P_.template block<3, 3>(kFW, kFDw) += dt * P_.template block<3, 3>(kFDw, kFDw);
    P_.template middleRows<3>(kFA) = Ra.transpose();
    P_.template middleRows<3>(kFL) *= phi;
    a_cols_of(std::integral_constant<int, kFA>{}, Ca);
    P_.template leftCols<3>() += dt * P_.template middleCols<3>(kFDw);
    P_.template block<D - kFA, 3>(kFA, kFA) = Ca;
    P_.template block<3, 3>(kFL, kFL) *= phi;
    F_w_ = w;
    F_a_ = g;
    last_phi_ = phi;
    // v_lin enters a_lin and, through it, a_B: var s^2 (1 - phi^2), scaled like a_B's noise
    // and by (1 + |a_lin|^2 / burst^2): a body that is accelerating changes its
    // acceleration faster than one at rest (the movements of a hand come in bursts).
    const double burst = cfg_.lin_burst > 0.0 ? 1.0 + l.squaredNorm() / (cfg_.lin_burst * cfg_.lin_burst) : 1.0;
    ql = cfg_.lin_std * cfg_.lin_std * lin_var_ * noise_scale_a() * burst;
  } else if (cfg_.rotating_a) {
    // a_B rotates with the body, a' = a + dT (a x w); its Jacobian F_aa = I - dT [w]x,
    // F_aw = dT [a]x propagates P (the bilinear term's second-order effect is O(dT^2)).
    const Vec3 w = x_.template segment<3>(kFW);
    const Vec3 a = x_.template segment<3>(kFA);
    const Eigen::Matrix3d Faa = Eigen::Matrix3d::Identity() - dt * skew(w), Faw = dt * skew(a);
    x_.template segment<3>(kFA) += dt * a.cross(w);
    x_.template segment<3>(kFW) += dt * x_.template segment<3>(kFDw);
    // F P F^T in place, by blocks of F = [I 0 dT I; Faw Faa 0; 0 0 I]: rows, then columns,
    // each a-block from the old w and a blocks (a quarter of the flops of two 9x9 products).
    const Eigen::Matrix<double, 3, kXDim> Ra =
        (Faw * P_.template topRows<3>()).eval() + Faa * P_.template middleRows<3>(kFA);
    P_.template topRows<3>() += dt * P_.template bottomRows<3>();
    P_.template middleRows<3>(kFA) = Ra;
    const Eigen::Matrix<double, kXDim, 3> Ca =
        (P_.template leftCols<3>() * Faw.transpose()).eval() + P_.template middleCols<3>(kFA) * Faa.transpose();
    P_.template leftCols<3>() += dt * P_.template rightCols<3>();
    P_.template middleCols<3>(kFA) = Ca;
    F_w_ = w;  // for last_F()
    F_a_ = a;
  } else {
    // eq. 4: x_k = F x_{k-1}, F = I except dw -> w with gain dT.
    x_.template segment<3>(kFW) += dt * x_.template segment<3>(kFDw);
    // F P F^T in place: rows, then columns.
    P_.template topRows<3>() += dt * P_.template bottomRows<3>();
    P_.template leftCols<3>() += dt * P_.template rightCols<3>();
  }
  // Q: v_dw enters dw directly and w through dT (eq. 4).
  last_dt_ = dt;
  const double qa = cfg_.q_a * cfg_.q_a * dt * noise_scale_a();
  const double qdw = cfg_.q_dw * cfg_.q_dw * dt * noise_scale_dw();
  const double qw = cfg_.q_w * cfg_.q_w * dt;
  // The integration of w (filter_config.hpp): eq. 4's backward Euler, the trapezoid rule
  // or white jerk. The paper's terms keep their arithmetic (model: paper bit-identical).
  using I = FilterConfig::Integration;
  const double qww = cfg_.integration == I::kEuler       ? qdw * dt * dt
                     : cfg_.integration == I::kTrapezoid ? qdw * dt * dt / 4.0
                                                         : qdw * dt * dt / 3.0;
  const double qwdw = cfg_.integration == I::kEuler ? qdw * dt : qdw * dt / 2.0;
  for (int i = 0; i < 3; ++i) {
    P_(kFA + i, kFA + i) += qa;
    P_(kFDw + i, kFDw + i) += qdw;
    P_(kFW + i, kFW + i) += qww + qw;
    P_(kFW + i, kFDw + i) += qwdw;
    P_(kFDw + i, kFW + i) += qwdw;
  }
  if constexpr (D == kFMaxDim) {
    for (int i = 0; i < 3; ++i) {
      P_(kFA + i, kFA + i) += ql;
      P_(kFL + i, kFL + i) += ql;
      P_(kFA + i, kFL + i) += ql;
      P_(kFL + i, kFA + i) += ql;
    }
    mirror_cov(P_);  // the lower triangle formed above
  } else {
    symmetrise(P_);
  }
}

template <int N, int D>
typename Ukf<N, D>::FMat Ukf<N, D>::last_F() const {
  FMat F = FMat::Identity();
  F.template block<3, 3>(kFW, kFDw).diagonal().setConstant(last_dt_);
  if (cfg_.rotating_a) {
    F.template block<3, 3>(kFA, kFA) = Eigen::Matrix3d::Identity() - last_dt_ * skew(F_w_);
    F.template block<3, 3>(kFA, kFW) = last_dt_ * skew(F_a_);
  }
  if constexpr (D == kFMaxDim) {
    F.template block<3, 3>(kFA, kFL) = (last_phi_ - 1.0) * Eigen::Matrix3d::Identity();
    if (cfg_.rotating_a) F.template block<3, 3>(kFA, kFL) += last_dt_ * skew(F_w_);
    F.template block<3, 3>(kFL, kFL) = last_phi_ * Eigen::Matrix3d::Identity();
  }
  return F;
}

template <int N, int D>
void Ukf<N, D>::repair_P() {
  // Symmetrise and add growing diagonal jitter; as a last resort fall back to P0.
  ++counters_.cholesky_recoveries;
  symmetrise(P_);
  const double scale = std::max(1e-12, P_.diagonal().cwiseAbs().maxCoeff());
  for (double eps = 1e-12; eps <= 1e-3; eps *= 100.0) {
    FMat Pj = P_;
    Pj.diagonal().array() += eps * scale;
    Eigen::LLT<FMat> llt(Pj);
    if (llt.info() == Eigen::Success && (Pj.diagonal().array() > 0.0).all()) {
      P_ = Pj;
      return;
    }
  }
  P_ = P0_;
}

template <int N, int D>
bool Ukf<N, D>::update(const YVec& y) {
  bool clean = true;
  // Coefficient-based products: for these fixed sizes Eigen's GEMV kernel costs more than
  // the arithmetic (same sums, same order).
  const auto project = [&] { zhat_.noalias() = proj_.lazyProduct(y - offset_); };
#if GFIMU_AVX_KERNELS
  if (N == 12 && vector_kernels()) {
    if constexpr (N == 12) avx::project12(proj_.data(), y.data(), offset_.data(), zhat_.data());
  } else {
    project();
  }
#else
  project();
#endif

  // The sigma points are x and x +- gamma L_i, L = chol(P) in the order [w, a, dw]: only
  // L_0..L_2 move w, and their w-block is chol(P_ww).
  Eigen::Matrix3d Lw;
  if (!cholesky3(P_.template topLeftCorner<3, 3>(), Lw) || !(P_.diagonal().array() > 0.0).all()) {
    repair_P();
    clean = false;
    cholesky3(P_.template topLeftCorner<3, 3>(), Lw);
  }
  const Eigen::Matrix3d Pww = P_.template topLeftCorner<3, 3>();
  const Vec3 m = x_.template segment<3>(kFW);
  const Vec6 p(Pww(0, 0), Pww(1, 1), Pww(2, 2), Pww(0, 1), Pww(0, 2), Pww(1, 2));

  // Unscented mean of z: the quadratic terms gain the w covariance, E[wi wj] = mi mj + Pij.
  ZVec zbar;
  zbar.template head<3>() = x_.template segment<3>(kFA);
  zbar.template segment<3>(3) = x_.template segment<3>(kFDw);
  zbar.template tail<6>() = quad(m) + p;

  // Cross-covariance Pxz (D x 12): exact for the linear entries, P_xw J^T for the quadratic.
  Eigen::Matrix<double, D, kZDim> Pxz;
  Pxz.template leftCols<6>() = P_.template middleCols<6>(kFA);
  Mat6 Pqq;
  if constexpr (D == kFMaxDim) {
    // J = d quad(w) / dw at the mean has one or two entries a row (quad(w) = [wx^2, wy^2,
    // wz^2, wx wy, wx wz, wy wz]):
    // P_xw J^T column by column from the nonzero ones, a third of the dense product's
    // arithmetic; and J P_ww J^T row by row from its top (w) rows, G = P_ww J^T. Only
    // rounding differs from the dense products (12 states, not bound to earlier output).
    const auto c = [&](int k) { return P_.col(kFW + k); };
    Pxz.col(6) = (2 * m.x()) * c(0);
    Pxz.col(7) = (2 * m.y()) * c(1);
    Pxz.col(8) = (2 * m.z()) * c(2);
    Pxz.col(9) = m.y() * c(0) + m.x() * c(1);
    Pxz.col(10) = m.z() * c(0) + m.x() * c(2);
    Pxz.col(11) = m.z() * c(1) + m.y() * c(2);
    const Eigen::Matrix<double, 3, 6> G = Pxz.template block<3, 6>(kFW, 6);
    Pqq.row(0) = (2 * m.x()) * G.row(0);
    Pqq.row(1) = (2 * m.y()) * G.row(1);
    Pqq.row(2) = (2 * m.z()) * G.row(2);
    Pqq.row(3) = m.y() * G.row(0) + m.x() * G.row(1);
    Pqq.row(4) = m.z() * G.row(0) + m.x() * G.row(2);
    Pqq.row(5) = m.z() * G.row(1) + m.y() * G.row(2);
  } else {
    Mat63 J;  // d quad(w) / dw at the mean
    J << 2 * m.x(), 0, 0, 0, 2 * m.y(), 0, 0, 0, 2 * m.z(), m.y(), m.x(), 0, m.z(), 0, m.x(), 0, m.z(), m.y();
    Pxz.template rightCols<6>().noalias() = P_.template leftCols<3>() * J.transpose();
    Pqq = J * Pww * J.transpose();
  }

  // Pzz + Rz. The quadratic block adds to J P_ww J^T the fourth-order terms of the sigma
  // points: the centre and the 2 D - 6 points that leave w unchanged deviate by -p, the 6
  // that move it by +-gamma J L_i + r_i with r_i = gamma^2 quad(L_i) - p.
  if constexpr (D == kFMaxDim) {
    // The four rank-one terms as one 6 x 4 x 6 product, [p r_0 r_1 r_2] diag(c) [...]^T.
    Eigen::Matrix<double, 6, 4> Rm, Rc;
    Rm.col(0) = p;
    for (int i = 0; i < 3; ++i) Rm.col(1 + i) = gamma2_ * quad(Lw.col(i)) - p;
    Rc.col(0) = (wc0_ + static_cast<double>(2 * D - 6) * wi_) * p;
    Rc.template rightCols<3>() = (2.0 * wi_) * Rm.template rightCols<3>();
    const auto rank4 = [&] { Pqq.noalias() += Rc.lazyProduct(Rm.transpose()); };
#if GFIMU_AVX_KERNELS
    if (vector_kernels()) {
      avx::add_rank4(Rc, Rm, Pqq);
    } else {
      rank4();
    }
#else
    rank4();
#endif
  } else {
    Pqq.noalias() += (wc0_ + static_cast<double>(2 * D - 6) * wi_) * p * p.transpose();
    for (int i = 0; i < 3; ++i) {
      const Vec6 r = gamma2_ * quad(Lw.col(i)) - p;
      Pqq.noalias() += (2.0 * wi_) * r * r.transpose();
    }
  }
  ZMat S;  // [P_ll Pxz_lq; Pxz_lq^T Pqq] + Rz, each block and its Rz in one pass
  S.template topLeftCorner<6, 6>() = P_.template block<6, 6>(kFA, kFA) + Rz_.template topLeftCorner<6, 6>();
  S.template topRightCorner<6, 6>() = Pxz.template block<6, 6>(kFA, 6) + Rz_.template topRightCorner<6, 6>();
  S.template bottomLeftCorner<6, 6>() =
      Pxz.template block<6, 6>(kFA, 6).transpose() + Rz_.template bottomLeftCorner<6, 6>();
  S.template bottomRightCorner<6, 6>() = Pqq + Rz_.template bottomRightCorner<6, 6>();

  if (cfg_.adaptive && last_dt_ > 0.0) {
    // Normalised innovations of the a_B and dw entries (per entry, ~1 when consistent).
    const ZVec nu = zhat_ - zbar;
    double ea = 0, edw = 0;
    for (int i = 0; i < 3; ++i) {
      ea += nu(kZA + i) * nu(kZA + i) / S(kZA + i, kZA + i);
      edw += nu(kZDw + i) * nu(kZDw + i) / S(kZDw + i, kZDw + i);
    }
    // Fast attack (a surprising innovation raises the noise at once), slow release over
    // adapt_tau, so that the onset of a fast movement is not lagged.
    double decay;
    if constexpr (D == kFMaxDim) {
      if (decay_memo_.stale(last_dt_)) decay_ = std::exp(-last_dt_ / cfg_.adapt_tau);
      decay = decay_;
    } else {
      decay = std::exp(-last_dt_ / cfg_.adapt_tau);
    }
    eps_a_ = std::max(ea / 3.0 * noise_scale_a(), 1.0 + (eps_a_ - 1.0) * decay);
    eps_dw_ = std::max(edw / 3.0 * noise_scale_dw(), 1.0 + (eps_dw_ - 1.0) * decay);
  }
  ZMat& L = L_;
  if (!factor<D>(S, L, A_ldl_)) {
    ++counters_.cholesky_recoveries;
    clean = false;
    symmetrise(S);
    S += Rz_;  // the measurement noise alone is positive definite
    if (!factor<D>(S, L, A_ldl_)) {
      reset_from(y);
      return false;
    }
  }
  // With S = L L^T: B = L^-1 [Pxz^T nu] by forward substitution; then K nu = B_x^T b_nu,
  // K S K^T = B_x^T B_x and NIS = |b_nu|^2.
  BMat<D> B;
  B.template leftCols<D>() = Pxz.transpose();
  B.col(D) = zhat_ - zbar;
  substitute<D>(L, B);
  // x += B_x^T b_nu: each entry's 12 products summed in order from zero, then added to x, as
  // Eigen's column-major GEMV kernel does (GeneralMatrixVector.h), along B's rows at once.
  const auto add_gain = [&] {
    FVec dx = FVec::Zero();
    for (int k = 0; k < kZDim; ++k) dx += B.row(k).template head<D>().transpose() * B(k, D);
    x_ += dx;
  };
#if GFIMU_AVX_KERNELS
  if (D == kFMaxDim && vector_kernels()) {
    if constexpr (D == kFMaxDim) avx::add_gain12(B, x_.data());
  } else {
    add_gain();
  }
#else
  add_gain();
#endif
  // P - B_x^T B_x, lower triangle, then mirrored (P stays exactly symmetric).
  downdate<D>(B, P_);
  nis_ = B.col(D).squaredNorm();

  if (!all_finite(x_) || !finite_cov(P_) || !std::isfinite(nis_)) {
    reset_from(y);
    nis_ = 0.0;
    return false;
  }
  return clean;
}

template <int N, int D>
typename Ukf<N, D>::YVec Ukf<N, D>::residual(const YVec& y) const {
  YVec r = y - offset_;
  r.noalias() -= A_ * zhat_;
  return r;
}

template class Ukf<12>;
template class Ukf<Eigen::Dynamic>;
template class Ukf<12, kFMaxDim>;
template class Ukf<Eigen::Dynamic, kFMaxDim>;

}  // namespace gfimu
