// The paired backward sweep (rod_pair.hpp) must give each of its two rods
// what the single sweep of rod.hpp gives that rod: the solver sweeps the
// robots of a system in pairs and everything downstream (forward sweep,
// residual, tip poses) reads the same RodSweep fields. The single sweep is
// the same kernel at half the vector width, so both are also held against a
// plain textbook RK4 written out here.
#include <gtest/gtest.h>

#include <random>

#include "rod/rod.hpp"

namespace {

using ccr::RodPiece;
using ccr::RodSweep;
using ccr::Vec3;
using ccr::Vec6;

struct LoadedRod {
  std::vector<RodPiece> pieces;
  std::vector<Vec6> jumps;
  int steps() const {
    int s = 0;
    for (const RodPiece& p : pieces) s += p.steps;
    return s;
  }
};

/// A rod of `count` pieces of random properties and step counts; loads at
/// random piece ends (some left zero, so that tip-side pieces can be
/// unloaded arcs).
LoadedRod randomRod(std::mt19937& rng, int count, double load_probability) {
  std::uniform_real_distribution<double> U(-1.0, 1.0), P(0.0, 1.0);
  std::uniform_int_distribution<int> steps(1, 30);
  LoadedRod rod;
  for (int j = 0; j < count; ++j) {
    RodPiece p;
    p.length = 0.05 + 0.5 * P(rng);
    p.steps = steps(rng);
    p.compliance = Vec3(1.0 + U(rng) * 0.5, 1.0 + U(rng) * 0.5, 1.2 + U(rng) * 0.5);
    p.precurvature = Vec3(0.3 * U(rng), 2.0 * U(rng), 0.1 * U(rng));
    rod.pieces.push_back(p);
    Vec6 w = Vec6::Zero();
    if (P(rng) < load_probability)
      for (int i = 0; i < 6; ++i) w[i] = 0.5 * U(rng);
    rod.jumps.push_back(w);
  }
  return rod;
}

RodSweep singleSweep(const LoadedRod& rod) {
  RodSweep sweep;
  sweep.reserve(static_cast<int>(rod.pieces.size()), rod.steps());
  ccr::rod::sweepBackward(rod.pieces.data(), static_cast<int>(rod.pieces.size()), rod.jumps.data(),
                          ccr::Integrator::kMagnus, sweep);
  return sweep;
}

/// Classic RK4 towards the base with the Hermite midpoint curvature, as
/// plainly as it can be written (docs/model.md: n' = -u x n, m' = -u x m -
/// e3 x n, u = K^-1 m + u0).
RodSweep referenceSweep(const LoadedRod& rod) {
  RodSweep sweep;
  const int count = static_cast<int>(rod.pieces.size());
  sweep.reserve(count, rod.steps());
  int first = 0;
  for (int j = 0; j < count; ++j) {
    sweep.pieces[j].first_step = first;
    first += rod.pieces[j].steps;
  }
  const Vec3 e3(0.0, 0.0, 1.0);
  Vec6 y = Vec6::Zero();
  for (int j = count - 1; j >= 0; --j) {
    const RodPiece& p = rod.pieces[j];
    auto curvature = [&](const Vec6& v) -> Vec3 {
      return p.compliance.cwiseProduct(v.tail<3>()) + p.precurvature;
    };
    auto rate = [&](const Vec6& v) {
      const Vec3 u = curvature(v), n = v.head<3>(), m = v.tail<3>();
      Vec6 d;
      d << -u.cross(n), -u.cross(m) - e3.cross(n);
      return d;
    };
    y += rod.jumps[j];
    ccr::RodPieceState& state = sweep.pieces[j];
    state.y_end = y;
    state.unloaded = y.isZero(0.0);
    ccr::RodStep* steps = sweep.steps.data() + state.first_step;
    const double h = p.length / p.steps;
    for (int k = p.steps - 1; k >= 0; --k) {
      if (state.unloaded) {
        steps[k] = {p.precurvature, p.precurvature, p.precurvature};
        continue;
      }
      const Vec6 k1 = rate(y), k2 = rate(y - 0.5 * h * k1), k3 = rate(y - 0.5 * h * k2),
                 k4 = rate(y - h * k3);
      const Vec6 y_lo = y - h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
      steps[k].u_hi = curvature(y);
      steps[k].u_lo = curvature(y_lo);
      steps[k].u_mid = 0.5 * (steps[k].u_lo + steps[k].u_hi) +
                       (h / 8.0) * p.compliance.cwiseProduct(rate(y_lo).tail<3>() - k1.tail<3>());
      y = y_lo;
    }
    state.y_start = y;
  }
  return sweep;
}

/// Largest difference between two sweeps of one rod, over every field the
/// forward sweep and the solver read.
double sweepDifference(const LoadedRod& rod, const RodSweep& a, const RodSweep& b, std::string* where) {
  double worst = 0.0;
  auto see = [&](double d, const std::string& what) {
    if (!(d <= worst)) {
      worst = d;
      *where = what;
    }
  };
  for (size_t j = 0; j < rod.pieces.size(); ++j) {
    const std::string piece = "piece " + std::to_string(j);
    if (a.pieces[j].first_step != b.pieces[j].first_step || a.pieces[j].unloaded != b.pieces[j].unloaded) {
      *where = piece + ": layout";
      return INFINITY;
    }
    see((a.pieces[j].y_start - b.pieces[j].y_start).norm(), piece + " y_start");
    see((a.pieces[j].y_end - b.pieces[j].y_end).norm(), piece + " y_end");
  }
  for (int k = 0; k < rod.steps(); ++k) {
    const std::string step = "step " + std::to_string(k);
    see((a.steps[k].u_lo - b.steps[k].u_lo).norm(), step + " u_lo");
    see((a.steps[k].u_mid - b.steps[k].u_mid).norm(), step + " u_mid");
    see((a.steps[k].u_hi - b.steps[k].u_hi).norm(), step + " u_hi");
  }
  return worst;
}

void expectPairMatchesSingles(const LoadedRod& a, const LoadedRod& b, const std::string& label) {
  const RodSweep single_a = singleSweep(a), single_b = singleSweep(b);
  RodSweep pair_a, pair_b;
  pair_a.reserve(static_cast<int>(a.pieces.size()), a.steps());
  pair_b.reserve(static_cast<int>(b.pieces.size()), b.steps());
  ccr::rod::sweepBackwardPair(a.pieces.data(), static_cast<int>(a.pieces.size()), a.jumps.data(), pair_a,
                              b.pieces.data(), static_cast<int>(b.pieces.size()), b.jumps.data(), pair_b);
  std::string where;
  // Same operations in the same order; only the contraction into fused
  // multiply-adds may differ: rounding, relative to values of order one.
  EXPECT_LE(sweepDifference(a, single_a, pair_a, &where), 1e-12) << label << ", rod a, " << where;
  EXPECT_LE(sweepDifference(b, single_b, pair_b, &where), 1e-12) << label << ", rod b, " << where;
  // Against the textbook RK4: the stages' sums are grouped differently.
  EXPECT_LE(sweepDifference(a, referenceSweep(a), single_a, &where), 1e-11) << label << ", rod a, " << where;
  EXPECT_LE(sweepDifference(b, referenceSweep(b), single_b, &where), 1e-11) << label << ", rod b, " << where;
}

TEST(RodPair, EachRodGetsItsSingleSweep) {
  std::mt19937 rng(11);
  std::uniform_int_distribution<int> pieces(1, 6);
  for (int trial = 0; trial < 200; ++trial) {
    const LoadedRod a = randomRod(rng, pieces(rng), trial % 3 == 0 ? 1.0 : 0.5);
    const LoadedRod b = randomRod(rng, pieces(rng), trial % 5 == 0 ? 1.0 : 0.5);
    expectPairMatchesSingles(a, b, "trial " + std::to_string(trial));
  }
}

TEST(RodPair, AnUnloadedRodIsAllArcsBesideALoadedOne) {
  std::mt19937 rng(3);
  LoadedRod a = randomRod(rng, 4, 1.0);
  LoadedRod b = randomRod(rng, 3, 0.0);
  for (Vec6& w : b.jumps) w.setZero();
  expectPairMatchesSingles(a, b, "b unloaded");
  expectPairMatchesSingles(b, a, "a unloaded");
  const RodSweep single_b = singleSweep(b);
  for (size_t j = 0; j < b.pieces.size(); ++j) EXPECT_TRUE(single_b.pieces[j].unloaded);
}

TEST(RodPair, RodsOfVeryDifferentLengthsFinishApart) {
  std::mt19937 rng(5);
  LoadedRod a = randomRod(rng, 1, 1.0);
  a.pieces[0].steps = 1;
  LoadedRod b = randomRod(rng, 6, 1.0);
  for (RodPiece& p : b.pieces) p.steps = 40;
  expectPairMatchesSingles(a, b, "short a");
  expectPairMatchesSingles(b, a, "short b");
}

}  // namespace
