// Derivatives of a converged solve (paper Sec. IV; analysis issue): how a
// robot's tip pose moves with every actuation, and how it yields to a force
// and moment on it. By the implicit function theorem on the coupled residual
// F(x, q) = 0 of the solve: dx/dq = -F_x^-1 F_q, no re-solve.
#pragma once

#include <Eigen/Core>
#include <string>
#include <vector>

#include "ccr/solver.hpp"

namespace ccr {

struct TipJacobian {
  bool converged = false;  ///< the solve it linearises had converged
  int robot = 0;           ///< whose tip
  /// "operative.insertion_mm", "operative.rotation_rad",
  /// "operative.curvature_per_mm", then the next robot's.
  std::vector<std::string> columns;
  /// Rows px, py, pz (mm) and rx, ry, rz (rad, world-frame rotation vector:
  /// R(q + dq) = exp(r^) R(q)); one column per actuation above.
  Eigen::Matrix<double, 6, Eigen::Dynamic> actuation;
  /// Same rows, columns: a world-frame force (N) and moment (N*mm, about the
  /// tip) added at the tip.
  Mat6 compliance = Mat6::Zero();
  /// d unknowns / d actuation (rows: SolverState::unknowns, same units;
  /// columns as above): the first-order change of the equilibrium, so that a
  /// solve at q + dq can start from unknowns + this * dq.
  Eigen::MatrixXd unknowns_per_actuation;
  /// The coupling residual's Jacobian F_x at the solve (central differences,
  /// solver units): what SolverState::jacobian holds, so that a warm start
  /// from this state after a move along unknowns_per_actuation begins with
  /// an exact Jacobian rather than a Broyden-aged one.
  Eigen::MatrixXd coupling_jacobian;
  PoseResult tip;  ///< the pose linearised about
  int sweeps = 0;  ///< backward-forward sweeps spent
};

struct TipJacobianOptions {
  int robot = 0;           ///< whose tip
  bool compliance = true;  ///< also the 6x6 compliance (6 more sweep pairs); IK needs none
};

/// Linearises the converged solve that `ws` holds for actuation q (call
/// solve() with the same q and options first). Every partial derivative is a
/// central difference of one sweep at fixed discretisation; F_x is factorised
/// once. Leaves the workspace as the solve left it.
TipJacobian tipJacobian(const System& system, const std::vector<Actuation>& q, const SolveOptions& options,
                        Workspace& ws, int robot = 0);
TipJacobian tipJacobian(const System& system, const std::vector<Actuation>& q, const SolveOptions& options,
                        Workspace& ws, const TipJacobianOptions& request);

}  // namespace ccr
