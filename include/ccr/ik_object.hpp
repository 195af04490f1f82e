// Inverse kinematics of a parallel robot: the actuation
// that puts an object's pose on a target, e.g. the insertions of a
// Stewart-Gough platform's legs for a platform pose (the peer's IK problem).
//
// The object's pose must be an unknown of the solve (Object::free_pose:
// build the System with SystemOptions::weld_fast_path = false if its first
// coupling is a WELD). Then d(pose)/d(actuation) is a block of the solve's
// own implicit-function sensitivity (TipJacobian::unknowns_per_actuation),
// and IK is Gauss-Newton on it: each step a warm solve from the last
// equilibrium, halved until the pose error falls, inside the limits.
#pragma once

#include <optional>
#include <vector>

#include "ccr/actuation.hpp"
#include "ccr/solver.hpp"
#include "ccr/system.hpp"

namespace ccr {

struct ObjectIkTarget {
  int object = 0;  ///< index into System::objects()
  Vec3 position_mm = Vec3::Zero();
  /// Wanted orientation ([w, x, y, z], normalised here); none: position only.
  std::optional<Quat> orientation;
};

struct ObjectIkOptions {
  /// The inputs IK may move; empty: every robot's insertion.
  std::vector<ActuationRef> free;
  /// Converged when the object is this close to the target (as IkOptions'
  /// defaults; tighter needs a tighter SolveOptions::tolerance too, or the
  /// pose's own convergence error stalls the search).
  double position_tolerance_mm = 1e-4;
  double orientation_tolerance_rad = 1e-6;
  int max_iterations = 50;
};

struct ObjectIkSummary {
  bool converged = false;
  int iterations = 0;  ///< Gauss-Newton steps accepted
  int solves = 0;      ///< forward solves (cold, warm)
  int jacobians = 0;   ///< sensitivities taken (tipJacobian)
  std::vector<Actuation> actuation;
  PoseResult pose;  ///< of the object at `actuation`
  double position_error_mm = 0.0;
  double orientation_error_rad = 0.0;  ///< 0 without a target orientation
  double time_us = 0.0;
};

/// Throws InvalidInput for an object index out of range or an object whose
/// pose is not free (path "target_object"), or a q_start that
/// System::checkActuation rejects. The first solve is cold (the assembly
/// path). On return `ws` holds the solve at summary.actuation.
ObjectIkSummary solveObjectIk(const System& system, const std::vector<Actuation>& q_start,
                              const ObjectIkTarget& target, const SolveOptions& options,
                              const ObjectIkOptions& ik_options, Workspace& ws);

}  // namespace ccr
