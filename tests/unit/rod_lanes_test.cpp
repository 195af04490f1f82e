// The lane sweeps (rod_lanes.hpp) must give each lane what the single sweep
// of rod.hpp gives for that lane's loads: the Jacobian's columns are
// differences of lanes, its base point a single sweep.
#include <gtest/gtest.h>

#include <random>
#include <string>

#include "rod/rod_lanes.hpp"
#include "rod/rod_tangent.hpp"

namespace {

using ccr::RodPiece;
using ccr::Transform;
using ccr::Vec3;
using ccr::Vec6;

constexpr int kLanes = 8;

struct Rod {
  std::vector<RodPiece> pieces;
  Transform base;
};

/// Three pieces of different properties; the middle one long-stepped so that
/// its Magnus steps turn by more than 0.1 rad (se3Exp's sin/cos branch).
Rod threePieceRod() {
  Rod rod;
  RodPiece a;
  a.length = 0.6;
  a.steps = 24;
  a.compliance = Vec3(1.1, 0.9, 1.3);
  a.precurvature = Vec3(0.0, 0.5, 0.0);
  RodPiece b = a;
  b.length = 0.4;
  b.steps = 2;
  b.compliance = Vec3(2.0, 1.7, 2.5);
  b.precurvature = Vec3(0.3, 2.0, 0.1);
  RodPiece c = a;
  c.length = 0.1;
  c.steps = 5;
  c.compliance = Vec3(0.3, 0.25, 0.4);
  c.precurvature = Vec3::Zero();
  rod.pieces = {a, b, c};
  rod.base.R = ccr::so3Exp(Vec3(0.2, -0.4, 0.7));
  rod.base.p = Vec3(0.1, -0.3, 0.2);
  return rod;
}

double poseDistance(const Transform& x, const Transform& y) {
  return (x.p - y.p).norm() + (x.R - y.R).norm();
}

/// Every lane against its own single sweep, loads random per lane; the
/// lanes swept in blocks of Block.
template <int Block>
void expectLanesMatchSingleSweepsInBlocks(const Rod& rod, const std::vector<std::vector<Vec6>>& lane_jumps) {
  SCOPED_TRACE("blocks of " + std::to_string(Block) + " lanes");
  const int count = static_cast<int>(rod.pieces.size());
  int steps = 0;
  for (const RodPiece& p : rod.pieces) steps += p.steps;
  ccr::rod::LaneSweep<kLanes> lanes;
  lanes.reserve(count, steps);
  std::vector<ccr::rod::LaneJump<kLanes>> jumps(count);
  for (int j = 0; j < count; ++j)
    for (int l = 0; l < kLanes; ++l)
      for (int i = 0; i < 6; ++i) jumps[j].w[i][l] = lane_jumps[l][j][i];
  ccr::rod::sweepBackwardLanes<kLanes, Block>(rod.pieces.data(), count, jumps.data(), lanes);
  ccr::rod::sweepForwardLanes<kLanes, Block>(rod.pieces.data(), count, rod.base, lanes);

  ccr::RodSweep single;
  single.reserve(count, steps);
  for (int l = 0; l < kLanes; ++l) {
    ccr::rod::sweepBackward(rod.pieces.data(), count, lane_jumps[l].data(), ccr::Integrator::kMagnus, single);
    ccr::rod::sweepForward(rod.pieces.data(), count, rod.base, ccr::Integrator::kMagnus, single);
    for (int j = 0; j < count; ++j)
      EXPECT_LT(poseDistance(lanes.end(j, l), single.pieces[j].pose_end), 1e-14)
          << "lane " << l << " piece " << j;
  }
}

/// Every block width a machine may take (the vector width: 2, 4 or 8
/// doubles), whichever this one compiles by default.
void expectLanesMatchSingleSweeps(const Rod& rod, const std::vector<std::vector<Vec6>>& lane_jumps) {
  expectLanesMatchSingleSweepsInBlocks<2>(rod, lane_jumps);
  expectLanesMatchSingleSweepsInBlocks<4>(rod, lane_jumps);
  expectLanesMatchSingleSweepsInBlocks<8>(rod, lane_jumps);
}

TEST(RodLanes, EveryLaneIsItsOwnSingleSweep) {
  const Rod rod = threePieceRod();
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> load(-0.8, 0.8);
  std::vector<std::vector<Vec6>> lane_jumps(kLanes, std::vector<Vec6>(rod.pieces.size()));
  for (auto& lane : lane_jumps)
    for (Vec6& w : lane)
      for (int i = 0; i < 6; ++i) w[i] = load(rng);
  expectLanesMatchSingleSweeps(rod, lane_jumps);
}

TEST(RodLanes, UnloadedLanesAndUnloadedPieces) {
  // Loads only at the middle piece's end, zero in some lanes: the distal
  // piece is unloaded in every lane (exact arc), the others in some only.
  const Rod rod = threePieceRod();
  std::vector<std::vector<Vec6>> lane_jumps(kLanes, std::vector<Vec6>(rod.pieces.size(), Vec6::Zero()));
  for (int l = 0; l < kLanes; ++l)
    if (l % 3 != 0) lane_jumps[l][1] << 0.1 * l, -0.2, 0.05, 0.3, -0.1 * l, 0.02;
  expectLanesMatchSingleSweeps(rod, lane_jumps);
  // A whole block of lanes unloaded (lanes 0-3) on pieces the others load.
  for (int l = 0; l < kLanes; ++l)
    if (l < 4)
      lane_jumps[l][1].setZero();
    else
      lane_jumps[l][1] << -0.1 * l, 0.2, 0.05, -0.3, 0.1 * l, 0.02;
  expectLanesMatchSingleSweeps(rod, lane_jumps);
}

TEST(RodLanes, ReusedBuffersFollowPiecesThatChanged) {
  // The sweeps keep an unloaded piece's arc between calls: a piece whose
  // length or precurvature changed (a new insertion, a knob) must get its
  // own arc, in the single sweep as in the lanes.
  Rod rod = threePieceRod();
  const int count = static_cast<int>(rod.pieces.size());
  std::vector<std::vector<Vec6>> lane_jumps(kLanes, std::vector<Vec6>(count, Vec6::Zero()));
  for (int l = 0; l < kLanes; ++l) lane_jumps[l][0] << 0.1, -0.2 * l, 0.05, 0.3, -0.1, 0.02 * l;
  expectLanesMatchSingleSweeps(rod, lane_jumps);  // pieces 1 and 2 unloaded
  ccr::RodSweep reused;
  reused.reserve(count, 40);
  ccr::rod::sweepBackward(rod.pieces.data(), count, lane_jumps[1].data(), ccr::Integrator::kMagnus, reused);
  ccr::rod::sweepForward(rod.pieces.data(), count, rod.base, ccr::Integrator::kMagnus, reused);
  const Transform before = reused.pieces[2].pose_end;
  rod.pieces[1].precurvature.y() += 0.25;
  rod.pieces[2].length *= 1.5;
  ccr::rod::sweepBackward(rod.pieces.data(), count, lane_jumps[1].data(), ccr::Integrator::kMagnus, reused);
  ccr::rod::sweepForward(rod.pieces.data(), count, rod.base, ccr::Integrator::kMagnus, reused);
  ccr::RodSweep fresh;
  fresh.reserve(count, 40);
  ccr::rod::sweepBackward(rod.pieces.data(), count, lane_jumps[1].data(), ccr::Integrator::kMagnus, fresh);
  ccr::rod::sweepForward(rod.pieces.data(), count, rod.base, ccr::Integrator::kMagnus, fresh);
  EXPECT_GT(poseDistance(before, fresh.pieces[2].pose_end), 1e-3);
  for (int j = 0; j < count; ++j)
    EXPECT_EQ(poseDistance(reused.pieces[j].pose_end, fresh.pieces[j].pose_end), 0.0) << "piece " << j;
  expectLanesMatchSingleSweeps(rod, lane_jumps);  // fresh lane buffers inside; see below for reused ones
  ccr::rod::LaneSweep<kLanes> lanes;
  lanes.reserve(count, 40);
  std::vector<ccr::rod::LaneJump<kLanes>> jumps(count);
  for (int j = 0; j < count; ++j)
    for (int l = 0; l < kLanes; ++l)
      for (int i = 0; i < 6; ++i) jumps[j].w[i][l] = lane_jumps[l][j][i];
  rod.pieces[1].precurvature.y() -= 0.25;
  ccr::rod::sweepBackwardLanes<kLanes>(rod.pieces.data(), count, jumps.data(), lanes);
  ccr::rod::sweepForwardLanes<kLanes>(rod.pieces.data(), count, rod.base, lanes);
  rod.pieces[1].precurvature.y() += 0.25;
  ccr::rod::sweepBackwardLanes<kLanes>(rod.pieces.data(), count, jumps.data(), lanes);
  ccr::rod::sweepForwardLanes<kLanes>(rod.pieces.data(), count, rod.base, lanes);
  EXPECT_LT(poseDistance(lanes.end(2, 1), fresh.pieces[2].pose_end), 1e-14);
}

TEST(RodTangent, VariationalEquationsAgreeWithCentralDifferences) {
  // The tangent sweep differentiates every RK4 stage and Magnus step; central
  // differences of single sweeps (step 1e-5, error ~1e-10) must agree, and
  // the nominal it carries must be the single sweep's.
  const Rod rod = threePieceRod();
  const int count = static_cast<int>(rod.pieces.size());
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> load(-0.8, 0.8);
  std::vector<Vec6> jumps(count);
  for (Vec6& w : jumps)
    for (int i = 0; i < 6; ++i) w[i] = load(rng);
  std::vector<ccr::rod::LaneJump<kLanes>> directions(count);
  for (auto& d : directions)
    for (int i = 0; i < 6; ++i)
      for (int l = 0; l < kLanes; ++l) d.w[i][l] = load(rng);
  int steps = 0;
  for (const RodPiece& p : rod.pieces) steps += p.steps;
  ccr::rod::TangentSweep<kLanes> tangent;
  tangent.reserve(count, steps);
  ccr::rod::sweepTangent<kLanes>(rod.pieces.data(), count, jumps.data(), directions.data(), rod.base,
                                 tangent);

  ccr::RodSweep single;
  single.reserve(count, steps);
  auto sweepWith = [&](const std::vector<Vec6>& w) {
    ccr::rod::sweepBackward(rod.pieces.data(), count, w.data(), ccr::Integrator::kMagnus, single);
    ccr::rod::sweepForward(rod.pieces.data(), count, rod.base, ccr::Integrator::kMagnus, single);
    std::vector<Transform> ends;
    for (int j = 0; j < count; ++j) ends.push_back(single.pieces[j].pose_end);
    return ends;
  };
  const std::vector<Transform> nominal = sweepWith(jumps);
  for (int j = 0; j < count; ++j) EXPECT_LT(poseDistance(tangent.ends[j].g, nominal[j]), 1e-14);
  const double eps = 1e-5;
  for (int l = 0; l < kLanes; ++l) {
    std::vector<Vec6> plus = jumps, minus = jumps;
    for (int j = 0; j < count; ++j)
      for (int i = 0; i < 6; ++i) {
        plus[j][i] += eps * directions[j].w[i][l];
        minus[j][i] -= eps * directions[j].w[i][l];
      }
    const std::vector<Transform> p = sweepWith(plus), m = sweepWith(minus);
    for (int j = 0; j < count; ++j) {
      ccr::Mat3 dR;
      Vec3 dp;
      for (int i = 0; i < 9; ++i) dR.data()[i] = tangent.ends[j].dR[i][l];
      for (int i = 0; i < 3; ++i) dp[i] = tangent.ends[j].dp[i][l];
      const ccr::Mat3 fd_R = (p[j].R - m[j].R) / (2.0 * eps);
      const Vec3 fd_p = (p[j].p - m[j].p) / (2.0 * eps);
      const double scale = 1.0 + fd_R.norm() + fd_p.norm();
      EXPECT_LT(((dR - fd_R).norm() + (dp - fd_p).norm()) / scale, 1e-9) << "lane " << l << " piece " << j;
    }
  }
}

}  // namespace
