// The assembly path's eigenvalue routine (src/numerics/eigenvalues.hpp) against
// Eigen's general EigenSolver: the same spectra on random, symmetric,
// triangular and permutation matrices of sizes 1 to 12 over six orders of
// magnitude and of sizes past 64 (a system of 11 or more couplings; the
// reflectors once had a buffer of 64), known spectra exactly where they are
// exact, and the same counts of eigenvalues left of the imaginary axis and on
// the negative real axis, which is what the branch check reads.
#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <complex>
#include <random>
#include <vector>

#include "numerics/eigenvalues.hpp"
#include "sanitizer_build.hpp"

namespace {

// Under the sanitizer run the test code, Eigen's solver with it, is
// unoptimised: fewer draws there.
using ccr::test::sanitizerBuild;

using Spectrum = std::vector<std::complex<double>>;

Spectrum ours(const Eigen::MatrixXd& a) {
  Eigen::MatrixXd h = a;
  const int n = static_cast<int>(a.rows());
  std::vector<double> re(n), im(n);
  EXPECT_TRUE(ccr::hessenbergQrEigenvalues(h.data(), n, re.data(), im.data()));
  Spectrum out;
  for (int i = 0; i < n; ++i) out.emplace_back(re[i], im[i]);
  return out;
}

Spectrum eigens(const Eigen::MatrixXd& a) {
  const Eigen::EigenSolver<Eigen::MatrixXd> solver(a, /*computeEigenvectors=*/false);
  Spectrum out;
  for (int i = 0; i < a.rows(); ++i) out.push_back(solver.eigenvalues()(i));
  return out;
}

/// Largest distance of a greedy one-to-one matching of the two spectra.
double mismatch(const Spectrum& a, const Spectrum& b) {
  std::vector<bool> used(b.size(), false);
  double worst = 0.0;
  for (const std::complex<double>& z : a) {
    size_t best = 0;
    double distance = INFINITY;
    for (size_t j = 0; j < b.size(); ++j)
      if (!used[j] && std::abs(z - b[j]) < distance) distance = std::abs(z - b[best = j]);
    used[best] = true;
    worst = std::max(worst, distance);
  }
  return worst;
}

struct Counts {
  int negative = 0, real_negative = 0;
  bool near_an_axis = false;  // counts there depend on rounding
};
Counts counts(const Spectrum& s, double scale) {
  Counts c;
  for (const std::complex<double>& z : s) {
    if (std::abs(z.real()) < 1e-6 * scale || (z.imag() != 0.0 && std::abs(z.imag()) < 1e-6 * scale))
      c.near_an_axis = true;
    if (z.real() >= 0.0) continue;
    ++c.negative;
    if (z.imag() == 0.0) ++c.real_negative;
  }
  return c;
}

}  // namespace

TEST(Eigenvalues, AgreeWithEigensGeneralSolver) {
  std::mt19937 rng(20261212);
  std::normal_distribution<double> normal(0.0, 1.0);
  std::uniform_real_distribution<double> decades(-3.0, 3.0);
  int compared_counts = 0;
  const int draws = sanitizerBuild() ? 50 : 150;
  for (int n = 1; n <= 12; ++n) {
    for (int rep = 0; rep < draws; ++rep) {
      Eigen::MatrixXd a(n, n);
      const double scale = std::pow(10.0, decades(rng));
      for (int i = 0; i < n; ++i)
        for (int j = 0; j < n; ++j) a(i, j) = scale * normal(rng);
      if (rep % 5 == 1) a = (a + a.transpose()).eval();
      if (rep % 7 == 2) a.triangularView<Eigen::StrictlyLower>().setZero();
      SCOPED_TRACE("n " + std::to_string(n) + ", draw " + std::to_string(rep));
      const Spectrum mine = ours(a), reference = eigens(a);
      EXPECT_LT(mismatch(mine, reference), 1e-10 * a.norm());
      const Counts c1 = counts(mine, a.norm()), c2 = counts(reference, a.norm());
      if (c1.near_an_axis || c2.near_an_axis) continue;
      ++compared_counts;
      EXPECT_EQ(c1.negative, c2.negative);
      EXPECT_EQ(c1.real_negative, c2.real_negative);
    }
  }
  EXPECT_GT(compared_counts, 10 * draws);  // of 12 * draws matrices, most have no eigenvalue near an axis
}

