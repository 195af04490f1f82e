// One answer per question. The SND length scale weighs the
// assembly path's step control and its stopping test, so it belongs to the
// solved actuation: a System built from one case must answer an actuation q
// exactly as one built from a case of the same description at q (what
// `ccr solve` gives), whatever actuation the case it was built from had.
// ccrd builds one System per description, so before this held its answer
// depended on which case of that description it had seen first.
#include <gtest/gtest.h>

#include <cmath>
#include <vector>

#include "ccr/case_io.hpp"
#include "ccr/solver.hpp"
#include "ccr/system.hpp"

namespace ccr {
namespace {

CaseSpec paperAt(const std::vector<Actuation>& q) {
  CaseSpec spec = loadCaseFile(CCR_TEST_DATA_DIR "/paper-supportive.json");
  for (size_t i = 0; i < q.size(); ++i) spec.robots[i].actuation = q[i];
  return spec;
}

/// Solves q cold through a System built from the paper case and through one
/// built from the paper case at q; both must give the same answer.
void expectOneAnswer(const std::vector<Actuation>& q) {
  const CaseSpec paper = loadCaseFile(CCR_TEST_DATA_DIR "/paper-supportive.json");
  const CaseSpec at_q = paperAt(q);
  const System built_at_paper = System::build(paper), built_at_q = System::build(at_q);
  Workspace ws_paper(built_at_paper), ws_q(built_at_q);
  const SolveSummary a = solve(built_at_paper, q, at_q.solver, ws_paper);
  const SolveSummary b = solve(built_at_q, q, at_q.solver, ws_q);
  EXPECT_EQ(a.converged, b.converged);
  EXPECT_EQ(a.termination, b.termination) << a.briefReport() << " | " << b.briefReport();
  EXPECT_EQ(a.path_outcome, b.path_outcome);
  EXPECT_EQ(a.iterations, b.iterations);
  for (int r = 0; r < 2; ++r)
    EXPECT_EQ(tipPose(built_at_paper, ws_paper, r).position_mm, tipPose(built_at_q, ws_q, r).position_mm);
}

// Two actuations of the paper pair, turned far apart, where the System built
// at the paper's actuation answered otherwise than `ccr solve` at q. A scan
// of random actuations (insertions 0-200 mm, any rotation, knobs within
// 0.04 /mm) found 15 such in its first 2007.
//
// Here it found an equilibrium (RESTART) where `ccr solve` at q ended
// NO_PROGRESS 16.4 mm from closure; now both converge (the fifth cold
// fallback, the strategies again at twice the solver's length unit: it
// follows the fold there).
TEST(ScaleFollowsTheActuation, TheSameOutcomeThroughEitherCase) {
  const std::vector<Actuation> q = {{1.1104, 1.5867, -0.0267}, {93.1638, -3.0696, 0.0086}};
  expectOneAnswer(q);
  const CaseSpec spec = paperAt(q);
  const System system = System::build(spec);
  Workspace ws(system);
  const SolveSummary s = solve(system, q, spec.solver, ws);
  EXPECT_TRUE(s.converged) << s.briefReport();
  EXPECT_TRUE(s.branch_ambiguous);
  EXPECT_EQ(s.path_outcome, PathOutcome::kFoldFollowed);
}

// Here both converged (FOLD_FOLLOWED), on equilibria 119 mm apart.
TEST(ScaleFollowsTheActuation, TheSameEquilibriumThroughEitherCase) {
  const std::vector<Actuation> q = {{30.7516, 0.1668, 0.0174}, {199.4087, 2.9103, -0.0127}};
  expectOneAnswer(q);
  const CaseSpec spec = paperAt(q);
  const System system = System::build(spec);
  Workspace ws(system);
  EXPECT_TRUE(solve(system, q, spec.solver, ws).converged);
}

// A warm start carries its Jacobian in the solver units of the actuation it
// was made at; a solve at another actuation (another length scale) takes it
// converted. The same state made directly at the new scale must give the
// same warm solve: the same iterations and the same answer.
TEST(ScaleFollowsTheActuation, AWarmJacobianFromAnotherScaleIsConverted) {
  const CaseSpec paper = loadCaseFile(CCR_TEST_DATA_DIR "/paper-supportive.json");
  const System system = System::build(paper);
  const std::vector<Actuation> q1 = system.nominalActuation();
  std::vector<Actuation> q2 = q1;
  for (Actuation& a : q2) a.insertion_mm += 40.0;  // length scale 167 -> 207 mm
  ASSERT_GT(system.sndLengthScale_mm(q2) / system.sndLengthScale_mm(q1), 1.2);

  Workspace ws(system);
  ASSERT_TRUE(solve(system, q1, paper.solver, ws).converged);
  SolverState at_own_scale;
  ws.saveState(at_own_scale);
  SolveOptions at_q2_scale = paper.solver;
  at_q2_scale.length_scale_mm = system.sndLengthScale_mm(q2);
  ASSERT_TRUE(solve(system, q1, at_q2_scale, ws).converged);
  SolverState at_new_scale;
  ws.saveState(at_new_scale);
  EXPECT_NE(at_own_scale.length_scale_mm, at_new_scale.length_scale_mm);
  // Without the tangent both start from the same physical unknowns.
  at_own_scale.unknowns = at_new_scale.unknowns;

  Workspace converted(system), direct(system);
  const SolveSummary a = solve(system, q2, paper.solver, converted, &at_own_scale);
  const SolveSummary b = solve(system, q2, paper.solver, direct, &at_new_scale);
  ASSERT_TRUE(a.converged && b.converged) << a.briefReport() << " | " << b.briefReport();
  EXPECT_EQ(a.iterations, b.iterations);
  EXPECT_EQ(a.sweeps, b.sweeps);
  EXPECT_LT((tipPose(system, converted, 0).position_mm - tipPose(system, direct, 0).position_mm).norm(),
            1e-9);
  // The Jacobians they end with (the adopted one, updated along the way):
  // unconverted, rows and columns would be off by powers of 207/167.
  SolverState end_a, end_b;
  converted.saveState(end_a);
  direct.saveState(end_b);
  ASSERT_EQ(end_a.length_scale_mm, end_b.length_scale_mm);
  EXPECT_LT((end_a.jacobian - end_b.jacobian).norm(), 1e-9 * end_b.jacobian.norm());
}

}  // namespace
}  // namespace ccr
