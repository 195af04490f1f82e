// When the documented assembly path fails (a fold it cannot pass in t, where
// the snap-through's LM finds nothing): the strategies a cold solve tries
// before it gives up, each only after the one before failed, so that a solve
// the regular path answers costs nothing more. In order:
//  1. the same path through its folds (pseudo-arclength continuation in
//     (x, t): at a fold t turns back, and the branch may turn again and
//     reach t = 1) -> PathOutcome::kFoldFollowed;
//  2. for systems with an AXIAL_REVOLUTE joint, the alternate path that
//     closes its gap along the first two components of log Q (the split
//     docs/model.md documents; the independent reference of tests/reference
//     converges along it on draws where the swing meets a fold), regular and
//     then through folds -> kAlternatePath;
//  3. LM at t = 1 from the last points of those paths -> kRestart;
//  4. the regular path at the middle of the actuation limits, then LM along
//     the line in actuation from there to q, and the same from a start near
//     q (each insertion a hundredth of its range inside) -> kAlternatePath;
//  5. the documented path and 1-4 again with the solver's length unit
//     doubled (the SND length scale weighs the path's step control and the
//     corrector's steps, not the stopping test) -> kAlternatePath, or the
//     outcome of the strategy that answered there.
// Every answer found so is flagged branch_ambiguous: another path could have
// ended elsewhere.
#include <array>

#include "solver/solver_impl.hpp"

