// A cold solve ends on an equilibrium where one exists.
// Random AXIAL_REVOLUTE pairs of paper catheters (offset joint, joint frame
// turned by the robots' rotation difference; study/study_draws.hpp) on which
// the documented assembly path meets a fold it cannot pass: before the
// fallbacks of src/solver/solver_fallbacks.cpp every draw pinned here ended
// NO_PROGRESS or MAX_ITERATIONS. Now each ends on an equilibrium, says how
// it got there (path_outcome) and is flagged; the independent world-frame
// solver of tests/reference confirms that the answer is an equilibrium.
#include <gtest/gtest.h>

#include <string>
#include <vector>

#include "ccr/case_io.hpp"
#include "ccr/solver.hpp"
#include "ccr/system.hpp"
#include "reference/world_frame_solver.hpp"
#include "study/study_draws.hpp"

namespace ccr {
namespace {

using study::DrawKind;

/// Draws of the path study's revolute kind (seed 7) where the cold solve
/// before the fallbacks did not converge, one or more per way out: the
/// index and the outcome they end with now.
struct PinnedDraw {
  int index;
  PathOutcome outcome;
};
const PinnedDraw kPinned[] = {
    {17, PathOutcome::kFoldFollowed},   // the fold followed round to t = 1
    {29, PathOutcome::kFoldFollowed},   // the reference converges; ccr used to fail
    {13, PathOutcome::kAlternatePath},  // the log Q split closes without a fold
    {18, PathOutcome::kAlternatePath},  //
    {11, PathOutcome::kRestart},        // every path meets a fold; LM from a path point
};

/// The reference's unknowns (world frame: each robot's base internal wrench,
/// each coupling's wrench on b) from a ccr answer.
Eigen::VectorXd referenceUnknowns(const CaseSpec& spec, const Solution& sol) {
  Eigen::VectorXd u = Eigen::VectorXd::Zero(reference::referenceUnknownCount(spec));
  int k = 0;
  for (const RobotResult& robot : sol.robots) {
    u.segment<3>(k) = robot.base_force_n;
    u.segment<3>(k + 3) = robot.base_moment_nmm;
    k += 6;
  }
  for (const CouplingResult& c : sol.couplings) {
    u.segment<3>(k) = c.force_n;
    u.segment<3>(k + 3) = c.moment_nmm;
    k += 6;
  }
  return u;
}

/// Newton of the independent reference at t = 1 from ccr's answer: it stays
/// there only if that answer is an equilibrium of the same system. Within
/// 5e-3 mm: ccr's grid of 2.5 mm steps is 1-2e-3 mm from the reference's
/// adaptive integration on these strongly bent, nearly singular chains
/// (the equilibria of one draw lie millimetres to metres apart).
void expectReferenceEquilibrium(const CaseSpec& spec, const Solution& sol, int max_newton_iterations = 6,
                                double tip_tolerance_mm = 5e-3) {
  reference::ReferenceOptions options;
  options.initial_unknowns = referenceUnknowns(spec, sol);
  const reference::ReferenceResult ref = reference::solveReference(spec, options);
  ASSERT_TRUE(ref.converged);
  EXPECT_LE(ref.newton_iterations, max_newton_iterations)
      << "the reference had to move far from ccr's answer";
  for (size_t i = 0; i < spec.robots.size(); ++i)
    EXPECT_LT((sol.robots[i].tip.position_mm - ref.tip_position_mm[i]).norm(), tip_tolerance_mm)
        << spec.robots[i].name << ": ccr " << sol.robots[i].tip.position_mm.transpose() << ", reference "
        << ref.tip_position_mm[i].transpose();
}

TEST(ColdFallback, RevoluteDrawsThatMeetAFoldEndOnAnEquilibrium) {
  for (const PinnedDraw& pinned : kPinned) {
    SCOPED_TRACE("revolute draw " + std::to_string(pinned.index));
    const CaseSpec spec = study::drawCase(DrawKind::kRevolute, 7, pinned.index);
    const Solution sol = solveCase(spec);
    ASSERT_TRUE(sol.summary.converged) << sol.summary.briefReport();
    EXPECT_EQ(sol.summary.termination, Termination::kConverged);
    EXPECT_EQ(sol.summary.path_outcome, pinned.outcome) << pathOutcomeName(sol.summary.path_outcome);
    EXPECT_TRUE(sol.summary.branch_ambiguous) << "an answer off the documented path must be flagged";
    EXPECT_LE(sol.summary.residual_position_mm, 1e-6);
    expectReferenceEquilibrium(spec, sol);
    // The result JSON says how (docs/case-format.md, `path_outcome`).
    const std::string json = solutionToJson(sol);
    EXPECT_NE(json.find(std::string("\"path_outcome\":\"") + pathOutcomeName(pinned.outcome) + "\""),
              std::string::npos)
        << json.substr(0, 400);
  }
}

/// The regular path answers the public cases by itself: REGULAR, unflagged
/// where it was, and the fallbacks never run (same sweeps as the path).
TEST(ColdFallback, PublicCasesStayOnTheRegularPath) {
  for (const char* name : {"paper-supportive", "public-revolute-3d", "public-weld-3d", "public-comanip",
                           "public-single-loaded"}) {
    SCOPED_TRACE(name);
    const Solution sol = solveCase(loadCaseFile(std::string(CCR_TEST_DATA_DIR) + "/" + name + ".json"));
    ASSERT_TRUE(sol.summary.converged);
    EXPECT_EQ(sol.summary.path_outcome, PathOutcome::kRegular);
    EXPECT_FALSE(sol.summary.branch_ambiguous);
    EXPECT_NE(solutionToJson(sol).find("\"path_outcome\":\"REGULAR\""), std::string::npos);
  }
}

/// A warm start reports REGULAR (no path) and the fallbacks do not run for
/// it: a warm solve that fails stays failed (the caller decides).
TEST(ColdFallback, WarmSolvesDoNotFallBack) {
  const CaseSpec spec = study::drawCase(DrawKind::kRevolute, 7, 17);
  const System system = System::build(spec);
  Workspace ws(system);
  const std::vector<Actuation> q = system.nominalActuation();
  ASSERT_TRUE(solve(system, q, spec.solver, ws).converged);
  const SolverState state = ws.state();
  const SolveSummary warm = solve(system, q, spec.solver, ws, &state);
  EXPECT_TRUE(warm.converged);
  EXPECT_TRUE(warm.warm_started);
  EXPECT_EQ(warm.path_outcome, PathOutcome::kRegular);
  EXPECT_EQ(warm.continuation_steps, 0);
}

/// Where no strategy finds an equilibrium the solve says NO_PROGRESS and
/// reports the smallest residual it reached at t = 1: a pair whose joint
/// cannot close (the supportive tip 300 mm from the operative's shaft end;
/// no equilibrium of the closed chain exists within the rods' reach).
TEST(ColdFallback, NoEquilibriumEndsNoProgressWithTheSmallestResidual) {
  CaseSpec spec = study::revolutePairCase({60.0, 0.0, 0.0}, {20.0, 0.0, 0.0}, Vec3(2.4, 0.0, 0.0));
  spec.robots[1].base.position_mm = Vec3(400.0, 0.0, 0.0);
  spec.solver.max_iterations = 30;
  spec.solver.max_continuation_steps = 40;
  const System system = System::build(spec);
  Workspace ws(system);
  const SolveSummary s = solve(system, system.nominalActuation(), spec.solver, ws);
  EXPECT_FALSE(s.converged);
  EXPECT_EQ(s.termination, Termination::kNoProgress) << s.briefReport();
  EXPECT_EQ(s.path_outcome, PathOutcome::kRegular);
  EXPECT_GT(s.residual_position_mm, 1.0);
  EXPECT_TRUE(std::isfinite(s.residual_position_mm));
}

/// The last fallback, the line in actuation from the middle of the limits:
/// an actuation of the paper pair with both insertions at 0 (the weld at
/// the clamp), where every path in t (the documented one, through its folds,
/// and LM restarts from its points) fails. A warm chain along the same line
/// in 128 equal steps reaches one equilibrium; the cold solve must end there,
/// flagged, ALTERNATE_PATH, and give it again from a fresh workspace and from
/// a System whose case file carried another actuation.
TEST(ColdFallback, TheActuationLineAnswersWhereEveryPathInTFails) {
  const CaseSpec spec = loadCaseFile(std::string(CCR_TEST_DATA_DIR) + "/paper-supportive.json");
  const System system = System::build(spec);
  const std::vector<Actuation> q = {{0.0, -2.0943951023931953, 0.0}, {0.0, 1.0471975511965974, 0.0}};
  Workspace ws(system);
  const SolveSummary s = solve(system, q, spec.solver, ws);
  ASSERT_TRUE(s.converged) << s.briefReport();
  EXPECT_EQ(s.path_outcome, PathOutcome::kAlternatePath) << s.briefReport();
  EXPECT_TRUE(s.branch_ambiguous);
  EXPECT_LE(s.residual_position_mm, 1e-6);
  const Vec3 tip = tipPose(system, ws, 0).position_mm;
  // The warm chain along the line, finer than the fallback's steps.
  Workspace chain(system);
  // From the middle of the limits, where the fallback's line starts.
  std::vector<Actuation> q0;
  for (const Robot& robot : system.robots())
    q0.push_back({0.5 * (robot.limits.insertion_mm.lo + robot.limits.insertion_mm.hi),
                  0.5 * (robot.limits.rotation_rad.lo + robot.limits.rotation_rad.hi),
                  0.5 * (robot.limits.curvature_per_mm.lo + robot.limits.curvature_per_mm.hi)});
  ASSERT_TRUE(solve(system, q0, spec.solver, chain).converged);
  SolverState state = chain.state();
  constexpr int kSteps = 128;
  for (int k = 1; k <= kSteps; ++k) {
    const double a = static_cast<double>(k) / kSteps;
    std::vector<Actuation> qk = q;
    if (k < kSteps)
      for (size_t i = 0; i < q.size(); ++i) {
        qk[i].insertion_mm = q0[i].insertion_mm + a * (q[i].insertion_mm - q0[i].insertion_mm);
        qk[i].rotation_rad = q0[i].rotation_rad + a * (q[i].rotation_rad - q0[i].rotation_rad);
        qk[i].curvature_per_mm =
            q0[i].curvature_per_mm + a * (q[i].curvature_per_mm - q0[i].curvature_per_mm);
      }
    ASSERT_TRUE(solve(system, qk, spec.solver, chain, &state).converged) << "step " << k;
    state = chain.state();
  }
  // Equilibria of a pair lie millimetres apart; two converged answers agree
  // to the tolerance's micrometre fractions.
  EXPECT_LT((tipPose(system, chain, 0).position_mm - tip).norm(), 1e-4)
      << "cold " << tip.transpose() << ", chain " << tipPose(system, chain, 0).position_mm.transpose();
  Workspace fresh(system);
  ASSERT_TRUE(solve(system, q, spec.solver, fresh).converged);
  EXPECT_EQ(tipPose(system, fresh, 0).position_mm, tip);
  // The same description with another actuation in its file (ccrd keeps one
  // System per description, built from whichever case came first): the
  // same answer at q.
  CaseSpec other = spec;
  for (RobotSpec& robot : other.robots) robot.actuation.insertion_mm *= 0.5;
  const System other_system = System::build(other);
  Workspace other_ws(other_system);
  ASSERT_TRUE(solve(other_system, q, spec.solver, other_ws).converged);
  EXPECT_EQ(tipPose(other_system, other_ws, 0).position_mm, tip);
}

/// Both insertions at 0 (a default-workspace sample of the paper case, 30 of
/// 1000): every path in t, the line from the middle of the limits and all of
/// it again at twice the length unit end NO_PROGRESS 3.38 mm from closure.
/// The line from 10 mm inside (a hundredth of the insertion range) answers;
/// an independent warm chain from 5 mm inside in 40 steps ends on the same
/// equilibrium, and the reference's Newton stays on it.
TEST(ColdFallback, TheLineFromANearbyStartAnswersAtAnInsertionLimit) {
  CaseSpec spec = loadCaseFile(std::string(CCR_TEST_DATA_DIR) + "/paper-supportive.json");
  const std::vector<Actuation> q = {{0.0, -1.0471975511965979, 0.040799904592075234},
                                    {0.0, -3.141592653589793, -0.040799904592075234}};
  for (size_t i = 0; i < q.size(); ++i) spec.robots[i].actuation = q[i];
  const System system = System::build(spec);
  Workspace ws(system);
  const SolveSummary s = solve(system, q, spec.solver, ws);
  ASSERT_TRUE(s.converged) << s.briefReport();
  EXPECT_EQ(s.path_outcome, PathOutcome::kAlternatePath) << s.briefReport();
  EXPECT_TRUE(s.branch_ambiguous);
  const Vec3 tip = tipPose(system, ws, 0).position_mm;

  std::vector<Actuation> qk = q;
  for (Actuation& a : qk) a.insertion_mm = 5.0;
  Workspace chain(system);
  ASSERT_TRUE(solve(system, qk, spec.solver, chain).converged);
  SolverState state = chain.state();
  constexpr int kSteps = 40;
  for (int k = 1; k <= kSteps; ++k) {
    for (size_t i = 0; i < q.size(); ++i)
      qk[i].insertion_mm = k < kSteps ? 5.0 * (1.0 - double(k) / kSteps) : 0.0;
    ASSERT_TRUE(solve(system, qk, spec.solver, chain, &state).converged) << "step " << k;
    state = chain.state();
  }
  EXPECT_LT((tipPose(system, chain, 0).position_mm - tip).norm(), 1e-4)
      << "cold " << tip.transpose() << ", chain " << tipPose(system, chain, 0).position_mm.transpose();
  // The reference's Newton from ccr's answer stays on it (7 iterations here
  // against 6 on the revolute draws: the rods are at zero insertion, their
  // steerable segments bent to the knob limit, and the iterations are the
  // reference's own convergence, not a move: the tips agree to 6e-11 mm).
  expectReferenceEquilibrium(spec, extractSolution(system, q, spec.solver, ws, 0), 8, 1e-6);
}

/// A fold path that crawls gives up: revolute draw 33 at the IK study's far
/// start (insertions 15% short, knobs 30% low). Its alternate split's path
/// through folds turns back below t = 0 and crawls (steps of 0.002-0.01
/// over hundreds of steps) until the step budget; the answer comes from an
/// LM restart after it. Stopped at the crawl, the same equilibrium costs
/// 30931 sweeps instead of 76424 (58 ms of the IK study's worst draw).
TEST(ColdFallback, AFoldPathThatCrawlsGivesUpAndTheAnswerStays) {
  const CaseSpec spec = study::drawCase(DrawKind::kRevolute, 7, 33);
  const System system = System::build(spec);
  const std::vector<Actuation> q = study::farIkStart(system.nominalActuation());
  Workspace ws(system);
  const SolveSummary s = solve(system, q, spec.solver, ws);
  ASSERT_TRUE(s.converged) << s.briefReport();
  EXPECT_EQ(s.path_outcome, PathOutcome::kRestart) << pathOutcomeName(s.path_outcome);
  EXPECT_LT(s.sweeps, 50000) << "the crawl ran on to the step budget";
  EXPECT_LT((tipPose(system, ws, 0).position_mm - Vec3(26.740840, -4.848025, 116.716144)).norm(), 1e-5)
      << tipPose(system, ws, 0).position_mm.transpose();
  CaseSpec at_q = spec;
  for (size_t i = 0; i < q.size(); ++i) at_q.robots[i].actuation = q[i];
  expectReferenceEquilibrium(at_q, extractSolution(system, q, spec.solver, ws, 0));
}

/// SolveOptions::cold_fallbacks = false: the documented path's answer (the
/// same bits as with the fallbacks), or the documented path's failure
/// (its own termination) where it fails, without the fallbacks' cost.
TEST(ColdFallback, WithoutFallbacksAColdSolveIsTheDocumentedPathOrNothing) {
  const CaseSpec paper = loadCaseFile(std::string(CCR_TEST_DATA_DIR) + "/paper-supportive.json");
  const System system = System::build(paper);
  Workspace with(system), without(system);
  SolveOptions documented_only = paper.solver;
  documented_only.cold_fallbacks = false;
  const SolveSummary a = solve(system, system.nominalActuation(), paper.solver, with);
  const SolveSummary b = solve(system, system.nominalActuation(), documented_only, without);
  ASSERT_TRUE(a.converged && b.converged);
  EXPECT_EQ(a.iterations, b.iterations);
  EXPECT_EQ(tipPose(system, with, 0).position_mm, tipPose(system, without, 0).position_mm);

  const CaseSpec folded = study::drawCase(DrawKind::kRevolute, 7, 17);  // FOLD_FOLLOWED with them
  const System folded_system = System::build(folded);
  Workspace ws(folded_system);
  SolveOptions folded_only = folded.solver;
  folded_only.cold_fallbacks = false;
  const SolveSummary c = solve(folded_system, folded_system.nominalActuation(), folded_only, ws);
  EXPECT_FALSE(c.converged) << c.briefReport();
  EXPECT_EQ(c.path_outcome, PathOutcome::kRegular);
  const SolveSummary full = solve(folded_system, folded_system.nominalActuation(), folded.solver, ws);
  ASSERT_TRUE(full.converged);
  EXPECT_EQ(full.path_outcome, PathOutcome::kFoldFollowed);
  EXPECT_LT(c.sweeps, full.sweeps) << "the fallbacks ran";
}

}  // namespace
}  // namespace ccr
