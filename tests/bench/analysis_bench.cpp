// Google Benchmark figures of the analysis layer: the exact tip Jacobian and
// compliance against one cold solve, IK (nearby targets along a trajectory
// and random targets anywhere in the limits), workspace samples per second.
// Run: build/tests/ccr_benchmarks --benchmark_filter='Jacobian|Ik|Workspace'
// (read the CPU column on a shared machine).
#include <benchmark/benchmark.h>

#include <random>

#include "ccr/case_io.hpp"
#include "ccr/ik.hpp"
#include "ccr/jacobian.hpp"
#include "ccr/reachable_set.hpp"
#include "ccr/report.hpp"
#include "ccr/solver.hpp"

namespace {

ccr::CaseSpec paperWithLimits() {
  ccr::CaseSpec spec = ccr::loadCaseFile(std::string(CCR_TEST_DATA_DIR) + "/paper-supportive.json");
  spec.robots[0].limits.insertion_mm = ccr::Range{60.0, 140.0};
  spec.robots[1].limits.insertion_mm = ccr::Range{20.0, 80.0};
  for (ccr::RobotSpec& r : spec.robots) {
    r.limits.rotation_rad = ccr::Range{-0.5, 0.5};
    r.limits.curvature_per_mm = ccr::Range{-0.035, 0.035};
  }
  return spec;
}

void coldSolveForComparison(benchmark::State& state) {
  const ccr::CaseSpec spec = paperWithLimits();
  const ccr::System system = ccr::System::build(spec);
  ccr::Workspace ws(system);
  const auto q = system.nominalActuation();
  for (auto _ : state) benchmark::DoNotOptimize(ccr::solve(system, q, spec.solver, ws).converged);
}
BENCHMARK(coldSolveForComparison)->Unit(benchmark::kMicrosecond);

// Jacobian (6 x 6 actuation) + 6 x 6 compliance at a converged solve.
void tipJacobianAndCompliance(benchmark::State& state) {
  const ccr::CaseSpec spec = paperWithLimits();
  const ccr::System system = ccr::System::build(spec);
  ccr::Workspace ws(system);
  const auto q = system.nominalActuation();
  ccr::solve(system, q, spec.solver, ws);
  for (auto _ : state)
    benchmark::DoNotOptimize(ccr::tipJacobian(system, q, spec.solver, ws).compliance(0, 0));
}
BENCHMARK(tipJacobianAndCompliance)->Unit(benchmark::kMicrosecond);

// What one IK cost on average: forward solves, exact Jacobians, sweeps.
void perIk(benchmark::State& state, long long runs, long long solves, long long jacobians, long long sweeps) {
  const double per = 1.0 / static_cast<double>(std::max<long long>(1, runs));
  state.counters["solves"] = solves * per;
  state.counters["jacobians"] = jacobians * per;
  state.counters["sweeps"] = sweeps * per;
}

// IK along a trajectory: each target 2 mm from the last answer, warm from its state.
void ikNearbyTargets(benchmark::State& state) {
  const ccr::CaseSpec spec = paperWithLimits();
  const ccr::System system = ccr::System::build(spec);
  ccr::Workspace ws(system);
  std::vector<ccr::Actuation> q = system.nominalActuation();
  ccr::solve(system, q, spec.solver, ws);
  ccr::SolverState st = ws.state();
  const ccr::Vec3 centre = ccr::extractSolution(system, q, spec.solver, ws, 0).robots[0].tip.position_mm;
  double angle = 0.0;
  long long converged = 0, runs = 0, solves = 0, jacobians = 0, sweeps = 0;
  for (auto _ : state) {
    angle += 2.0 / 20.0;  // 2 mm along a circle of radius 20 mm
    ccr::IkTarget target;
    target.position_mm = centre + ccr::Vec3(20.0 * std::cos(angle) - 20.0, 20.0 * std::sin(angle), 0.0);
    const ccr::IkSummary s = ccr::solveIk(system, q, target, spec.solver, ccr::IkOptions{}, ws, &st);
    converged += s.converged;
    ++runs;
    solves += s.solves, jacobians += s.jacobians, sweeps += s.sweeps;
    if (s.converged) {
      q = s.actuation;
      st = s.state;
    }
  }
  state.counters["converged_fraction"] = static_cast<double>(converged) / std::max<long long>(1, runs);
  perIk(state, runs, solves, jacobians, sweeps);
}
BENCHMARK(ikNearbyTargets)->Unit(benchmark::kMicrosecond);

// IK to random reachable targets from random starts (the unit test's draw),
// with restart seeds.
void ikRandomTargets(benchmark::State& state) {
  const ccr::CaseSpec spec = paperWithLimits();
  const ccr::System system = ccr::System::build(spec);
  ccr::Workspace ws(system);
  static const std::vector<ccr::IkSeed> seeds = ccr::buildIkSeeds(system, spec.solver, 729, 0, ws);
  ccr::IkOptions ik;
  ik.seeds = &seeds;
  std::mt19937 rng(20170917);
  auto draw = [&]() {
    std::vector<ccr::Actuation> q = system.nominalActuation();
    for (const ccr::ActuationRef& ref : ccr::allActuations(system)) {
      const ccr::Range r = ccr::actuationLimit(system, ref);
      ccr::actuationValue(q, ref) = std::uniform_real_distribution<double>(r.lo, r.hi)(rng);
    }
    return q;
  };
  struct Problem {
    std::vector<ccr::Actuation> start;
    ccr::SolverState state;
    ccr::IkTarget target;
  };
  std::vector<Problem> problems;
  while (problems.size() < 50) {
    const auto qt = draw();
    if (!ccr::solve(system, qt, spec.solver, ws).converged) continue;
    Problem p;
    p.target.position_mm = ccr::extractSolution(system, qt, spec.solver, ws, 0).robots[0].tip.position_mm;
    p.start = draw();
    if (!ccr::solve(system, p.start, spec.solver, ws).converged) continue;
    p.state = ws.state();
    problems.push_back(std::move(p));
  }
  size_t i = 0;
  long long converged = 0, runs = 0, solves = 0, jacobians = 0, sweeps = 0;
  for (auto _ : state) {
    const Problem& p = problems[i++ % problems.size()];
    const ccr::IkSummary s = ccr::solveIk(system, p.start, p.target, spec.solver, ik, ws, &p.state);
    converged += s.converged;
    ++runs;
    solves += s.solves, jacobians += s.jacobians, sweeps += s.sweeps;
  }
  state.counters["converged_fraction"] = static_cast<double>(converged) / std::max<long long>(1, runs);
  perIk(state, runs, solves, jacobians, sweeps);
}
BENCHMARK(ikRandomTargets)->Unit(benchmark::kMicrosecond);

// Workspace sampling, samples per second (items/s).
void workspaceSampling(benchmark::State& state, bool cooperative) {
  const ccr::CaseSpec full = ccr::withReportLimits(ccr::paperCase());
  const ccr::CaseSpec spec = cooperative ? full : ccr::singleRobotCase(full, "operative");
  const ccr::System system = ccr::System::build(spec);
  ccr::Workspace ws(system);
  ccr::ReachableSetOptions wo;
  wo.samples = state.range(0);
  wo.vary = ccr::parseActuationList(
      system,
      cooperative ? "operative.insertion_mm,operative.curvature_per_mm,supportive.insertion_mm"
                  : "operative.insertion_mm,operative.rotation_rad,operative.curvature_per_mm",
      "vary");
  long long converged = 0, sweeps = 0, samples = 0;
  for (auto _ : state) {
    const ccr::ReachableSetResult r = ccr::sampleReachableSet(system, spec.solver, wo, ws);
    converged += r.converged, sweeps += r.sweeps, samples += r.samples;
  }
  state.SetItemsProcessed(converged);
  state.counters["sweeps_per_sample"] = static_cast<double>(sweeps) / std::max<long long>(1, samples);
}
BENCHMARK_CAPTURE(workspaceSampling, ccr, true)->Arg(8000)->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(workspaceSampling, single, false)->Arg(8000)->Unit(benchmark::kMillisecond);

}  // namespace