namespace ccr {

void Workspace::Impl::recordPathPoint() {
  if (n == 0) return;
  restart_points.col(restart_next) = x;
  restart_next = (restart_next + 1) % kRestartPoints;
  restart_count = std::min(restart_count + 1, kRestartPoints);
}

bool Workspace::Impl::jacobianAndRate() {
  if (!jacobian(/*with_t_rate=*/true)) return false;
  jacobian_fresh = true;
  if (!t_rate_done) {
    const double t0 = t;
    t = t0 + kTangentStep;
    evaluate(x, r_t);
    r_t = (r_t - r) / kTangentStep;
    t = t0;
    evaluate(x, r);
  }
  return r_t.allFinite();
}

Workspace::Impl::LmResult Workspace::Impl::polishOnFullGrid(const std::vector<Actuation>& q,
                                                            const SolveOptions& options, bool coarse) {
  LmResult out;
  t = 1.0;
  if (coarse) setupRobots(q, options);
  if (!evaluate(x, r)) {
    out.termination = Termination::kNonFinite;
    return out;
  }
  return lm(options.tolerance, options.max_iterations, kCloseLambda, false);
}

Workspace::Impl::LmResult Workspace::Impl::followThroughFolds(const std::vector<Actuation>& q,
                                                              const SolveOptions& options) {
  LmResult total;
  total.termination = Termination::kPathFailed;
  const bool coarse = options.path_step_coarsening > 1.0 && options.integrator != Integrator::kEuler;
  if (coarse) {
    SolveOptions path_options = options;
    path_options.max_step_mm = options.max_step_mm * options.path_step_coarsening;
    setupRobots(q, path_options);
  } else {
    setupRobots(q, options);
  }
  startPath();
  const double path_tolerance = std::max(options.tolerance, options.path_tolerance);
  // The unit tangent of the path in (x, t) from the bordered system
  // [J r_t; v_prev^T] w = (0, 1): regular through a simple fold, where J
  // alone is singular; oriented along v_prev (at the start: increasing t).
  auto unitTangent = [&](const Eigen::VectorXd& previous, Eigen::VectorXd& out) {
    bordered.topLeftCorner(n, n) = J;
    bordered.topRightCorner(n, 1) = r_t;
    bordered.bottomRows(1) = previous.transpose();
    bordered_lu.compute(bordered);
    bordered_rhs.setZero();
    bordered_rhs(n) = 1.0;
    out.noalias() = bordered_lu.solve(bordered_rhs);
    const double norm = out.norm();
    if (!(norm > 0.0) || !std::isfinite(norm)) return false;
    out /= norm;
    if (out.dot(previous) < 0.0) out = -out;
    return true;
  };
  if (!jacobianAndRate()) return total;
  arc_tangent.setZero();
  arc_tangent(n) = 1.0;
  if (!unitTangent(arc_tangent, arc_tangent_next)) return total;
  arc_tangent.swap(arc_tangent_next);
  // Arclength steps: the first as long as the regular path's first step in
  // t would be; the shortest as its shortest.
  const double first = options.initial_path_step / std::max(1e-12, arc_tangent(n));
  double h = std::min(first, 1.0);
  const double h_min = options.min_path_step, h_max = 2.0;
  // A cos of the angle between the tangents at a step's ends below this:
  // the step jumped to another branch (the regular path's 45 degrees).
  const double min_cos = std::cos(kMaxTangentTurnDeg * M_PI / 180.0);
  constexpr int kNewtonIterations = 10;
  // A path that crawls (its last kCrawlWindow accepted steps together
  // shorter than kCrawlArclength) has met a region it cannot pass: it gives
  // up there instead of spending its whole step budget. On 20000 cold solves
  // of the path study's draws (6000 revolute at q and at the IK study's far
  // start, 1000 of each other kind) every fold path that reached t = 1
  // covered at least 27.9 in any 100 of its accepted steps; the failing
  // ones that crawl (steps of 0.002-0.05, t below 0 and |x| growing) cover
  // 0.03-2 there; left to go on to the step cap, each such path would be
  // the costliest part of a cold solve that ends not converged anyway.
  constexpr int kCrawlWindow = 100;
  constexpr double kCrawlArclength = 5.0;
  std::array<double, kCrawlWindow> recent_steps{};
  double recent_arclength = 0.0;
  int accepted_steps = 0;
  for (int steps = 0; steps < 4 * options.max_continuation_steps; ++steps) {
    if (stopRequested()) {
      total.termination = Termination::kCancelled;
      return total;
    }
    arc_start.head(n) = x;
    arc_start(n) = t;
    arc_pred = arc_start + h * arc_tangent;
    x = arc_pred.head(n);
    t = arc_pred(n);
    // Newton on r(x, t) = 0, v^T ((x, t) - predicted) = 0 with a fresh
    // Jacobian each iteration (one lane sweep on a pair).
    bool converged = false;
    for (int it = 0; it < kNewtonIterations; ++it) {
      if (!x.allFinite() || !std::isfinite(t) || !evaluate(x, r)) break;
      ++total.iterations;
      if (measure(r) <= path_tolerance) {
        converged = true;
        break;
      }
      if (!jacobianAndRate()) break;
      bordered.topLeftCorner(n, n) = J;
      bordered.topRightCorner(n, 1) = r_t;
      bordered.bottomRows(1) = arc_tangent.transpose();
      bordered_lu.compute(bordered);
      bordered_rhs.head(n) = -r;
      bordered_rhs(n) = 0.0;  // the step stays on the plane: the predictor put it there
      arc_pred.noalias() = bordered_lu.solve(bordered_rhs);
      x += arc_pred.head(n);
      t += arc_pred(n);
    }
    arc_pred.head(n) = x;
    arc_pred(n) = t;
    const double moved = (arc_pred - arc_start).norm();
    bool accepted = converged && moved <= 2.0 * h;
    if (accepted) {
      if (!jacobianAndRate() || !unitTangent(arc_tangent, arc_tangent_next)) {
        accepted = false;
      } else if (arc_tangent_next.dot(arc_tangent) < min_cos && h > h_min) {
        accepted = false;  // turned too fast: perhaps another branch
      }
    }
    if (!accepted) {
      x = arc_start.head(n);
      t = arc_start(n);
      if (h <= h_min) return total;
      h = std::max(h_min, 0.5 * h);
      continue;
    }
    const double t0 = arc_start(n), t1 = t;
    arc_tangent.swap(arc_tangent_next);
    ++summary.continuation_steps;
    recordPathPoint();
    double& oldest = recent_steps[accepted_steps % kCrawlWindow];
    recent_arclength += h - oldest;
    oldest = h;
    if (++accepted_steps >= kCrawlWindow && recent_arclength < kCrawlArclength) return total;
    if (t1 < -0.5) return total;  // gone back past the free robots: this branch does not close
    if (t1 >= 1.0) {
      // Crossed t = 1 in this step: interpolate there and correct at t = 1.
      const double s = (1.0 - t0) / (t1 - t0);
      x = arc_start.head(n) + s * (x - arc_start.head(n));
      t = 1.0;
      if (!evaluate(x, r)) return total;
      const LmResult end = lm(path_tolerance, options.max_iterations, kCloseLambda, false);
      total.iterations += end.iterations;
      if (!end.converged) return total;
      const LmResult polish = polishOnFullGrid(q, options, coarse);
      total.iterations += polish.iterations;
      total.converged = polish.converged;
      total.termination = polish.termination;
      return total;
    }
    h = std::min(h_max, 1.5 * h);
  }
  return total;
}

Workspace::Impl::LmResult Workspace::Impl::followActuationLine(const std::vector<Actuation>& q,
                                                               const SolveOptions& options, LineStart from) {
  LmResult total;
  total.termination = Termination::kPathFailed;
  const std::vector<Robot>& robots = system->robots();
  // The line starts at the middle of every input's limits, or near q: a
  // function of the system's description and q alone. (Not the case's own
  // actuation: ccrd builds one System per description whatever actuation
  // its first case carried, so a start there would make the answer depend
  // on what was asked first.)
  std::vector<Actuation>& line_start = q_line_start;
  bool at_start = true;
  for (size_t i = 0; i < robots.size(); ++i) {
    const ActuationLimits& limits = robots[i].limits;
    const double middle = 0.5 * (limits.insertion_mm.lo + limits.insertion_mm.hi);
    if (from == LineStart::kNearby) {
      // A hundredth of the range towards the middle (10 mm on the contract's
      // default [0, 1000]): on the paper case's default workspace the 8
      // samples every other strategy left, at an insertion limit, converge
      // cold 5-20 mm inside and along the line back (2 mm is not enough on
      // one of them).
      const double nudge = 0.01 * (limits.insertion_mm.hi - limits.insertion_mm.lo);
      const double in = q[i].insertion_mm;
      line_start[i] = q[i];
      line_start[i].insertion_mm = in < middle ? std::min(middle, in + nudge) : std::max(middle, in - nudge);
    } else {
      line_start[i] = {middle, 0.5 * (limits.rotation_rad.lo + limits.rotation_rad.hi),
                       0.5 * (limits.curvature_per_mm.lo + limits.curvature_per_mm.hi)};
    }
    q_between[i] = line_start[i];
    at_start = at_start && q_between[i].insertion_mm == q[i].insertion_mm &&
               q_between[i].rotation_rad == q[i].rotation_rad &&
               q_between[i].curvature_per_mm == q[i].curvature_per_mm;
  }
  if (at_start) return total;  // the regular path from there is the one that failed
  auto endAtQ = [&](LmResult out) {
    // Whatever happened on the way, the robots are set up for q again.
    setupRobots(q, options);
    t = 1.0;
    evaluate(x, r);
    return out;
  };
  // The case's actuation by the regular path only: no fallbacks within a
  // fallback, and where that path fails this line has no start.
  const LmResult start = followAssemblyPath(q_between, options);
  total.iterations += start.iterations;
  if (!start.converged) {
    total.termination = start.termination == Termination::kCancelled ? start.termination : total.termination;
    return endAtQ(total);
  }
  const double path_tolerance = std::max(options.tolerance, options.path_tolerance);
  const double min_step = 1.0 / 1024.0;
  double s = 0.0, ds = 0.125;
  t = 1.0;
  // The line's LM steps, tried or taken, count against the path's budget:
  // a case that bounds its paths (max_continuation_steps) bounds this one.
  for (int attempts = 0; s < 1.0; ++attempts) {
    if (attempts >= options.max_continuation_steps) return endAtQ(total);
    if (stopRequested()) {
      total.termination = Termination::kCancelled;
      return endAtQ(total);
    }
    const double s1 = std::min(1.0, s + ds);
    for (size_t i = 0; i < robots.size(); ++i) {
      const Actuation& a = line_start[i];
      q_between[i].insertion_mm = a.insertion_mm + s1 * (q[i].insertion_mm - a.insertion_mm);
      q_between[i].rotation_rad = a.rotation_rad + s1 * (q[i].rotation_rad - a.rotation_rad);
      q_between[i].curvature_per_mm = a.curvature_per_mm + s1 * (q[i].curvature_per_mm - a.curvature_per_mm);
    }
    // At s = 1 the actuation is q itself (the line's end need not be q to
    // the last bit).
    setupRobots(s1 < 1.0 ? q_between : q, options);
    x_start = x;
    LmResult step;
    if (evaluate(x, r))
      step =
          lm(s1 < 1.0 ? path_tolerance : options.tolerance,
             s1 < 1.0 ? std::min(12, options.max_iterations) : options.max_iterations, kCloseLambda, false);
    total.iterations += step.iterations;
    if (step.termination == Termination::kCancelled) {
      total.termination = Termination::kCancelled;
      return endAtQ(total);
    }
    if (step.converged) {
      s = s1;
      recordPathPoint();
      ds = std::min(0.25, 2.0 * ds);
      continue;
    }
    x = x_start;
    ds *= 0.5;
    if (ds < min_step) return endAtQ(total);
  }
  total.converged = true;
  total.termination = Termination::kConverged;
  return total;
}

Workspace::Impl::LmResult Workspace::Impl::coldChain(const std::vector<Actuation>& q,
                                                     const SolveOptions& options, bool last_resort) {
  restart_count = restart_next = 0;
  const LmResult regular = followAssemblyPath(q, options);
  // Only when the documented path fails: other ways to an equilibrium.
  if (regular.converged || regular.termination == Termination::kCancelled || !options.cold_fallbacks)
    return regular;
  return coldFallbacks(q, options, regular, last_resort);
}

Workspace::Impl::LmResult Workspace::Impl::coldFallbacks(const std::vector<Actuation>& q,
                                                         const SolveOptions& options, const LmResult& regular,
                                                         bool last_resort) {
  LmResult total = regular;
  auto succeed = [&](PathOutcome outcome, const LmResult& step) {
    total.iterations += step.iterations;
    total.converged = true;
    total.termination = Termination::kConverged;
    summary.path_outcome = outcome;
    flagAmbiguous(summary.branch_ambiguous ? summary.ambiguous_at_t : 1.0);
    return total;
  };
  auto cancelled = [&](const LmResult& step) {
    if (step.termination != Termination::kCancelled && !stopRequested()) return false;
    total.termination = Termination::kCancelled;
    return true;
  };
  const bool revolute = [&] {
    for (const Coupling& c : system->couplings())
      if (c.kind == CouplingKind::kAxialRevolute) return true;
    return false;
  }();

  // 1. The documented path through its folds.
  const LmResult folded = followThroughFolds(q, options);
  if (folded.converged) return succeed(PathOutcome::kFoldFollowed, folded);
  total.iterations += folded.iterations;
  if (cancelled(folded)) return total;

  // 2. The alternate split of the revolute gaps, regular and through folds.
  if (revolute) {
    revolute_split = RevoluteSplit::kLogHead;
    LmResult alternate = followAssemblyPath(q, options);
    if (!alternate.converged && !cancelled(alternate)) {
      total.iterations += alternate.iterations;
      alternate = followThroughFolds(q, options);
    }
    revolute_split = RevoluteSplit::kSwing;
    open_rotation_t = NAN;  // gap_orientation_free holds the alternate gaps
    if (alternate.converged) {
      // Its gaps are of the alternate split; at t = 1 the problem is the same.
      return succeed(PathOutcome::kAlternatePath, alternate);
    }
    total.iterations += alternate.iterations;
    if (cancelled(alternate)) return total;
  }

  // 3. LM at t = 1 on the full grid from the recorded path points, newest
  // first, and from the free robots' unknowns; keep the smallest residual.
  t = 1.0;
  open_rotation_t = NAN;
  setupRobots(q, options);
  double best = INFINITY;
  for (int k = 0; k <= restart_count; ++k) {
    if (k < restart_count)
      x = restart_points.col((restart_next - 1 - k + kRestartPoints) % kRestartPoints);
    else
      x.setZero();
    if (!evaluate(x, r)) continue;
    const LmResult restart = lm(options.tolerance, options.max_iterations, kBlindLambda, false);
    if (restart.converged) return succeed(PathOutcome::kRestart, restart);
    total.iterations += restart.iterations;
    if (cancelled(restart)) return total;
    const double m = measure(r);
    if (r.allFinite() && m < best) {
      best = m;
      best_x = x;
    }
  }
  // 4. Another path altogether: from the middle of the limits along the
  // line in actuation to q. Still a cold answer: it depends on the system's
  // description and q alone. The default workspace of the paper case has 73 samples of
  // 1000 with both insertions at 0 where every path in t ends NO_PROGRESS
  // (residual 9.26 mm) and such a line converges.
  const LmResult line = followActuationLine(q, options);
  if (line.converged) return succeed(PathOutcome::kAlternatePath, line);
  total.iterations += line.iterations;
  if (cancelled(line)) return total;
  // ... and from a start near q (a hundredth of each insertion's range
  // inside): where q lies at a limit whose own paths all fail.
  const LmResult near_line = followActuationLine(q, options, LineStart::kNearby);
  if (near_line.converged) return succeed(PathOutcome::kAlternatePath, near_line);
  total.iterations += near_line.iterations;
  if (cancelled(near_line)) return total;
  // 5. Everything again at twice the solver's length unit: a function of q
  // alone too. Of 2000 random actuations of the paper pair (insertions
  // 0-200 mm, any rotation, knobs within 0.04 /mm) 3 ended NO_PROGRESS
  // (residuals 8.9-25 mm); at twice the unit all 3 converge (at half: 2).
  if (last_resort && options.formulation != Formulation::kUnscaled && options.length_scale_mm == 0.0) {
    const Eigen::VectorXd closest = best_x;  // the failure path only: may allocate
    setupScales(options, q, 2.0);
    setupRobots(q, options);
    const LmResult again = coldChain(q, options, /*last_resort=*/false);
    if (again.converged) {
      const PathOutcome how =
          summary.path_outcome == PathOutcome::kRegular ? PathOutcome::kAlternatePath : summary.path_outcome;
      return succeed(how, again);
    }
    total.iterations += again.iterations;
    if (again.termination == Termination::kCancelled) {
      total.termination = Termination::kCancelled;
      return total;
    }
    // Back to q's own units for the closest point of the first attempt.
    setupScales(options, q);
    setupRobots(q, options);
    t = 1.0;
    open_rotation_t = NAN;
    best_x = closest;
  }
  // Every strategy failed: the closest point found, at t = 1 on the full grid.
  if (best < INFINITY) {
    x = best_x;
    evaluate(x, r);
  }
  total.converged = false;
  total.termination = best < INFINITY ? Termination::kNoProgress : Termination::kNonFinite;
  return total;
}

}  // namespace ccr
