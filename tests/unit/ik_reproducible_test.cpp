// An IK answer is one a cold solve reproduces. A far start on AXIAL_REVOLUTE
// pairs of the path study
// (study/study_draws.hpp): the target is the operative tip of the cold solve
// at the draw's actuation, the start has every insertion 15% short and every
// knob 30% low. Before IkOptions::verify_cold, the IK's warm chain ended on
// another branch on draws 3, 12, 14, 25 and 29 of the first 40: "converged",
// while `ccr solve` at the answer put the tip 23-191 mm from the target.
// (Since the SND length scale follows the solved actuation, as `ccr solve`
// of a case at that actuation has it, the unchecked chain of draw 3 stalls
// instead; 12, 14, 25 and 29 still land 137-191 mm from the target.)
#include <gtest/gtest.h>

#include <chrono>
#include <string>
#include <vector>

#include "ccr/ik.hpp"
#include "ccr/solver.hpp"
#include "ccr/system.hpp"
#include "sanitizer_build.hpp"
#include "study/study_draws.hpp"

namespace ccr {
namespace {

struct IkScenario {
  CaseSpec spec;
  System system;
  IkTarget target;
  std::vector<Actuation> start;
};

IkScenario shortAndLowStart(int draw) {
  CaseSpec spec = study::drawCase(study::DrawKind::kRevolute, 7, draw);
  System system = System::build(spec);
  Workspace ws(system);
  const std::vector<Actuation> q = system.nominalActuation();
  EXPECT_TRUE(solve(system, q, spec.solver, ws).converged);
  IkTarget target;
  target.position_mm = tipPose(system, ws, 0).position_mm;
  const std::vector<Actuation> start = study::farIkStart(q);
  return {spec, std::move(system), target, start};
}

/// The tip of a cold solve at q, from a workspace that has seen nothing.
Vec3 coldTip(const System& system, const std::vector<Actuation>& q, const SolveOptions& options) {
  Workspace fresh(system);
  EXPECT_TRUE(solve(system, q, options, fresh).converged);
  return tipPose(system, fresh, 0).position_mm;
}

TEST(IkReproducible, AnswersAreWhatAColdSolveGivesThere) {
  const std::vector<int> draws =
      test::sanitizerBuild() ? std::vector<int>{12, 2} : std::vector<int>{12, 14, 25, 29, 0, 2, 4};
  for (const int draw : draws) {
    SCOPED_TRACE("revolute draw " + std::to_string(draw));
    const IkScenario s = shortAndLowStart(draw);
    Workspace ws(s.system);
    const IkOptions ik;
    const IkSummary answer = solveIk(s.system, s.start, s.target, s.spec.solver, ik, ws);
    if (!answer.converged) {
      // Not converged: the closest point must be reproducible too (UNREACHABLE
      // when it is the cold branch's own closest point).
      EXPECT_TRUE(answer.termination == IkTermination::kNotReproducible ||
                  answer.termination == IkTermination::kUnreachable)
          << answer.briefReport();
      EXPECT_LT((coldTip(s.system, answer.actuation, s.spec.solver) - answer.tip.position_mm).norm(), 1e-6);
      continue;
    }
    EXPECT_LE((coldTip(s.system, answer.actuation, s.spec.solver) - s.target.position_mm).norm(),
              ik.position_tolerance_mm * (1.0 + 1e-9))
        << answer.briefReport();
    // The answer's own tip is the cold solve's.
    EXPECT_LT((coldTip(s.system, answer.actuation, s.spec.solver) - answer.tip.position_mm).norm(), 1e-9);
  }
}

/// Without the check (the branch followed), draw 12 is
/// one that lands elsewhere: the check is what makes the test above pass.
TEST(IkReproducible, WithoutTheCheckTheBranchFollowedMayNotBeTheColdOne) {
  const IkScenario s = shortAndLowStart(12);
  Workspace ws(s.system);
  IkOptions ik;
  ik.verify_cold = false;
  const IkSummary answer = solveIk(s.system, s.start, s.target, s.spec.solver, ik, ws);
  ASSERT_TRUE(answer.converged) << answer.briefReport();
  EXPECT_GT((coldTip(s.system, answer.actuation, s.spec.solver) - s.target.position_mm).norm(), 1.0);
}

/// The target is reachable (it is the cold tip at the draw's own actuation)
/// and a cold solve at the answer reproduces it, from a fresh workspace.
void expectReproducedOnTarget(const IkScenario& s, const IkSummary& answer, const IkOptions& ik) {
  ASSERT_TRUE(answer.converged) << answer.briefReport();
  EXPECT_EQ(answer.termination, IkTermination::kConverged);
  EXPECT_LE((coldTip(s.system, answer.actuation, s.spec.solver) - s.target.position_mm).norm(),
            ik.position_tolerance_mm * (1.0 + 1e-9))
      << answer.briefReport();
}

/// A run that stops short (UNREACHABLE on its branch) is followed by the
/// cold chain too, as a converged one always was: on draw 3 the first run
/// ends 30 mm off on a branch the cold solve there does not give; before,
/// the search ended with that point's cold tip, 73 mm from the target. The
/// chain from that cold equilibrium reaches the target (no jumps needed).
TEST(IkReproducible, TheChainGoesOnFromARunThatStopsShort) {
  const IkScenario s = shortAndLowStart(3);
  Workspace ws(s.system);
  IkOptions ik;
  ik.branch_jumps = 0;
  expectReproducedOnTarget(s, solveIk(s.system, s.start, s.target, s.spec.solver, ik, ws), ik);
}

/// A run's end that is not an answer is checked along the documented path
/// only (a closest point needs no fallbacks): on draw 1 no strategy finds an
/// equilibrium at the first run's end, and the full cold solve there cost
/// 51257 of the search's 55951 sweeps before (60 ms). Now 6701; the closest
/// point returned is still one a cold solve reproduces.
TEST(IkReproducible, ARunsEndThatIsNoAnswerCostsNoFallbacks) {
  const IkScenario s = shortAndLowStart(1);
  Workspace ws(s.system);
  IkOptions ik;
  ik.branch_jumps = 0;
  const IkSummary answer = solveIk(s.system, s.start, s.target, s.spec.solver, ik, ws);
  ASSERT_FALSE(answer.converged) << answer.briefReport();
  EXPECT_EQ(answer.termination, IkTermination::kNotReproducible) << answer.briefReport();
  EXPECT_LT((coldTip(s.system, answer.actuation, s.spec.solver) - answer.tip.position_mm).norm(), 1e-6);
  EXPECT_LT(answer.sweeps, 20000) << answer.briefReport();
}

/// Draws 19 and 35: every run on the start's branch and on the cold branches
/// at the runs' ends stays 146-181 mm from the target (the start's cold
/// equilibrium itself is the closest confirmed point); the run that may jump
/// where its branch ends (IkOptions::branch_jumps) reaches it.
TEST(IkReproducible, ARunThatMayJumpReachesWhatTheStartsBranchCannot) {
  for (const int draw : {19, 35}) {
    SCOPED_TRACE("revolute draw " + std::to_string(draw));
    const IkScenario s = shortAndLowStart(draw);
    IkOptions without;
    without.branch_jumps = 0;
    Workspace ws(s.system);
    const IkSummary stuck = solveIk(s.system, s.start, s.target, s.spec.solver, without, ws);
    EXPECT_FALSE(stuck.converged) << stuck.briefReport();
    EXPECT_GT(stuck.position_error_mm, 100.0) << stuck.briefReport();
    const IkOptions ik;
    expectReproducedOnTarget(s, solveIk(s.system, s.start, s.target, s.spec.solver, ik, ws), ik);
  }
}

/// The seed grid (IkOptions::seed_samples_on_failure, `ccr ik`'s 729) is
/// built only when the cheaper searches found nothing: on draw 19 the
/// jumping run answers, and the answer is the one without seeds, bit for
/// bit. Before, the grid was built as soon as the first run failed, and that
/// search ended NOT_REPRODUCIBLE 181 mm from the target after 3.2 s (186
/// iterations); now 59 iterations, 8 ms.
TEST(IkReproducible, SeedsAreBuiltOnlyWhenTheCheaperSearchesFail) {
  if (test::sanitizerBuild())
    GTEST_SKIP() << "Release only (the old order's grid: minutes under the sanitizers)";
  const IkScenario s = shortAndLowStart(19);
  Workspace ws(s.system);
  const IkOptions without_seeds;
  const IkSummary plain = solveIk(s.system, s.start, s.target, s.spec.solver, without_seeds, ws);
  IkOptions with_seeds;
  with_seeds.seed_samples_on_failure = 729;
  const IkSummary seeded = solveIk(s.system, s.start, s.target, s.spec.solver, with_seeds, ws);
  expectReproducedOnTarget(s, seeded, with_seeds);
  EXPECT_EQ(seeded.restarts, 0) << seeded.briefReport();
  EXPECT_EQ(seeded.iterations, plain.iterations) << seeded.briefReport();
  for (size_t i = 0; i < plain.actuation.size(); ++i) {
    EXPECT_EQ(seeded.actuation[i].insertion_mm, plain.actuation[i].insertion_mm);
    EXPECT_EQ(seeded.actuation[i].curvature_per_mm, plain.actuation[i].curvature_per_mm);
  }
}

/// The time limit: SolveOptions::deadline stops the IK's solves (the CLI's
/// --time-limit-ms, the RPC deadline on the server).
TEST(IkReproducible, ADeadlineStopsTheSearch) {
  const IkScenario s = shortAndLowStart(3);
  Workspace ws(s.system);
  SolveOptions options = s.spec.solver;
  options.deadline = std::chrono::steady_clock::now() + std::chrono::microseconds(300);
  const auto started = std::chrono::steady_clock::now();
  const IkSummary answer = solveIk(s.system, s.start, s.target, options, IkOptions{}, ws);
  const double ms =
      std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - started).count();
  EXPECT_FALSE(answer.converged);
  EXPECT_EQ(answer.termination, IkTermination::kCancelled) << answer.briefReport();
  EXPECT_LT(ms, test::sanitizerBuild() ? 2000.0 : 100.0);
}

}  // namespace
}  // namespace ccr
