// The analysis layer (paper Sec. IV): the exact tip Jacobian and compliance
// against central differences of full re-solves, inverse kinematics on random
// reachable targets, workspace sampling (counts, the CCR's lateral reach
// beyond one catheter's), the serpentine grid, the convex hull, dexterity,
// and the SVG writer.
#include <gtest/gtest.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <iostream>
#include <random>
#include <string>
#include <vector>

#include "case_test_names.hpp"
#include "ccr/actuation.hpp"
#include "ccr/case_io.hpp"
#include "ccr/ik.hpp"
#include "ccr/jacobian.hpp"
#include "ccr/reachable_set.hpp"
#include "ccr/report.hpp"
#include "ccr/solver.hpp"
#include "ccr/svg.hpp"
#include "ccr/system.hpp"
#include "sanitizer_build.hpp"

namespace ccr {
namespace {

using test::sanitizerBuild;

CaseSpec loadCase(const std::string& name) {
  return loadCaseFile(std::string(CCR_TEST_DATA_DIR) + "/" + name + ".json");
}

PoseResult tipOf(const System& system, const std::vector<Actuation>& q, const SolveOptions& options,
                 Workspace& ws, int robot = 0) {
  return extractSolution(system, q, options, ws, 0).robots[robot].tip;
}

Vec6 poseDifference(const PoseResult& plus, const PoseResult& minus) {
  Vec6 d;
  d.head<3>() = plus.position_mm - minus.position_mm;
  d.tail<3>() = so3Log(plus.orientation.normalized().toRotationMatrix() *
                       minus.orientation.normalized().toRotationMatrix().transpose());
  return d;
}

/// The paper's catheters with limits around its planar study (3-D: the
/// rotations move too).
CaseSpec paperWithLimits(double rotation_rad = 0.5) {
  CaseSpec spec = loadCase("paper-supportive");
  spec.robots[0].limits.insertion_mm = Range{60.0, 140.0};
  spec.robots[1].limits.insertion_mm = Range{20.0, 80.0};
  for (RobotSpec& r : spec.robots) {
    r.limits.rotation_rad = Range{-rotation_rad, rotation_rad};
    r.limits.curvature_per_mm = Range{-0.035, 0.035};
  }
  return spec;
}

// ------------------------------------------------------------ Jacobian

/// Central difference of full re-solves, Richardson-extrapolated (error
/// O(h^4)), each re-solve warm from the converged state at q and converged
/// to 1e-13.
struct JacobianCase {
  const char* name;
};

class JacobianVsResolves : public ::testing::TestWithParam<const char*> {};

TEST_P(JacobianVsResolves, ColumnsAndComplianceAgreeToOneInAMillion) {
  CaseSpec spec = loadCase(GetParam());
  spec.solver.tolerance = 1e-13;
  const System system = System::build(spec);
  const std::vector<Actuation> q = system.nominalActuation();
  Workspace ws(system);
  ASSERT_TRUE(solve(system, q, spec.solver, ws).converged);
  const SolverState state = ws.state();
  const TipJacobian J = tipJacobian(system, q, spec.solver, ws);
  ASSERT_TRUE(J.converged);
  ASSERT_EQ(J.actuation.cols(), 3 * static_cast<int>(system.robots().size()));

  auto resolvedTip = [&](const std::vector<Actuation>& qq) {
    Workspace w(system);
    const SolveSummary s = solve(system, qq, spec.solver, w, &state);
    EXPECT_TRUE(s.converged);
    return tipOf(system, qq, spec.solver, w);
  };
  double worst_actuation = 0.0, worst_compliance = 0.0;  // relative, per 3-row block
  const double steps[3] = {2e-2, 2e-4, 2e-5};            // mm, rad, 1/mm
  for (const ActuationRef& ref : allActuations(system)) {
    const double h = steps[static_cast<int>(ref.input)];
    auto central = [&](double step) {
      std::vector<Actuation> plus = q, minus = q;
      actuationValue(plus, ref) += step;
      actuationValue(minus, ref) -= step;
      return Vec6(poseDifference(resolvedTip(plus), resolvedTip(minus)) / (2.0 * step));
    };
    const Vec6 fd = (4.0 * central(0.5 * h) - central(h)) / 3.0;
    const Vec6 exact = J.actuation.col(ref.column());
    // Position and rotation rows are compared as blocks (their units differ).
    for (int block = 0; block < 2; ++block) {
      const double scale = std::max(exact.segment<3>(3 * block).norm(), 1e-9 * exact.norm());
      worst_actuation = std::max(worst_actuation, (fd - exact).segment<3>(3 * block).norm() / scale);
      EXPECT_LE((fd - exact).segment<3>(3 * block).norm(), 1e-6 * scale + 1e-12)
          << GetParam() << " column " << actuationName(system, ref) << (block ? " rotation" : " position")
          << "\n exact " << exact.transpose() << "\n fd    " << fd.transpose();
    }
  }

  // Compliance: a WORLD-frame tip force/moment added to the case, +-h,
  // solved cold (the extra load changes the unknowns, so no warm start).
  auto loadedTip = [&](int k, double h) {
    CaseSpec loaded = spec;
    LoadSpec load;
    load.at.robot = spec.robots[0].name;
    load.at.segment_end = "tip";
    load.frame = LoadFrame::kWorld;
    (k < 3 ? load.force_n : load.moment_nmm)[k % 3] = h;
    loaded.loads.push_back(load);
    const System s = System::build(loaded);
    Workspace w(s);
    EXPECT_TRUE(solve(s, q, loaded.solver, w).converged);
    return tipOf(s, q, loaded.solver, w);
  };
  for (int k = 0; k < 6; ++k) {
    const double h = k < 3 ? 2e-4 : 2e-2;  // N, N*mm: the tip moves about 1 mm
    auto central = [&](double step) {
      return Vec6(poseDifference(loadedTip(k, step), loadedTip(k, -step)) / (2.0 * step));
    };
    const Vec6 fd = (4.0 * central(0.5 * h) - central(h)) / 3.0;
    const Vec6 exact = J.compliance.col(k);
    for (int block = 0; block < 2; ++block) {
      const double scale = std::max(exact.segment<3>(3 * block).norm(), 1e-9 * exact.norm());
      worst_compliance = std::max(worst_compliance, (fd - exact).segment<3>(3 * block).norm() / scale);
      EXPECT_LE((fd - exact).segment<3>(3 * block).norm(), 1e-6 * scale + 1e-12)
          << GetParam() << " compliance column " << k << (block ? " rotation" : " position") << "\n exact "
          << exact.transpose() << "\n fd    " << fd.transpose();
    }
  }
  std::cout << GetParam() << ": worst relative difference to re-solves " << worst_actuation
            << " (actuation), " << worst_compliance << " (compliance)\n";
}

INSTANTIATE_TEST_SUITE_P(PublicCases, JacobianVsResolves,
                         ::testing::Values("public-weld-3d", "public-revolute-3d", "public-single-loaded",
                                           "public-comanip", "spherical-supportive-3d",
                                           "cosserat-supportive-3d"),
                         ccr::test::caseTestName);

// ------------------------------------------------------------ actuation names

TEST(ActuationNames, ParseListsAndRejectUnknownNames) {
  const System system = System::build(loadCase("paper-supportive"));
  const auto refs =
      parseActuationList(system, "supportive.insertion_mm,operative.curvature_per_mm", "--free");
  ASSERT_EQ(refs.size(), 2u);
  EXPECT_EQ(actuationName(system, refs[0]), "operative.curvature_per_mm");
  EXPECT_EQ(actuationName(system, refs[1]), "supportive.insertion_mm");
  EXPECT_EQ(parseActuationList(system, "operative", "--free").size(), 3u);
  try {
    parseActuationList(system, "operative.insertion_mm,operative.twist", "--free");
    FAIL() << "no error";
  } catch (const InvalidInput& e) {
    EXPECT_EQ(e.error().path, "--free");
    EXPECT_NE(e.error().reason.find("operative.twist"), std::string::npos);
  }
  EXPECT_THROW(parseActuationList(system, "operative,,supportive", "--free"), InvalidInput);
  EXPECT_THROW(parseActuationList(system, "nobody.insertion_mm", "--free"), InvalidInput);
}

// ------------------------------------------------------------ inverse kinematics

std::vector<Actuation> randomActuation(const System& system, std::mt19937& rng) {
  std::vector<Actuation> q = system.nominalActuation();
  for (const ActuationRef& ref : allActuations(system)) {
    const Range r = actuationLimit(system, ref);
    actuationValue(q, ref) = std::uniform_real_distribution<double>(r.lo, r.hi)(rng);
  }
  return q;
}

TEST(InverseKinematics, RandomReachableTargetsConvergeWithinLimits) {
  const CaseSpec spec = paperWithLimits();
  const System system = System::build(spec);
  const SolveOptions& options = spec.solver;
  Workspace ws(system);
  std::mt19937 rng(20170917);
  const int targets = sanitizerBuild() ? 12 : 200;
  int converged = 0, tried = 0, attempts = 0, restarted = 0, cold_agrees = 0;
  double worst_error = 0.0, worst_resolve = 0.0;
  std::vector<double> times_us;
  // Restart seeds: a coarse continuation grid over all six inputs.
  const auto seeds_start = std::chrono::steady_clock::now();
  const std::vector<IkSeed> seeds = buildIkSeeds(system, options, sanitizerBuild() ? 64 : 729, 0, ws);
  const double seeds_ms =
      std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - seeds_start).count();
  IkOptions ik;
  ik.seeds = &seeds;
  while (tried < targets && attempts < 20 * targets) {
    ++attempts;
    // A reachable target: the tip of a random in-limit actuation.
    const std::vector<Actuation> q_target = randomActuation(system, rng);
    if (!solve(system, q_target, options, ws).converged) continue;
    IkTarget target;
    target.position_mm = tipOf(system, q_target, options, ws).position_mm;
    // Started from another random actuation's equilibrium.
    const std::vector<Actuation> q_start = randomActuation(system, rng);
    if (!solve(system, q_start, options, ws).converged) continue;
    const SolverState start_state = ws.state();
    ++tried;
    const IkSummary s = solveIk(system, q_start, target, options, ik, ws, &start_state);
    times_us.push_back(s.time_us);
    restarted += s.restarts > 0;
    EXPECT_TRUE(withinLimits(system, s.actuation)) << "limits violated";
    if (!s.converged) {
      std::cout << "  not converged: " << s.briefReport() << "\n";
      continue;
    }
    ++converged;
    worst_error = std::max(worst_error, s.position_error_mm);
    // The answer's state is converged to the full tolerance (far trials are
    // solved coarsely, the answer never): zero LM iterations from it suffice.
    Workspace check(system);
    SolveOptions no_iterations = options;
    no_iterations.max_iterations = 0;
    EXPECT_TRUE(solve(system, s.actuation, no_iterations, check, &s.state).converged) << s.briefReport();
    // Re-solving the returned actuation from its own state puts the tip there.
    ASSERT_TRUE(solve(system, s.actuation, options, check, &s.state).converged);
    const double resolve_error =
        (tipOf(system, s.actuation, options, check).position_mm - target.position_mm).norm();
    worst_resolve = std::max(worst_resolve, resolve_error);
    EXPECT_LE(resolve_error, 1e-3);
    // For the record: does a cold solve (the assembly path) land on the same
    // equilibrium? Not always: the chain has several (docs/model.md).
    Workspace cold(system);
    if (solve(system, s.actuation, options, cold).converged &&
        (tipOf(system, s.actuation, options, cold).position_mm - target.position_mm).norm() <= 1e-3)
      ++cold_agrees;
  }
  ASSERT_EQ(tried, targets);
  std::sort(times_us.begin(), times_us.end());
  std::cout << "IK: " << seeds.size() << " seeds in " << seeds_ms << " ms; " << restarted << " restarted; ";
  std::cout << converged << "/" << tried << " converged, worst error " << worst_error
            << " mm, worst re-solve error " << worst_resolve << " mm, median "
            << times_us[times_us.size() / 2] << " us (warm start); a cold re-solve agrees for " << cold_agrees
            << "\n";
  EXPECT_GE(converged, static_cast<int>(std::ceil(0.99 * tried)));
  EXPECT_LE(worst_error, 1e-3);
}

TEST(InverseKinematics, ColdResolveOfTheAnswerFindsTheSameEquilibrium) {
  // From the case's own actuation to nearby targets, the IK stays on the
  // assembly path's branch: a cold solve of the answer agrees.
  const CaseSpec spec = paperWithLimits();
  const System system = System::build(spec);
  Workspace ws(system);
  const std::vector<Actuation> q0 = system.nominalActuation();
  ASSERT_TRUE(solve(system, q0, spec.solver, ws).converged);
  const Vec3 tip0 = tipOf(system, q0, spec.solver, ws).position_mm;
  for (const Vec3& offset : {Vec3(5, 0, 0), Vec3(0, 8, -3), Vec3(-6, 4, 10)}) {
    IkTarget target;
    target.position_mm = tip0 + offset;
    const IkSummary s = solveIk(system, q0, target, spec.solver, IkOptions{}, ws);
    ASSERT_TRUE(s.converged) << s.briefReport();
    Workspace cold(system);
    ASSERT_TRUE(solve(system, s.actuation, spec.solver, cold).converged);
    EXPECT_LE((tipOf(system, s.actuation, spec.solver, cold).position_mm - target.position_mm).norm(), 1e-3);
  }
}

TEST(InverseKinematics, ImplicitFunctionPredictorLandsOnTheBranchEquilibrium) {
  // IK's trials start at state + (d unknowns / d q) dq: that start must be
  // closer to the equilibrium at q + dq than the state itself (first order
  // against zeroth), and the corrector from it must land on the equilibrium
  // that a sub-stepped continuation from the state reaches (same branch).
  const CaseSpec spec = paperWithLimits();
  const System system = System::build(spec);
  Workspace ws(system);
  const std::vector<Actuation> q0 = system.nominalActuation();
  ASSERT_TRUE(solve(system, q0, spec.solver, ws).converged);
  SolverState state;
  ws.saveState(state);  // the zeroth-order start: no tangent
  TipJacobianOptions request;
  request.compliance = false;
  const TipJacobian tj = tipJacobian(system, q0, spec.solver, ws, request);
  ASSERT_EQ(tj.unknowns_per_actuation.rows(), state.unknowns.size());
  SolveOptions start_only = spec.solver;
  start_only.max_iterations = 0;  // reports the residual of the start itself
  int compared = 0;
  for (const ActuationRef& ref : movableActuations(system)) {
    const Range r = actuationLimit(system, ref);
    std::vector<Actuation> q1 = q0;
    const double dq = 0.02 * (r.hi - r.lo);
    actuationValue(q1, ref) = std::min(r.hi, actuationValue(q0, ref) + dq);
    const double moved = actuationValue(q1, ref) - actuationValue(q0, ref);
    SolverState predicted = state;
    predicted.unknowns += tj.unknowns_per_actuation.col(ref.column()) * moved;
    const double r_state = solve(system, q1, start_only, ws, &state).residual_dimensionless;
    const double r_predicted = solve(system, q1, start_only, ws, &predicted).residual_dimensionless;
    if (r_state > 1e3 * spec.solver.tolerance) {
      EXPECT_LT(r_predicted, 0.2 * r_state) << ref.column();
      ++compared;
    }
    ASSERT_TRUE(solve(system, q1, spec.solver, ws, &predicted).converged);
    const SolverState from_prediction = ws.state();
    const Vec3 tip_prediction = tipPose(system, ws, 0).position_mm;
    // Reference: eight sub-steps from the state, no predictor.
    SolverState walked = state;
    for (int piece = 1; piece <= 8; ++piece) {
      std::vector<Actuation> q = q0;
      actuationValue(q, ref) += moved * piece / 8.0;
      ASSERT_TRUE(solve(system, q, spec.solver, ws, &walked).converged);
      walked = ws.state();
    }
    EXPECT_LE((from_prediction.unknowns - walked.unknowns).norm(), 1e-6 * (1.0 + walked.unknowns.norm()))
        << ref.column();
    EXPECT_LE((tip_prediction - tipPose(system, ws, 0).position_mm).norm(), 1e-5) << ref.column();
  }
  EXPECT_GE(compared, 3);
}

TEST(InverseKinematics, CountsAddUpAndTheAnswerIsFullyConverged) {
  const CaseSpec spec = paperWithLimits();
  const System system = System::build(spec);
  Workspace ws(system);
  const std::vector<Actuation> q0 = system.nominalActuation();
  ASSERT_TRUE(solve(system, q0, spec.solver, ws).converged);
  IkTarget target;
  target.position_mm = tipPose(system, ws, 0).position_mm + Vec3(4, -3, 2);
  const IkSummary s = solveIk(system, q0, target, spec.solver, IkOptions{}, ws);
  ASSERT_TRUE(s.converged) << s.briefReport();
  EXPECT_GE(s.jacobians, 1);
  EXPECT_GE(s.solves, s.iterations);  // every trial is a solve, plus the start's
  // Each solve sweeps at least once; each Jacobian (no compliance) twice per unknown and actuation.
  EXPECT_GE(s.sweeps, s.solves + s.jacobians * 2 * static_cast<int>(s.state.unknowns.size()));
  EXPECT_LE(s.predicted_rejected, s.solves);
  // ws holds the answer's solve: its tip is the summary's.
  EXPECT_LE((tipPose(system, ws, 0).position_mm - s.tip.position_mm).norm(), 1e-12);
  // ...fully converged, and so is the returned state (zero LM iterations from it).
  EXPECT_LE(solve(system, s.actuation, spec.solver, ws, &s.state).iterations, 0);
  SolveOptions no_iterations = spec.solver;
  no_iterations.max_iterations = 0;
  EXPECT_TRUE(solve(system, s.actuation, no_iterations, ws, &s.state).converged);
}

TEST(InverseKinematics, PoseTargetsOfTheCcr) {
  // Six inputs, six constraints: position and orientation together.
  const CaseSpec spec = paperWithLimits();
  const System system = System::build(spec);
  Workspace ws(system);
  std::mt19937 rng(7);
  int converged = 0, tried = 0;
  while (tried < (sanitizerBuild() ? 2 : 10)) {
    const std::vector<Actuation> q_target = randomActuation(system, rng);
    if (!solve(system, q_target, spec.solver, ws).converged) continue;
    const PoseResult pose = tipOf(system, q_target, spec.solver, ws);
    // Start near it (a different actuation), so that the pose is reachable on this branch.
    std::vector<Actuation> q_start = q_target;
    for (Actuation& a : q_start) {
      a.insertion_mm += 3.0;
      a.rotation_rad -= 0.05;
      a.curvature_per_mm += 0.002;
    }
    q_start = clampToLimits(system, q_start);
    ++tried;
    IkTarget target{pose.position_mm, pose.orientation};
    const IkSummary s = solveIk(system, q_start, target, spec.solver, IkOptions{}, ws);
    if (s.converged) ++converged;
    EXPECT_LE(s.orientation_error_rad, s.converged ? 1e-6 : 10.0);
    EXPECT_TRUE(withinLimits(system, s.actuation));
  }
  EXPECT_GE(converged, tried - 1);
}

TEST(InverseKinematics, UnreachableTargetGivesTheClosestPointNotAnError) {
  const CaseSpec spec = paperWithLimits();
  const System system = System::build(spec);
  Workspace ws(system);
  IkTarget target;
  target.position_mm = Vec3(0, 0, 600);  // far beyond 140 + 97 mm of catheter
  const IkSummary s = solveIk(system, system.nominalActuation(), target, spec.solver, IkOptions{}, ws);
  EXPECT_FALSE(s.converged);
  EXPECT_TRUE(s.termination == IkTermination::kUnreachable || s.termination == IkTermination::kMaxIterations)
      << s.briefReport();
  EXPECT_TRUE(withinLimits(system, s.actuation));
  // The closest point: the operative fully inserted and nearly straight.
  EXPECT_NEAR(s.actuation[0].insertion_mm, 140.0, 1e-9);
  EXPECT_GT(s.tip.position_mm.z(), 230.0);
  EXPECT_NEAR(s.position_error_mm, (target.position_mm - s.tip.position_mm).norm(), 1e-12);
  // And it is a real equilibrium.
  Workspace check(system);
  ASSERT_TRUE(solve(system, s.actuation, spec.solver, check, &s.state).converged);
  EXPECT_LE((tipOf(system, s.actuation, spec.solver, check).position_mm - s.tip.position_mm).norm(), 1e-6);

  // Out of the bending plane with only in-plane inputs free.
  IkOptions planar;
  planar.free = parseActuationList(system, "operative.insertion_mm,operative.curvature_per_mm", "free");
  Workspace ws2(system);
  ASSERT_TRUE(solve(system, system.nominalActuation(), spec.solver, ws2).converged);
  const Vec3 in_plane = tipOf(system, system.nominalActuation(), spec.solver, ws2).position_mm;
  target.position_mm = in_plane + Vec3(0, 10, 0);
  const IkSummary p = solveIk(system, system.nominalActuation(), target, spec.solver, planar, ws2);
  EXPECT_FALSE(p.converged);
  EXPECT_EQ(p.termination, IkTermination::kUnreachable);
  EXPECT_NEAR(p.position_error_mm, 10.0, 1e-3);
  EXPECT_EQ(p.actuation[1].insertion_mm, system.nominalActuation()[1].insertion_mm);  // not free: untouched
}

TEST(InverseKinematics, SingleCatheterHitsItsOwnTips) {
  CaseSpec spec = singleRobotCase(paperWithLimits(M_PI), "operative");
  const System system = System::build(spec);
  Workspace ws(system);
  std::mt19937 rng(3);
  int converged = 0;
  const int n = sanitizerBuild() ? 5 : 40;
  for (int i = 0; i < n; ++i) {
    std::vector<Actuation> q_target = randomActuation(system, rng);
    // Bent at least a little: a straight catheter's rotation is undetermined
    // but harmless; keep the knob away from 0 so that the answer is unique.
    if (std::abs(q_target[0].curvature_per_mm) < 0.005) continue;
    ASSERT_TRUE(solve(system, q_target, spec.solver, ws).converged);
    IkTarget target;
    target.position_mm = tipOf(system, q_target, spec.solver, ws).position_mm;
    const IkSummary s = solveIk(system, randomActuation(system, rng), target, spec.solver, IkOptions{}, ws);
    converged += s.converged;
    EXPECT_TRUE(withinLimits(system, s.actuation));
  }
  EXPECT_GE(converged, 0.9 * n - 10);
}

TEST(InverseKinematics, BadTargetsAndOptionsNameTheField) {
  const System system = System::build(loadCase("paper-supportive"));
  Workspace ws(system);
  const SolveOptions options;
  IkTarget target;
  target.position_mm = Vec3(0, NAN, 100);
  try {
    solveIk(system, system.nominalActuation(), target, options, IkOptions{}, ws);
    FAIL();
  } catch (const InvalidInput& e) {
    EXPECT_EQ(e.error().path, "target.position_mm[1]");
  }
  target.position_mm = Vec3(0, 0, 100);
  target.orientation = Quat(0, 0, 0, 0);
  try {
    solveIk(system, system.nominalActuation(), target, options, IkOptions{}, ws);
    FAIL();
  } catch (const InvalidInput& e) {
    EXPECT_EQ(e.error().path, "target.orientation_wxyz");
  }
  target.orientation.reset();
  IkOptions bad;
  bad.position_tolerance_mm = -1;
  try {
    solveIk(system, system.nominalActuation(), target, options, bad, ws);
    FAIL();
  } catch (const InvalidInput& e) {
    EXPECT_EQ(e.error().path, "ik_options.position_tolerance_mm");
  }
}

// ------------------------------------------------------------ sampling grid

TEST(ActuationGrid, SerpentinePathMovesOneInputOneStepAtATime) {
  const System system = System::build(paperWithLimits());
  const ActuationGrid grid = makeGrid(system, {}, 1000);
  ASSERT_EQ(grid.inputs.size(), 6u);
  ASSERT_GE(grid.points(), 1000);
  EXPECT_LT(grid.points(), 2000);
  std::vector<int> previous = grid.indicesAt(0);
  std::vector<std::vector<int>> seen = {previous};
  for (long long k = 1; k < grid.points(); ++k) {
    const std::vector<int> index = grid.indicesAt(k);
    int changed = 0, size = 0;
    for (size_t i = 0; i < index.size(); ++i) {
      changed += index[i] != previous[i];
      size += std::abs(index[i] - previous[i]);
      ASSERT_GE(index[i], 0);
      ASSERT_LT(index[i], grid.counts[i]);
    }
    ASSERT_EQ(changed, 1) << "at " << k;
    ASSERT_EQ(size, 1) << "at " << k;
    previous = index;
    seen.push_back(index);
  }
  std::sort(seen.begin(), seen.end());
  EXPECT_EQ(std::unique(seen.begin(), seen.end()), seen.end()) << "every grid point exactly once";
  const std::vector<long long> positions = pathPositions(grid, 1000);
  ASSERT_EQ(positions.size(), 1000u);
  EXPECT_EQ(positions.front(), 0);
  EXPECT_EQ(positions.back(), grid.points() - 1);
  for (size_t i = 1; i < positions.size(); ++i) EXPECT_LE(positions[i] - positions[i - 1], 2);
  // Grid values stay inside the limits and reach both ends.
  for (long long k : {0LL, grid.points() - 1}) EXPECT_TRUE(withinLimits(system, grid.actuationAt(system, k)));
  // The in-place form gives the same actuation as the returning one, and
  // each input's value is the one its grid index names.
  std::vector<Actuation> in_place;
  for (long long k = 0; k < grid.points(); ++k) {
    grid.actuationAt(system, k, in_place);
    const std::vector<Actuation> returned = grid.actuationAt(system, k);
    const std::vector<int> index = grid.indicesAt(k);
    ASSERT_EQ(in_place.size(), returned.size());
    for (size_t i = 0; i < grid.inputs.size(); ++i) {
      EXPECT_EQ(actuationValue(in_place, grid.inputs[i]), actuationValue(returned, grid.inputs[i]));
      const Range r = actuationLimit(system, grid.inputs[i]);
      if (grid.counts[i] > 1) {
        EXPECT_NEAR(actuationValue(in_place, grid.inputs[i]),
                    r.lo + (r.hi - r.lo) * index[i] / (grid.counts[i] - 1), 1e-12 * (1.0 + std::abs(r.hi)));
      }
    }
    for (size_t j = 0; j < returned.size(); ++j) {
      EXPECT_EQ(in_place[j].insertion_mm, returned[j].insertion_mm);
      EXPECT_EQ(in_place[j].rotation_rad, returned[j].rotation_rad);
      EXPECT_EQ(in_place[j].curvature_per_mm, returned[j].curvature_per_mm);
    }
  }
}

// ------------------------------------------------------------ convex hull

TEST(ConvexHull, VolumesOfKnownSolids) {
  std::vector<Vec3> cube;
  for (int i = 0; i <= 10; ++i)
    for (int j = 0; j <= 10; ++j)
      for (int k = 0; k <= 10; ++k) cube.emplace_back(0.2 * i, 0.3 * j, 0.5 * k);  // a 2 x 3 x 5 box
  EXPECT_NEAR(convexHullVolume(cube), 30.0, 1e-9);
  std::mt19937 rng(1);
  std::normal_distribution<double> normal;
  std::vector<Vec3> sphere;
  for (int i = 0; i < 20000; ++i)
    sphere.push_back(10.0 * Vec3(normal(rng), normal(rng), normal(rng)).normalized());
  EXPECT_NEAR(convexHullVolume(sphere), 4.0 / 3.0 * M_PI * 1000.0, 0.01 * 4.0 / 3.0 * M_PI * 1000.0);
  std::vector<Vec3> flat;
  for (int i = 0; i < 100; ++i) flat.emplace_back(i % 10, i / 10, 0.0);
  EXPECT_EQ(convexHullVolume(flat), 0.0);
  EXPECT_EQ(convexHullVolume({}), 0.0);
}

// ------------------------------------------------------------ workspace

TEST(Workspace, CountsAddUpAndNonConvergedSamplesAreLeftOut) {
  const CaseSpec spec = paperWithLimits();
  const System system = System::build(spec);
  Workspace ws(system);
  ReachableSetOptions wo;
  wo.samples = sanitizerBuild() ? 27 : 500;
  long long progress_calls = 0;
  wo.progress = [&](long long done, long long total) {
    ++progress_calls;
    EXPECT_EQ(total, wo.samples);
    EXPECT_EQ(done, progress_calls);
  };
  const ReachableSetResult w = sampleReachableSet(system, spec.solver, wo, ws);
  EXPECT_EQ(w.samples, wo.samples);
  EXPECT_EQ(progress_calls, wo.samples);
  EXPECT_LE(w.converged, w.samples);
  EXPECT_EQ(static_cast<long long>(w.tips_mm.size()), w.converged);
  EXPECT_GT(w.converged, 0);
  for (const Vec3& p : w.tips_mm)
    for (int i = 0; i < 3; ++i) {
      EXPECT_GE(p[i], w.min_mm[i]);
      EXPECT_LE(p[i], w.max_mm[i]);
    }
  EXPECT_GT(w.hull_volume_mm3, 0.0);
  ReachableSetOptions none;
  none.samples = 0;
  EXPECT_THROW(sampleReachableSet(system, spec.solver, none, ws), InvalidInput);
  ReachableSetOptions huge;
  huge.samples = kMaxWorkspaceSamples + 1;
  EXPECT_THROW(sampleReachableSet(system, spec.solver, huge, ws), InvalidInput);
}

TEST(Workspace, FailedSamplesInThePreviousRowDoNotBreakTheRowPredictor) {
  // The row predictor extrapolates differences to the previous row's
  // samples; one of them missing (not converged) must drop the
  // extrapolation's order, not read an empty state (this grid crashed).
  // With the cold solve's fallbacks every sample of this grid
  // converges with the default options; paths cut to 8 steps and correctors
  // to 6 iterations bring failures back (16 of 20 converge).
  CaseSpec spec = loadCase("public-revolute-3d");
  spec.solver.max_continuation_steps = 8;
  spec.solver.max_iterations = 6;
  const System system = System::build(spec);
  Workspace ws(system);
  ReachableSetOptions wo;
  wo.answer = ReachableSetAnswer::kFollowPath;  // the row predictor is continuation's
  wo.samples = 20;
  wo.vary = parseActuationList(system, "operative.insertion_mm,operative.rotation_rad", "vary");
  const ReachableSetResult w = sampleReachableSet(system, spec.solver, wo, ws);
  EXPECT_EQ(w.samples, 20);
  EXPECT_LT(w.converged, w.samples);  // the grid has the failures this is about
  EXPECT_GT(w.converged, 0);
  EXPECT_EQ(static_cast<long long>(w.tips_mm.size()), w.converged);
  // Every failure reported, with the residual its last solve reached.
  ASSERT_EQ(static_cast<long long>(w.unanswered.size()), w.samples - w.converged);
  for (const UnansweredSample& u : w.unanswered) {
    EXPECT_TRUE(std::isfinite(u.residual_position_mm));
    EXPECT_GE(u.sample, 0);
    EXPECT_LT(u.sample, w.samples);
  }
}

TEST(Workspace, CcrReachesFartherSidewaysThanOneCatheter) {
  // Paper Sec. IV-B, Fig. 5a: the operative tip's lateral extent in the
  // bending plane, with the operative's insertion and knob (and, for the
  // CCR, the supportive's insertion) swept over the same limits.
  const CaseSpec spec = withReportLimits(paperCase());
  const System ccr = System::build(spec);
  const CaseSpec single_spec = singleRobotCase(spec, "operative");
  const System single = System::build(single_spec);
  const long long samples = sanitizerBuild() ? 64 : 1500;
  ReachableSetOptions so;
  so.samples = samples;
  so.vary = parseActuationList(single, "operative.insertion_mm,operative.curvature_per_mm", "vary");
  Workspace single_ws(single);
  const ReachableSetResult one = sampleReachableSet(single, single_spec.solver, so, single_ws);
  ReachableSetOptions co;
  co.samples = samples;
  co.vary = parseActuationList(
      ccr, "operative.insertion_mm,operative.curvature_per_mm,supportive.insertion_mm", "vary");
  Workspace ccr_ws(ccr);
  const ReachableSetResult two = sampleReachableSet(ccr, spec.solver, co, ccr_ws);
  EXPECT_EQ(one.converged, one.samples);
  EXPECT_GT(two.converged, 0.9 * two.samples);
  const double one_width = one.max_mm.x() - one.min_mm.x(), two_width = two.max_mm.x() - two.min_mm.x();
  std::cout << "lateral extent (x): single [" << one.min_mm.x() << ", " << one.max_mm.x()
            << "] = " << one_width << " mm; CCR [" << two.min_mm.x() << ", " << two.max_mm.x()
            << "] = " << two_width << " mm\n";
  EXPECT_GT(two_width, one_width);
  EXPECT_GT(two.max_mm.x(), one.max_mm.x());
  // Both planar: the section is the whole cloud.
  EXPECT_NEAR(one.max_mm.y() - one.min_mm.y(), 0.0, 1e-9);
  const SectionPlane plane = midPlane(ccr);
  EXPECT_EQ(sectionPoints(plane, two.tips_mm).size(), two.tips_mm.size());
}

TEST(Workspace, PredictedContinuationStaysOnTheNeighboursBranch) {
  // Sampling predicts each sample's unknowns from its neighbours (along the
  // row, and from the row before); the equilibria it lands on must be those
  // of a plain sub-stepped continuation along the same path.
  struct Study {
    CaseSpec spec;
    const char* vary;
  };
  // Both with the operative's insertion kept off its short end, where the
  // chain folds: there even plain continuation jumps, in any path order, and
  // the planar pair reaches a pitchfork whose side rounding decides (at 60
  // mm in, the plain continuation left the plane by 49 mm or not depending
  // on the last bit of the forward sweep's pose products).
  CaseSpec planar = withReportLimits(paperCase());
  planar.robots[0].limits.insertion_mm = Range{90.0, 140.0};
  CaseSpec awayFromFolds = paperWithLimits(0.3);
  awayFromFolds.robots[0].limits.insertion_mm = Range{90.0, 140.0};
  const Study studies[] = {
      {planar, "operative.insertion_mm,operative.curvature_per_mm,supportive.insertion_mm"},
      {awayFromFolds, "operative.insertion_mm,operative.rotation_rad,supportive.rotation_rad"},
  };
  const int per_input = sanitizerBuild() ? 3 : 5;
  for (Study study : studies) {
    // Converged far below the default tolerance, so that the comparison sees
    // which equilibrium, not where each solve stopped (at the default 1e-8 the
    // two ways differ by up to 1.6e-4 mm near the limits, where the chain is
    // stiff against the residual).
    study.spec.solver.tolerance = 1e-10;
    const System system = System::build(study.spec);
    Workspace ws(system);
    ReachableSetOptions wo;
    wo.answer = ReachableSetAnswer::kFollowPath;
    wo.samples = per_input * per_input * per_input;
    wo.vary = parseActuationList(system, study.vary, "vary");
    const ReachableSetResult w = sampleReachableSet(system, study.spec.solver, wo, ws);
    ASSERT_EQ(w.converged, w.samples) << study.vary;
    const ActuationGrid grid = makeGrid(system, wo.vary, wo.samples);
    ASSERT_EQ(grid.points(), wo.samples);
    std::vector<Actuation> last_q;
    SolverState last;
    double worst = 0.0;
    for (long long k = 0; k < wo.samples; ++k) {
      const std::vector<Actuation> q = grid.actuationAt(system, k);
      if (!last.valid()) {
        ASSERT_TRUE(solve(system, q, study.spec.solver, ws).converged);
      } else {
        for (int piece = 1; piece <= 8; ++piece) {
          std::vector<Actuation> qp = q;
          for (size_t i = 0; i < q.size(); ++i) {
            qp[i].insertion_mm =
                last_q[i].insertion_mm + (q[i].insertion_mm - last_q[i].insertion_mm) * piece / 8.0;
            qp[i].rotation_rad =
                last_q[i].rotation_rad + (q[i].rotation_rad - last_q[i].rotation_rad) * piece / 8.0;
            qp[i].curvature_per_mm = last_q[i].curvature_per_mm +
                                     (q[i].curvature_per_mm - last_q[i].curvature_per_mm) * piece / 8.0;
          }
          ASSERT_TRUE(solve(system, qp, study.spec.solver, ws, &last).converged) << k;
          ws.saveState(last);
        }
      }
      ws.saveState(last);
      last_q = q;
      worst = std::max(worst, (tipPose(system, ws, 0).position_mm - w.tips_mm[k]).norm());
    }
    EXPECT_LE(worst, 1e-4) << study.vary;
  }
}

TEST(Workspace, EverySampleIsTheColdSolvesAnswerOrReportedWithItsResidual) {
  // The default call (the public paper case, its default
  // limits, all six inputs free) answers each sample with the cold solve at
  // its actuation, what `ccr solve` gives there, whatever was sampled
  // before; a sample without an equilibrium is listed with its residual.
  // Continuation along the same path (kFollowPath) ends elsewhere on 44 of
  // 98 checked samples of the 1000-sample call (up to 974 mm away).
  const CaseSpec spec = loadCase("paper-supportive");
  const System system = System::build(spec);
  ReachableSetOptions wo;
  wo.samples = sanitizerBuild() ? 6 : 64;
  Workspace ws(system);
  const ReachableSetResult w = sampleReachableSet(system, spec.solver, wo, ws);
  ASSERT_EQ(w.varied.size(), 6u);
  EXPECT_EQ(w.answer, ReachableSetAnswer::kCold);
  EXPECT_EQ(w.cold_solves, w.samples);
  ASSERT_EQ(static_cast<long long>(w.tips_mm.size()), w.converged);
  ASSERT_EQ(w.tip_path_positions.size(), w.tips_mm.size());
  ASSERT_EQ(static_cast<long long>(w.unanswered.size()), w.samples - w.converged);
  // Tips and unanswered samples together are the sampling path, each once.
  const ActuationGrid grid = makeGrid(system, wo.vary, wo.samples);
  std::vector<long long> seen = w.tip_path_positions;
  for (const UnansweredSample& u : w.unanswered) seen.push_back(u.path_position);
  std::sort(seen.begin(), seen.end());
  EXPECT_EQ(seen, pathPositions(grid, wo.samples));
  // Each answer is a cold solve's in a workspace that solved nothing before.
  double worst = 0.0;
  for (size_t i = 0; i < w.tips_mm.size(); i += sanitizerBuild() ? 1 : 3) {
    Workspace fresh(system);
    const std::vector<Actuation> q = grid.actuationAt(system, w.tip_path_positions[i]);
    ASSERT_TRUE(solve(system, q, spec.solver, fresh).converged) << i;
    worst = std::max(worst, (tipPose(system, fresh, 0).position_mm - w.tips_mm[i]).norm());
  }
  EXPECT_LE(worst, 1e-6);
  for (const UnansweredSample& u : w.unanswered) {
    Workspace fresh(system);
    const SolveSummary s = solve(system, grid.actuationAt(system, u.path_position), spec.solver, fresh);
    EXPECT_FALSE(s.converged) << u.sample;
    EXPECT_EQ(u.residual_position_mm, s.residual_position_mm) << u.sample;
    EXPECT_GT(u.residual_position_mm, 0.0);
  }
  // Two threads: the same result, bit for bit.
  ReachableSetOptions two = wo;
  two.threads = 2;
  const ReachableSetResult w2 = sampleReachableSet(system, spec.solver, two, ws);
  EXPECT_EQ(w2.tip_path_positions, w.tip_path_positions);
  ASSERT_EQ(w2.tips_mm.size(), w.tips_mm.size());
  for (size_t i = 0; i < w.tips_mm.size(); ++i) EXPECT_EQ(w2.tips_mm[i], w.tips_mm[i]) << i;
  EXPECT_EQ(w2.unanswered.size(), w.unanswered.size());
  EXPECT_EQ(w2.flagged, w.flagged);
  ReachableSetOptions none = wo;
  none.threads = 0;
  EXPECT_THROW(sampleReachableSet(system, spec.solver, none, ws), InvalidInput);
}

TEST(Workspace, DensityMapAndOutlineOfTheOccupiedCells) {
  // Two clusters: an L of three cells and a single cell apart from it.
  const std::vector<std::pair<double, double>> points = {{0.1, 0.1}, {0.2, 0.3}, {1.5, 0.5},
                                                         {0.5, 1.5}, {3.9, 3.9}, {3.5, 3.2}};
  const DensityMap map = densityMap(points, 4);
  EXPECT_DOUBLE_EQ(map.cell, (3.9 - 0.1) / 4);
  int total = 0;
  for (int c : map.counts) total += c;
  EXPECT_EQ(total, static_cast<int>(points.size()));
  EXPECT_EQ(map.at(0, 0), 2);
  EXPECT_EQ(map.at(-1, 0), 0);
  const auto outline = occupiedOutline(map);
  // Every loop closed, made of cell edges; its length adds up to the
  // perimeter of the occupied cells: 8 edges for the L, 4 for each lone cell.
  double length = 0.0;
  int edges = 0;
  for (const auto& loop : outline) {
    ASSERT_GE(loop.size(), 5u);
    EXPECT_EQ(loop.front(), loop.back());
    for (size_t i = 1; i < loop.size(); ++i) {
      const double d = std::hypot(loop[i].first - loop[i - 1].first, loop[i].second - loop[i - 1].second);
      EXPECT_NEAR(d, map.cell, 1e-12);
      length += d;
      ++edges;
    }
  }
  int occupied = 0, shared = 0;
  for (int iy = 0; iy < map.ny; ++iy)
    for (int ix = 0; ix < map.nx; ++ix)
      if (map.at(ix, iy) > 0) {
        ++occupied;
        shared += (map.at(ix + 1, iy) > 0) + (map.at(ix, iy + 1) > 0);
      }
  EXPECT_EQ(edges, 4 * occupied - 2 * shared);
  EXPECT_NEAR(length, edges * map.cell, 1e-9);
  EXPECT_TRUE(densityMap({}, 10).counts.empty());
}

TEST(Workspace, SingleRobotCaseKeepsOnlyThatRobot) {
  const CaseSpec spec = loadCase("public-comanip");
  const CaseSpec single = singleRobotCase(spec, "right");
  ASSERT_EQ(single.robots.size(), 1u);
  EXPECT_EQ(single.robots[0].name, "right");
  EXPECT_TRUE(single.couplings.empty());
  EXPECT_TRUE(single.objects.empty());
  EXPECT_TRUE(single.loads.empty());  // the load is on the object
  EXPECT_NO_THROW(System::build(single));
  try {
    singleRobotCase(spec, "middle", "--robot");
    FAIL();
  } catch (const InvalidInput& e) {
    EXPECT_EQ(e.error().path, "--robot");
  }
}

// ------------------------------------------------------------ dexterity

TEST(Dexterity, CcrReachesARangeOfDirectionsOneCatheterOne) {
  const CaseSpec spec = withReportLimits(paperCase());
  const System ccr = System::build(spec);
  const CaseSpec single_spec = singleRobotCase(spec, "operative");
  const System single = System::build(single_spec);
  Workspace single_ws(single);
  const std::vector<Actuation> q1 = single.nominalActuation();
  ASSERT_TRUE(solve(single, q1, single_spec.solver, single_ws).converged);
  const Vec3 point = tipOf(single, q1, single_spec.solver, single_ws).position_mm;

  DexterityOptions one;
  one.samples = 5;
  const DexterityResult d1 = sampleDexterity(single, q1, point, single_spec.solver, one, single_ws);
  EXPECT_EQ(d1.samples, 1);  // nothing to sweep
  ASSERT_EQ(d1.converged, 1);
  EXPECT_NEAR(d1.cone_half_angle_deg, 0.0, 1e-12);

  DexterityOptions two;
  two.samples = sanitizerBuild() ? 6 : 30;
  two.vary = parseActuationList(ccr, "supportive.insertion_mm,supportive.curvature_per_mm", "vary");
  two.ik.free = parseActuationList(ccr, "operative.insertion_mm,operative.curvature_per_mm", "free");
  Workspace ws(ccr);
  const DexterityResult d2 = sampleDexterity(ccr, ccr.nominalActuation(), point, spec.solver, two, ws);
  EXPECT_EQ(d2.samples, two.samples);
  EXPECT_GE(d2.converged, 2);
  for (const DexteritySample& s : d2.reached) {
    EXPECT_LE((s.tip_mm - point).norm(), 1e-3);
    EXPECT_NEAR(s.direction.norm(), 1.0, 1e-12);
  }
  std::cout << "dexterity: " << d2.converged << "/" << d2.samples << " reached, cone half-angle "
            << d2.cone_half_angle_deg << " deg\n";
  EXPECT_GT(d2.cone_half_angle_deg, 2.0);
  EXPECT_FALSE(d2.shapes.empty());
}

TEST(Dexterity, SweepingEveryInputLeavesNothingForIkAndIsRefused) {
  // An empty free set means "all free" to the IK, which would move the
  // swept inputs too: refused, naming the option.
  const CaseSpec spec = withReportLimits(paperCase());
  const System system = System::build(spec);
  Workspace ws(system);
  DexterityOptions all;
  all.samples = 4;
  all.vary = movableActuations(system);
  try {
    sampleDexterity(system, system.nominalActuation(), Vec3(-64.5, 0.0, 166.5), spec.solver, all, ws);
    ADD_FAILURE() << "accepted a sweep of every input";
  } catch (const InvalidInput& e) {
    EXPECT_EQ(e.error().path, "dexterity_options.vary") << e.what();
  }
}

TEST(Dexterity, EnclosingConeOfKnownDirections) {
  std::vector<Vec3> directions;
  for (int i = 0; i < 36; ++i) {
    const double a = 2 * M_PI * i / 36, t = 20.0 * M_PI / 180.0;
    directions.emplace_back(std::sin(t) * std::cos(a), std::sin(t) * std::sin(a), std::cos(t));
  }
  directions.push_back(Vec3::UnitZ());
  const auto [axis, half] = enclosingCone(directions);
  EXPECT_NEAR(half * 180.0 / M_PI, 20.0, 0.05);
  EXPECT_NEAR(axis.z(), 1.0, 1e-3);
}

// ------------------------------------------------------------ SVG

/// Well-formedness good enough for our own output: tags balance and nest.
bool balancedXml(const std::string& text) {
  std::vector<std::string> open;
  for (size_t at = text.find('<'); at != std::string::npos; at = text.find('<', at + 1)) {
    const size_t end = text.find('>', at);
    if (end == std::string::npos) return false;
    const std::string tag = text.substr(at + 1, end - at - 1);
    if (tag.empty() || tag[0] == '?' || tag[0] == '!') continue;
    if (tag[0] == '/') {
      const std::string name = tag.substr(1);
      if (open.empty() || open.back() != name) return false;
      open.pop_back();
    } else if (tag.back() != '/') {
      open.push_back(tag.substr(0, tag.find_first_of(" \t\n")));
    }
  }
  return open.empty();
}

TEST(Svg, PlotsAreBalancedXmlAndEscapeText) {
  svg::Plot plot("a <title> & \"quotes\"", "x (mm)", "y (mm)");
  plot.equalAspect()
      .points("cloud", {{0, 0}, {1, 2}, {NAN, 1}}, {})
      .line("path", {{0, 0}, {2, 2}}, {"#000", 1, 1, true});
  const std::string doc = plot.render();
  EXPECT_TRUE(balancedXml(doc));
  EXPECT_NE(doc.find("a &lt;title&gt; &amp; &quot;quotes&quot;"), std::string::npos);
  svg::Plot log("residual", "iteration", "r");
  log.logY().line("r", {{0, 1}, {1, 1e-3}, {2, 0}, {3, 1e-12}});
  const std::string fig = svg::figure({plot, log}, 2, 400, 300, "two");
  EXPECT_TRUE(balancedXml(fig));
  EXPECT_NE(fig.find("1e-12"), std::string::npos);
  const std::vector<double> ticks = svg::niceTicks(-3.2, 17.9, 6);
  ASSERT_FALSE(ticks.empty());
  EXPECT_GE(ticks.front(), -3.2);
  EXPECT_LE(ticks.back(), 17.9);
}

}  // namespace
}  // namespace ccr
