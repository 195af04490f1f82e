// The branch checks of the assembly path: where J's eigenvalues lie (a
// fold or bifurcation crossed between two path points), and the flag a
// solve raises when its end point depends on how such a point is crossed.
#include "solver/solver_impl.hpp"

#include "numerics/eigenvalues.hpp"

namespace ccr {

Workspace::Impl::Spectrum Workspace::Impl::spectrum() {
  Spectrum out;
  if (n == 0) return out;
  spectrum_scratch = J;
  if (!hessenbergQrEigenvalues(spectrum_scratch.data(), n, eigen_re.data(), eigen_im.data())) {
    // Not seen on any case. No second eigenvalue routine behind it (Eigen's
    // general one allocates, and was a third of this file's compile time):
    // the path says the branch could not be checked here instead.
    out.known = false;
    return out;
  }
  for (int i = 0; i < n; ++i) {
    if (eigen_re(i) >= 0.0) continue;
    ++out.negative;
    if (eigen_im(i) == 0.0) ++out.real_negative;
  }
  return out;
}

void Workspace::Impl::flagAmbiguous(double at_t) {
  if (summary.branch_ambiguous) return;
  summary.branch_ambiguous = true;
  summary.ambiguous_at_t = at_t;
}

Workspace::Impl::StepContinuity Workspace::Impl::stepContinuity(double t0, double t1, bool have_curvature) {
  StepContinuity out;
  // The path turned faster than the predictor knew: the exact tangent
  // at t1 is far from the one the second-order model predicted there.
  // The corrector may then have converged on a neighbouring branch
  // with a small correction (seen on random draws of the paper pair).
  x_trial = tangent_before;
  if (have_curvature) x_trial += (t1 - t0) * path_curvature;
  const double c = tangent.dot(x_trial) / (tangent.norm() * x_trial.norm());
  const double turn_deg = std::acos(std::max(-1.0, std::min(1.0, c))) * (180.0 / M_PI);
  out.turned_too_far = turn_deg > kMaxTangentTurnDeg;
  // The move against the trapezoidal rule on the two exact tangents:
  // a jump across a fold to another branch, which the spectrum may
  // not see (both branches can have the same count of negative
  // eigenvalues).
  x_trial = (x - x_start) - (0.5 * (t1 - t0)) * (tangent_before + tangent);
  const double move = (x - x_start).norm();
  out.jumped = x_trial.norm() > kMaxTrapezoidMismatch * move + 1e-9 * (1.0 + x_start.norm());
  return out;
}

}  // namespace ccr
