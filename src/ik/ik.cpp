// Inverse kinematics: bounded trust-region Gauss-Newton on the exact tip
// Jacobian, every trial a warm solve from the last accepted equilibrium
// (see ik.hpp for the method and why).
#include "ccr/ik.hpp"

#include <Eigen/Cholesky>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>

#include "ccr/jacobian.hpp"
#include "ccr/reachable_set.hpp"
#include "ccr/warm_then_cold.hpp"

namespace ccr {
namespace {

using Eigen::MatrixXd;
using Eigen::VectorXd;

/// min 1/2 d^T H d - g^T d  subject to lo <= d <= hi, with H positive
/// definite and lo <= 0 <= hi (so d = 0 is feasible). A primal active-set
/// method: the problems here have at most 3 inputs per robot, so every
/// subproblem is a tiny dense Cholesky solve.
VectorXd boundedQuadraticMin(const MatrixXd& H, const VectorXd& g, const VectorXd& lo, const VectorXd& hi) {
  const int m = static_cast<int>(g.size());
  VectorXd d = VectorXd::Zero(m);
  std::vector<int> state(m, 0);  // 0 free, -1 at lo, +1 at hi
  const double tiny = 1e-14 * (1.0 + g.cwiseAbs().maxCoeff());
  for (int round = 0; round < 20 * m + 20; ++round) {
    std::vector<int> free_set;
    for (int i = 0; i < m; ++i)
      if (state[i] == 0) free_set.push_back(i);
    const int f = static_cast<int>(free_set.size());
    VectorXd candidate = d;
    if (f > 0) {
      MatrixXd H_ff(f, f);
      VectorXd rhs(f);
      for (int a = 0; a < f; ++a) {
        rhs(a) = g(free_set[a]);
        for (int i = 0; i < m; ++i)
          if (state[i] != 0) rhs(a) -= H(free_set[a], i) * d(i);
        for (int b = 0; b < f; ++b) H_ff(a, b) = H(free_set[a], free_set[b]);
      }
      const VectorXd y = H_ff.llt().solve(rhs);
      for (int a = 0; a < f; ++a) candidate(free_set[a]) = y(a);
    }
    // Feasible: optimal on this active set; check the multipliers.
    double alpha = 1.0;
    int blocking = -1, blocking_side = 0;
    for (int i : free_set) {
      const double step = candidate(i) - d(i);
      if (candidate(i) < lo(i) && step < 0.0) {
        const double a = (lo(i) - d(i)) / step;
        if (a < alpha) alpha = a, blocking = i, blocking_side = -1;
      } else if (candidate(i) > hi(i) && step > 0.0) {
        const double a = (hi(i) - d(i)) / step;
        if (a < alpha) alpha = a, blocking = i, blocking_side = 1;
      }
    }
    if (blocking < 0) {
      d = candidate;
      const VectorXd gradient = H * d - g;
      int worst = -1;
      double worst_violation = tiny;
      for (int i = 0; i < m; ++i) {
        // At lo the objective must not fall by moving up (gradient >= 0); at hi likewise down.
        const double violation = state[i] < 0 ? -gradient(i) : state[i] > 0 ? gradient(i) : 0.0;
        if (violation > worst_violation) worst_violation = violation, worst = i;
      }
      if (worst < 0) break;
      state[worst] = 0;
      continue;
    }
    d += std::max(0.0, alpha) * (candidate - d);
    d(blocking) = blocking_side < 0 ? lo(blocking) : hi(blocking);
    state[blocking] = blocking_side;
  }
  return d.cwiseMax(lo).cwiseMin(hi);
}

/// Pose change from `from` to `to`: position (mm), world rotation vector (rad).
Vec6 poseDelta(const PoseResult& from, const PoseResult& to) {
  Vec6 d;
  d.head<3>() = to.position_mm - from.position_mm;
  d.tail<3>() = so3Log(to.orientation.normalized().toRotationMatrix() *
                       from.orientation.normalized().toRotationMatrix().transpose());
  return d;
}

constexpr int kTrialMaxIterations = 15;
/// While the tip is far from the target, trials are solved only to a coarse
/// residual: the last LM iterations to the full tolerance buy nothing there. A residual
/// r (dimensionless) leaves the tip about r times the SND length scale from
/// the exact equilibrium (paper case: 0.2 mm at 1e-3, 2e-4 mm at 1e-6), so
/// a tier is used while the error is kCoarseErrorMargin times that offset
/// or more, and the 1e-6 tier also only beyond kCoarseErrorFactor position
/// tolerances. An accepted coarse equilibrium is re-solved to the full
/// tolerance (polished) before it can be an answer or the point of an exact
/// Jacobian.
constexpr double kCoarseErrorFactor = 1000.0;
constexpr double kCoarseErrorMargin = 50.0;
constexpr double kCoarseTolerance = 1e-6, kFarTolerance = 1e-3;
/// Far trials also run on a grid this much coarser (as the assembly path
/// does, SolveOptions::path_step_coarsening): its discretisation error (0.003
/// mm on the paper case, 0.05 mm on the public revolute one at 4x) is far
/// below the far tier's error, and a polish on the full grid follows.
constexpr double kFarStepCoarsening = 4.0;
/// Coarse-tier trials (error beyond ~0.1 mm) on a 2x coarser grid: 16x less
/// discretisation error than at 4x (0.003 mm on the public revolute case).
constexpr double kCoarseStepCoarsening = 2.0;
/// The trust radius grows to at most this fraction of each input's range
/// (or the initial radius, if larger): on the paper's case trials of half
/// the range mostly failed or cost 100+ sweeps in their warm solve, more
/// than the two shorter steps they replace.
constexpr double kMaxTrustRadius = 0.35;

/// Everything a local run needs, fixed for one solveIk call.
struct IkProblem {
  IkProblem(const System& s, const SolveOptions& o, const IkOptions& i, const IkTarget& t)
      : system(s), options(o), ik(i), target(t), documented_only(o) {
    documented_only.cold_fallbacks = false;
  }
  const System& system;
  const SolveOptions& options;
  const IkOptions& ik;
  const IkTarget& target;
  /// `options` for cold solves along the documented path only
  /// (SolveOptions::cold_fallbacks): `ccr solve`'s answer where it converges.
  SolveOptions documented_only;
  Mat3 R_target = Mat3::Identity();
  std::vector<ActuationRef> free;  // movable free inputs
  VectorXd range;                  // their limit ranges (the normalisation)
  bool with_orientation = false;
  double w_o = 1.0;        // mm per rad in the cost
  double length_mm = 1.0;  // the SND length scale at the start actuation
  int rows = 3;

