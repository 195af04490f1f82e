// The LM step's solver of its normal equations (src/numerics/normal_equations.hpp)
// against Eigen's LLT: random symmetric positive definite matrices of sizes
// 1 to 12 with scales over twelve orders of magnitude (as J^T J of coupling
// unknowns in N and N mm has), in the fixed-size and dynamic-size forms the
// solver instantiates; and the refusal of matrices that are not positive
// definite, leaving the right-hand side as it was.
#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <random>

#include "numerics/normal_equations.hpp"

namespace {

/// A random SPD matrix D (M^T M + I / 10) D with D = diag(10^[-3, 3]).
Eigen::MatrixXd randomSpd(int n, std::mt19937& rng) {
  std::uniform_real_distribution<double> entry(-1.0, 1.0), exponent(-3.0, 3.0);
  Eigen::MatrixXd m(n, n);
  for (int i = 0; i < n * n; ++i) m.data()[i] = entry(rng);
  Eigen::VectorXd d(n);
  for (int i = 0; i < n; ++i) d(i) = std::pow(10.0, exponent(rng));
  const Eigen::MatrixXd core = m.transpose() * m + 0.1 * Eigen::MatrixXd::Identity(n, n);
  return d.asDiagonal() * core * d.asDiagonal();
}

template <int N>
Eigen::VectorXd solved(const Eigen::MatrixXd& a, const Eigen::VectorXd& b, bool* ok) {
  const int n = static_cast<int>(a.rows());
  Eigen::MatrixXd factor = Eigen::MatrixXd::Constant(n, n, 123.0);  // stale scratch must not matter
  Eigen::VectorXd y = b;
  *ok = ccr::ldltSolveInPlace<N>(a.data(), factor.data(), y.data(), n);
  return y;
}

/// Error of y against Eigen's solution, relative in the scaled norm the
/// diagonal scaling calls for.
double relativeError(const Eigen::MatrixXd& a, const Eigen::VectorXd& b, const Eigen::VectorXd& y) {
  const Eigen::VectorXd reference = a.llt().solve(b);
  const Eigen::VectorXd scale = a.diagonal().cwiseSqrt();
  return (scale.cwiseProduct(y - reference)).norm() / (scale.cwiseProduct(reference)).norm();
}

TEST(NormalEquations, MatchEigenOnRandomSpdMatricesOfEverySize) {
  std::mt19937 rng(20261212);
  std::uniform_real_distribution<double> entry(-1.0, 1.0);
  for (int n = 1; n <= 12; ++n) {
    for (int trial = 0; trial < 50; ++trial) {
      const Eigen::MatrixXd a = randomSpd(n, rng);
      Eigen::VectorXd b(n);
      for (int i = 0; i < n; ++i) b(i) = entry(rng) * std::sqrt(a(i, i));
      bool ok = false;
      const Eigen::VectorXd y = solved<Eigen::Dynamic>(a, b, &ok);
      ASSERT_TRUE(ok) << "n " << n;
      EXPECT_LT(relativeError(a, b, y), 1e-9) << "n " << n << " trial " << trial;
      if (n == 6 || n == 12) {
        const Eigen::VectorXd y_fixed = n == 6 ? solved<6>(a, b, &ok) : solved<12>(a, b, &ok);
        ASSERT_TRUE(ok);
        EXPECT_LT((y_fixed - y).norm(), 1e-12 * y.norm()) << "fixed-size form, n " << n;
      }
    }
  }
}

TEST(NormalEquations, RefuseMatricesThatAreNotPositiveDefinite) {
  const int n = 6;
  std::mt19937 rng(7);
  Eigen::MatrixXd a = randomSpd(n, rng);
  // An eigenvalue moved below zero: a negative pivot somewhere.
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(a);
  Eigen::VectorXd values = eig.eigenvalues();
  values(0) = -values(0);
  const Eigen::MatrixXd indefinite =
      eig.eigenvectors() * values.asDiagonal() * eig.eigenvectors().transpose();
  const Eigen::VectorXd b = Eigen::VectorXd::LinSpaced(n, 1.0, 2.0);
  for (const Eigen::MatrixXd& bad : {indefinite, Eigen::MatrixXd::Zero(n, n).eval()}) {
    bool ok = true;
    const Eigen::VectorXd y = solved<6>(bad, b, &ok);
    EXPECT_FALSE(ok);
    EXPECT_EQ(y, b) << "the right-hand side is left as it was";
    const Eigen::VectorXd y_dynamic = solved<Eigen::Dynamic>(bad, b, &ok);
    EXPECT_FALSE(ok);
    EXPECT_EQ(y_dynamic, b);
  }
  // A NaN pivot is refused too (the LM step then takes Eigen's LDLT).
  a(2, 2) = NAN;
  bool ok = true;
  solved<6>(a, b, &ok);
  EXPECT_FALSE(ok);
}

}  // namespace
