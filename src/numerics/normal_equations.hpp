// The LM step's linear solve (src/solver/solver.cpp): the normal equations of a
// few unknowns. Internal to libccr; tests/unit/normal_equations_test.cpp
// checks it against Eigen.
#pragma once

#include <Eigen/Core>

namespace ccr {

/// Solves A y = b in place for the LM normal equations of a few unknowns,
/// where Eigen's pivoting LDLT costs more than the arithmetic: an LDL^T
/// factorisation without pivoting or square roots, one division per column
/// (a Cholesky's square roots and divisions in a row were most of its time).
/// False (b unchanged) if a pivot is not positive, e.g. a singular J with
/// vanishing damping. N: the size when known at compile time (the loops then
/// unroll), else Eigen::Dynamic and the runtime `size`. A and L are n x n
/// column-major; L's diagonal holds the pivots' inverses, its upper
/// triangle scratch.
template <int N>
bool ldltSolveInPlace(const double* A, double* L, double* b, int size) {
  const int n = N == Eigen::Dynamic ? size : N;
  // Column j: W_ij = A_ij - sum_{k<j} W_ik L_jk for i >= j (W = L D), d_j = W_jj,
  // L_ij = W_ij / d_j; W_ij is kept in the spare upper triangle, at (j, i).
  for (int j = 0; j < n; ++j) {
    double d = A[j + n * j];
    for (int k = 0; k < j; ++k) d -= L[k + n * j] * L[j + n * k];
    if (!(d > 0.0)) return false;
    const double inverse = 1.0 / d;
    L[j + n * j] = inverse;
    for (int i = j + 1; i < n; ++i) {
      double w = A[i + n * j];
      for (int k = 0; k < j; ++k) w -= L[k + n * i] * L[j + n * k];
      L[j + n * i] = w;
      L[i + n * j] = w * inverse;
    }
  }
  for (int i = 0; i < n; ++i) {  // L z = b (unit diagonal)
    double v = b[i];
    for (int k = 0; k < i; ++k) v -= L[i + n * k] * b[k];
    b[i] = v;
  }
  for (int i = 0; i < n; ++i) b[i] *= L[i + n * i];  // D^-1
  for (int i = n - 1; i >= 0; --i) {                 // L^T y = z (unit diagonal)
    double v = b[i];
    for (int k = i + 1; k < n; ++k) v -= L[k + n * i] * b[k];
    b[i] = v;
  }
  return true;
}

}  // namespace ccr