  VectorXd errorOf(const PoseResult& pose) const {
    VectorXd e(rows);
    errorOf(pose, e);
    return e;
  }
  /// The same into `e` (sized rows): no allocation.
  void errorOf(const PoseResult& pose, VectorXd& e) const {
    e.head<3>() = target.position_mm - pose.position_mm;
    if (with_orientation)
      e.tail<3>() = w_o * so3Log(R_target * pose.orientation.normalized().toRotationMatrix().transpose());
  }
  double orientationError(const PoseResult& pose) const {
    return with_orientation
               ? so3Log(R_target * pose.orientation.normalized().toRotationMatrix().transpose()).norm()
               : 0.0;
  }
  bool reached(const PoseResult& pose) const {
    return (target.position_mm - pose.position_mm).norm() <= ik.position_tolerance_mm &&
           orientationError(pose) <= ik.orientation_tolerance_rad;
  }
};

/// One trust-region run from q_start (inside the limits) with `warm` (or a
/// cold solve). Adds its counts to `out` and fills its answer. With
/// branch_jumps > 0, up to that many trials whose warm solve fails (the
/// branch followed ends at a fold between) are solved cold along the
/// documented path instead, and where that converges nearer the target the
/// run goes on from there: the equilibrium the robot snaps to and a cold
/// solve at that actuation reaches, so every point the run stands on is
/// still one a cold solve reproduces. Only the documented path: its answer
/// is `ccr solve`'s where it converges, at a fraction of the fallbacks' cost.
/// The members are the run's state between its steps; one object a run.
class LocalIk {
 public:
  LocalIk(const IkProblem& P, std::vector<Actuation> q, Workspace& ws, IkSummary& out, int branch_jumps)
      : P(P),
        system(P.system),
        options(P.options),
        ik(P.ik),
        free(P.free),
        range(P.range),
        m(static_cast<int>(P.free.size())),
        rows(P.rows),
        iterations_before(out.iterations),
        ws(ws),
        out(out),
        branch_jumps(branch_jumps),
        q(std::move(q)) {
    // A trial warm solve that needs many LM iterations is a step too long
    // (or onto another branch): give up on it early and shrink the step.
    trial_options = options;
    trial_options.max_iterations = std::min(options.max_iterations, kTrialMaxIterations);
    coarse_options = trial_options, far_options = trial_options;
    coarse_options.tolerance = std::max(options.tolerance, kCoarseTolerance);
    coarse_options.max_step_mm = options.max_step_mm * kCoarseStepCoarsening;
    far_options.tolerance = std::max(options.tolerance, kFarTolerance);
    far_options.max_step_mm = options.max_step_mm * kFarStepCoarsening;
    const double length_mm = P.length_mm;
    coarse_beyond_mm = std::max(kCoarseErrorFactor * ik.position_tolerance_mm,
                                kCoarseErrorMargin * kCoarseTolerance * length_mm);
    far_beyond_mm = std::max(coarse_beyond_mm, kCoarseErrorMargin * kFarTolerance * length_mm);
  }

  void run(const SolverState* warm, int max_iterations, IkSummary* cold_start);

 private:
  /// What the trust-region loop does after a step of it.
  enum class Next { kGoOn, kContinue, kBreak };

  SolveSummary solveAt(const std::vector<Actuation>& at, const SolveOptions& with, const SolverState* from) {
    const SolveSummary s = solve(system, at, with, ws, from);
    ++out.solves;
    out.sweeps += s.sweeps;
    return s;
  }
  void finish(IkTermination why) {
    out.termination = why;
    out.converged = why == IkTermination::kConverged;
    out.actuation = q;
    out.tip = tip;
    out.position_error_mm = (P.target.position_mm - tip.position_mm).norm();
    out.orientation_error_rad = P.orientationError(tip);
  }
  bool reached() const { return P.reached(tip); }
  void polish();
  void exactJacobian();
  Next model();
  Next trial();
  Next branchJump();
  Next accept(bool coarse);

  const IkProblem& P;
  const System& system;
  const SolveOptions& options;
  const IkOptions& ik;
  const std::vector<ActuationRef>& free;
  const VectorXd& range;
  const int m;
  const int rows;
  const int iterations_before;
  Workspace& ws;
  IkSummary& out;
  int branch_jumps;
  SolveOptions trial_options, coarse_options, far_options;
  double coarse_beyond_mm = 0.0, far_beyond_mm = 0.0;

