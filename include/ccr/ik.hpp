// Inverse kinematics of a robot's tip (docs/cli.md, `ccr ik`):
// the actuation, inside its limits, that puts the tip on a target position
// and optionally a target orientation.
//
// Method: a bounded trust-region Gauss-Newton in actuation coordinates
// normalised by their limit ranges. Each step solves a small box-constrained
// least-squares problem on the exact actuation Jacobian (tipJacobian, implicit
// function theorem) intersected with an infinity-norm trust region, so the
// limits hold at every iterate. Every trial actuation is a warm solve from
// the last accepted equilibrium (its SolverState), so the chain stays on the
// branch it started on (docs/model.md); a trial whose warm solve does not
// converge is never accepted: the trust region shrinks and the step is
// retried. Between exact Jacobians, accepted steps update the Jacobian by
// Broyden's rank-one formula; an exact one is taken again as soon as a step
// disappoints. Right after an exact Jacobian, a trial starts at the
// equilibrium it predicts (implicit function theorem). While the tip is far
// from the target (1000 position tolerances), trials are solved to a coarse
// residual (1e-6) only; such an iterate is re-solved to the full tolerance
// before it is taken as the answer, so every answer is a fully converged
// solve (else IK goes back to the last fully converged iterate).
//
//   ccr::IkOptions ik;                       // all inputs free, 1e-4 mm
//   ccr::IkTarget target{{-60, 0, 170}};
//   ccr::IkSummary s = ccr::solveIk(system, q0, target, spec.solver, ik, ws);
//   if (!s.converged) { /* s.tip is the closest point reached */ }
#pragma once

#include <optional>
#include <string>
#include <vector>

#include "ccr/actuation.hpp"
#include "ccr/solver.hpp"

namespace ccr {

struct IkTarget {
  Vec3 position_mm = Vec3::Zero();
  /// Wanted tip orientation ([w, x, y, z], normalised here); none: position only.
  std::optional<Quat> orientation;
};

/// A converged equilibrium to restart from: see buildIkSeeds (reachable_set.hpp).
struct IkSeed {
  std::vector<Actuation> actuation;
  SolverState state;
  PoseResult tip;  ///< of IkOptions::tip_robot
};

struct IkOptions {
  /// Whose tip: robot index (0: the operative, the first robot).
  int tip_robot = 0;
  /// The inputs IK may move; empty: every input of every robot. Inputs whose
  /// limits are a single value (lo == hi) stay there.
  std::vector<ActuationRef> free;
  /// Converged when the tip is this close to the target position...
  double position_tolerance_mm = 1e-4;
  /// ...and (with a target orientation) the rotation to it is this small.
  double orientation_tolerance_rad = 1e-6;
  /// Weight of an orientation error against a position error in the least
  /// squares cost, in mm per rad; 0 picks the system's SND length scale.
  double orientation_weight_mm = 0.0;
  /// Trust-region iterations (accepted and rejected trials) before giving up.
  int max_iterations = 100;
  /// First trust-region radius, as a fraction of each input's limit range.
  /// It grows up to the larger of this and 0.35 (longer trials cost more in
  /// their warm solve than they save).
  double initial_trust_radius = 0.25;
  /// Below this radius (same units) without reaching the target, the target
  /// is taken as unreachable from this branch.
  double min_trust_radius = 1e-10;
  /// Restarts. Bounded IK has local minima, mostly on a limit (a knob that
  /// would have to pass through straight, a rotation at its bound). When the
  /// run from the start ends in one, up to max_restarts runs start from the
  /// seeds whose tips are nearest the target (and whose inputs that are not
  /// free equal the start's), and the best answer is kept. Null: no restarts.
  /// The seeds must belong to the same System and tip robot.
  const std::vector<IkSeed>* seeds = nullptr;
  int max_restarts = 6;
  /// Without `seeds`: when the first run fails, build this many seeds over
  /// the free inputs (buildIkSeeds, the others at the start's values) for
  /// the restarts. 0: no restarts. Costs a workspace sampling (about 0.5 s
  /// for 729 samples of the paper's CCR), so only on failure.
  long long seed_samples_on_failure = 0;

