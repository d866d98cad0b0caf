// The dense kernels of the UKF's update (ukf.cpp, gain_and_downdate), written for the fixed
// 12 x 12 innovation covariance S: its factorisation together with the solve L^-1 C, and the
// symmetric downdate of P. Eigen's LLT and triangular solver are made for large matrices
// and cost several times more at this size; here every column is an Eigen expression of
// compile-time length (the loops over columns are unrolled by std::integer_sequence), which
// the compiler maps to the target's vector unit: SSE2 or AVX on x86-64, NEON on arm64,
// scalar code elsewhere. One arithmetic path on every target.
//
// The factorisation is S = U D^-1 U^T, U lower triangular with U(j, j) = d_j (the LDL^T
// recurrence on unscaled columns: the Cholesky factor is L = U D^-1/2). It needs no square
// root, and from one pivot to the next the chain of dependent operations is one division.
// The Cholesky factor of the symmetric [S C; C^T X] has chol(S) in its top-left block and
// (L^-1 C)^T below it, whatever X; so the recurrence run on the 12 columns of the stacked
// M = [S; C^T] ((12 + K) x 12) yields U and V = (L^-1 C)^T D^1/2 at once. The update then
// needs only B^T B = V D^-1 V^T and B^T b = V D^-1 v for the columns of B = L^-1 C.
#pragma once

#include "model/model.hpp"

#include <Eigen/Dense>

#include <cmath>
#include <utility>

namespace gfimu::kernels {

// (P + P^T) / 2: a covariance kept symmetric against rounding.
template <typename Mat>
void symmetrise(Mat& P) {
  P = (0.5 * (P + P.transpose())).eval();
}

template <int K>
using Stacked = Eigen::Matrix<double, kZDim + K, kZDim>;

// Column J: M(J:, J) - sum_{k < J} M(J:, k) M(J, k) / d_k, in place (the columns before J
// already hold U and V). False if the pivot d_J is not positive and finite.
template <int J, int K>
bool factor_column(Stacked<K>& M, ZVec& inv_d) {
  constexpr int kLen = kZDim + K - J;
  Eigen::Matrix<double, kLen, 1> c = M.col(J).template tail<kLen>();
  for (int k = 0; k < J; ++k) c -= M.col(k).template tail<kLen>() * (M(J, k) * inv_d(k));
  const double d = c(0);
  if (!(d > 0.0) || !std::isfinite(d)) return false;
  M.col(J).template tail<kLen>() = c;
  inv_d(J) = 1.0 / d;
  return true;
}

template <int K, int... J>
bool factor_columns(Stacked<K>& M, ZVec& inv_d, std::integer_sequence<int, J...>) {
  return (factor_column<J, K>(M, inv_d) && ...);  // in order, stopping at the first failure
}

// M = [S; C^T] in, [U; V] out (the entries above U's diagonal are left as they were), and
// inv_d = 1 / diag(U). False if S is not positive definite. K is not deduced (callers name it).
template <int K>
bool factor_and_solve(Stacked<K>& M, ZVec& inv_d) {
  return factor_columns<K>(M, inv_d, std::make_integer_sequence<int, kZDim>{});
}

// Column J of P - V D^-1 V^T from the diagonal down (V: the D rows from kZDim of the
// factored M): sum_k V(J:, k) V(J, k) / d_k, then mirrored into row J.
template <int J, int D, int K>
void downdate_column(const Stacked<K>& M, const ZVec& inv_d, Eigen::Matrix<double, D, D>& P) {
  constexpr int kLen = D - J;
  const auto V = M.template middleRows<D>(kZDim);
  Eigen::Matrix<double, kLen, 1> g = V.col(0).template segment<kLen>(J) * (V(J, 0) * inv_d(0));
  for (int k = 1; k < kZDim; ++k) g += V.col(k).template segment<kLen>(J) * (V(J, k) * inv_d(k));
  P.col(J).template tail<kLen>() -= g;
  P.row(J).template tail<kLen>() = P.col(J).template tail<kLen>().transpose();
}

template <int D, int K, int... J>
void downdate_columns(const Stacked<K>& M, const ZVec& inv_d, Eigen::Matrix<double, D, D>& P,
                      std::integer_sequence<int, J...>) {
  (downdate_column<J, D, K>(M, inv_d, P), ...);
}

// P -= B_x^T B_x from the factored M: exactly symmetric (each pair of entries is one sum,
// written twice).
template <int D, int K>
void downdate(const Stacked<K>& M, const ZVec& inv_d, Eigen::Matrix<double, D, D>& P) {
  static_assert(K >= D);
  downdate_columns<D, K>(M, inv_d, P, std::make_integer_sequence<int, D>{});
}

}  // namespace gfimu::kernels