  std::vector<Actuation> q;
  PoseResult tip;
  // The accepted equilibrium, a trial's warm start and a trial's answer:
  // buffers reused across iterations.
  SolverState state, predicted, trial_state;
  int n = 0;
  VectorXd e, e_trial;
  // Jacobian of the (unweighted) pose in normalised inputs: column i is
  // d pose / d z_i with q_i = lo_i + range_i z_i. Uz: the same for the
  // solver's unknowns (d unknowns / d z, SolverState units) at the last
  // exact Jacobian, the predictor of a trial's equilibrium.
  MatrixXd Jz, Uz;
  VectorXd unknowns_moved;
  bool fresh = false;
  bool ws_at_q = true;  // does ws hold the converged solve at q?
  // Coarse trials: is the accepted state only coarsely converged, and the
  // last fully converged accepted point to go back to should polishing fail.
  bool state_coarse = false, coarse_allowed = true;
  std::vector<Actuation> q_fine;
  SolverState state_fine;
  PoseResult tip_fine;
  bool need_exact = false;
  VectorXd weights;
  IkTermination termination = IkTermination::kMaxIterations;
  // Error norms after accepted steps: a far target makes Gauss-Newton crawl
  // (a large residual), so progress below a relative 1e-4 over five
  // accepted steps counts as having found the closest point.
  std::vector<double> accepted_errors;
  static constexpr int kStallWindow = 5;
  static constexpr double kStallRelative = 1e-4;
  double radius = 0.0, max_radius = 0.0;
  std::vector<Actuation> q_trial;
  VectorXd lo, hi, d;
  MatrixXd A, H;
  VectorXd g, Ad;
  // The step of this iteration: its model's cost and predicted reduction.
  double cost = 0.0, predicted_reduction = 0.0, step = 0.0;
};

void LocalIk::run(const SolverState* warm, int max_iterations, IkSummary* cold_start) {
  const WarmThenCold start = solveWarmThenCold(system, q, options, ws, warm);
  out.solves += start.solves();
  out.sweeps += start.failed_warm.sweeps + start.summary.sweeps;
  const SolveSummary& solved = start.summary;
  const bool cold = !warm || start.went_cold;
  tip = tipPose(system, ws, ik.tip_robot);
  if (cold_start && cold && solved.converged) {
    // The start's cold equilibrium: a point a cold solve confirms.
    cold_start->actuation = q;
    cold_start->tip = tip;
    cold_start->position_error_mm = (P.target.position_mm - tip.position_mm).norm();
    cold_start->orientation_error_rad = P.orientationError(tip);
    ws.saveState(cold_start->state);
  }
  if (!solved.converged) {
    ws.saveState(out.state);
    finish(solved.termination == Termination::kCancelled ? IkTermination::kCancelled
                                                         : IkTermination::kStartNotConverged);
    return;
  }
  ws.saveState(state);
  n = static_cast<int>(state.unknowns.size());
  e = P.errorOf(tip);
  e_trial.resize(rows);
  Jz.resize(6, m);
  Uz = MatrixXd::Zero(n, m);
  unknowns_moved.resize(n);
  need_exact = m > 0;
  weights = VectorXd::Ones(rows);
  if (P.with_orientation) weights.tail<3>().setConstant(P.w_o);

  accepted_errors = {e.norm()};
  if (m == 0) termination = reached() ? IkTermination::kConverged : IkTermination::kUnreachable;
  radius = ik.initial_trust_radius;
  max_radius = std::max(ik.initial_trust_radius, kMaxTrustRadius);
  q_trial = q;
  lo.resize(m), hi.resize(m), d.resize(m);
  A.resize(rows, m), H.resize(m, m);
  g.resize(m), Ad.resize(rows);
  while (m > 0) {
    if (reached()) {
      if (state_coarse) {
        polish();  // then look again
        continue;
      }
      termination = IkTermination::kConverged;
      break;
    }
    if (out.iterations - iterations_before >= max_iterations) break;
    if (need_exact) {
      exactJacobian();
      need_exact = false;
    }
    const Next after_model = model();
    if (after_model == Next::kBreak) break;
    if (after_model == Next::kContinue) continue;
    if (trial() == Next::kBreak) break;
  }
  polish();
  if (!ws_at_q) solveAt(q, options, &state);
  out.state = std::move(state);
  finish(termination);
}

void LocalIk::polish() {
  if (!state_coarse) return;
  state_coarse = false;
  const SolveSummary s = solveAt(q, options, &state);
  if (s.converged) {
    ws.saveState(state);
    tip = tipPose(system, ws, ik.tip_robot);
    ws_at_q = true;
  } else {
    // Never accept an unconverged equilibrium: back to the last converged
    // one, without coarse trials from now on.
    std::swap(q, q_fine);
    std::swap(state, state_fine);
    tip = tip_fine;
    ws_at_q = false;
    coarse_allowed = false;
    need_exact = true;
  }
  P.errorOf(tip, e);
}

void LocalIk::exactJacobian() {
  polish();
  if (!ws_at_q) {
    solveAt(q, options, &state);  // already converged: one sweep
    ws_at_q = true;
  }
  TipJacobianOptions request;
  request.robot = ik.tip_robot;
  request.compliance = false;  // IK needs only d pose / d q
  const TipJacobian tj = tipJacobian(system, q, options, ws, request);
  ++out.jacobians;
  out.sweeps += tj.sweeps;
  for (int i = 0; i < m; ++i) {
    Jz.col(i) = tj.actuation.col(free[i].column()) * range(i);
    if (n > 0) Uz.col(i) = tj.unknowns_per_actuation.col(free[i].column()) * range(i);
  }
  // The exact coupling Jacobian at q replaces the state's Broyden-aged one:
  // the predicted trial starts from a first-order point with an exact J.
  if (n > 0 && tj.coupling_jacobian.rows() == n) state.jacobian = tj.coupling_jacobian;
  fresh = true;
}

/// The linear model within the limits and the trust radius, and its step d:
/// kBreak where it shows a constrained stationary point (termination set),
/// kContinue where it has no descent left but is stale.
LocalIk::Next LocalIk::model() {
  A.noalias() = weights.asDiagonal() * Jz.topRows(rows);
  H.noalias() = A.transpose() * A;
  g.noalias() = A.transpose() * e;
  // A whisper of damping keeps H definite with redundant inputs (the
  // step then has no component the cost cannot see).
  H.diagonal().array() += 1e-12 * (1.0 + H.diagonal().maxCoeff());
  for (int i = 0; i < m; ++i) {
    const Range r = actuationLimit(system, free[i]);
    const double z = actuationValue(q, free[i]);
    lo(i) = std::min(0.0, std::max(-radius, (r.lo - z) / range(i)));
    hi(i) = std::max(0.0, std::min(radius, (r.hi - z) / range(i)));
  }
  if (fresh) {
    // First-order optimality within the limits: the projected gradient
    // vanishes against the size of the error and of the Jacobian.
    double projected = 0.0;
    for (int i = 0; i < m; ++i) {
      const bool at_lo = lo(i) == 0.0 && g(i) < 0.0, at_hi = hi(i) == 0.0 && g(i) > 0.0;
      if (!at_lo && !at_hi) projected = std::max(projected, std::abs(g(i)));
    }
    if (projected <= 1e-9 * e.norm() * std::sqrt(H.diagonal().maxCoeff())) {
      termination = IkTermination::kUnreachable;
      return Next::kBreak;
    }
  }
  d = boundedQuadraticMin(H, g, lo, hi);
  Ad.noalias() = A * d;
  cost = 0.5 * e.squaredNorm();
  predicted_reduction = e.dot(Ad) - 0.5 * Ad.squaredNorm();
  step = d.size() ? d.cwiseAbs().maxCoeff() : 0.0;
  if (!(predicted_reduction > 1e-15 * cost) || step < 1e-15) {
    // No descent left in the linear model within the limits.
    if (fresh) {
      termination = IkTermination::kUnreachable;
      return Next::kBreak;
    }
    need_exact = true;
    return Next::kContinue;
  }
  return Next::kGoOn;
}

/// The trial at q + d, solved warm, then a branch jump where it fails, the
/// radius shrunk or the step accepted.
LocalIk::Next LocalIk::trial() {
  ++out.iterations;
  q_trial = q;
  for (int i = 0; i < m; ++i) {
    const Range r = actuationLimit(system, free[i]);
    double& v = actuationValue(q_trial, free[i]);
    v = std::clamp(v + range(i) * d(i), r.lo, r.hi);
  }
  // Right after an exact Jacobian, warm-start at the predicted equilibrium
  // state + Uz d (implicit function theorem: first order in the step), with
  // the accepted state's coupling Jacobian. After Broyden steps Uz belongs
  // to an older actuation and (measured on the paper's case) predicts worse
  // than the accepted state itself, so those trials start from the state.
  // If the corrector ends far from the prediction (more than half the
  // predicted move away) it may have jumped to another branch: re-solve
  // from the accepted state, as continuation without a predictor would.
  predicted = state;
  if (fresh) {
    unknowns_moved.noalias() = Uz * d;
    predicted.unknowns += unknowns_moved;
  } else {
    unknowns_moved.setZero();
  }
  const bool coarse = coarse_allowed && e.norm() > coarse_beyond_mm;
  const SolveOptions& this_trial = !coarse                    ? trial_options
                                   : e.norm() > far_beyond_mm ? far_options
                                                              : coarse_options;
  SolveSummary solved = solveAt(q_trial, this_trial, &predicted);
  ws_at_q = false;
  if (solved.converged && n > 0) {
    ws.saveState(trial_state);
    const double off = (trial_state.unknowns - predicted.unknowns).norm();
    if (unknowns_moved.norm() > 0 &&
        off > 0.5 * unknowns_moved.norm() + 1e-9 * (1.0 + state.unknowns.norm())) {
      ++out.predicted_rejected;
      solved = solveAt(q_trial, this_trial, &state);
      if (solved.converged) ws.saveState(trial_state);
    }
  }
  if (solved.termination == Termination::kCancelled) {
    termination = IkTermination::kCancelled;
    return Next::kBreak;
  }
  if (!solved.converged && branch_jumps > 0) {
    const Next after_jump = branchJump();
    if (after_jump != Next::kGoOn) return after_jump;
  }
  if (!solved.converged) {
    // Never accept an unconverged equilibrium: shrink and retry.
    ++out.failed_solves;
    radius = 0.25 * step;
    if (radius < ik.min_trust_radius) {
      termination = IkTermination::kUnreachable;
      return Next::kBreak;
    }
    return Next::kContinue;
  }
  return accept(coarse);
}

/// The failed trial solved cold along the documented path: where that is
/// nearer the target the run jumps there (kContinue); kGoOn where not.
LocalIk::Next LocalIk::branchJump() {
  --branch_jumps;
  const SolveSummary cold_trial = solveAt(q_trial, P.documented_only, nullptr);
  if (cold_trial.termination == Termination::kCancelled) {
    termination = IkTermination::kCancelled;
    return Next::kBreak;
  }
  if (!cold_trial.converged) return Next::kGoOn;
  const PoseResult tip_cold = tipPose(system, ws, ik.tip_robot);
  P.errorOf(tip_cold, e_trial);
  if (!(e_trial.norm() < e.norm())) return Next::kGoOn;
  // The jump: a fully converged equilibrium on the full grid, whose
  // Jacobian is taken afresh.
  ++out.iterations;
  std::swap(q, q_trial);
  tip = tip_cold;
  e = e_trial;
  ws.saveState(state);
  ws_at_q = true;
  state_coarse = false;
  need_exact = true;
  fresh = false;
  accepted_errors.push_back(e.norm());
  return Next::kContinue;
}

/// A converged trial: accepted where it reduces the cost (the radius and
/// the Broyden Jacobian updated), else the model or the radius judged.
LocalIk::Next LocalIk::accept(bool coarse) {
  if (n == 0) ws.saveState(trial_state);
  const PoseResult tip_trial = tipPose(system, ws, ik.tip_robot);
  P.errorOf(tip_trial, e_trial);
  const double actual = cost - 0.5 * e_trial.squaredNorm();
  const double rho = actual / predicted_reduction;
  if (actual > 0.0 && rho > 1e-4) {
    // Broyden's update in the normalised inputs: J += (dpose - J d) d^T / d^T d.
    const Vec6 moved = poseDelta(tip, tip_trial);
    Jz += ((moved - Jz * d) / d.squaredNorm()) * d.transpose();
    fresh = false;
    if (coarse && !state_coarse) {
      q_fine = q;
      state_fine = state;
      tip_fine = tip;
    }
    state_coarse = coarse;
    std::swap(q, q_trial);
    tip = tip_trial;
    e = e_trial;
    std::swap(state, trial_state);
    ws_at_q = true;
    if (rho > 0.75 && step > 0.5 * radius)
      radius = std::min(max_radius, 2.0 * radius);
    else if (rho < 0.25)
      radius = std::max(0.25 * step, ik.min_trust_radius);
    // A Broyden Jacobian that predicts poorly is replaced by an exact one.
    if (rho < 0.25) need_exact = true;
    accepted_errors.push_back(e.norm());
    const size_t count = accepted_errors.size();
    if (count > kStallWindow && !reached() &&
        accepted_errors[count - 1 - kStallWindow] - accepted_errors.back() <
            kStallRelative * accepted_errors.back()) {
      termination = IkTermination::kUnreachable;
      return Next::kBreak;
    }
  } else if (!fresh) {
    need_exact = true;  // the model was stale, not necessarily the radius too large
  } else {
    radius = 0.25 * step;
    if (radius < ik.min_trust_radius) {
      termination = IkTermination::kUnreachable;
      return Next::kBreak;
    }
  }
  return Next::kContinue;
}

void localIk(const IkProblem& P, std::vector<Actuation> q, const SolverState* warm, int max_iterations,
             Workspace& ws, IkSummary& out, IkSummary* cold_start = nullptr, int branch_jumps = 0) {
  LocalIk(P, std::move(q), ws, out, branch_jumps).run(warm, max_iterations, cold_start);
}

/// Where a run ends in a failure of its own (UNREACHABLE, MAX_ITERATIONS,
/// START_NOT_CONVERGED: typically a minimum on a limit, the start's basin
/// holds no solution), runs from the seeds nearest the target whose fixed
/// inputs match the start's, each warm from the seed's own state; `out`
/// becomes the best answer (its counts the sum). Returns whether ws holds
/// the solve at out.actuation (false when no restart ran: unknown).
bool warmSeedRestarts(const IkProblem& P, const std::vector<Actuation>& q0, const std::vector<IkSeed>& seeds,
                      Workspace& ws, IkSummary& out) {
  const IkOptions& ik = P.ik;
  if (out.converged || ik.max_restarts <= 0 ||
      !(out.termination == IkTermination::kUnreachable || out.termination == IkTermination::kMaxIterations ||
        out.termination == IkTermination::kStartNotConverged))
    return false;
  auto weightedError = [&](const PoseResult& pose) { return P.errorOf(pose).norm(); };
  std::vector<std::pair<double, const IkSeed*>> candidates;
  for (const IkSeed& seed : seeds) {
    if (seed.actuation.size() != q0.size()) continue;
    bool compatible = true;
    for (const ActuationRef& ref : allActuations(P.system)) {
      if (std::find(P.free.begin(), P.free.end(), ref) != P.free.end()) continue;
      const Range r = actuationLimit(P.system, ref);
      compatible = compatible && std::abs(actuationValue(seed.actuation, ref) - actuationValue(q0, ref)) <=
                                     1e-12 * (1.0 + std::abs(r.hi) + std::abs(r.lo));
    }
    if (compatible && withinLimits(P.system, seed.actuation))
      candidates.emplace_back(weightedError(seed.tip), &seed);
  }
  const size_t tries = std::min<size_t>(candidates.size(), ik.max_restarts);
  std::partial_sort(candidates.begin(), candidates.begin() + tries, candidates.end(),
                    [](const auto& a, const auto& b) { return a.first < b.first; });
  IkSummary best = out;
  double best_error =
      out.termination == IkTermination::kStartNotConverged ? INFINITY : weightedError(out.tip);
  bool ws_at_best = false;
  for (size_t k = 0; k < tries && !best.converged; ++k) {
    IkSummary run;
    ++best.restarts;
    localIk(P, candidates[k].second->actuation, &candidates[k].second->state, ik.max_iterations, ws, run);
    best.work() += run.work();
    ws_at_best = false;
    if (run.termination == IkTermination::kCancelled) break;
    if (run.termination != IkTermination::kStartNotConverged &&
        (run.converged || weightedError(run.tip) < best_error)) {
      best_error = weightedError(run.tip);
      const IkWork counts = best.work();
      best = std::move(run);
      best.work() = counts;
      ws_at_best = true;
    }
  }
  out = std::move(best);
  return ws_at_best;
}

/// The cold solve at s.actuation (what `ccr solve` and the Solve RPC answer
/// there) in place of the answer's own equilibrium: its tip, errors and
/// state. Returns whether that tip is on the target; ws holds the solve.
/// documented_only: only the documented path (SolveOptions::cold_fallbacks),
/// for a point that is not an answer: where it converges it is the cold
/// answer; where it fails the point stays unconfirmed (an infinite error)
/// instead of costing the fallbacks (tens of milliseconds where no strategy
/// finds an equilibrium, for a point that only has to be ruled out).
bool coldAnswer(const IkProblem& P, Workspace& ws, IkSummary& s, bool documented_only = false) {
  const SolveSummary cold = solve(P.system, s.actuation, documented_only ? P.documented_only : P.options, ws);
  ++s.solves;
  s.sweeps += cold.sweeps;
  if (!cold.converged) {
    s.position_error_mm = INFINITY;
    return false;
  }
  s.tip = tipPose(P.system, ws, P.ik.tip_robot);
  s.position_error_mm = (P.target.position_mm - s.tip.position_mm).norm();
  s.orientation_error_rad = P.orientationError(s.tip);
  ws.saveState(s.state);
  return P.reached(s.tip);
}

/// An IK answer counts only if a cold solve at its actuation puts
/// the tip on the target. A run follows the branch of its start by warm
/// solves; where the cold answer at the end lies on another branch, the
/// search goes on from that cold equilibrium (a run warm from it moves along
/// the branch a cold solve gives there), up to kColdChainRuns times. Failing
/// that, `out` becomes the closest point any cold solve confirmed (the
/// start's, at worst), not converged, kNotReproducible. Leaves ws holding
/// the solve at out.actuation.
constexpr int kColdChainRuns = 4;

/// The same actuation, to the last bit: where a cold solve's answer is
/// known already.
bool sameActuation(const std::vector<Actuation>& a, const std::vector<Actuation>& b) {
  if (a.size() != b.size()) return false;
  for (size_t i = 0; i < a.size(); ++i)
    if (a[i].insertion_mm != b[i].insertion_mm || a[i].rotation_rad != b[i].rotation_rad ||
        a[i].curvature_per_mm != b[i].curvature_per_mm)
      return false;
  return true;
}

/// Has the caller's cancel flag or deadline stopped the solves?
bool stopped(const SolveOptions& o) {
  return (o.cancel && o.cancel->load()) || (o.deadline != std::chrono::steady_clock::time_point::max() &&
                                            std::chrono::steady_clock::now() >= o.deadline);
}

/// Puts ws at the answer's equilibrium: a warm solve from its state (a cold
/// solve's, at that very actuation), which starts converged, so that it
/// still runs once the deadline has passed.
void settleAt(const IkProblem& P, Workspace& ws, IkSummary& out) {
  if (out.actuation.empty()) return;
  if (!out.state.valid()) {  // no equilibrium to start from: a cold solve, within the limit
    const SolveSummary at = solve(P.system, out.actuation, P.options, ws);
    ++out.solves;
    out.sweeps += at.sweeps;
    return;
  }
  SolveOptions unbounded = P.options;
  unbounded.cancel = nullptr;
  unbounded.deadline = std::chrono::steady_clock::time_point::max();
  const SolveSummary at = solve(P.system, out.actuation, unbounded, ws, &out.state);
  ++out.solves;
  out.sweeps += at.sweeps;
}

/// At the time limit (or on cancel), before any answer was confirmed: the
/// start's cold equilibrium when the first solve was cold, not converged,
/// kCancelled (on the target: an answer); else the point reached, unconfirmed.
void timeLimitAnswer(const IkProblem& P, Workspace& ws, IkSummary& out, const IkSummary& cold_start) {
  if (!cold_start.actuation.empty()) {
    out.actuation = cold_start.actuation;
    out.tip = cold_start.tip;
    out.position_error_mm = cold_start.position_error_mm;
    out.orientation_error_rad = cold_start.orientation_error_rad;
    out.state = cold_start.state;
    out.converged = P.reached(out.tip);
    out.termination = out.converged ? IkTermination::kConverged : IkTermination::kCancelled;
  }
  settleAt(P, ws, out);
}

/// The search for an answer a cold solve reproduces, after the first run
/// (see solveIk): its members are what the search's phases share, the work
/// done so far and the closest confirmed point.
class ColdCheckedSearch {
 public:
  ColdCheckedSearch(const IkProblem& P, const std::vector<Actuation>& q0, Workspace& ws, const IkSummary& out,
                    const IkSummary& cold_start)
      : P(P), q0(q0), ws(ws), first(out), cold_start(cold_start), counts(out.work()) {
    best.position_error_mm = INFINITY;
  }
  /// The answer into `out`; `own_seeds` holds a seed grid built on the way.
  void run(IkSummary& out, std::vector<IkSeed>& own_seeds);