  /// Accept an answer only if a cold solve at its actuation (what `ccr
  /// solve` and the Solve RPC answer there) puts the tip on the target: a
  /// run follows its start's branch by warm solves, and the cold answer at
  /// its end may lie on another, tens of millimetres away, while a planner
  /// asking one question twice must get one answer, the one `ccr solve`
  /// confirms. Otherwise the search goes on from that cold equilibrium, and
  /// failing that returns the closest confirmed point (kNotReproducible).
  /// The answer's tip, errors and state are the cold solve's. Costs one
  /// cold solve per answer. false: the answer of the branch followed, which
  /// a cold solve there may not give.
  bool verify_cold = true;
  /// With verify_cold, when no run found a reproducible answer: one more run
  /// from the start's cold equilibrium in which up to this many trials whose
  /// warm solve fails (the branch ends at a fold on the way) are solved cold
  /// along the documented path instead, and the run goes on from there when
  /// that equilibrium is nearer the target: where the robot would snap to,
  /// and what a cold solve gives at that actuation. From a far start the
  /// start's branch often cannot reach the target at all (its branch and
  /// the target's lie 100-200 mm apart on the IK study's revolute draws);
  /// a few jumps reach most of them. 0: no such run.
  int branch_jumps = 4;
  /// Empty when valid, else "field: reason".
  std::string validate() const;
};

enum class IkTermination {
  kConverged,
  kUnreachable,        ///< a constrained stationary point: the closest point reached
  kMaxIterations,      ///< iteration cap before either
  kStartNotConverged,  ///< no converged solve at the (clamped) start actuation
  /// SolveOptions::cancel or deadline came before an answer was confirmed
  /// (IkOptions::verify_cold): the actuation is then the closest point a
  /// cold solve confirmed by then (the start's, when the first solve was
  /// cold), with that solve's tip and errors; only when not even that one
  /// finished, the point reached, unconfirmed.
  kCancelled,
  /// Every answer found lies on an equilibrium that a cold solve at its
  /// actuation does not reach (IkOptions::verify_cold): the closest point a
  /// cold solve confirms is returned instead.
  kNotReproducible,
};

const char* ikTerminationName(IkTermination t);

/// The work an IK search did; a search's runs add theirs up with +=.
struct IkWork {
  int iterations = 0;          ///< trust-region trials
  int solves = 0;              ///< forward solves, all kinds
  int failed_solves = 0;       ///< warm solves that did not converge (step shrunk)
  int jacobians = 0;           ///< exact tip Jacobians taken
  int sweeps = 0;              ///< backward-forward sweeps of the whole system, solves and Jacobians
  int predicted_rejected = 0;  ///< predicted warm starts that left the prediction (re-solved unpredicted)
  int restarts = 0;            ///< runs from seeds after the first

  IkWork& operator+=(const IkWork& other) {
    iterations += other.iterations;
    solves += other.solves;
    failed_solves += other.failed_solves;
    jacobians += other.jacobians;
    sweeps += other.sweeps;
    predicted_rejected += other.predicted_rejected;
    restarts += other.restarts;
    return *this;
  }
  /// The counts alone, to add or to set as a whole.
  IkWork& work() { return *this; }
  const IkWork& work() const { return *this; }
};

struct IkSummary : IkWork {
  bool converged = false;
  IkTermination termination = IkTermination::kMaxIterations;
  std::vector<Actuation> actuation;  ///< the answer (the closest point when not converged)
  PoseResult tip;                    ///< tip pose at `actuation`
  double position_error_mm = 0.0;
  double orientation_error_rad = 0.0;  ///< 0 without a target orientation
  double time_us = 0.0;
  /// The equilibrium at `actuation`: seeds a next IK or solve nearby.
  SolverState state;

  std::string briefReport() const;
};

/// Solves the IK from q_start (clamped into the limits first). `warm`, if
/// given, is a state near the equilibrium at q_start (else the first solve is
/// cold, along the assembly path). Throws InvalidInput for a bad target
/// (path "target.position_mm" / "target.orientation_wxyz") or bad options
/// ("ik_options.<field>"), or a q_start that System::checkActuation rejects.
/// An unreachable target is not an error: converged is false and the summary
/// holds the closest point found. On return `ws` holds the solve at
/// summary.actuation.
IkSummary solveIk(const System& system, const std::vector<Actuation>& q_start, const IkTarget& target,
                  const SolveOptions& options, const IkOptions& ik_options, Workspace& ws,
                  const SolverState* warm = nullptr);

}  // namespace ccr
