// The series behind every Magnus step (math.hpp): se3Exp's coefficients
// a = sin t / t, b = (1 - cos t) / t^2, c = (t - sin t) / t^3 as series in
// q = t^2, long (q < kSe3SeriesLimit) and short (q < kSe3ShortSeriesLimit),
// against the same series summed to twenty terms in long double (the closed
// forms cancel catastrophically at small t, so they cannot be the reference
// there).
#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "ccr/math.hpp"

namespace {

/// sum_n (-q)^n / (2n + first)!, twenty terms, long double.
long double reference(double q, int first) {
  long double sum = 0.0L, term = 1.0L;
  for (int k = 2; k <= first; ++k) term /= k;  // 1 / first!
  for (int n = 0; n < 20; ++n) {
    sum += term;
    term *= -static_cast<long double>(q) / ((2 * n + first + 1) * (2 * n + first + 2));
  }
  return sum;
}

void expectSeries(double q, bool short_form) {
  double a = 0, b = 0, c = 0;
  if (short_form) {
    ccr::se3ExpSeriesShort(q, a, b, c);
  } else {
    ccr::se3ExpSeries(q, a, b, c);
  }
  // Within a few units of the last place of each coefficient.
  EXPECT_NEAR(a, static_cast<double>(reference(q, 1)), 4e-16) << "a at q " << q;
  EXPECT_NEAR(b, static_cast<double>(reference(q, 2)), 2e-16) << "b at q " << q;
  EXPECT_NEAR(c, static_cast<double>(reference(q, 3)), 1e-16) << "c at q " << q;
}

TEST(Se3Series, LongSeriesOverItsRange) {
  for (int i = 0; i <= 1000; ++i) expectSeries(ccr::kSe3SeriesLimit * i / 1000.0 * (1.0 - 1e-12), false);
}

TEST(Se3Series, ShortSeriesOverItsRange) {
  for (int i = 0; i <= 1000; ++i) expectSeries(ccr::kSe3ShortSeriesLimit * i / 1000.0 * (1.0 - 1e-12), true);
  // Beyond its limit it is not accurate enough, which is why it has one.
  double a, b, c;
  ccr::se3ExpSeriesShort(0.25, a, b, c);
  EXPECT_GT(std::abs(a - static_cast<double>(reference(0.25, 1))), 1e-14);
}

TEST(Se3Series, MatchTheClosedFormsWhereTheyAreAccurate) {
  // At t near 0.5 the closed forms lose only a few digits to cancellation.
  const double t = 0.49, q = t * t;
  double a, b, c;
  ccr::se3ExpSeries(q, a, b, c);
  EXPECT_NEAR(a, std::sin(t) / t, 1e-15);
  EXPECT_NEAR(b, (1.0 - std::cos(t)) / q, 1e-14);
  EXPECT_NEAR(c, (t - std::sin(t)) / (q * t), 1e-13);
}

/// so3Log inverts so3Exp on both of its routes (the skew-part series below
/// 0.1 rad, the quaternion above) and across the switch between them.
TEST(So3Log, InvertsSo3ExpAtEveryAngle) {
  std::mt19937 rng(5);
  std::normal_distribution<double> normal(0.0, 1.0);
  std::vector<double> angles = {0.0, 1e-12, 1e-8, 1e-4, 0.01, 0.05, 0.3, 1.0, 2.0, 3.0, 3.14159};
  for (double a = 0.095; a < 0.106; a += 0.0005) angles.push_back(a);  // around the switch
  for (double angle : angles) {
    for (int trial = 0; trial < 20; ++trial) {
      ccr::Vec3 axis(normal(rng), normal(rng), normal(rng));
      axis.normalize();
      const ccr::Vec3 w = angle * axis;
      const ccr::Vec3 back = ccr::so3Log(ccr::so3Exp(w));
      EXPECT_LT((back - w).norm(), 1e-15 + 2e-15 * angle) << "angle " << angle;
    }
  }
}

}  // namespace
