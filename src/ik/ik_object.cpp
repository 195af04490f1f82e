// Object-pose IK (ik_object.hpp): Gauss-Newton on the pose block of the
// solve's sensitivity to the actuation.
#include "ccr/ik_object.hpp"

#include <Eigen/QR>
#include <chrono>

#include "ccr/jacobian.hpp"

namespace ccr {
namespace {

/// The object's pose block in the solver state: position (mm) and world
/// rotation vector (rad), SolverState units.
int poseOffset(const System& system, int object) {
  for (const UnknownBlock& block : system.unknownBlocks())
    if (block.kind == UnknownBlock::kObjectPose && block.index == object) return block.offset;
  return -1;
}

}  // namespace

ObjectIkSummary solveObjectIk(const System& system, const std::vector<Actuation>& q_start,
                              const ObjectIkTarget& target, const SolveOptions& options,
                              const ObjectIkOptions& ik_options, Workspace& ws) {
  const auto start = std::chrono::steady_clock::now();
  if (target.object < 0 || target.object >= static_cast<int>(system.objects().size()))
    throw InvalidInput(FieldError{"target_object", "no object " + std::to_string(target.object)});
  const int offset = poseOffset(system, target.object);
  if (offset < 0)
    throw InvalidInput(FieldError{"target_object", "object \"" + system.objects()[target.object].name +
                                                       "\" has no free pose (its first coupling is a WELD "
                                                       "on the fast path)"});
  if (auto error = system.checkActuation(q_start)) throw InvalidInput(*error);
  std::vector<ActuationRef> free = ik_options.free;
  if (free.empty())
    for (int i = 0; i < static_cast<int>(system.robots().size()); ++i)
      free.push_back({i, ActuationInput::kInsertion});
  const int m = static_cast<int>(free.size());

  // Pose error in one measure: rotation in rad times the SND length scale.
  const double weight_mm = system.sndLengthScale_mm(q_start);
  const bool oriented = target.orientation.has_value();
  const Quat target_rotation = oriented ? target.orientation->normalized() : Quat::Identity();
  const Vec3 target_phi = so3Log(target_rotation.toRotationMatrix());
  // Position only: the rotation rows are zero, in the error and in J.
  auto poseError = [&](const SolverState& st) {
    Vec6 e = Vec6::Zero();
    e.head<3>() = st.unknowns.segment<3>(offset) - target.position_mm;
    if (oriented) e.tail<3>() = (st.unknowns.segment<3>(offset + 3) - target_phi) * weight_mm;
    return e;
  };

  ObjectIkSummary out;
  std::vector<Actuation> q = clampToLimits(system, q_start);
  SolveSummary solved = solve(system, q, options, ws);
  ++out.solves;
  SolverState state = ws.state();
  Vec6 error = poseError(state);
  auto finish = [&](bool converged) {
    out.converged = converged;
    out.actuation = q;
    out.pose.position_mm = state.unknowns.segment<3>(offset);
    out.pose.orientation = Quat(so3Exp(state.unknowns.segment<3>(offset + 3)));
    out.position_error_mm = error.head<3>().norm();
    out.orientation_error_rad = oriented ? out.pose.orientation.angularDistance(target_rotation) : 0.0;
    out.time_us = std::chrono::duration<double, std::micro>(std::chrono::steady_clock::now() - start).count();
    return out;
  };
  if (!solved.converged) return finish(false);
  TipJacobianOptions request;
  request.compliance = false;
  for (int iteration = 0; iteration < ik_options.max_iterations; ++iteration) {
    if (error.head<3>().norm() <= ik_options.position_tolerance_mm &&
        error.tail<3>().norm() <= ik_options.orientation_tolerance_rad * weight_mm)
      return finish(true);
    const TipJacobian jac = tipJacobian(system, q, options, ws, request);
    ++out.jacobians;
    Eigen::MatrixXd J(6, m);
    for (int k = 0; k < m; ++k) {
      J.col(k).head<3>() = jac.unknowns_per_actuation.col(free[k].column()).segment<3>(offset);
      J.col(k).tail<3>() =
          oriented ? Vec3(jac.unknowns_per_actuation.col(free[k].column()).segment<3>(offset + 3) * weight_mm)
                   : Vec3::Zero();
    }
    const Eigen::VectorXd step = -J.colPivHouseholderQr().solve(error);
    bool accepted = false;
    for (double fraction = 1.0; fraction > 1e-3 && !accepted; fraction *= 0.5) {
      std::vector<Actuation> trial = q;
      for (int k = 0; k < m; ++k) actuationValue(trial, free[k]) += fraction * step(k);
      trial = clampToLimits(system, trial);
      const SolveSummary s = solve(system, trial, options, ws, &state);
      ++out.solves;
      if (!s.converged) continue;
      SolverState trial_state = ws.state();
      const Vec6 trial_error = poseError(trial_state);
      if (trial_error.norm() >= error.norm()) continue;
      q = trial;
      state = std::move(trial_state);
      error = trial_error;
      accepted = true;
    }
    if (!accepted) {
      solve(system, q, options, ws, &state);  // leave ws at the answer
      return finish(false);
    }
    ++out.iterations;
  }
  const bool converged = error.head<3>().norm() <= ik_options.position_tolerance_mm &&
                         error.tail<3>().norm() <= ik_options.orientation_tolerance_rad * weight_mm;
  return finish(converged);
}

}  // namespace ccr
