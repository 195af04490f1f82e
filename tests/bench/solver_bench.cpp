// Google Benchmark figures of the model core (docs/performance.md's table comes
// from these and from `ccr bench`). Run: build/tests/ccr_benchmarks
#include <benchmark/benchmark.h>

#include "ccr/case_io.hpp"
#include "ccr/jacobian.hpp"
#include "ccr/solver.hpp"
#include "rod/rod.hpp"
#include "rod/rod_tangent.hpp"

namespace {

ccr::CaseSpec paperCase() {
  return ccr::loadCaseFile(std::string(CCR_TEST_DATA_DIR) + "/paper-supportive.json");
}

// One rod of 100 steps, loaded at its tip: backward (RK4) + forward sweep.
void rodSweep(benchmark::State& state, ccr::Integrator integrator) {
  ccr::RodPiece piece;
  piece.length = 1.0;
  piece.steps = 100;
  piece.compliance = ccr::Vec3(1.1, 0.9, 1.3);
  piece.precurvature = ccr::Vec3(0.0, 2.0, 0.0);
  ccr::RodSweep sweep;
  sweep.reserve(1, 100);
  ccr::Vec6 tip_load;
  tip_load << 0.3, -0.2, 0.1, 0.5, 0.4, -0.1;
  const ccr::Transform base;
  for (auto _ : state) {
    ccr::rod::sweepBackward(&piece, 1, &tip_load, integrator, sweep);
    ccr::rod::sweepForward(&piece, 1, base, integrator, sweep);
    benchmark::DoNotOptimize(sweep.pieces[0].pose_end.p);
    tip_load(0) += 1e-15;  // a new problem each time
  }
}
BENCHMARK_CAPTURE(rodSweep, rk4_backward_magnus_forward, ccr::Integrator::kMagnus);
BENCHMARK_CAPTURE(rodSweep, rk4_both, ccr::Integrator::kRk4);

// The residual Jacobian's cost is its sweeps: eight directions through one
// 100-step rod, by forward differences (eight perturbed rods as lanes, what
// the solver uses) or by the variational equations (nominal + eight tangents).
ccr::RodPiece benchRod() {
  ccr::RodPiece piece;
  piece.length = 1.0;
  piece.steps = 100;
  piece.compliance = ccr::Vec3(1.1, 0.9, 1.3);
  piece.precurvature = ccr::Vec3(0.0, 2.0, 0.0);
  return piece;
}
void jacobianColumnsForwardDifferenceLanes(benchmark::State& state) {
  const ccr::RodPiece piece = benchRod();
  ccr::rod::LaneSweep<8> lanes;
  lanes.reserve(1, 100);
  ccr::rod::LaneJump<8> jumps;
  for (int i = 0; i < 6; ++i)
    for (int l = 0; l < 8; ++l) jumps.w[i][l] = 0.1 * (i + 1) + (i == l % 6 ? 1e-7 : 0.0);
  for (auto _ : state) {
    ccr::rod::sweepBackwardLanes<8>(&piece, 1, &jumps, lanes);
    ccr::rod::sweepForwardLanes<8>(&piece, 1, ccr::Transform{}, lanes);
    benchmark::DoNotOptimize(lanes.ends[0].p[0][0]);
    jumps.w[0][0] += 1e-15;
  }
}
BENCHMARK(jacobianColumnsForwardDifferenceLanes);
void jacobianColumnsVariational(benchmark::State& state) {
  const ccr::RodPiece piece = benchRod();
  ccr::rod::TangentSweep<8> tangent;
  tangent.reserve(1, 100);
  ccr::Vec6 tip;
  tip << 0.1, 0.2, 0.3, 0.4, 0.5, 0.6;
  ccr::rod::LaneJump<8> directions;
  for (int i = 0; i < 6; ++i)
    for (int l = 0; l < 8; ++l) directions.w[i][l] = i == l % 6 ? 1.0 : 0.0;
  for (auto _ : state) {
    ccr::rod::sweepTangent<8>(&piece, 1, &tip, &directions, ccr::Transform{}, tangent);
    benchmark::DoNotOptimize(tangent.ends[0].dp[0][0]);
    tip(0) += 1e-15;
  }
}
BENCHMARK(jacobianColumnsVariational);

void coldSolve(benchmark::State& state, ccr::Formulation formulation) {
  ccr::CaseSpec spec = paperCase();
  spec.solver.formulation = formulation;
  const ccr::System system = ccr::System::build(spec);
  ccr::Workspace ws(system);
  const auto q = system.nominalActuation();
  for (auto _ : state) benchmark::DoNotOptimize(ccr::solve(system, q, spec.solver, ws).converged);
}
BENCHMARK_CAPTURE(coldSolve, paper_snd, ccr::Formulation::kSnd)->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(coldSolve, paper_unscaled, ccr::Formulation::kUnscaled)->Unit(benchmark::kMicrosecond);

// Warm: from the converged state of the same case with insertions 1 mm
// shorter: as Workspace::state() returns it (the contract's warm start; it
// carries the tangent columns that cost no sweep), bare (saveState, no
// tangent), or as ccrd's warm cache keeps it, with its whole actuation
// tangent. With a tangent the solve starts at the first-order prediction.
enum class WarmFrom { kState, kBareState, kCachedState };
void warmSolve(benchmark::State& state, WarmFrom from) {
  const ccr::CaseSpec spec = paperCase();
  const ccr::System system = ccr::System::build(spec);
  ccr::Workspace ws(system);
  const auto q = system.nominalActuation();
  auto q_near = q;
  for (auto& a : q_near) a.insertion_mm -= 1.0;
  ccr::solve(system, q_near, spec.solver, ws);
  ccr::SolverState near_state = ws.state();
  if (from == WarmFrom::kBareState) ws.saveState(near_state);
  if (from == WarmFrom::kCachedState) ccr::addActuationTangent(system, spec.solver, ws, near_state);
  for (auto _ : state)
    benchmark::DoNotOptimize(ccr::solve(system, q, spec.solver, ws, &near_state).converged);
}
BENCHMARK_CAPTURE(warmSolve, from_state, WarmFrom::kState)->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(warmSolve, from_bare_state, WarmFrom::kBareState)->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(warmSolve, cached_state_with_tangent, WarmFrom::kCachedState)
    ->Unit(benchmark::kMicrosecond);

// What Workspace::state() costs with its sweep-free tangent columns, once
// per saved state (saveState, without them, copies the unknowns and J).
void savedState(benchmark::State& state) {
  const ccr::CaseSpec spec = paperCase();
  const ccr::System system = ccr::System::build(spec);
  ccr::Workspace ws(system);
  ccr::solve(system, system.nominalActuation(), spec.solver, ws);
  for (auto _ : state) benchmark::DoNotOptimize(ws.state().unknowns_per_actuation.data());
}
BENCHMARK(savedState)->Unit(benchmark::kMicrosecond);

// What the tangent costs, once per cached state.
void actuationTangent(benchmark::State& state) {
  const ccr::CaseSpec spec = paperCase();
  const ccr::System system = ccr::System::build(spec);
  ccr::Workspace ws(system);
  const auto q = system.nominalActuation();
  ccr::solve(system, q, spec.solver, ws);
  const ccr::SolverState solved = ws.state();
  ccr::SolverState with_tangent = solved;
  for (auto _ : state) {
    with_tangent = solved;
    ccr::addActuationTangent(system, spec.solver, ws, with_tangent);
    benchmark::DoNotOptimize(with_tangent.unknowns_per_actuation.data());
  }
}
BENCHMARK(actuationTangent)->Unit(benchmark::kMicrosecond);

void jacobianAndCompliance(benchmark::State& state) {
  const ccr::CaseSpec spec = paperCase();
  const ccr::System system = ccr::System::build(spec);
  ccr::Workspace ws(system);
  const auto q = system.nominalActuation();
  ccr::solve(system, q, spec.solver, ws);
  for (auto _ : state)
    benchmark::DoNotOptimize(ccr::tipJacobian(system, q, spec.solver, ws, 0).compliance(0, 0));
}
BENCHMARK(jacobianAndCompliance)->Unit(benchmark::kMicrosecond);

}  // namespace

BENCHMARK_MAIN();
