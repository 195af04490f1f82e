#include "numerics/eigenvalues.hpp"

#include <algorithm>
#include <cfloat>
#include <cmath>

namespace ccr {
namespace {

/// A Householder reflector P = I - beta v v^T with P u = (alpha, 0, ...),
/// made in place: v overwrites u (the caller's column below the
/// subdiagonal, or the bulge's three entries), so any size needs no buffer.
/// beta = 0 means P = I (u is already of that form; v is then unset).
struct Reflector {
  const double* v = nullptr;
  int m = 0;
  double beta = 0.0;
  double alpha = 0.0;

  Reflector(double* u, int length) : v(u), m(length) {
    // The tail's squares summed directly: near convergence it is tiny next
    // to u[0]^2, and norm2 - u[0]^2 would be rounding noise.
    double tail2 = 0.0;
    for (int i = 1; i < m; ++i) tail2 += u[i] * u[i];
    alpha = u[0];
    if (tail2 == 0.0) return;  // nothing below the first entry
    const double norm2 = u[0] * u[0] + tail2;
    alpha = u[0] > 0.0 ? -std::sqrt(norm2) : std::sqrt(norm2);
    u[0] -= alpha;  // no cancellation: alpha has the sign opposite to u[0]
    beta = 2.0 / (u[0] * u[0] + tail2);
  }
};

class Hessenberg {
 public:
  Hessenberg(double* a, int n) : a_(a), n_(n) {}
  double& operator()(int i, int j) { return a_[i + n_ * j]; }
  double* column(int i, int j) { return a_ + i + n_ * j; }

  /// P from the left on rows r0.., columns c0..c1.
  void left(const Reflector& p, int r0, int c0, int c1) {
    if (p.beta == 0.0) return;
    for (int j = c0; j <= c1; ++j) {
      double s = 0.0;
      for (int i = 0; i < p.m; ++i) s += p.v[i] * (*this)(r0 + i, j);
      s *= p.beta;
      for (int i = 0; i < p.m; ++i) (*this)(r0 + i, j) -= s * p.v[i];
    }
  }
  /// P from the right on rows q0..q1, columns c0..
  void right(const Reflector& p, int q0, int q1, int c0) {
    if (p.beta == 0.0) return;
    for (int i = q0; i <= q1; ++i) {
      double s = 0.0;
      for (int j = 0; j < p.m; ++j) s += (*this)(i, c0 + j) * p.v[j];
      s *= p.beta;
      for (int j = 0; j < p.m; ++j) (*this)(i, c0 + j) -= s * p.v[j];
    }
  }

