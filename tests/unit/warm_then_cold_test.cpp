// solveWarmThenCold (include/ccr/warm_then_cold.hpp): warm from a seed, cold
// where the warm solve fails, no cold solve after a cancelled warm one or
// where the caller forbids it; the failed warm solve's work is reported.
#include "ccr/warm_then_cold.hpp"

#include <gtest/gtest.h>

#include <atomic>
#include <string>
#include <vector>

#include "ccr/case_io.hpp"
#include "ccr/system.hpp"

namespace {

using namespace ccr;

class WarmThenColdTest : public ::testing::Test {
 protected:
  WarmThenColdTest()
      : spec(loadCaseFile(std::string(CCR_TEST_DATA_DIR) + "/paper-supportive.json")),
        system(System::build(spec)),
        q(system.nominalActuation()),
        ws(system) {}
  /// A state of the right layout that no solve converges from.
  SolverState hopeless() {
    SolverState s = good();
    s.unknowns.setConstant(1e6);
    s.jacobian.resize(0, 0);
    s.unknowns_per_actuation.resize(0, 0);
    return s;
  }
  SolverState good() {
    EXPECT_TRUE(solve(system, q, spec.solver, ws).converged);
    return ws.state();
  }
  CaseSpec spec;
  System system;
  std::vector<Actuation> q;
  Workspace ws;
};

TEST_F(WarmThenColdTest, AConvergedWarmSolveIsTheAnswer) {
  const SolverState seed = good();
  const WarmThenCold r = solveWarmThenCold(system, q, spec.solver, ws, &seed);
  EXPECT_TRUE(r.warm_started);
  EXPECT_FALSE(r.went_cold);
  EXPECT_EQ(r.solves(), 1);
  EXPECT_TRUE(r.summary.converged);
  EXPECT_EQ(r.failed_warm.sweeps, 0);
}

TEST_F(WarmThenColdTest, AFailedWarmSolveIsRedoneColdWithItsWorkReported) {
  const SolverState seed = hopeless();
  const SolveSummary cold = solve(system, q, spec.solver, ws);
  const WarmThenCold r = solveWarmThenCold(system, q, spec.solver, ws, &seed);
  EXPECT_FALSE(r.warm_started);
  EXPECT_TRUE(r.went_cold);
  EXPECT_EQ(r.solves(), 2);
  EXPECT_FALSE(r.failed_warm.converged);
  EXPECT_GT(r.failed_warm.sweeps, 0);
  ASSERT_TRUE(r.summary.converged);
  EXPECT_EQ(r.summary.sweeps, cold.sweeps);  // the cold solve's, unchanged by the failed one
}

TEST_F(WarmThenColdTest, NoColdSolveWhereForbiddenOrCancelled) {
  const SolverState seed = hopeless();
  const WarmThenCold forbidden = solveWarmThenCold(system, q, spec.solver, ws, &seed, /*cold_allowed=*/false);
  EXPECT_FALSE(forbidden.warm_started);
  EXPECT_FALSE(forbidden.went_cold);
  EXPECT_FALSE(forbidden.summary.converged);
  // A seed a warm solve needs iterations from (the equilibrium 1 mm of
  // insertion away), cancelled before the first: stopped, and not redone.
  std::vector<Actuation> moved = q;
  moved[0].insertion_mm -= 1.0;
  ASSERT_TRUE(solve(system, moved, spec.solver, ws).converged);
  const SolverState near = ws.state();
  std::atomic<bool> cancel{true};
  SolveOptions cancelled = spec.solver;
  cancelled.cancel = &cancel;
  const WarmThenCold stopped = solveWarmThenCold(system, q, cancelled, ws, &near);
  EXPECT_EQ(stopped.summary.termination, Termination::kCancelled);
  EXPECT_FALSE(stopped.went_cold);
  EXPECT_EQ(stopped.solves(), 1);
}

TEST_F(WarmThenColdTest, WithoutASeedTheColdSolveAlone) {
  const WarmThenCold r = solveWarmThenCold(system, q, spec.solver, ws, nullptr);
  EXPECT_FALSE(r.warm_started);
  EXPECT_FALSE(r.went_cold);
  EXPECT_EQ(r.solves(), 1);
  EXPECT_TRUE(r.summary.converged);
}

}  // namespace
