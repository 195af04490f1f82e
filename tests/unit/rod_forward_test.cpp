// The forward sweep's Magnus composition (rod.hpp magnusPiece): however a
// piece's steps are grouped (eight-step chunks multiplied out in lanes for
// long pieces, batches of 8, 4 or 2 lanes for the rest), the pose must be
// the product of the steps' motions in order, as written out here step by
// step with se3Exp and plain matrix products.
#include <gtest/gtest.h>

#include <random>
#include <vector>

#include "rod/rod.hpp"

namespace {

using ccr::RodStep;
using ccr::Transform;
using ccr::Vec3;

/// One 4th-order Magnus step's motion from its curvature samples, the
/// textbook way: Omega = h/6 (xi_lo + 4 xi_mid + xi_hi) + h^2/12 [xi_lo, xi_hi]
/// with xi = (e3, u), then exp on SE(3).
Transform textbookStep(double h, const RodStep& s) {
  const Vec3 e3(0.0, 0.0, 1.0);
  const Vec3 w = (h / 6.0) * (s.u_lo + 4.0 * s.u_mid + s.u_hi) + (h * h / 12.0) * s.u_lo.cross(s.u_hi);
  // [xi_lo, xi_hi]'s linear part: u_lo x e3 - u_hi x e3.
  const Vec3 v = h * e3 + (h * h / 12.0) * (s.u_lo.cross(e3) - s.u_hi.cross(e3));
  return ccr::se3Exp(v, w);
}

std::vector<RodStep> randomSteps(std::mt19937& rng, int count, double curvature) {
  std::uniform_real_distribution<double> U(-1.0, 1.0);
  std::vector<RodStep> steps(count);
  for (RodStep& s : steps) {
    for (int i = 0; i < 3; ++i) {
      s.u_lo[i] = curvature * U(rng);
      s.u_mid[i] = curvature * U(rng);
      s.u_hi[i] = curvature * U(rng);
    }
  }
  return steps;
}

double maxPoseDifference(const Transform& a, const Transform& b) {
  return std::max((a.R - b.R).cwiseAbs().maxCoeff(), (a.p - b.p).cwiseAbs().maxCoeff());
}

TEST(RodForward, EveryGroupingOfStepsIsTheProductInOrder) {
  std::mt19937 rng(5);
  Transform base;
  base.R = ccr::so3Exp(Vec3(0.3, -0.7, 0.2));
  base.p = Vec3(0.1, -0.2, 0.4);
  // Curvatures that keep every step in the short series, that reach the
  // long one, and that turn a step by more than half a radian (se3Exp
  // itself, lane by lane).
  for (double curvature : {0.5, 8.0, 40.0}) {
    for (int count = 1; count <= 72; ++count) {
      const double h = 1.0 / count;
      const std::vector<RodStep> steps = randomSteps(rng, count, curvature);
      Transform expected = base;
      for (const RodStep& s : steps) expected = expected * textbookStep(h, s);
      Transform g = base;
      ccr::rod::magnusPiece(h, steps.data(), count, g);
      EXPECT_LT(maxPoseDifference(g, expected), 1e-13) << count << " steps, curvature " << curvature;
      // Still a rotation: the chunks' products are not renormalised.
      EXPECT_LT((g.R.transpose() * g.R - ccr::Mat3::Identity()).cwiseAbs().maxCoeff(), 1e-13);
    }
  }
}

TEST(RodForward, AGroupingDoesNotLeakBetweenPieces) {
  // Two pieces after each other, composed piece by piece, equal the
  // textbook product over both: no chunk or lane state is carried across.
  std::mt19937 rng(9);
  const std::vector<RodStep> first = randomSteps(rng, 37, 3.0), second = randomSteps(rng, 5, 3.0);
  Transform expected, g;
  for (const RodStep& s : first) expected = expected * textbookStep(0.02, s);
  for (const RodStep& s : second) expected = expected * textbookStep(0.03, s);
  ccr::rod::magnusPiece(0.02, first.data(), 37, g);
  ccr::rod::magnusPiece(0.03, second.data(), 5, g);
  EXPECT_LT(maxPoseDifference(g, expected), 1e-13);
}

}  // namespace
