#include "ccr/options.hpp"

#include <cmath>
#include <cstdio>
#include <string>

namespace ccr {

std::string SolveOptions::validate() const {
  auto finite_positive = [](double v) { return std::isfinite(v) && v > 0.0; };
  if (!finite_positive(max_step_mm)) return "solver.max_step_mm: must be a finite number > 0";
  if (max_step_mm > 1e4) return "solver.max_step_mm: must be at most 10000";
  if (euler_elements_per_rod < 1 || euler_elements_per_rod > 100000)
    return "solver.euler_elements_per_rod: must lie in [1, 100000]";
  if (max_iterations < 1 || max_iterations > 100000) return "solver.max_iterations: must lie in [1, 100000]";
  if (!finite_positive(tolerance) || tolerance >= 1.0) return "solver.tolerance: must lie in (0, 1)";
  // Scales far outside the physical ones overflow the dimensionless
  // equations (1e-300 mm gives NaN); results do not depend on them otherwise.
  if (!(length_scale_mm == 0.0 || (length_scale_mm >= 1e-6 && length_scale_mm <= 1e9)))
    return "solver.length_scale_mm: must be 0 (automatic) or lie in [1e-6, 1e9]";
  if (!(rigidity_scale_nmm2 == 0.0 || (rigidity_scale_nmm2 >= 1e-9 && rigidity_scale_nmm2 <= 1e18)))
    return "solver.rigidity_scale_nmm2: must be 0 (automatic) or lie in [1e-9, 1e18]";
  for (size_t i = 0; i < initial_wrench.size(); ++i) {
    if (!initial_wrench[i].force_n.allFinite())
      return "solver.initial_wrench[" + std::to_string(i) + "].force_n: must be finite";
    if (!initial_wrench[i].moment_nmm.allFinite())
      return "solver.initial_wrench[" + std::to_string(i) + "].moment_nmm: must be finite";
  }
  if (max_continuation_steps < 1) return "solver.max_continuation_steps: must be >= 1";
  if (!(initial_path_step > 0.0 && initial_path_step <= 1.0))
    return "solver.initial_path_step: must lie in (0, 1]";
  if (!(min_path_step > 0.0 && min_path_step <= initial_path_step))
    return "solver.min_path_step: must lie in (0, initial_path_step]";
  if (!(max_path_step >= min_path_step && max_path_step <= 1.0))
    return "solver.max_path_step: must lie in [min_path_step, 1]";
  if (!(path_tolerance > 0.0 && path_tolerance <= 1e-2))
    return "solver.path_tolerance: must lie in (0, 1e-2]";
  if (!(path_step_coarsening >= 1.0 && path_step_coarsening <= 16.0))
    return "solver.path_step_coarsening: must lie in [1, 16]";
  return {};
}

const char* terminationName(Termination t) {
  switch (t) {
    case Termination::kConverged:
      return "CONVERGED";
    case Termination::kMaxIterations:
      return "MAX_ITERATIONS";
    case Termination::kNoProgress:
      return "NO_PROGRESS";
    case Termination::kPathFailed:
      return "PATH_FAILED";
    case Termination::kNonFinite:
      return "NON_FINITE";
    case Termination::kCancelled:
      return "CANCELLED";
  }
  return "UNKNOWN";
}

const char* pathOutcomeName(PathOutcome outcome) {
  switch (outcome) {
    case PathOutcome::kRegular:
      return "REGULAR";
    case PathOutcome::kFoldFollowed:
      return "FOLD_FOLLOWED";
    case PathOutcome::kAlternatePath:
      return "ALTERNATE_PATH";
    case PathOutcome::kRestart:
      return "RESTART";
  }
  return "UNKNOWN";
}

std::string SolveSummary::briefReport() const {
  char line[360];
  std::snprintf(line, sizeof line,
                "%s (%s): %d iterations, %d sweeps, %d path steps, residual %.3g mm / %.3g rad, %.1f us%s%s",
                converged ? "converged" : "NOT converged", terminationName(termination), iterations, sweeps,
                continuation_steps, residual_position_mm, residual_orientation_rad, solve_time_us,
                branch_ambiguous ? ", branch ambiguous" : "",
                path_outcome == PathOutcome::kRegular
                    ? ""
                    : (std::string(", ") + pathOutcomeName(path_outcome)).c_str());
  return line;
}

}  // namespace ccr
