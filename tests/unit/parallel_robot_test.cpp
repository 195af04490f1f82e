// Parallel continuum robots (docs/model.md, "Objects"): objects held by any
// coupling kind, their pose an unknown of the solve; the WELD fast path
// against that formulation; cold solves of Stewart-Gough platforms (3 and 6
// legs, AXIAL_REVOLUTE and SPHERICAL joints, with and without a platform
// load, Kirchhoff and Cosserat legs) against plain LM from a nearby guess,
// and against the peer's own IK (tests/data/peer-stewart-gough.json).
#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <iostream>
#include <string>

#include "ccr/case.hpp"
#include "ccr/case_io.hpp"
#include "ccr/ik_object.hpp"
#include "ccr/jacobian.hpp"
#include "ccr/solver.hpp"
#include "ccr/system.hpp"
#include "ccr/validate.hpp"
#include "stewart_gough_case.hpp"

namespace ccr {
// Named, not anonymous: the unit tests are built as unity files.
namespace parallel_robot_test {

CaseSpec loadCase(const std::string& name) {
  return loadCaseFile(std::string(CCR_TEST_DATA_DIR) + "/" + name);
}

bool underSanitizer() { return std::getenv("CCR_SANITIZER_BUILD") != nullptr; }

using test::coldSolve;  // tests/unit/stewart_gough_case.hpp

double rotationGap_rad(const Quat& a, const Quat& b) { return a.angularDistance(b); }

/// Largest difference between two solutions' tips, object poses and
/// coupling wrenches (mm, rad, N, N mm).
struct Difference {
  double position_mm = 0.0, rotation_rad = 0.0, force_n = 0.0, moment_nmm = 0.0;
};
Difference compare(const Solution& a, const Solution& b) {
  Difference d;
  for (size_t i = 0; i < a.robots.size(); ++i) {
    d.position_mm =
        std::max(d.position_mm, (a.robots[i].tip.position_mm - b.robots[i].tip.position_mm).norm());
    d.rotation_rad =
        std::max(d.rotation_rad, rotationGap_rad(a.robots[i].tip.orientation, b.robots[i].tip.orientation));
  }
  for (size_t o = 0; o < a.objects.size(); ++o) {
    d.position_mm =
        std::max(d.position_mm, (a.objects[o].pose.position_mm - b.objects[o].pose.position_mm).norm());
    d.rotation_rad = std::max(d.rotation_rad,
                              rotationGap_rad(a.objects[o].pose.orientation, b.objects[o].pose.orientation));
  }
  for (size_t c = 0; c < a.couplings.size(); ++c) {
    d.force_n = std::max(d.force_n, (a.couplings[c].force_n - b.couplings[c].force_n).norm());
    d.moment_nmm = std::max(d.moment_nmm, (a.couplings[c].moment_nmm - b.couplings[c].moment_nmm).norm());
  }
  return d;
}

/// The net world-frame wrench on an object from its couplings (the reaction
/// of the wrench each joint exerts on its point b) and its loads, about the
/// object's origin: zero when the object is in equilibrium. An independent
/// check: it uses only the reported wrenches, points and pose.
Vec6 netWrenchOnObject(const CaseSpec& spec, const Solution& s, int object) {
  const std::string& name = spec.objects[object].name;
  const Vec3 origin = s.objects[object].pose.position_mm;
  Vec3 force = Vec3::Zero(), moment = Vec3::Zero();
  for (size_t c = 0; c < spec.couplings.size(); ++c) {
    const CouplingSpec& cs = spec.couplings[c];
    if (cs.a.object != name) continue;
    const int robot = [&] {
      for (size_t i = 0; i < spec.robots.size(); ++i)
        if (spec.robots[i].name == cs.b.robot) return static_cast<int>(i);
      return -1;
    }();
    const Vec3 at = s.robots[robot].tip.position_mm;  // b is a robot tip in these cases
    force -= s.couplings[c].force_n;
    moment -= s.couplings[c].moment_nmm + (at - origin).cross(s.couplings[c].force_n);
  }
  for (const LoadSpec& load : spec.loads) {
    if (load.at.object != name) continue;
    const Mat3 R = s.objects[object].pose.orientation.toRotationMatrix();
    const Vec3 f = load.frame == LoadFrame::kWorld ? load.force_n : R * load.force_n;
    const Vec3 m = load.frame == LoadFrame::kWorld ? load.moment_nmm : R * load.moment_nmm;
    force += f;
    moment += m + (R * load.point_mm).cross(f);
  }
  Vec6 w;
  w << force, moment;
  return w;
}

TEST(ParallelRobot, WeldFastPathAndFreePoseAgreeOnPublicComanip) {
  CaseSpec spec = loadCase("public-comanip.json");
  spec.solver.tolerance = 1e-13;  // compare the formulations, not two stops of LM
  SystemOptions free_pose;
  free_pose.weld_fast_path = false;
  const System fast = System::build(spec), general = System::build(spec, free_pose);
  ASSERT_EQ(general.unknownCount(), fast.unknownCount() + 12);  // the pose, and the first WELD's wrench
  const Solution a = coldSolve(spec), b = coldSolve(spec, free_pose);
  ASSERT_TRUE(a.summary.converged);
  ASSERT_TRUE(b.summary.converged);
  const Difference d = compare(a, b);
  std::cout << "fast path vs free pose: " << d.position_mm << " mm, " << d.rotation_rad << " rad, "
            << d.force_n << " N, " << d.moment_nmm << " N mm\n";
  EXPECT_LT(d.position_mm, 1e-9);
  EXPECT_LT(d.rotation_rad, 1e-10);
  EXPECT_LT(d.force_n, 1e-9);
  EXPECT_LT(d.moment_nmm, 1e-8);
}

/// The fast path closes a pair's second joint rigidly along the path (no
/// path compliance). Its start is singular only where no first-order move
/// closes that gap: both legs straight and parallel with the second joint in
/// line with its leg, and the first robot's tip turning the object about a
/// lever arm of zero, i.e. robots facing each other on one axis (a buckling
/// problem in either formulation). Here the legs are straight and parallel
/// and the gap (5 mm) lies along the second leg, 40 mm off the first: the
/// object's turn about the first tip closes it, and both formulations take
/// a regular path to one equilibrium.
TEST(ParallelRobot, FastPathWithAStraightSecondLegInLineWithItsGap) {
  CaseSpec spec = loadCase("public-comanip.json");
  spec.solver.tolerance = 1e-13;
  for (RobotSpec& robot : spec.robots) robot.actuation = {65.0, 0.0, 0.0};
  spec.couplings[0].offset_mm = Vec3::Zero();
  spec.couplings[0].relative_orientation = Quat::Identity();
  spec.couplings[1].offset_mm = Vec3(40.0, 0.0, 5.0);  // the right tip is at (40, 0, 0) in the left's frame
  spec.couplings[1].relative_orientation = Quat::Identity();
  spec.loads.clear();
  SystemOptions free_pose;
  free_pose.weld_fast_path = false;
  const Solution a = coldSolve(spec), b = coldSolve(spec, free_pose);
  ASSERT_TRUE(a.summary.converged) << a.summary.briefReport();
  ASSERT_TRUE(b.summary.converged) << b.summary.briefReport();
  EXPECT_EQ(a.summary.path_outcome, PathOutcome::kRegular);
  EXPECT_FALSE(a.summary.branch_ambiguous);
  const Difference d = compare(a, b);
  EXPECT_LT(d.position_mm, 1e-9);
  EXPECT_LT(d.rotation_rad, 1e-10);
  // Not the free state: the gap is closed by bending (the object turned).
  EXPECT_GT(std::abs(a.objects[0].pose.position_mm.x()), 1.0);
}

using test::stewartGough;  // tests/unit/stewart_gough_case.hpp

/// Plain LM (a warm start without a tangent) from the cold answer's state
/// moved by a few percent, and by 0.5 mm and 0.01 rad in the pose.
Solution fromNearbyGuess(const CaseSpec& spec, const Solution& cold) {
  const System system = System::build(spec);
  Workspace ws(system);
  SolverState guess;
  guess.unknowns = cold.state.unknowns;
  for (Eigen::Index k = 0; k < guess.unknowns.size(); ++k)
    guess.unknowns(k) = guess.unknowns(k) * (1.0 + 0.03 * std::sin(1.0 + k)) + 0.01 * std::cos(3.0 * k);
  guess.actuation = cold.state.actuation;
  const std::vector<Actuation> q = system.nominalActuation();
  solve(system, q, spec.solver, ws, &guess);
  return extractSolution(system, q, spec.solver, ws, 0);
}

TEST(ParallelRobot, StewartGoughColdSolveEqualsPlainLmFromANearbyGuess) {
  int cases = 0;
  for (int legs : {3, 6})
    for (CouplingKind kind : {CouplingKind::kAxialRevolute, CouplingKind::kSpherical})
      // 0.4 N: below the sway buckling load of 3 legs pinned at the platform
      // (3 pi^2 EI / 4 L^2 = 0.93 N), where the path would meet a fold.
      for (double load_n : {0.0, 0.4})
        for (bool cosserat : {false, true}) {
          // Under the sanitizers: 3 of the 16 (cases 0, 7, 14: 3 and 6 legs,
          // both kinds, with and without load, both rod models among them).
          if (underSanitizer() && cases++ % 7 != 0) continue;
          const CaseSpec spec = stewartGough(legs, kind, load_n, cosserat);
          SCOPED_TRACE(std::to_string(legs) + " legs, " + couplingKindName(kind) + ", load " +
                       std::to_string(load_n) + (cosserat ? " N, Cosserat" : " N, Kirchhoff"));
          const Solution cold = coldSolve(spec);
          std::cout << couplingKindName(kind) << " " << legs << " " << load_n << " " << cosserat << ": "
                    << cold.summary.continuation_steps << " steps, " << cold.summary.iterations << " it, "
                    << cold.summary.solve_time_us << " us, flag " << cold.summary.branch_ambiguous << "\n";
          ASSERT_TRUE(cold.summary.converged);
          EXPECT_GT(cold.summary.continuation_steps, 0);
          EXPECT_FALSE(cold.summary.branch_ambiguous);
          const Solution plain = fromNearbyGuess(spec, cold);
          ASSERT_TRUE(plain.summary.converged);
          const Difference d = compare(cold, plain);
          EXPECT_LT(d.position_mm, 1e-7);
          EXPECT_LT(d.rotation_rad, 1e-9);
          const Vec6 net = netWrenchOnObject(spec, cold, 0);
          EXPECT_LT(net.head<3>().norm(), 1e-9);
          EXPECT_LT(net.tail<3>().norm(), 1e-7);
          // The platform moved off its straight-leg fit: the problem is not trivial.
          EXPECT_GT(cold.objects[0].pose.orientation.angularDistance(Quat::Identity()), 1e-3);
        }
}

/// The reported case: the peer's platform "made to fit" with its first
/// joint a WELD. A platform of three or more legs takes the free pose even
/// so (the fast path's rigid path started singular: 1592 iterations, 7.8 s,
/// a fold followed): a regular, unflagged cold solve, the equilibrium plain
/// LM reaches from a nearby guess. A pair holding an object (public-comanip)
/// keeps the fast path.
TEST(ParallelRobot, APlatformWhoseFirstJointIsAWeldTakesTheFreePose) {
  CaseSpec spec = loadCase("peer-stewart-gough.json");
  for (RobotSpec& robot : spec.robots) {  // Kirchhoff legs, as in the report
    robot.segments[0].ea_n.reset();
    robot.segments[0].ga_n.reset();
  }
  spec.couplings[0].kind = CouplingKind::kWeld;
  spec.solver.tolerance = 1e-12;  // compare two starts, not two stops of LM
  const System system = System::build(spec);
  ASSERT_EQ(system.objects().size(), 1u);
  EXPECT_TRUE(system.objects()[0].free_pose);
  const Solution cold = coldSolve(spec);
  std::cout << "WELD-first platform: " << cold.summary.continuation_steps << " steps, "
            << cold.summary.iterations << " iterations, " << cold.summary.solve_time_us << " us, "
            << pathOutcomeName(cold.summary.path_outcome) << "\n";
  ASSERT_TRUE(cold.summary.converged);
  EXPECT_EQ(cold.summary.path_outcome, PathOutcome::kRegular);
  EXPECT_FALSE(cold.summary.branch_ambiguous);
  const Solution plain = fromNearbyGuess(spec, cold);
  ASSERT_TRUE(plain.summary.converged);
  EXPECT_LT(compare(cold, plain).position_mm, 1e-7);
  const Vec6 net = netWrenchOnObject(spec, cold, 0);
  EXPECT_LT(net.head<3>().norm(), 1e-9);
  EXPECT_LT(net.tail<3>().norm(), 1e-7);
  const System pair = System::build(loadCase("public-comanip.json"));
  EXPECT_FALSE(pair.objects()[0].free_pose) << "a pair keeps the WELD fast path";
}

TEST(ParallelRobot, AnswerDoesNotDependOnThePathJointCompliance) {
  for (bool cosserat : {false, true}) {
    if (underSanitizer() && cosserat) continue;  // scalar Cosserat sweeps: slow there
    const CaseSpec spec = stewartGough(underSanitizer() ? 3 : 6, CouplingKind::kAxialRevolute, 1.0, cosserat);
    SystemOptions stiff, soft;
    stiff.path_joint_compliance = 0.02;
    soft.path_joint_compliance = 1.0;
    const Solution a = coldSolve(spec), b = coldSolve(spec, stiff), c = coldSolve(spec, soft);
    ASSERT_TRUE(a.summary.converged && b.summary.converged && c.summary.converged);
    EXPECT_LT(compare(a, b).position_mm, 1e-8);
    EXPECT_LT(compare(a, c).position_mm, 1e-8);
  }
}

TEST(ParallelRobot, WithoutThePathJointComplianceThePeerPlatformStartsSingular) {
  // Kirchhoff legs (the inextensible rods of the reported case): straight at
  // t = 0 and in line with the gaps they close, so J has no axial stiffness.
  CaseSpec spec = loadCase("peer-stewart-gough.json");
  for (RobotSpec& robot : spec.robots) {
    robot.segments[0].ea_n.reset();
    robot.segments[0].ga_n.reset();
  }
  spec.solver.max_continuation_steps = 40;  // enough for the regular path (9 steps), bounds the fallbacks
  SystemOptions rigid;
  rigid.path_joint_compliance = 0.0;
  const Solution with = coldSolve(spec), without = coldSolve(spec, rigid);
  std::cout << "path joint compliance 0.1: " << with.summary.continuation_steps << " steps, "
            << with.summary.solve_time_us << " us, outcome " << pathOutcomeName(with.summary.path_outcome)
            << "; 0: converged " << without.summary.converged << ", " << without.summary.continuation_steps
            << " steps, " << without.summary.solve_time_us << " us, outcome "
            << pathOutcomeName(without.summary.path_outcome) << "\n";
  EXPECT_TRUE(with.summary.converged);
  EXPECT_EQ(with.summary.path_outcome, PathOutcome::kRegular);
  EXPECT_FALSE(without.summary.converged && without.summary.path_outcome == PathOutcome::kRegular);
}

/// The peer's continuum Stewart-Gough IK example (six 1.3 mm spring-steel
/// rods, E = 207 GPa, nu = 0.305, base and platform hole patterns of radius
/// 87 mm, platform at (0, 20, 480) mm, unrotated, no load), with the leg
/// lengths the peer's own code finds for it when run to a residual norm of
/// 2.3e-13 (its RK4 at 400 and 100 points agree to 2e-7 mm). Cosserat: the
/// peer's rods; Kirchhoff: the peer's run with K_se times 1e6.
TEST(ParallelRobot, PeerStewartGoughPlatformAtThePeersIkPose) {
  const Vec3 target_mm(0.0, 20.0, 480.0);
  const double kirchhoff_lengths_mm[6] = {482.315963680583, 487.569890747124, 484.90588452764,
                                          482.315963680577, 487.569890747137, 484.905884527635};
  for (bool cosserat : {true, false}) {
    if (underSanitizer() && cosserat) continue;  // 9 s there; the Kirchhoff twin stands for it
    CaseSpec spec = loadCase("peer-stewart-gough.json");
    if (!cosserat)
      for (size_t i = 0; i < spec.robots.size(); ++i) {
        spec.robots[i].segments[0].ea_n.reset();
        spec.robots[i].segments[0].ga_n.reset();
        spec.robots[i].actuation.insertion_mm = kirchhoff_lengths_mm[i];
      }
    const Solution s = coldSolve(spec);
    ASSERT_TRUE(s.summary.converged);
    const double position_gap = (s.objects[0].pose.position_mm - target_mm).norm();
    const double rotation_gap = s.objects[0].pose.orientation.angularDistance(Quat::Identity());
    std::cout << (cosserat ? "Cosserat" : "Kirchhoff") << ": platform " << position_gap << " mm, "
              << rotation_gap << " rad from the peer's IK pose; " << s.summary.continuation_steps
              << " path steps\n";
    EXPECT_LT(position_gap, 1e-3);
    EXPECT_LT(rotation_gap * 87.0, 1e-3);  // rad times the platform radius: mm at its rim
  }
}

/// The peer's IK problem itself: from every leg at
/// 480 mm, the insertions that put the platform at (0, 20, 480) mm,
/// unrotated, against the lengths the peer's code finds (comment above).
TEST(ParallelRobot, PeerStewartGoughIkLengthsEqualThePeers) {
  const double cosserat_lengths_mm[6] = {482.314669008307, 487.571084140665, 484.905823497979,
                                         482.314669008301, 487.571084140677, 484.905823497966};
  const double kirchhoff_lengths_mm[6] = {482.315963680583, 487.569890747124, 484.90588452764,
                                          482.315963680577, 487.569890747137, 484.905884527635};
  for (bool cosserat : {true, false}) {
    if (underSanitizer() && cosserat) continue;  // the scalar Cosserat sweeps are slow there
    CaseSpec spec = loadCase("peer-stewart-gough.json");
    for (RobotSpec& robot : spec.robots) {
      robot.actuation.insertion_mm = 480.0;
      if (!cosserat) {
        robot.segments[0].ea_n.reset();
        robot.segments[0].ga_n.reset();
      }
    }
    const System system = System::build(spec);
    Workspace ws(system);
    ObjectIkTarget target;
    target.object = 0;
    target.position_mm = Vec3(0.0, 20.0, 480.0);
    target.orientation = Quat::Identity();
    SolveOptions options = spec.solver;
    options.tolerance = 1e-12;
    ObjectIkOptions ik;
    ik.position_tolerance_mm = 1e-6;
    ik.orientation_tolerance_rad = 1e-9;
    const ObjectIkSummary s = solveObjectIk(system, system.nominalActuation(), target, options, ik, ws);
    ASSERT_TRUE(s.converged);
    double worst_mm = 0.0;
    for (int i = 0; i < 6; ++i)
      worst_mm = std::max(worst_mm, std::abs(s.actuation[i].insertion_mm -
                                             (cosserat ? cosserat_lengths_mm : kirchhoff_lengths_mm)[i]));
    std::cout << (cosserat ? "Cosserat" : "Kirchhoff") << " IK: lengths within " << worst_mm
              << " mm of the peer's; " << s.iterations << " steps, " << s.solves << " solves, " << s.time_us
              << " us\n";
    EXPECT_LT(worst_mm, 1e-3);
    EXPECT_LT(s.position_error_mm, 1e-6);
    EXPECT_LT(s.orientation_error_rad, 1e-9);
  }
}

/// What the object IK steps on: the pose rows of the solve's sensitivity to
/// an insertion (implicit function theorem) against central differences of
/// re-solves (peer platform, Kirchhoff legs).
TEST(ParallelRobot, PoseSensitivityToAnInsertionMatchesReSolves) {
  CaseSpec spec = loadCase("peer-stewart-gough.json");
  for (RobotSpec& robot : spec.robots) {
    robot.segments[0].ea_n.reset();
    robot.segments[0].ga_n.reset();
  }
  spec.solver.tolerance = 1e-13;
  const System system = System::build(spec);
  Workspace ws(system);
  const std::vector<Actuation> q = system.nominalActuation();
  ASSERT_TRUE(solve(system, q, spec.solver, ws).converged);
  const SolverState at = ws.state();
  TipJacobianOptions request;
  request.compliance = false;
  const TipJacobian jac = tipJacobian(system, q, spec.solver, ws, request);
  const int pose = system.unknownCount() - 6;  // the platform's block: last (no WORLD loads)
  ASSERT_EQ(system.unknownBlocks().back().kind, UnknownBlock::kObjectPose);
  for (int leg : {0, 2}) {
    const double h_mm = 1e-3;
    Vec6 moved[2];
    for (int side = 0; side < 2; ++side) {
      std::vector<Actuation> qh = q;
      qh[leg].insertion_mm += side == 0 ? h_mm : -h_mm;
      Workspace other(system);
      ASSERT_TRUE(solve(system, qh, spec.solver, other, &at).converged);
      moved[side] = other.state().unknowns.segment<6>(pose);
    }
    const Vec6 difference = (moved[0] - moved[1]) / (2.0 * h_mm);
    const Vec6 exact = jac.unknowns_per_actuation.col(3 * leg).segment<6>(pose);
    std::cout << "leg " << leg << ": d pose / d insertion " << exact.transpose() << "; re-solves off by "
              << (exact - difference).norm() << "\n";
    EXPECT_LT((exact - difference).norm(), 1e-5 * exact.norm());
  }
}

TEST(ParallelRobot, ValidationRefusesObjectsThatCouldTurnFreely) {
  CaseSpec one = stewartGough(3, CouplingKind::kSpherical, 0.0, false);
  one.couplings.resize(1);
  one.robots.resize(1);
  auto error = validateCase(one);
  ASSERT_TRUE(error);
  EXPECT_EQ(error->path, "objects[0]");
  EXPECT_NE(error->reason.find("one joint"), std::string::npos) << error->reason;

  CaseSpec line = stewartGough(3, CouplingKind::kSpherical, 0.0, false);
  for (CouplingSpec& c : line.couplings) c.offset_mm = Vec3(c.offset_mm.x(), 0.0, 0.0);
  error = validateCase(line);
  ASSERT_TRUE(error);
  EXPECT_EQ(error->path, "objects[0]");
  EXPECT_NE(error->reason.find("on one line"), std::string::npos) << error->reason;

  // Accepted: an object whose first coupling is not a WELD.
  EXPECT_FALSE(validateCase(stewartGough(3, CouplingKind::kAxialRevolute, 0.0, false)));
  EXPECT_FALSE(validateCase(stewartGough(3, CouplingKind::kSpherical, 1.0, true)));
}

}  // namespace parallel_robot_test
}  // namespace ccr