 private:
  double* a_;
  int n_;
};

/// Reduction to upper Hessenberg form by Householder similarity transforms
/// (n - 2 reflectors of the full column below the subdiagonal). Reflector k
/// lives in column k below the subdiagonal while it is applied: neither
/// product reads or writes column k (the left one starts at column k + 1,
/// the right one acts on columns k + 1..), which is set afterwards.
void reduceToHessenberg(double* a, int n) {
  Hessenberg H(a, n);
  for (int k = 0; k + 2 < n; ++k) {
    const int m = n - k - 1;  // rows k+1 .. n-1
    const Reflector p(H.column(k + 1, k), m);
    if (p.beta == 0.0) continue;
    H.left(p, k + 1, k + 1, n - 1);
    H.right(p, 0, n - 1, k + 1);
    H(k + 1, k) = p.alpha;
    for (int i = 1; i < m; ++i) H(k + 1 + i, k) = 0.0;
  }
}

/// The eigenvalues of [[a, b], [c, d]] (real ones with im exactly 0).
void twoByTwo(double a, double b, double c, double d, double* re, double* im) {
  const double mean = 0.5 * (a + d), p = 0.5 * (a - d);
  const double disc = p * p + b * c;
  if (disc >= 0.0) {
    // The root of larger magnitude directly, the other from the determinant
    // (no cancellation between mean and the square root).
    const double root = std::sqrt(disc);
    const double big = mean + (mean >= 0.0 ? root : -root);
    const double det = a * d - b * c;
    re[0] = big;
    re[1] = big != 0.0 ? det / big : 0.0;
    im[0] = im[1] = 0.0;
  } else {
    const double imag = std::sqrt(-disc);
    re[0] = re[1] = mean;
    im[0] = imag;
    im[1] = -imag;
  }
}

}  // namespace

bool hessenbergQrEigenvalues(double* a, int n, double* re, double* im) {
  if (n <= 0) return true;
  reduceToHessenberg(a, n);
  Hessenberg H(a, n);
  double norm = 0.0;  // for deflation next to zero diagonal entries
  for (int j = 0; j < n; ++j)
    for (int i = 0; i <= std::min(n - 1, j + 1); ++i) norm += std::abs(H(i, j));
  int hi = n - 1, iterations = 0, since_deflation = 0;
  const int max_iterations = 30 * n;
  while (hi >= 0) {
    // The unreduced window [l, hi]: scan up for a negligible subdiagonal.
    int l = hi;
    for (; l > 0; --l) {
      double scale = std::abs(H(l - 1, l - 1)) + std::abs(H(l, l));
      if (scale == 0.0) scale = norm;
      if (std::abs(H(l, l - 1)) <= DBL_EPSILON * scale) {
        H(l, l - 1) = 0.0;
        break;
      }
    }
    if (l == hi) {  // a 1 x 1 block
      re[hi] = H(hi, hi);
      im[hi] = 0.0;
      --hi;
      since_deflation = 0;
      continue;
    }
    if (l == hi - 1) {  // a 2 x 2 block
      twoByTwo(H(hi - 1, hi - 1), H(hi - 1, hi), H(hi, hi - 1), H(hi, hi), re + hi - 1, im + hi - 1);
      hi -= 2;
      since_deflation = 0;
      continue;
    }
    if (++iterations > max_iterations) return false;
    ++since_deflation;
    // Shifts: the eigenvalues of the trailing 2 x 2 block, as their sum s and
    // product t; after every 10 steps without deflation an ad hoc pair
    // breaks the cycles that exact shifts can fall into.
    double s = H(hi - 1, hi - 1) + H(hi, hi);
    double t = H(hi - 1, hi - 1) * H(hi, hi) - H(hi - 1, hi) * H(hi, hi - 1);
    if (since_deflation % 10 == 0) {
      const double w = std::abs(H(hi, hi - 1)) + std::abs(H(hi - 1, hi - 2));
      s = 1.5 * w + H(hi, hi);
      t = w * w;
    }
    // First column of (H - r1)(H - r2) restricted to the window: the bulge.
    double u[3];
    u[0] = H(l, l) * H(l, l) + H(l, l + 1) * H(l + 1, l) - s * H(l, l) + t;
    u[1] = H(l + 1, l) * (H(l, l) + H(l + 1, l + 1) - s);
    u[2] = H(l + 1, l) * H(l + 2, l + 1);
    for (int k = l; k <= hi - 2; ++k) {
      const Reflector p(u, 3);
      const int c0 = std::max(l, k - 1);
      H.left(p, k, c0, hi);
      H.right(p, l, std::min(k + 3, hi), k);
      if (k > l) H(k + 1, k - 1) = H(k + 2, k - 1) = 0.0;  // the bulge moved on
      // The bulge's next column: column k below the subdiagonal.
      u[0] = H(k + 1, k);
      u[1] = H(k + 2, k);
      u[2] = k + 3 <= hi ? H(k + 3, k) : 0.0;
    }
    // Last reflector: rows hi-1, hi.
    const Reflector p(u, 2);
    H.left(p, hi - 1, hi - 2, hi);
    H.right(p, l, hi, hi - 1);
    H(hi, hi - 2) = 0.0;
  }
  return true;
}

}  // namespace ccr
