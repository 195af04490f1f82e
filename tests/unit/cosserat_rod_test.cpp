// Cosserat segments (ea_n, ga_n given: the rod stretches and shears, v =
// K_se^-1 n + e3) against closed forms: a bar stretches by FL/EA, a short
// cantilever's shear deflection FL/GA adds to FL^3/3EI, Clapeyron's energy;
// the three integrators on one large deflection; large rigidities converge
// to the Kirchhoff answer at first order in 1/EA. Agreement with the
// independent reference is in independent_agreement_test.cpp, the Jacobian
// against re-solves in analysis_test.cpp.
#include <gtest/gtest.h>

#include <cmath>
#include <iostream>
#include <optional>
#include <random>
#include <string>

#include "ccr/case.hpp"
#include "ccr/case_io.hpp"
#include "ccr/solver.hpp"
#include "ccr/system.hpp"
#include "rod/rod.hpp"
#include "rod/rod_cosserat.hpp"
#include "rod/rod_cosserat_lanes.hpp"

namespace ccr {
namespace {

/// One uniform segment of length L, fully inserted, along +z from the origin.
CaseSpec rod(double length_mm, double ei_nmm2, double gj_nmm2, std::optional<double> ea_n,
             std::optional<double> ga_n) {
  CaseSpec spec;
  RobotSpec r;
  r.name = "rod";
  SegmentSpec s;
  s.name = "body";
  s.length_mm = length_mm;
  s.ei1_nmm2 = s.ei2_nmm2 = ei_nmm2;
  s.gj_nmm2 = gj_nmm2;
  s.ea_n = ea_n;
  s.ga_n = ga_n;
  r.segments = {s};
  r.actuation.insertion_mm = length_mm;
  spec.robots = {r};
  spec.solver.tolerance = 1e-13;
  return spec;
}

LoadSpec tipForce(const Vec3& force_n, LoadFrame frame) {
  LoadSpec load;
  load.at = {"rod", "tip", ""};
  load.force_n = force_n;
  load.frame = frame;
  return load;
}

TEST(CosseratRod, AxialBarStretchesByFLOverEA) {
  // A straight bar under an axial tip force: n = F e3 all along, v = (1 +
  // F/EA) e3, so the tip moves by exactly FL/EA, and E = F^2 L / (2 EA).
  // Exact in every integrator (the strain is constant); a Kirchhoff bar does
  // not move.
  const double L = 50.0, EA = 2e4;
  for (Integrator integrator : {Integrator::kMagnus, Integrator::kRk4, Integrator::kEuler})
    for (LoadFrame frame : {LoadFrame::kLocal, LoadFrame::kWorld})
      for (double F : {40.0, -40.0}) {
        SCOPED_TRACE("integrator " + std::to_string(static_cast<int>(integrator)) + " frame " +
                     std::to_string(static_cast<int>(frame)) + " F " + std::to_string(F));
        CaseSpec spec = rod(L, 1000.0, 800.0, EA, 1e4);
        spec.solver.integrator = integrator;
        spec.loads = {tipForce(Vec3(0.0, 0.0, F), frame)};
        const Solution s = solveCase(spec);
        ASSERT_TRUE(s.summary.converged) << s.summary.briefReport();
        const Vec3 tip = s.robots[0].tip.position_mm;
        EXPECT_NEAR(tip.z(), L + F * L / EA, 1e-12 * L);
        EXPECT_LT(tip.head<2>().norm(), 1e-12 * L);
        EXPECT_NEAR(s.summary.elastic_energy_nmm, F * F * L / (2.0 * EA), 1e-10 * F * F * L / EA);
        CaseSpec kirchhoff = rod(L, 1000.0, 800.0, std::nullopt, std::nullopt);
        kirchhoff.solver.integrator = integrator;
        kirchhoff.loads = spec.loads;
        EXPECT_NEAR(solveCase(kirchhoff).robots[0].tip.position_mm.z(), L, 1e-12 * L);
      }
}

TEST(CosseratRod, ShortCantileverShearAddsFLOverGA) {
  // Timoshenko's cantilever under a transverse dead tip load, small
  // deflection: delta = F L^3 / (3 EI) + F L / GA, the cross-section turns
  // by F L^2 / (2 EI) whatever GA (shear tilts the centreline, not the
  // section), E = F delta / 2. A short, shear-soft rod so that both terms
  // count (shear is 3/8 of delta). The rest is geometric nonlinearity, of
  // second order in the angles: the tolerance is 10 (theta + gamma)^2 of
  // the deflection, theta the section's turn and gamma = F/GA the shear.
  const double L = 10.0, EI = 200.0, GA = 10.0, EA = 100.0;
  const double bending_per_n = L * L * L / (3.0 * EI), shear_per_n = L / GA;
  const double F = 1e-4 * L / (bending_per_n + shear_per_n);  // delta = 1e-4 L
  const double theta = F * L * L / (2.0 * EI), gamma = F / GA;
  const double second_order = 10.0 * (theta + gamma) * (theta + gamma);

  CaseSpec spec = rod(L, EI, 150.0, EA, GA);
  spec.loads = {tipForce(Vec3(F, 0.0, 0.0), LoadFrame::kWorld)};
  const Solution cosserat = solveCase(spec);
  ASSERT_TRUE(cosserat.summary.converged) << cosserat.summary.briefReport();
  const double delta = F * (bending_per_n + shear_per_n);
  EXPECT_NEAR(cosserat.robots[0].tip.position_mm.x(), delta, second_order * delta);
  std::cout << "cantilever: delta " << cosserat.robots[0].tip.position_mm.x() << " mm, FL^3/3EI + FL/GA "
            << delta << " mm, off by " << cosserat.robots[0].tip.position_mm.x() - delta << " (tolerance "
            << second_order * delta << ")\n";
  const Vec3 turn = so3Log(cosserat.robots[0].tip.orientation.toRotationMatrix());
  EXPECT_NEAR(turn.y(), theta, second_order * theta);
  EXPECT_NEAR(cosserat.summary.elastic_energy_nmm, 0.5 * F * delta, second_order * F * delta);

  CaseSpec kirchhoff_spec = rod(L, EI, 150.0, std::nullopt, std::nullopt);
  kirchhoff_spec.loads = spec.loads;
  const Solution kirchhoff = solveCase(kirchhoff_spec);
  ASSERT_TRUE(kirchhoff.summary.converged);
  const double delta_bending = F * bending_per_n;
  EXPECT_NEAR(kirchhoff.robots[0].tip.position_mm.x(), delta_bending, second_order * delta_bending);
  // The difference of the two is the shear term (and it is no rounding noise).
  const double shear = cosserat.robots[0].tip.position_mm.x() - kirchhoff.robots[0].tip.position_mm.x();
  EXPECT_NEAR(shear, F * shear_per_n, second_order * delta);
  EXPECT_GT(shear, 0.3 * delta);
}

TEST(CosseratRod, IntegratorsAgreeOnALargeDeflection) {
  // A cantilever bent far (PL^2/EI about 1.8) by a dead load, with shear
  // and stretch strains of about 0.5%: Magnus and RK4 (both 4th order)
  // agree closely; the Euler preset converges to the same answer at first
  // order.
  CaseSpec spec = rod(80.0, 400.0, 300.0, 80.0, 20.0);
  spec.loads = {tipForce(Vec3(0.1, 0.05, 0.02), LoadFrame::kWorld)};
  spec.solver.max_step_mm = 1.0;
  const Solution magnus = solveCase(spec);
  ASSERT_TRUE(magnus.summary.converged) << magnus.summary.briefReport();
  const Vec3 tip = magnus.robots[0].tip.position_mm;
  EXPECT_GT(tip.x(), 10.0);  // a large deflection indeed
  spec.solver.integrator = Integrator::kRk4;
  const Solution rk4 = solveCase(spec);
  ASSERT_TRUE(rk4.summary.converged);
  EXPECT_LT((rk4.robots[0].tip.position_mm - tip).norm(), 1e-5);
  spec.solver.integrator = Integrator::kEuler;
  double previous_error = 0.0;
  for (int elements : {400, 800}) {
    spec.solver.euler_elements_per_rod = elements;
    const Solution euler = solveCase(spec);
    ASSERT_TRUE(euler.summary.converged);
    const double error = (euler.robots[0].tip.position_mm - tip).norm();
    std::cout << "Euler, " << elements << " elements: " << error << " mm from Magnus\n";
    EXPECT_LT(error, 20.0 / elements) << elements << " elements";
    if (previous_error > 0.0) {
      EXPECT_NEAR(previous_error / error, 2.0, 0.3);  // first order
    }
    previous_error = error;
  }
}

/// The Cosserat supportive pair of tests/data with every EA and GA times `scale`.
CaseSpec scaledRigidities(double scale) {
  CaseSpec spec = loadCaseFile(std::string(CCR_TEST_DATA_DIR) + "/cosserat-supportive-3d.json");
  for (RobotSpec& r : spec.robots)
    for (SegmentSpec& s : r.segments) {
      *s.ea_n *= scale;
      *s.ga_n *= scale;
    }
  spec.solver.tolerance = 1e-12;
  return spec;
}

TEST(CosseratRod, LargeRigiditiesGiveTheKirchhoffAnswer) {
  // A coupled case (cold solve along the assembly path): the Cosserat answer
  // tends to the Kirchhoff one at first order in 1/EA, 1/GA.
  CaseSpec kirchhoff_spec = scaledRigidities(1.0);
  for (RobotSpec& r : kirchhoff_spec.robots)
    for (SegmentSpec& s : r.segments) s.ea_n = s.ga_n = std::nullopt;
  const Solution kirchhoff = solveCase(kirchhoff_spec);
  ASSERT_TRUE(kirchhoff.summary.converged);
  auto distance = [&](double scale) {
    const Solution s = solveCase(scaledRigidities(scale));
    EXPECT_TRUE(s.summary.converged) << scale << ": " << s.summary.briefReport();
    return (s.robots[0].tip.position_mm - kirchhoff.robots[0].tip.position_mm).norm();
  };
  const double at_catheter = distance(1.0), at_10 = distance(10.0), at_100 = distance(100.0);
  std::cout << "Cosserat - Kirchhoff operative tip: " << at_catheter << " mm (catheter EA, GA), " << at_10
            << " (x10), " << at_100 << " (x100)\n";
  EXPECT_GT(at_catheter, 1e-3);  // the option matters at a catheter's rigidities
  EXPECT_NEAR(at_catheter / at_10, 10.0, 1.5);
  EXPECT_NEAR(at_10 / at_100, 10.0, 0.5);
  EXPECT_LT(distance(1e9), 1e-7);
}

TEST(CosseratSweep, ZeroStrainComplianceIsTheKirchhoffSweep) {
  // rod_cosserat.hpp's scalar sweeps on pieces marked extensible with
  // K_se^-1 = 0 integrate the Kirchhoff equations: the poses agree with
  // rod.hpp's (vectorised) sweeps to rounding, in every integrator, loaded
  // pieces and an unloaded (exact arc) one alike; with strain they do not.
  std::vector<RodPiece> pieces(3);
  pieces[0] = {0.6, 24, Vec3(1.1, 0.9, 1.3), Vec3(0.0, 0.5, 0.0)};
  pieces[1] = {0.4, 7, Vec3(2.0, 1.7, 2.5), Vec3(0.3, 2.0, 0.1)};
  pieces[2] = {0.1, 5, Vec3(0.3, 0.25, 0.4), Vec3::Zero()};
  std::vector<Vec6> jumps(3, Vec6::Zero());
  jumps[1] << 0.3, -0.2, 0.5, 0.1, 0.4, -0.2;
  jumps[0] << -0.1, 0.2, 0.1, 0.3, -0.1, 0.2;
  Transform base;
  base.R = so3Exp(Vec3(0.2, -0.4, 0.7));
  base.p = Vec3(0.1, -0.3, 0.2);
  std::vector<RodPiece> marked = pieces;
  for (RodPiece& p : marked) p.extensible = true;
  std::vector<RodPiece> strained = marked;
  strained[0].shear_compliance = Vec3(0.05, 0.05, 0.02);
  for (Integrator integrator : {Integrator::kMagnus, Integrator::kRk4, Integrator::kEuler}) {
    RodSweep kirchhoff, cosserat, with_strain;
    kirchhoff.reserve(3, 36);
    cosserat.reserve(3, 36, true);
    with_strain.reserve(3, 36, true);
    rod::sweepBackward(pieces.data(), 3, jumps.data(), integrator, kirchhoff);
    rod::sweepForward(pieces.data(), 3, base, integrator, kirchhoff);
    const bool euler = integrator == Integrator::kEuler;
    rod::sweepBackwardExtensible(marked.data(), 3, jumps.data(), euler, cosserat);
    rod::sweepForwardExtensible(marked.data(), 3, base, integrator, cosserat);
    rod::sweepBackwardExtensible(strained.data(), 3, jumps.data(), euler, with_strain);
    rod::sweepForwardExtensible(strained.data(), 3, base, integrator, with_strain);
    EXPECT_TRUE(cosserat.pieces[2].unloaded);
    for (int j = 0; j < 3; ++j) {
      const Transform &a = kirchhoff.pieces[j].pose_end, &b = cosserat.pieces[j].pose_end;
      EXPECT_LT((a.p - b.p).norm() + (a.R - b.R).norm(), 1e-13)
          << static_cast<int>(integrator) << " piece " << j;
      EXPECT_LT((kirchhoff.pieces[j].y_start - cosserat.pieces[j].y_start).norm(), 1e-13);
    }
    EXPECT_GT((with_strain.pieces[2].pose_end.p - kirchhoff.pieces[2].pose_end.p).norm(), 1e-3);
  }
}

// The lanes of rod_cosserat_lanes.hpp (the solver's forward-difference
// Jacobian columns of a robot with a Cosserat segment) on a rod whose first
// piece shears and stretches by a few percent under its loads, a Kirchhoff
// piece (K_se^-1 = 0) of two long steps that turn by more than half a
// radian (se3Exp's sin/cos branch) and an unloaded tip piece (exact arc).
struct StrainedRod {
  std::vector<RodPiece> pieces;
  Transform base;
  int steps = 0;
};

StrainedRod strainedRod() {
  StrainedRod rod;
  rod.pieces.resize(3);
  rod.pieces[0] = {0.6, 24, Vec3(1.1, 0.9, 1.3), Vec3(0.0, 0.5, 0.0)};
  rod.pieces[0].shear_compliance = Vec3(0.05, 0.04, 0.02);
  rod.pieces[0].extensible = true;
  rod.pieces[1] = {0.4, 2, Vec3(2.0, 1.7, 2.5), Vec3(0.3, 2.0, 0.1)};
  rod.pieces[2] = {0.1, 5, Vec3(0.3, 0.25, 0.4), Vec3::Zero()};
  rod.base.R = so3Exp(Vec3(0.2, -0.4, 0.7));
  rod.base.p = Vec3(0.1, -0.3, 0.2);
  for (const RodPiece& p : rod.pieces) rod.steps += p.steps;
  return rod;
}

constexpr int kCosseratLanes = 8;

/// Lane sweeps of per-lane jumps (lane_jumps[l][piece]) in blocks of Block.
template <int Block>
void sweepCosseratLanes(const StrainedRod& rod, const std::vector<std::vector<Vec6>>& lane_jumps,
                        rod::CosseratLaneSweep<kCosseratLanes>& lanes) {
  const int count = static_cast<int>(rod.pieces.size());
  lanes.reserve(count, rod.steps);
  std::vector<rod::LaneJump<kCosseratLanes>> jumps(count);
  for (int j = 0; j < count; ++j)
    for (int l = 0; l < kCosseratLanes; ++l)
      for (int i = 0; i < 6; ++i) jumps[j].w[i][l] = lane_jumps[l][j][i];
  rod::sweepBackwardCosseratLanes<kCosseratLanes, Block>(rod.pieces.data(), count, jumps.data(), lanes);
  rod::sweepForwardCosseratLanes<kCosseratLanes, Block>(rod.pieces.data(), count, rod.base, lanes);
}

Transform scalarCosseratSweep(const StrainedRod& rod, const std::vector<Vec6>& jumps, int piece) {
  RodSweep sweep;
  const int count = static_cast<int>(rod.pieces.size());
  sweep.reserve(count, rod.steps, true);
  rod::sweepBackwardExtensible(rod.pieces.data(), count, jumps.data(), false, sweep);
  rod::sweepForwardExtensible(rod.pieces.data(), count, rod.base, Integrator::kMagnus, sweep);
  return sweep.pieces[piece].pose_end;
}

template <int Block>
void expectCosseratLanesMatchScalarSweeps() {
  SCOPED_TRACE("blocks of " + std::to_string(Block) + " lanes");
  const StrainedRod rod = strainedRod();
  std::mt19937 rng(16);
  std::uniform_real_distribution<double> load(-0.8, 0.8);
  std::vector<std::vector<Vec6>> lane_jumps(kCosseratLanes, std::vector<Vec6>(3, Vec6::Zero()));
  for (int l = 0; l < kCosseratLanes; ++l)
    for (int j = 0; j < 2; ++j)
      for (int i = 0; i < 6; ++i) lane_jumps[l][j][i] = l == 5 ? 0.0 : load(rng);  // lane 5: no load
  rod::CosseratLaneSweep<kCosseratLanes> lanes;
  sweepCosseratLanes<Block>(rod, lane_jumps, lanes);
  EXPECT_FALSE(lanes.unloaded[0]);
  EXPECT_TRUE(lanes.unloaded[2]);
  double strain = 0.0;  // the strain is there: |v - e3| of the lanes' first piece
  for (int k = 0; k < rod.pieces[0].steps; ++k)
    for (int l = 0; l < kCosseratLanes; ++l)
      strain = std::max(strain, std::hypot(lanes.steps[k].v_lo[0][l], lanes.steps[k].v_lo[1][l],
                                           lanes.steps[k].v_lo[2][l] - 1.0));
  EXPECT_GT(strain, 0.02);
  for (int l = 0; l < kCosseratLanes; ++l)
    for (int j = 0; j < 3; ++j) {
      const Transform a = lanes.end(j, l), b = scalarCosseratSweep(rod, lane_jumps[l], j);
      EXPECT_LT((a.p - b.p).norm() + (a.R - b.R).norm(), 1e-13) << "lane " << l << " piece " << j;
    }
}

TEST(CosseratLanes, EveryLaneIsItsOwnScalarSweep) {
  expectCosseratLanesMatchScalarSweeps<rod::kLaneBlock<kCosseratLanes>>();
  expectCosseratLanesMatchScalarSweeps<4>();
  expectCosseratLanesMatchScalarSweeps<2>();
}

TEST(CosseratLanes, ForwardDifferenceColumnsAreTheScalarOnes) {
  // What the solver's Jacobian takes from the lanes: lane 6 unperturbed,
  // lanes 0-5 one tip wrench component each moved by 1e-7; the columns of
  // the tip pose (position, rotation vector) against the scalar sweep's
  // forward differences (the same quotient: equal to its rounding, 1e-6)
  // and against the scalar sweep's central differences (a derivative:
  // equal to the forward difference's truncation, 1e-5).
  const StrainedRod rod = strainedRod();
  std::vector<Vec6> nominal(3, Vec6::Zero());
  nominal[0] << 0.3, -0.2, 0.5, 0.1, 0.4, -0.2;
  nominal[1] << -0.4, 0.6, -0.7, 0.2, -0.3, 0.5;  // the tip load of the loaded part
  const double step = 1e-7, central = 1e-5;
  std::vector<std::vector<Vec6>> lane_jumps(kCosseratLanes, nominal);
  for (int k = 0; k < 6; ++k) lane_jumps[k][1][k] += step;
  rod::CosseratLaneSweep<kCosseratLanes> lanes;
  sweepCosseratLanes<rod::kLaneBlock<kCosseratLanes>>(rod, lane_jumps, lanes);
  const Transform lane_base = lanes.end(2, 6), scalar_base = scalarCosseratSweep(rod, nominal, 2);
  auto rate = [](const Transform& a, const Transform& b, double h) {
    Vec6 d;
    d << (a.p - b.p) / h, so3Log(a.R * b.R.transpose()) / h;
    return d;
  };
  for (int k = 0; k < 6; ++k) {
    std::vector<Vec6> plus = nominal, minus = nominal;
    plus[1][k] += step;
    const Vec6 lane_column = rate(lanes.end(2, k), lane_base, step);
    const Vec6 scalar_column = rate(scalarCosseratSweep(rod, plus, 2), scalar_base, step);
    plus = nominal;
    plus[1][k] += central;
    minus[1][k] -= central;
    const Vec6 central_column =
        rate(scalarCosseratSweep(rod, plus, 2), scalarCosseratSweep(rod, minus, 2), 2.0 * central);
    const double size = central_column.norm();
    EXPECT_GT(size, 0.05) << "column " << k;
    EXPECT_LT((lane_column - scalar_column).norm(), 1e-6 * size) << "column " << k;
    EXPECT_LT((lane_column - central_column).norm(), 1e-5 * size) << "column " << k;
  }
}

TEST(CosseratLanes, RodsSideBySideAreTheirOwnSweeps) {
  // sweepBackwardExtensibleRods (the solver's full sweeps of a system with
  // Cosserat robots): rods of different pieces, step counts, strains and
  // loads side by side, one of them unloaded throughout and one with
  // K_se^-1 = 0, each against its own sweepBackwardExtensible: the same
  // samples and piece-end wrenches to rounding, so the same forward sweep.
  const StrainedRod a = strainedRod();
  StrainedRod b = a, c = a, d = a, e = a;
  b.pieces[0].steps = 31;
  b.pieces[0].shear_compliance = Vec3(0.01, 0.03, 0.05);
  b.pieces[2].steps = 1;
  c.pieces.erase(c.pieces.begin() + 1);
  c.pieces[0].length = 0.9;
  for (RodPiece& p : d.pieces) p.shear_compliance.setZero();
  const std::vector<const StrainedRod*> rods = {&a, &b, &c, &d, &e};
  std::mt19937 rng(61);
  std::uniform_real_distribution<double> load(-0.8, 0.8);
  std::vector<std::vector<Vec6>> jumps(rods.size());
  for (size_t r = 0; r < rods.size(); ++r) {
    jumps[r].assign(rods[r]->pieces.size(), Vec6::Zero());
    if (r == 4) continue;  // e: no load at all
    for (size_t j = 0; j + 1 < rods[r]->pieces.size(); ++j)
      for (int i = 0; i < 6; ++i) jumps[r][j][i] = load(rng);
  }
  constexpr int W = rod::kVectorDoubles;
  for (size_t first = 0; first < rods.size(); first += W) {
    const int count = std::min<int>(W, static_cast<int>(rods.size() - first));
    std::vector<RodSweep> together(count), alone(count);
    const RodPiece* pieces[W];
    const Vec6* loads[W];
    RodSweep* sweeps[W];
    int counts[W];
    for (int r = 0; r < count; ++r) {
      const StrainedRod& rod = *rods[first + r];
      const int n = static_cast<int>(rod.pieces.size());
      int steps = 0;
      for (const RodPiece& p : rod.pieces) steps += p.steps;
      together[r].reserve(n, steps, true);
      alone[r].reserve(n, steps, true);
      pieces[r] = rod.pieces.data();
      loads[r] = jumps[first + r].data();
      sweeps[r] = &together[r];
      counts[r] = n;
      rod::sweepBackwardExtensible(rod.pieces.data(), n, jumps[first + r].data(), false, alone[r]);
    }
    rod::sweepBackwardExtensibleRods<W>(pieces, counts, loads, sweeps, count);
    for (int r = 0; r < count; ++r) {
      SCOPED_TRACE("rod " + std::to_string(first + r));
      const StrainedRod& rod = *rods[first + r];
      double worst = 0.0;
      for (size_t j = 0; j < rod.pieces.size(); ++j) {
        const RodPieceState &x = together[r].pieces[j], &y = alone[r].pieces[j];
        EXPECT_EQ(x.unloaded, y.unloaded) << "piece " << j;
        EXPECT_EQ(x.first_step, y.first_step) << "piece " << j;
        worst = std::max(worst, (x.y_start - y.y_start).norm() + (x.y_end - y.y_end).norm());
        for (int k = x.first_step; k < x.first_step + rod.pieces[j].steps; ++k) {
          const RodStep &s = together[r].steps[k], &t = alone[r].steps[k];
          const RodStrainStep &v = together[r].strains[k], &w = alone[r].strains[k];
          worst = std::max(worst, (s.u_lo - t.u_lo).norm() + (s.u_mid - t.u_mid).norm() +
                                      (s.u_hi - t.u_hi).norm() + (v.v_lo - w.v_lo).norm() +
                                      (v.v_mid - w.v_mid).norm() + (v.v_hi - w.v_hi).norm());
        }
      }
      EXPECT_LT(worst, 1e-13);
      EXPECT_EQ(together[r].pieces[0].unloaded, first + r == 4);
    }
  }
}

}  // namespace
}  // namespace ccr
