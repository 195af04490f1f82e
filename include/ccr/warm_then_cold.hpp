// "Warm from a seed, cold if that fails": the one policy of every caller
// that keeps an equilibrium to start from (ccrd's engine and DDS bridge, IK's
// runs, the simulators).
#pragma once

#include <vector>

#include "ccr/solver.hpp"

namespace ccr {

struct WarmThenCold {
  /// The kept answer's solve: the warm one, or the cold one after it.
  SolveSummary summary;
  /// The warm solve that failed before the cold one (default, no work,
  /// when there was none): its work is part of the answer's.
  SolveSummary failed_warm;
  bool warm_started = false;  ///< the answer is the warm solve's, converged
  bool went_cold = false;     ///< a warm solve failed and the cold one ran
  int solves() const { return went_cold ? 2 : 1; }
};

/// With `warm` (a valid state of this system), a warm solve from it; where
/// that does not converge, a cold solve at q (the assembly path), unless the
/// warm solve was cancelled (SolveOptions::cancel or deadline: no further
/// solve is wanted) or `cold_allowed` is false (the caller answers
/// otherwise). Without `warm`, the cold solve alone. `ws` holds the last
/// solve made.
WarmThenCold solveWarmThenCold(const System& system, const std::vector<Actuation>& q,
                               const SolveOptions& options, Workspace& ws, const SolverState* warm,
                               bool cold_allowed = true);

}  // namespace ccr
