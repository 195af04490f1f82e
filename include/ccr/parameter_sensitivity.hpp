// How a converged equilibrium's tip poses move with the system's own
// description (a segment's stiffness, a base pose, the actuation map of
// RobotSpec::knob_gain ...): what a calibration's derivatives need. By the
// implicit function theorem on the coupled residual F(x, p) = 0, as the
// actuation Jacobian (jacobian.hpp): dx/dp = -F_x^-1 F_p and
// d tip/dp = P_p + P_x dx/dp, each partial a central difference of one
// sweep at fixed unknowns and fixed discretisation, no re-solve.
#pragma once

#include <Eigen/Core>
#include <vector>

#include "ccr/solver.hpp"

namespace ccr {

/// One parameter's central difference: the system built with the parameter
/// at value + h (`plus`) and at value - h (`minus`), both with the solved
/// system's layout (robots, segments, couplings, loads: only numbers differ).
struct SystemVariation {
  const System* plus = nullptr;
  const System* minus = nullptr;
  double two_h = 0.0;  ///< (value + h) - (value - h), in the parameter's unit
};

struct ParameterSensitivity {
  bool converged = false;        ///< the solve it linearises had converged
  std::vector<PoseResult> tips;  ///< every robot's tip at the solve
  /// Per robot: rows px, py, pz (mm) and rx, ry, rz (rad, world-frame
  /// rotation vector: R(p + dp) = exp(r^) R(p)); one column per variation.
  std::vector<Eigen::Matrix<double, 6, Eigen::Dynamic>> per_robot;
  int sweeps = 0;  ///< backward-forward sweeps spent
};

/// Linearises the converged solve that `ws` holds for `system` at actuation
/// q (solve() with the same q and options first) in the given variations.
/// Leaves the workspace as the solve left it. Throws std::invalid_argument
/// when `ws` belongs to another System or a variation's layout differs.
ParameterSensitivity parameterSensitivity(const System& system, const std::vector<Actuation>& q,
                                          const SolveOptions& options, Workspace& ws,
                                          const std::vector<SystemVariation>& variations);

}  // namespace ccr