TEST(Eigenvalues, KnownSpectra) {
  // A cyclic permutation of 5: the fifth roots of unity (one real, two pairs).
  Eigen::MatrixXd cycle = Eigen::MatrixXd::Zero(5, 5);
  for (int i = 0; i + 1 < 5; ++i) cycle(i + 1, i) = 1.0;
  cycle(0, 4) = 1.0;
  Spectrum roots;
  for (int k = 0; k < 5; ++k) roots.push_back(std::polar(1.0, 2.0 * M_PI * k / 5.0));
  EXPECT_LT(mismatch(ours(cycle), roots), 1e-13);
  const Counts c = counts(ours(cycle), 1.0);
  EXPECT_EQ(c.negative, 2);
  EXPECT_EQ(c.real_negative, 0);

  // A rotation generator: +-i exactly complex, and a real -2 beside it.
  Eigen::MatrixXd rotation(3, 3);
  rotation << 0, -1, 0, 1, 0, 0, 0, 0, -2;
  const Spectrum r = ours(rotation);
  EXPECT_LT(mismatch(r, {{0, 1}, {0, -1}, {-2, 0}}), 1e-15);
  EXPECT_EQ(counts(r, 1.0).real_negative, 1);

  // Triangular: the diagonal, real (im exactly 0).
  Eigen::MatrixXd upper(4, 4);
  upper << -3, 1, 2, 3, 0, 5, 1, 1, 0, 0, -1e-3, 4, 0, 0, 0, 7;
  for (const std::complex<double>& z : ours(upper)) EXPECT_EQ(z.imag(), 0.0);
  EXPECT_LT(mismatch(ours(upper), {{-3, 0}, {5, 0}, {-1e-3, 0}, {7, 0}}), 1e-14);

  // The zero matrix, and a 1 x 1.
  EXPECT_LT(mismatch(ours(Eigen::MatrixXd::Zero(6, 6)), Spectrum(6, 0.0)), 1e-300);
  EXPECT_LT(mismatch(ours(Eigen::MatrixXd::Constant(1, 1, -4.5)), {{-4.5, 0}}), 1e-300);
}

TEST(Eigenvalues, LargeMatricesOfManyCouplings) {
  // 65 and 66 are just past the old buffer; 150 is 25 couplings (a case may
  // hold up to 256; larger sizes only cost time: 16 s under the sanitizers
  // at 400, 22 s at 150 once the test code there is unoptimised).
  std::mt19937 rng(20261217);
  std::normal_distribution<double> normal(0.0, 1.0);
  for (const int n : {65, 66, sanitizerBuild() ? 100 : 150}) {
    Eigen::MatrixXd a(n, n);
    for (int i = 0; i < n; ++i)
      for (int j = 0; j < n; ++j) a(i, j) = normal(rng);
    // A coupling Jacobian is dominated by its diagonal blocks: shift part of
    // the spectrum left so both counts are exercised.
    a.diagonal().array() -= 0.5 * std::sqrt(static_cast<double>(n));
    SCOPED_TRACE("n " + std::to_string(n));
    const Spectrum mine = ours(a), reference = eigens(a);
    EXPECT_LT(mismatch(mine, reference), 1e-9 * a.norm());
    const Counts c1 = counts(mine, a.norm()), c2 = counts(reference, a.norm());
    EXPECT_GT(c1.negative, 0);
    EXPECT_LT(c1.negative, n);
    if (c1.near_an_axis || c2.near_an_axis) continue;
    EXPECT_EQ(c1.negative, c2.negative);
    EXPECT_EQ(c1.real_negative, c2.real_negative);
  }
}

TEST(Eigenvalues, GivesUpInsteadOfSpinningOnANonFiniteMatrix) {
  // The solver's spectrum() relies on a false answer here (it then flags the
  // path branch_ambiguous rather than trusting counts): with a NaN nothing
  // ever deflates, so only the 30 n step limit ends the iteration.
  for (const int n : {3, 6, 12}) {
    Eigen::MatrixXd a = Eigen::MatrixXd::Identity(n, n);
    a(n - 1, 0) = std::nan("");
    std::vector<double> re(n), im(n);
    EXPECT_FALSE(ccr::hessenbergQrEigenvalues(a.data(), n, re.data(), im.data())) << "n " << n;
  }
}
