// The IK's reproducibility search does not repeat a cold
// solve whose answer it has. Revolute draw 14 of the IK study (seed 7, the
// start with insertions 15% short and knobs 30% low): the local run
// converges, the cold solve there (through the fallbacks, 35-50 ms) lies on
// another branch, and every run from that cold equilibrium ends where it
// began. Each of the four runs of the cold chain then solved the same
// actuation cold again: 98 solves and 271 582 rod sweeps for an answer that
// was known after the first check. Now the chain stops at the first run that
// does not move, with the same answer.
#include <gtest/gtest.h>

#include <vector>

#include "ccr/ik.hpp"
#include "ccr/solver.hpp"
#include "ccr/system.hpp"
#include "sanitizer_build.hpp"
#include "study/study_draws.hpp"

namespace ccr {
namespace {

TEST(IkColdReuse, AChainThatCannotMoveIsNotSolvedAgain) {
  // 0.13 s in Release, 6 s under the sanitizers (the fallbacks' cold solve
  // at this draw is 50 times slower there): run in Release only, where CI
  // runs it too.
  if (test::sanitizerBuild()) GTEST_SKIP() << "Release only (6 s under the sanitizers)";
  const CaseSpec spec = study::drawCase(study::DrawKind::kRevolute, 7, 14);
  const System system = System::build(spec);
  Workspace ws(system);
  const std::vector<Actuation> q = system.nominalActuation();
  ASSERT_TRUE(solve(system, q, spec.solver, ws).converged);
  IkTarget target;
  target.position_mm = tipPose(system, ws, 0).position_mm;
  const std::vector<Actuation> start = study::farIkStart(q);
  Workspace ik_ws(system);
  const IkSummary answer = solveIk(system, start, target, spec.solver, IkOptions{}, ik_ws);
  // The same answer as with the repeated solves: no reproducible point on
  // the target, the closest confirmed one 94.6 mm from it.
  ASSERT_FALSE(answer.converged) << answer.briefReport();
  EXPECT_EQ(answer.termination, IkTermination::kNotReproducible) << answer.briefReport();
  EXPECT_NEAR(answer.position_error_mm, 94.6, 0.1) << answer.briefReport();
  // What ccr solve gives at the answer's actuation.
  Workspace fresh(system);
  ASSERT_TRUE(solve(system, answer.actuation, spec.solver, fresh).converged);
  EXPECT_LT((tipPose(system, fresh, 0).position_mm - answer.tip.position_mm).norm(), 1e-9);
  // The work, counted (not timed): 34 981 sweeps in 92 solves now (the
  // chain's 40, then IkOptions::branch_jumps's run from the start, mostly
  // warm trials); with the repeated cold solves 271 582 in 98.
  EXPECT_LT(answer.sweeps, 100000) << answer.briefReport();
  EXPECT_LT(answer.solves, 120) << answer.briefReport();
}

}  // namespace
}  // namespace ccr