 private:
  enum class RunOutcome { kAccepted, kCancelled, kNotReproduced, kStuck };

  double weighted(const IkSummary& s) const {
    return std::isfinite(s.position_error_mm) ? P.errorOf(s.tip).norm() : INFINITY;
  }
  void keepIfCloser(const IkSummary& s, IkTermination why = IkTermination::kNotReproducible);
  /// A closest point whose cold solve lands on the run's own equilibrium
  /// keeps the run's termination (UNREACHABLE: the cold branch has no closer
  /// point nearby); any other confirmed point is NOT_REPRODUCIBLE's closest
  /// one.
  static bool onItsOwnEquilibrium(const IkSummary& cold, const IkSummary& run) {
    return std::isfinite(cold.position_error_mm) &&
           (cold.tip.position_mm - run.tip.position_mm).norm() <= 1e-3;
  }
  RunOutcome checkCold(IkSummary& run);
  RunOutcome runThenCheckCold(const IkSummary& cold, IkSummary& run, int branch_jumps);
  void followColdChain(IkSummary from);
  void seedRestarts(const std::vector<IkSeed>& seeds);
  void coldSeedRestarts(const std::vector<IkSeed>& seeds);
  void coldStart();

  const IkProblem& P;
  const std::vector<Actuation>& q0;
  Workspace& ws;
  const IkSummary& first;       // the first run's answer
  const IkSummary& cold_start;  // the start's cold equilibrium, if it had one
  const bool have_start = !cold_start.actuation.empty();
  IkWork counts;           // the work so far; answers come and go
  IkSummary best;          // the closest point a cold solve confirmed
  bool cancelled = false;  // the time limit (or cancel) came: no more solves
};

void ColdCheckedSearch::keepIfCloser(const IkSummary& s, IkTermination why) {
  // A run's own closest point (why: its UNREACHABLE) as close as the one
  // kept (a run that could not move from the start) says why it is one.
  const double w = weighted(s), kept = weighted(best);
  const bool as_close_with_a_reason = why != IkTermination::kNotReproducible &&
                                      best.termination == IkTermination::kNotReproducible &&
                                      w <= kept + 1e-9 * (1.0 + kept);
  if (!(w < kept) && !as_close_with_a_reason) return;
  best = s;
  best.converged = false;  // a closest point, not an answer
  best.termination = why;
}

/// The cold check of where a run ended, in place of its own equilibrium: an
/// answer by the full cold solve there (what `ccr solve` answers), a closest
/// point by the documented path only (coldAnswer's documented_only).
/// Accepted into `best` when on the target, else kept if closer.
ColdCheckedSearch::RunOutcome ColdCheckedSearch::checkCold(IkSummary& run) {
  const IkSummary warm_end = run;
  run.work() = IkWork();
  const bool reproduced = coldAnswer(P, ws, run, /*documented_only=*/!warm_end.converged);
  counts += run.work();
  if (!std::isfinite(run.position_error_mm) && stopped(P.options)) {
    cancelled = true;
    return RunOutcome::kCancelled;
  }
  if (reproduced) {
    best = run;
    best.converged = true;  // reproduced as it is (or, not converged, on the target cold)
    best.termination = IkTermination::kConverged;
    return RunOutcome::kAccepted;
  }
  keepIfCloser(run, !warm_end.converged && onItsOwnEquilibrium(run, warm_end)
                        ? warm_end.termination
                        : IkTermination::kNotReproducible);
  return RunOutcome::kNotReproduced;
}

/// One local IK run from the cold answer `cold` (its equilibrium and
/// actuation), then checkCold where it ends. A run that ends where it
/// started (no step along the cold branch gets closer) has `cold` as its
/// cold answer: a cold solve depends on the actuation alone, so it is not
/// solved again, and a further run from there would repeat this one
/// (kStuck). On revolute draw 14 of the IK study four such runs each
/// repeated a 35-50 ms cold solve through the fallbacks at one actuation.
ColdCheckedSearch::RunOutcome ColdCheckedSearch::runThenCheckCold(const IkSummary& cold, IkSummary& run,
                                                                  int branch_jumps) {
  localIk(P, cold.actuation, &cold.state, P.ik.max_iterations, ws, run, nullptr, branch_jumps);
  counts += run.work();
  if (run.termination == IkTermination::kCancelled) {
    cancelled = true;
    return RunOutcome::kCancelled;
  }
  if (!run.converged && sameActuation(run.actuation, cold.actuation)) {
    run.tip = cold.tip;
    run.position_error_mm = cold.position_error_mm;
    run.orientation_error_rad = cold.orientation_error_rad;
    run.state = cold.state;
    keepIfCloser(run, run.termination);
    return RunOutcome::kStuck;
  }
  return checkCold(run);
}

/// Runs warm from a cold equilibrium (`from`, checked), each from the cold
/// answer where the one before ended, up to kColdChainRuns.
void ColdCheckedSearch::followColdChain(IkSummary from) {
  for (int k = 0; k < kColdChainRuns && !cancelled && std::isfinite(from.position_error_mm); ++k) {
    IkSummary run;
    if (runThenCheckCold(from, run, 0) != RunOutcome::kNotReproduced) break;
    from = std::move(run);
  }
}

/// Runs from the seeds' own states where the first run failed by itself (as
/// without verify_cold), their best answer checked cold and the chain from
/// there.
void ColdCheckedSearch::seedRestarts(const std::vector<IkSeed>& seeds) {
  IkSummary restarted = first;
  restarted.work() = IkWork();
  warmSeedRestarts(P, q0, seeds, ws, restarted);
  counts += restarted.work();
  if (restarted.termination == IkTermination::kCancelled) {
    cancelled = true;
  } else if (restarted.restarts > 0 && !sameActuation(restarted.actuation, first.actuation) &&
             checkCold(restarted) == RunOutcome::kNotReproduced) {
    followColdChain(restarted);
  }
}

/// Restarts from cold equilibria at the seeds nearest the target: runs that
/// start on a branch a cold solve gives.
void ColdCheckedSearch::coldSeedRestarts(const std::vector<IkSeed>& seeds) {
  std::vector<std::pair<double, const IkSeed*>> nearest;
  for (const IkSeed& seed : seeds)
    if (seed.actuation.size() == q0.size() && withinLimits(P.system, seed.actuation))
      nearest.emplace_back(P.errorOf(seed.tip).norm(), &seed);
  const size_t tries = std::min<size_t>(nearest.size(), P.ik.max_restarts);
  std::partial_sort(nearest.begin(), nearest.begin() + tries, nearest.end(),
                    [](const auto& a, const auto& b) { return a.first < b.first; });
  for (size_t k = 0; k < tries && !best.converged; ++k) {
    IkSummary from_seed;
    from_seed.actuation = nearest[k].second->actuation;
    const bool on_target = coldAnswer(P, ws, from_seed);
    counts += from_seed.work();
    if (!std::isfinite(from_seed.position_error_mm)) {
      if (stopped(P.options)) {
        cancelled = true;
        break;
      }
      continue;
    }
    if (on_target) {
      best = from_seed;
      best.converged = true;
      best.termination = IkTermination::kConverged;
      break;
    }
    IkSummary run;
    ++counts.restarts;
    const RunOutcome outcome = runThenCheckCold(from_seed, run, 0);
    if (outcome == RunOutcome::kAccepted || outcome == RunOutcome::kCancelled) break;
  }
}

/// The start itself, cold: reproducible by definition.
void ColdCheckedSearch::coldStart() {
  IkSummary start;
  start.actuation = q0;
  if (coldAnswer(P, ws, start)) {
    start.converged = true;  // on the target already
    start.termination = IkTermination::kConverged;
    best = start;
  }
  counts += start.work();
  if (!best.converged) keepIfCloser(start);
}

void ColdCheckedSearch::run(IkSummary& out, std::vector<IkSeed>& own_seeds) {
  // The start's cold equilibrium, when the first run began with one: the
  // closest confirmed point so far (and its cold solve need not be redone).
  if (have_start) {
    keepIfCloser(cold_start);
    if (P.reached(cold_start.tip)) {
      best.converged = true;  // on the target already
      best.termination = IkTermination::kConverged;
    }
  }
  // Where the first run ended.
  IkSummary candidate = out;
  if (checkCold(candidate) == RunOutcome::kAccepted) {
    best.work() = counts;
    out = std::move(best);
    return;
  }
  // The cold branch where the run ended.
  followColdChain(candidate);
  // Then a run from the start's cold equilibrium that may jump where its
  // branch ends (localIk's branch_jumps): on the IK study's far starts the
  // start's branch often cannot reach a target that the cold solve at another
  // actuation puts the tip on (on the IK study's revolute draws the branches
  // of the start and of the target's actuation often lie 100-200 mm apart).
  // Only after the plain runs failed, so that
  // their answers stay as they were.
  if (!best.converged && !cancelled && have_start && P.ik.branch_jumps > 0) {
    IkSummary run;
    runThenCheckCold(cold_start, run, P.ik.branch_jumps);
  }
  // The seeds: the caller's, or (IkOptions::seed_samples_on_failure) a grid
  // over the free inputs built only now, when the runs above found nothing:
  // it costs hundreds of solves, hundreds of times what the chain or the
  // jumping run costs when they answer.
  const std::vector<IkSeed>* seeds = P.ik.seeds;
  if (!best.converged && !cancelled && !seeds && P.ik.seed_samples_on_failure > 0 && P.ik.max_restarts > 0 &&
      !P.free.empty()) {
    own_seeds =
        buildIkSeeds(P.system, P.options, P.ik.seed_samples_on_failure, P.ik.tip_robot, ws, P.free, &q0);
    seeds = &own_seeds;
    if (stopped(P.options)) cancelled = true;  // the grid was cut short: no restarts
  }
  if (!best.converged && !cancelled && seeds) seedRestarts(*seeds);
  if (!best.converged && !cancelled && seeds && P.ik.max_restarts > 0) coldSeedRestarts(*seeds);
  if (!best.converged && !cancelled && !have_start) coldStart();
  if (best.actuation.empty()) {
    // No cold solve converged anywhere (not seen): the branch's answer,
    // said to be unconfirmed.
    best = out;
    best.converged = false;
    best.termination = IkTermination::kNotReproducible;
  }
  // Stopped before an answer was confirmed: the closest confirmed point,
  // said to be cut short.
  if (cancelled && !best.converged) best.termination = IkTermination::kCancelled;
  best.work() = counts;
  out = std::move(best);
  // ws holds the last solve made; put it at the answer (whose state is the
  // cold solve's there).
  settleAt(P, ws, out);
}

void reproducibleAnswer(const IkProblem& P, const std::vector<Actuation>& q0, Workspace& ws, IkSummary& out,
                        const IkSummary& cold_start, std::vector<IkSeed>& own_seeds) {
  ColdCheckedSearch(P, q0, ws, out, cold_start).run(out, own_seeds);
}

}  // namespace

std::string IkOptions::validate() const {
  auto bad = [](const char* field, double v, const char* why) {
    char text[128];
    std::snprintf(text, sizeof text, "%s: %g %s", field, v, why);
    return std::string(text);
  };
  if (tip_robot < 0) return bad("tip_robot", tip_robot, "is negative");
  if (!(position_tolerance_mm > 0.0) || !std::isfinite(position_tolerance_mm))
    return bad("position_tolerance_mm", position_tolerance_mm, "must be positive and finite");
  if (!(orientation_tolerance_rad > 0.0) || !std::isfinite(orientation_tolerance_rad))
    return bad("orientation_tolerance_rad", orientation_tolerance_rad, "must be positive and finite");
  if (!(orientation_weight_mm >= 0.0) || !std::isfinite(orientation_weight_mm))
    return bad("orientation_weight_mm", orientation_weight_mm, "must be non-negative and finite");
  if (max_iterations < 1) return bad("max_iterations", max_iterations, "must be at least 1");
  if (max_restarts < 0) return bad("max_restarts", max_restarts, "is negative");
  if (branch_jumps < 0 || branch_jumps > 1000)
    return bad("branch_jumps", branch_jumps, "is outside [0, 1000]");
  if (seed_samples_on_failure < 0 || seed_samples_on_failure > 10000000)
    return bad("seed_samples_on_failure", static_cast<double>(seed_samples_on_failure),
               "is outside [0, 1e7]");
  if (!(initial_trust_radius > 0.0) || !(initial_trust_radius <= 1.0))
    return bad("initial_trust_radius", initial_trust_radius, "must lie in (0, 1]");
  if (!(min_trust_radius > 0.0) || !(min_trust_radius < initial_trust_radius))
    return bad("min_trust_radius", min_trust_radius, "must lie in (0, initial_trust_radius)");
  return {};
}

const char* ikTerminationName(IkTermination t) {
  switch (t) {
    case IkTermination::kConverged:
      return "CONVERGED";
    case IkTermination::kUnreachable:
      return "UNREACHABLE";
    case IkTermination::kMaxIterations:
      return "MAX_ITERATIONS";
    case IkTermination::kStartNotConverged:
      return "START_NOT_CONVERGED";
    case IkTermination::kCancelled:
      return "CANCELLED";
    case IkTermination::kNotReproducible:
      return "NOT_REPRODUCIBLE";
  }
  return "?";
}

std::string IkSummary::briefReport() const {
  char text[256];
  std::snprintf(text, sizeof text,
                "%s after %d iterations (%d solves, %d failed, %d Jacobians, %d sweeps): %.3g mm, %.3g rad",
                ikTerminationName(termination), iterations, solves, failed_solves, jacobians, sweeps,
                position_error_mm, orientation_error_rad);
  return text;
}

IkSummary solveIk(const System& system, const std::vector<Actuation>& q_start, const IkTarget& target,
                  const SolveOptions& options, const IkOptions& ik, Workspace& ws, const SolverState* warm) {
  const auto start_time = std::chrono::steady_clock::now();
  if (const std::string error = ik.validate(); !error.empty()) {
    const size_t colon = error.find(':');
    throw InvalidInput({"ik_options." + error.substr(0, colon), error.substr(colon + 2)});
  }
  const int robots = static_cast<int>(system.robots().size());
  if (ik.tip_robot >= robots)
    throw InvalidInput({"ik_options.tip_robot", std::to_string(ik.tip_robot) + " is not a robot index (" +
                                                    std::to_string(robots) + " robots)"});
  for (int i = 0; i < 3; ++i)
    if (!std::isfinite(target.position_mm[i]))
      throw InvalidInput({"target.position_mm[" + std::to_string(i) + "]", "must be a finite number"});
  Mat3 R_target = Mat3::Identity();
  if (target.orientation) {
    const Quat& q = *target.orientation;
    const double wxyz[4] = {q.w(), q.x(), q.y(), q.z()};
    for (int i = 0; i < 4; ++i)
      if (!std::isfinite(wxyz[i]))
        throw InvalidInput({"target.orientation_wxyz[" + std::to_string(i) + "]", "must be a finite number"});
    if (!(q.norm() > 1e-12))
      throw InvalidInput({"target.orientation_wxyz", "a rotation needs a non-zero quaternion"});
    R_target = q.normalized().toRotationMatrix();
  }
  if (auto error = system.checkActuation(q_start)) throw InvalidInput(*error);
  for (const ActuationRef& ref : ik.free)
    if (ref.robot < 0 || ref.robot >= robots)
      throw InvalidInput({"ik_options.free", "robot index " + std::to_string(ref.robot) + " out of range"});

  IkProblem P(system, options, ik, target);
  P.R_target = R_target;
  for (const ActuationRef& ref : ik.free.empty() ? allActuations(system) : ik.free)
    if (actuationLimit(system, ref).lo < actuationLimit(system, ref).hi) P.free.push_back(ref);
  const int m = static_cast<int>(P.free.size());
  P.range.resize(m);
  for (int i = 0; i < m; ++i)
    P.range(i) = actuationLimit(system, P.free[i]).hi - actuationLimit(system, P.free[i]).lo;
  P.with_orientation = target.orientation.has_value();
  // The SND length scale at the start: part of the question like the start.
  P.length_mm = options.length_scale_mm > 0.0 ? options.length_scale_mm : system.sndLengthScale_mm(q_start);
  P.w_o = ik.orientation_weight_mm > 0.0 ? ik.orientation_weight_mm : P.length_mm;
  P.rows = P.with_orientation ? 6 : 3;

  IkSummary out, cold_start;
  const std::vector<Actuation> q0 = clampToLimits(system, q_start);
  localIk(P, q0, warm, ik.max_iterations, ws, out, &cold_start);
  std::vector<IkSeed> own_seeds;
  // With verify_cold the restarts start from the seeds' cold equilibria, in
  // reproducibleAnswer, after its cheaper searches; without, from the seeds'
  // own states here.
  const std::vector<IkSeed>* seeds = ik.verify_cold ? nullptr : ik.seeds;
  const bool failed = !out.converged && out.termination != IkTermination::kCancelled;
  bool ws_at_out = true;  // does ws still hold the solve at out.actuation?
  if (failed && !ik.verify_cold && !seeds && ik.seed_samples_on_failure > 0 && ik.max_restarts > 0 && m > 0) {
    own_seeds = buildIkSeeds(system, options, ik.seed_samples_on_failure, ik.tip_robot, ws, P.free, &q0);
    seeds = &own_seeds;
    ws_at_out = false;
  }
  if (seeds && !out.converged) {
    const int restarts_before = out.restarts;
    const bool ws_at_restart = warmSeedRestarts(P, q0, *seeds, ws, out);
    if (out.restarts > restarts_before) ws_at_out = ws_at_restart;
  }
  if (ik.verify_cold) {
    if (out.termination != IkTermination::kCancelled)
      reproducibleAnswer(P, q0, ws, out, cold_start, own_seeds);
    else
      timeLimitAnswer(P, ws, out, cold_start);
    ws_at_out = true;
    // A search cut short (seeds or restarts left out) says so, whatever the
    // run it kept had ended with.
    if (!out.converged && stopped(options)) out.termination = IkTermination::kCancelled;
  }
  if (!ws_at_out) {
    // Already converged there: one sweep.
    out.sweeps += solve(system, out.actuation, options, ws, out.state.valid() ? &out.state : nullptr).sweeps;
    ++out.solves;
  }
  out.time_us =
      std::chrono::duration<double, std::micro>(std::chrono::steady_clock::now() - start_time).count();
  return out;
}

}  // namespace ccr
