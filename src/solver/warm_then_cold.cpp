#include "ccr/warm_then_cold.hpp"

namespace ccr {

WarmThenCold solveWarmThenCold(const System& system, const std::vector<Actuation>& q,
                               const SolveOptions& options, Workspace& ws, const SolverState* warm,
                               bool cold_allowed) {
  WarmThenCold out;
  if (!warm) {
    out.summary = solve(system, q, options, ws);
    return out;
  }
  out.summary = solve(system, q, options, ws, warm);
  out.warm_started = out.summary.converged;
  if (out.warm_started || out.summary.termination == Termination::kCancelled || !cold_allowed) return out;
  out.went_cold = true;
  out.failed_warm = out.summary;
  out.summary = solve(system, q, options, ws);
  return out;
}

}  // namespace ccr
