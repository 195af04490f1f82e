// SPHERICAL couplings (position closed, no moment transmitted, every relative
// rotation free): a case with a small-deflection closed form that tells a
// ball joint from a weld, the joint's free rotation and zero moment, warm
// starts across formulations (its angles carry no scale), inverse kinematics
// through it. Agreement with the independent world-frame reference is in
// independent_agreement_test.cpp, the Jacobian against re-solves in
// analysis_test.cpp, the case format in case_io_test.cpp.
#include <gtest/gtest.h>

#include <cmath>
#include <iostream>
#include <string>

#include "ccr/case.hpp"
#include "ccr/case_io.hpp"
#include "ccr/ik.hpp"
#include "ccr/solver.hpp"
#include "ccr/system.hpp"

namespace ccr {
namespace {

constexpr double kEI = 500.0;       // N mm^2, both bending axes
constexpr double kGJ = 400.0;       // N mm^2
constexpr double kUpright = 100.0;  // mm, rod A along +z
constexpr double kAcross = 60.0;    // mm, rod B along +x

RobotSpec straightRod(const std::string& name, double length_mm, const Vec3& base_mm, const Quat& base) {
  RobotSpec r;
  r.name = name;
  r.base.position_mm = base_mm;
  r.base.orientation = base;
  SegmentSpec s;
  s.name = "body";
  s.length_mm = length_mm;
  s.ei1_nmm2 = kEI;
  s.ei2_nmm2 = kEI;
  s.gj_nmm2 = kGJ;
  r.segments = {s};
  r.actuation.insertion_mm = length_mm;
  return r;
}

/// Rod A upright from the origin, rod B from (-kAcross, 0, kUpright) along
/// +x: their straight tips meet at (0, 0, kUpright) at right angles, so the
/// free robots close the joint exactly (R_rel = R_A^T R_B there). A WORLD
/// force F along y on A's tip bends both rods out of their common plane.
CaseSpec perpendicularPair(CouplingKind kind, double force_n) {
  CaseSpec spec;
  const Quat along_x(Eigen::AngleAxisd(M_PI / 2, Vec3::UnitY()));  // d3 = +x
  spec.robots = {straightRod("upright", kUpright, Vec3::Zero(), Quat::Identity()),
                 straightRod("across", kAcross, Vec3(-kAcross, 0.0, kUpright), along_x)};
  CouplingSpec joint;
  joint.kind = kind;
  joint.a = {"upright", "tip", ""};
  joint.b = {"across", "tip", ""};
  joint.relative_orientation = along_x;
  spec.couplings = {joint};
  LoadSpec load;
  load.at = {"upright", "tip", ""};
  load.frame = LoadFrame::kWorld;
  load.force_n = Vec3(0.0, force_n, 0.0);
  spec.loads = {load};
  spec.solver.tolerance = 1e-12;
  return spec;
}

TEST(SphericalJoint, PerpendicularCantileversShareTheLoadAsPinnedEnds) {
  // A ball joint passes only the force: each rod is a cantilever with a
  // pinned-free tip, and the two act as springs in parallel,
  //   delta = F / (3 EI / L_A^3 + 3 EI / L_B^3)
  // (small deflection; out of plane, so neither rod's torsion enters). A
  // weld would also pass the moment that keeps the tips' rotations equal:
  // A's bending slope twists B, B's slope twists A, a stiffer pair.
  const double F = 2e-4;  // N: delta / L_B about 5e-4
  const double k = 3.0 * kEI / std::pow(kUpright, 3) + 3.0 * kEI / std::pow(kAcross, 3);
  const double delta_linear = F / k;
  // Geometric nonlinearity enters at second order in the slopes (the rods'
  // end rotations, of order delta / L): the deflection agrees with the
  // linear one to a relative 10 theta^2, far above the integration error.
  const double theta = 1.5 * delta_linear / kAcross;
  const double tolerance = 10.0 * theta * theta * delta_linear;

  const Solution ball = solveCase(perpendicularPair(CouplingKind::kSpherical, F));
  ASSERT_TRUE(ball.summary.converged) << ball.summary.briefReport();
  const Vec3 tip_a = ball.robots[0].tip.position_mm, tip_b = ball.robots[1].tip.position_mm;
  EXPECT_NEAR(tip_a.y(), delta_linear, tolerance) << "delta " << tip_a.y() << " linear " << delta_linear;
  std::cout << "ball joint: delta " << tip_a.y() << " mm, linear " << delta_linear << " mm, off by "
            << tip_a.y() - delta_linear << " (tolerance " << tolerance << ")\n";
  // The joint closes position (zero offset: the tips coincide) ...
  EXPECT_LT((tip_a - tip_b).norm(), 1e-9);
  // ... transmits no moment ...
  EXPECT_EQ(ball.couplings[0].moment_nmm.norm(), 0.0);
  // ... but the force: F is shared in the ratio of the rods' stiffnesses.
  const double share_b = (3.0 * kEI / std::pow(kAcross, 3)) / k;
  EXPECT_NEAR(ball.couplings[0].force_n.y(), share_b * F, 20.0 * theta * F);
  // ... and lets the tips turn apart: A's tip slope about x is 3 delta / (2 L_A),
  // B's about z is 3 delta / (2 L_B).
  const Mat3 R_a = ball.robots[0].tip.orientation.toRotationMatrix();
  const Mat3 R_b = ball.robots[1].tip.orientation.toRotationMatrix();
  const Mat3 R_rel = Quat(Eigen::AngleAxisd(M_PI / 2, Vec3::UnitY())).toRotationMatrix();
  const Vec3 joint_turn = so3Log((R_a * R_rel).transpose() * R_b);
  const double expected_turn = std::hypot(1.5 * delta_linear / kUpright, 1.5 * delta_linear / kAcross);
  EXPECT_NEAR(joint_turn.norm(), expected_turn, 0.01 * expected_turn);

  // The same pair welded: measurably stiffer (the test tells the kinds apart).
  const Solution weld = solveCase(perpendicularPair(CouplingKind::kWeld, F));
  ASSERT_TRUE(weld.summary.converged);
  EXPECT_LT(weld.robots[0].tip.position_mm.y(), delta_linear - 100.0 * tolerance);
  std::cout << "weld: delta " << weld.robots[0].tip.position_mm.y() << " mm\n";
  EXPECT_GT(weld.couplings[0].moment_nmm.norm(), 1e-4 * F * kUpright);
}

TEST(SphericalJoint, NoInternalMomentAtEitherEndOfTheJoint) {
  // The internal moment of both rods at the joint (shape samples at their
  // tips, from the sweeps themselves) vanishes, while at the bases it
  // carries the load's lever arms.
  CaseSpec spec = perpendicularPair(CouplingKind::kSpherical, 0.05);
  spec.shape_points = 11;
  const Solution s = solveCase(spec);
  ASSERT_TRUE(s.summary.converged);
  for (const RobotResult& robot : s.robots) {
    ASSERT_EQ(robot.shape.size(), 11u);
    EXPECT_LT(robot.shape.back().moment_nmm.norm(), 1e-10) << robot.name;
    EXPECT_GT(robot.shape.front().moment_nmm.norm(), 0.1) << robot.name;
  }
}

TEST(SphericalJoint, WarmStartAcrossFormulationsKeepsTheAngles) {
  // A state is in physical units with the joint's rotation in rad (never
  // scaled): a warm start from an SND solve in the unscaled formulation
  // starts at its solution.
  CaseSpec spec = loadCaseFile(std::string(CCR_TEST_DATA_DIR) + "/spherical-supportive-3d.json");
  const System system = System::build(spec);
  const std::vector<Actuation> q = system.nominalActuation();
  Workspace ws(system);
  ASSERT_TRUE(solve(system, q, spec.solver, ws).converged);
  const SolverState state = ws.state();
  const PoseResult tip = tipPose(system, ws, 0);
  SolveOptions unscaled = spec.solver;
  unscaled.formulation = Formulation::kUnscaled;
  Workspace other(system);
  const SolveSummary warm = solve(system, q, unscaled, other, &state);
  ASSERT_TRUE(warm.converged);
  EXPECT_LE(warm.iterations, 1);
  EXPECT_LT((tipPose(system, other, 0).position_mm - tip.position_mm).norm(), 1e-5);
}

TEST(SphericalJoint, InverseKinematicsReachesATargetThroughTheJoint) {
  // The operative tip of the supportive pair joined by a ball joint, sent to
  // where another actuation puts it.
  CaseSpec spec = loadCaseFile(std::string(CCR_TEST_DATA_DIR) + "/spherical-supportive-3d.json");
  const System system = System::build(spec);
  std::vector<Actuation> q_target = system.nominalActuation();
  q_target[0].insertion_mm += 4.0;
  q_target[1].curvature_per_mm += 0.002;
  Workspace ws(system);
  ASSERT_TRUE(solve(system, q_target, spec.solver, ws).converged);
  const IkTarget target{tipPose(system, ws, 0).position_mm, std::nullopt};
  IkOptions ik;
  const IkSummary s = solveIk(system, system.nominalActuation(), target, spec.solver, ik, ws);
  EXPECT_TRUE(s.converged) << s.briefReport();
  EXPECT_LT(s.position_error_mm, ik.position_tolerance_mm);
}

// Since objects may be held by any joints a SPHERICAL
// first coupling is accepted, but two ball joints alone leave the object
// free to turn about the line through them.
TEST(SphericalJoint, MayHoldAnObjectButTwoAloneLeaveItFreeAboutTheirLine) {
  CaseSpec spec = loadCaseFile(std::string(CCR_TEST_DATA_DIR) + "/public-comanip.json");
  spec.couplings[1].kind = CouplingKind::kSpherical;
  const Solution s = solveCase(spec);
  ASSERT_TRUE(s.summary.converged) << s.summary.briefReport();
  EXPECT_EQ(s.couplings[1].moment_nmm.norm(), 0.0);
  spec.couplings[0].kind = CouplingKind::kSpherical;
  try {
    System::build(spec);
    FAIL() << "an object held by two SPHERICAL joints alone was accepted";
  } catch (const InvalidInput& e) {
    EXPECT_EQ(e.error().path, "objects[0]");
    EXPECT_NE(e.error().reason.find("on one line"), std::string::npos) << e.error().reason;
  }
}

}  // namespace
}  // namespace ccr
