// A path step that jumps to another branch is caught.
// Draws of the path study's revolute kind (seed 7, study/study_draws.hpp)
// where the adaptive assembly path used to accept a step whose corrector
// converged, within the distance check, onto a neighbouring branch: the
// answer differed from the one the path gives in fine steps and was not
// flagged. The corrector's work now decides as well (solver_path.cpp,
// kMaxCalmCorrectorIterations).
#include <gtest/gtest.h>

#include <string>
#include <vector>

#include "ccr/solver.hpp"
#include "ccr/system.hpp"
#include "reference/world_frame_solver.hpp"
#include "sanitizer_build.hpp"
#include "study/study_draws.hpp"

namespace ccr {
namespace {

using study::DrawKind;

/// Revolute draw 2289: the first step (t 0 to 0.25) took 10 corrector
/// iterations and landed 0.97 mm from the predicted point, on the branch
/// that ends at (26.36, -63.33, 157.95) mm; the independent reference (20 to
/// 640 equal steps) and ccr's own 512-step path all end at (37.55, 85.72,
/// 128.86) mm, with no sign change of det J on the way, so the answer must
/// be theirs, and unflagged.
TEST(PathStepCheck, RevoluteDraw2289EndsWhereTheReferenceEnds) {
  const CaseSpec spec = study::drawCase(DrawKind::kRevolute, 7, 2289);
  const System system = System::build(spec);
  Workspace ws(system);
  const SolveSummary s = solve(system, system.nominalActuation(), spec.solver, ws);
  ASSERT_TRUE(s.converged) << s.briefReport();
  const Vec3 tip = tipPose(system, ws, 0).position_mm;
  // The reference's tip, as it printed it (ccr_path_study --draw 2289);
  // in the sanitizer build (where the reference takes 6 s) only this.
  Vec3 expected(37.5479, 85.7216, 128.8597);
  if (!test::sanitizerBuild()) {
    const reference::ReferenceResult ref = reference::solveReference(spec);
    ASSERT_TRUE(ref.converged);
    ASSERT_TRUE(ref.jacobian_sign_change_t.empty()) << "the reference's path is no longer regular";
    ASSERT_LT((ref.tip_position_mm[0] - expected).norm(), 1e-3);
    expected = ref.tip_position_mm[0];
  }
  // Equilibria of this draw lie tens of millimetres apart; the two solvers'
  // discretisations agree to 1e-3 mm.
  EXPECT_LT((tip - expected).norm(), 1e-2)
      << "ccr " << tip.transpose() << ", reference " << expected.transpose();
  EXPECT_EQ(s.path_outcome, PathOutcome::kRegular) << s.briefReport();
  EXPECT_FALSE(s.branch_ambiguous) << s.briefReport();
}

/// Revolute draw 913: the reference stalls at a residual of 0.9 for every
/// step count and ccr's 512-step path needs the fold fallback; the adaptive
/// path used to step over that fold (t 0.19 to 0.44, 8 corrector
/// iterations) and answer unflagged. The answer may stand, but not as a
/// regular one.
TEST(PathStepCheck, RevoluteDraw913IsFlagged) {
  const CaseSpec spec = study::drawCase(DrawKind::kRevolute, 7, 913);
  const System system = System::build(spec);
  Workspace ws(system);
  const SolveSummary s = solve(system, system.nominalActuation(), spec.solver, ws);
  ASSERT_TRUE(s.converged) << s.briefReport();
  EXPECT_TRUE(s.branch_ambiguous) << s.briefReport();
  EXPECT_NE(s.path_outcome, PathOutcome::kRegular) << s.briefReport();
}

}  // namespace
}  // namespace ccr
