// The assembly path of docs/model.md: from the free robots (t = 0) to the
// assembled system (t = 1) by predictor-corrector continuation.
#include "solver/solver_impl.hpp"

namespace ccr {
namespace {

/// Q = Rz(twist) * exp(swing) with the swing normal to e3: how an open
/// AXIAL_REVOLUTE gap is split into the part the assembly path closes (the
/// swing) and the free axial angle. Another split takes "the first two
/// components" of log(Q); measured that way the path from the free robots of
/// the public revolute case passes within a hair of a singular point (det J
/// dips to a tenth of its start near t = 0.047) and ends on another
/// equilibrium (-88.2, 74.2, 55.4) mm once the steps are fine, while this
/// split follows a regular path to the published one for any step count, as
/// the independent reference solver in tests/reference also finds.
void twistSwing(const Mat3& Q, double& twist, Vec3& swing) {
  // First the swing-first split Q = exp(s') Rz(twist): s' turns e3 onto Q e3
  // by the shortest way. Then exp(s') Rz(t) = Rz(t) exp(Rz(-t) s').
  const Vec3 z = Q.col(2);
  const Vec3 axis = Vec3::UnitZ().cross(z);
  const double sine = axis.norm();
  const double angle = std::atan2(sine, z.z());
  const Vec3 swing_first = sine > 1e-300 ? Vec3(axis * (angle / sine)) : Vec3::Zero();
  const Mat3 T = so3Exp(swing_first).transpose() * Q;
  twist = std::atan2(T(1, 0), T(0, 0));
  swing = rotZ(-twist) * swing_first;
}

/// Most corrector iterations an accepted path step may take (above the
/// smallest step). Revolute draw 2289 of the path study (seed 7): the first
/// step, t 0 to 0.25, took 10 iterations to converge 0.97 mm from the
/// predicted point (26% of the predictor's move, below the distance check's
/// half) onto another branch; the steps of the paper case take 3-4, and the
/// step control already halves the next step above 6.
constexpr int kMaxCalmCorrectorIterations = 6;

}  // namespace

void Workspace::Impl::startPath() {
  const System& sys = *system;
  t = 0.0;
  x.setZero();
  for (size_t c = 0; c < sys.couplings().size(); ++c) {
    gap_position_free[c].setZero();
    gap_orientation_free[c].setZero();
  }
  open_rotation_t = NAN;
  evaluate(x, r);
  fitObjectPoses();  // free objects start where the free robots' points put them
  for (const UnknownBlock& block : sys.unknownBlocks()) {
    if (block.kind != UnknownBlock::kCoupling) continue;
    const int c = block.index;
    const Coupling& cp = sys.couplings()[c];
    const Transform& a = pointPose(cp.a);
    const Transform& b = pointPose(cp.b);
    // Gap in a's joint frame: dP = R_a^T (P_a + R_a r - P_b), dO = log((R_a R_rel)^T R_b).
    gap_position_free[c] = cp.offset_mm / scales.length_mm - a.R.transpose() * (b.p - a.p);
    const Mat3 Q = cp.R_rel.transpose() * a.R.transpose() * b.R;
    if (cp.kind == CouplingKind::kAxialRevolute) {
      if (revolute_split == RevoluteSplit::kLogHead) {
        const Vec3 log_q = so3Log(Q);
        gap_orientation_free[c] = Vec3(log_q.x(), log_q.y(), 0.0);
        x(block.offset + 5) = log_q.z();
      } else {
        double axial_angle = 0.0;
        twistSwing(Q, axial_angle, gap_orientation_free[c]);
        x(block.offset + 5) = axial_angle;
      }
    } else if (cp.kind == CouplingKind::kSpherical) {
      // No rotation gap to close: the free robots' relative rotation is the
      // joint's starting angle, free all along the path.
      x.segment<3>(block.offset + 3) = so3Log(Q);
    } else {
      gap_orientation_free[c] = so3Log(Q);
    }
  }
  open_rotation_t = NAN;  // the gaps changed
  evaluate(x, r);
}

bool Workspace::Impl::exactTangent() {
  if (!jacobian(/*with_t_rate=*/true)) return false;
  jacobian_fresh = true;
  lu.compute(J);
  if (!t_rate_done) {
    const double t0 = t;
    t = t0 + kTangentStep;
    evaluate(x, r_t);
    r_t = (r_t - r) / kTangentStep;
    t = t0;
    evaluate(x, r);
  }
  tangent.noalias() = lu.solve(r_t);
  tangent = -tangent;
  return tangent.allFinite();
}

Workspace::Impl::LmResult Workspace::Impl::followAssemblyPath(const std::vector<Actuation>& q,
                                                              const SolveOptions& options) {
  const bool coarse = options.path_step_coarsening > 1.0 && options.integrator != Integrator::kEuler;
  if (coarse) {
    SolveOptions path_options = options;
    path_options.max_step_mm = options.max_step_mm * options.path_step_coarsening;
    setupRobots(q, path_options);
  }
  startPath();
  LmResult total;
  // Corrector tolerance on the way: tight enough to stay on the branch.
  const double path_tolerance = std::max(options.tolerance, options.path_tolerance);
  // At t = 1: the answer's own tolerance, unless a polish follows.
  const double end_tolerance = coarse ? path_tolerance : options.tolerance;
  if (!exactTangent()) {
    total.termination = Termination::kNonFinite;
    return total;
  }
  bool tangent_exact = true;
  bool have_curvature = false;  // path_curvature holds d2x/dt2 from the last step
  Spectrum spectrum_before = spectrum();
  double dt = std::min(options.initial_path_step, options.max_path_step);
  int attempts = 0;
  // Back to an accepted step's start (x_start at t_start) after its end was
  // accepted by the corrector, with the exact tangent there and a shorter
  // step; false if that tangent is not finite.
  auto backToStart = [&](double t_start, double step) {
    t = t_start;
    x = x_start;
    dt = std::max(options.min_path_step, step);
    return exactTangent();
  };
  while (t < 1.0) {
    if (++attempts > options.max_continuation_steps) {
      total.termination = Termination::kPathFailed;
      return total;
    }
    const double t0 = t;
    const double t1 = std::min(1.0, t0 + dt);
    t = t1;
    // Second-order predictor: the exact tangent plus the change of the
    // tangent over the last accepted step. The path bends (the corrector
    // moved a predicted point by a fifth of the step on the paper case with
    // the tangent alone); the curvature term lets the steps be longer.
    x_pred = x + (t1 - t0) * tangent;
    if (have_curvature) x_pred += (0.5 * (t1 - t0) * (t1 - t0)) * path_curvature;
    x_start = x;
    x = x_pred;
    LmResult step;
    bool ok = x.allFinite() && evaluate(x, r);
    if (stopRequested()) {
      total.termination = Termination::kCancelled;
      return total;
    }
    if (ok) {
      step = t1 < 1.0 ? lm(path_tolerance, 12, kCloseLambda, true)
                      : lm(end_tolerance, options.max_iterations, kCloseLambda, true);
      total.iterations += step.iterations;
      ok = step.converged;
    }
    const double predicted = (x_pred - x_start).norm();
    const double corrected = (x - x_pred).norm();
    const bool near = corrected <= 0.5 * predicted + 1e-6 * (1.0 + x_start.norm());
    // A corrector that needed many iterations to reach the path tolerance
    // started outside the quick (Newton-like) basin of the branch point
    // predicted, so it may have landed on another branch. Only where the
    // corrector's tolerance is the path's (at t = 1 without a polish it
    // is the tighter answer tolerance, which takes more iterations).
    const bool calm =
        step.iterations <= kMaxCalmCorrectorIterations || (t1 >= 1.0 && end_tolerance != path_tolerance);
    const bool last_resort = tangent_exact && dt <= options.min_path_step;
    if (!(ok && ((near && calm) || last_resort))) {
      // Back to the last accepted point; retry with an exact tangent
      // first, then with half the step.
      t = t0;
      x = x_start;
      evaluate(x, r);
      if (last_resort) {
        // No solution near the branch past t0 even at the smallest step: a
        // fold, where the assembling device snaps through. Snap: solve at t1
        // from the last point with blind-start LM, and say the endpoint
        // depends on how this point is crossed.
        t = t1;
        evaluate(x, r);
        const LmResult snap =
            lm(t1 < 1.0 ? path_tolerance : end_tolerance, options.max_iterations, kBlindLambda, false);
        total.iterations += snap.iterations;
        if (!snap.converged) {
          total.termination =
              snap.termination == Termination::kConverged ? Termination::kPathFailed : snap.termination;
          return total;
        }
        flagAmbiguous(t0);
        ++summary.continuation_steps;
        if (!exactTangent()) {
          total.termination = Termination::kNonFinite;
          return total;
        }
        spectrum_before = spectrum();
        tangent_exact = true;
        continue;
      }
      if (tangent_exact) {
        dt = std::max(options.min_path_step, 0.5 * dt);
      } else if (!exactTangent()) {
        total.termination = Termination::kNonFinite;
        return total;
      }
      tangent_exact = true;
      continue;
    }
    // Accepted. A fresh Jacobian at the new point gives the exact tangent
    // for the next step, and its spectrum: an eigenvalue that crossed zero
    // means a fold or a bifurcation lies in (t0, t1].
    tangent_before.swap(tangent);
    if (!exactTangent()) {
      total.termination = Termination::kNonFinite;
      return total;
    }
    {
      const StepContinuity step_check = stepContinuity(t0, t1, have_curvature);
      if ((step_check.turned_too_far || step_check.jumped) && t1 - t0 > options.min_path_step) {
        if (!backToStart(t0, 0.5 * (t1 - t0))) {
          total.termination = Termination::kNonFinite;
          return total;
        }
        continue;
      }
      if (step_check.jumped) flagAmbiguous(t0);  // still at the smallest step: a snap-through
    }
    path_curvature = (tangent - tangent_before) / (t1 - t0);
    have_curvature = true;
    tangent_exact = true;
    const Spectrum spectrum_now = spectrum();
    if (!spectrum_now.known || !spectrum_before.known) {
      // No count to compare: whether an eigenvalue crossed zero in this
      // step is not known, and locating a crossing needs the counts.
      flagAmbiguous(0.5 * (t0 + t1));
    } else if (spectrum_now.crossedFrom(spectrum_before)) {
      if (t1 - t0 > kLocateStep) {
        // Go back and cross it again in small steps, to say where it is.
        if (!backToStart(t0, 0.25 * (t1 - t0))) {
          total.termination = Termination::kNonFinite;
          return total;
        }
        continue;
      }
      flagAmbiguous(0.5 * (t0 + t1));
    }
    spectrum_before = spectrum_now;
    if (!near) flagAmbiguous(0.5 * (t0 + t1));  // a jump at the smallest step
    ++summary.continuation_steps;
    recordPathPoint();
    // Step control on the corrector's work and on how far it had to move
    // the predicted point (the branch check rejects a half): a long step
    // that needed a large correction is not lengthened further.
    const double correction = predicted > 0.0 ? corrected / predicted : 0.0;
    if (step.iterations <= 3 && correction < 0.15)
      dt = std::min(options.max_path_step, 2.0 * dt);
    else if (step.iterations > 6 || correction > 0.3)
      dt = std::max(options.min_path_step, 0.5 * dt);
  }
  if (coarse) {
    // Polish on the full grid: the coarse answer is within the coarse
    // grid's discretisation error of it, and the coarse J is a good start.
    setupRobots(q, options);
    if (!evaluate(x, r)) {
      total.termination = Termination::kNonFinite;
      return total;
    }
    const LmResult polish = lm(options.tolerance, options.max_iterations, kCloseLambda, true);
    total.iterations += polish.iterations;
    if (!polish.converged) {
      total.termination = polish.termination;
      return total;
    }
  }
  total.converged = true;
  total.termination = Termination::kConverged;
  return total;
}

}  // namespace ccr
