// Solver options (every knob with its default and why) and the summary of a
// solve. The CLI, the gRPC service and the DDS bridge translate these; they
// do not reinvent them.
#pragma once

#include <atomic>
#include <chrono>
#include <string>
#include <vector>

#include "ccr/math.hpp"

namespace ccr {

/// How the rod equations are made dimensionless.
enum class Formulation {
  /// Scaled non-dimensional (paper Sec. III-C): lengths by a length scale,
  /// forces and moments by a rigidity scale. The default: the coupling
  /// Jacobian has entries of one order of magnitude.
  kSnd,
  /// The paper's "initial algorithm": the same equations in mm, N, N*mm.
  /// Kept as the baseline that shows what SND buys.
  kUnscaled,
};

/// How each rod is integrated along its arc length.
enum class Integrator {
  /// RK4 on the backward (force/moment) sweep, 4th-order SE(3) Magnus on the
  /// forward (pose) sweep: exact on arcs of constant curvature, orthogonal
  /// rotations by construction. The default.
  kMagnus,
  /// Classic RK4 on both sweeps (pose as a unit quaternion).
  kRk4,
  /// The paper's preset: explicit Euler, `euler_elements_per_rod` identical
  /// elements per rod whatever `max_step_mm` says. Millimetre-level error on
  /// the paper's catheters; for reproducing the paper only.
  kEuler,
};

/// One coupling's initial wrench (the paper's initial guess), in the local
/// frame of the coupling's point b, physical units.
struct InitialWrench {
  Vec3 force_n = Vec3::Zero();
  Vec3 moment_nmm = Vec3::Zero();
};

struct SolveOptions {
  Formulation formulation = Formulation::kSnd;
  Integrator integrator = Integrator::kMagnus;
  /// Largest integration step along a rod. Measured on the public cases: the
  /// operative tip error is ~h^4, 1.4e-3 mm at 4 mm and 2e-4 mm at 2.5 mm on
  /// the large-deflection AXIAL_REVOLUTE case (7e-5 mm on the paper case at 4).
  double max_step_mm = 2.5;
  /// Elements per rod of the Euler preset (the paper used 100).
  int euler_elements_per_rod = 100;
  /// Levenberg-Marquardt iteration cap, per corrector and for a plain solve.
  int max_iterations = 100;
  /// Convergence bar on the dimensionless residual: position gaps divided by
  /// the SND length scale, orientation gaps in rad, load residuals divided by
  /// the SND force/moment scales. The same physical bar for both formulations.
  /// 1e-8 leaves the operative tip within 3e-6 mm of a solve to 1e-13 (worst
  /// of 200 random actuations of the paper pair, cold and warm; 4e-8 mm at
  /// 1e-10), and up to ~1.6e-4 mm near the workspace limits, where the chain
  /// is stiff against the residual: inside the 1e-3 mm bar, and below the
  /// discretisation error of max_step_mm (1.3e-5 mm on the paper case). Each
  /// factor of 100 tighter costs about one more LM iteration.
  double tolerance = 1e-8;
  /// SND scales; 0 picks them from the system (mean active robot length and
  /// mean bending rigidity). Results must not depend on them.
  double length_scale_mm = 0.0;
  double rigidity_scale_nmm2 = 0.0;
  /// Given: plain LM from this guess at full load and closed gaps, no
  /// continuation (the paper's Algorithm 2). One entry per coupling.
  std::vector<InitialWrench> initial_wrench;
  /// Continuation along the assembly path (docs/model.md) for cold solves.
  int max_continuation_steps = 200;
  double initial_path_step = 0.25;
  double min_path_step = 1.0 / 4096.0;
  /// Longest step the step control may take; 1 lets it grow freely. Small
  /// values give a reference path (tests compare the adaptive path with
  /// one of 512 equal steps).
  double max_path_step = 1.0;
  /// Corrector tolerance at the points of the path before its end (and at
  /// its end when a full-grid polish follows): they only have to keep the
  /// path on its branch. Measured against a path of 512 equal steps on 3000
  /// random actuations of the paper pair: 1e-3 ends on another equilibrium
  /// 9 times (3 unflagged), 1e-4 twice (1 unflagged); on the paper case 1e-3
  /// would save one path step, not worth an answer on another branch.
  double path_tolerance = 1e-4;
  /// The assembly path is followed with steps this many times max_step_mm
  /// and only its end point is solved on the full grid: the path only has to
  /// stay on the branch, and a coarser grid's equilibria lie within its
  /// discretisation error of the fine ones (~0.05 mm at 4x on the public
  /// revolute case, whose full-grid error is 2e-4 mm). 4: the cold solve's
  /// time falls steeply up to it and little beyond. 1 follows the path
  /// on the full grid. Not used by the Euler preset.
  double path_step_coarsening = 4.0;
  /// Where the documented assembly path fails, a cold solve tries the other
  /// strategies of PathOutcome in turn (1-65 ms on the path study's revolute
  /// draws). false: it ends there, not converged, with the documented path's
  /// own termination. A cold solve that converges without them gives the
  /// answer it gives with them (they run only after the documented path
  /// failed), so a caller that can do without an answer at some actuations
  /// (IK's jumps between branches) gets `ccr solve`'s answer or none, at the
  /// documented path's cost.
  bool cold_fallbacks = true;

  /// Stop early (Termination::kCancelled) once *cancel is true or the
  /// deadline has passed; checked between LM iterations and path steps, so a
  /// solve stops within one iteration (tens of microseconds). For services.
  const std::atomic<bool>* cancel = nullptr;
  std::chrono::steady_clock::time_point deadline = std::chrono::steady_clock::time_point::max();

  /// Empty when valid, else "field: reason" naming the offending option.
  std::string validate() const;
};

enum class Termination {
  kConverged,
  kMaxIterations,  ///< iteration cap reached before the tolerance
  kNoProgress,     ///< LM could not reduce the residual any further
  kPathFailed,     ///< continuation could not follow the assembly path
  kNonFinite,      ///< a sweep produced NaN/Inf (e.g. absurd wrench guess)
  kCancelled,      ///< SolveOptions::cancel or deadline stopped it
};

const char* terminationName(Termination t);

/// How a cold solve reached its equilibrium at t = 1 (docs/model.md). The
/// regular path is tried first and is all a solve costs when it succeeds;
/// the others run only when it fails, in this order, and each answer they
/// give is flagged branch_ambiguous: which equilibrium it is depends on a
/// choice the documented path did not make.
enum class PathOutcome {
  /// The documented assembly path, or no path at all (a warm solve, a solve
  /// from SolveOptions::initial_wrench, a system without unknowns).
  kRegular,
  /// The documented path, followed through a fold it could not pass in its
  /// path parameter (pseudo-arclength continuation: t turns back and on).
  kFoldFollowed,
  /// Another path: from the free robots with each AXIAL_REVOLUTE gap closed
  /// along the first two components of log Q instead of the swing, or, where
  /// every path in t fails, from the middle of the actuation limits (its
  /// regular path) along the straight line in actuation to the one asked.
  kAlternatePath,
  /// Levenberg-Marquardt at t = 1 from points of the failed paths.
  kRestart,
};

/// "REGULAR", "FOLD_FOLLOWED", "ALTERNATE_PATH", "RESTART" (the result
/// JSON's path_outcome).
const char* pathOutcomeName(PathOutcome outcome);

/// What a solve did. Filled in by solve(); cheap to copy.
struct SolveSummary {
  bool converged = false;
  Termination termination = Termination::kMaxIterations;
  int iterations = 0;                     ///< LM iterations, all correctors summed
  int sweeps = 0;                         ///< backward-forward sweeps of the whole system
  int continuation_steps = 0;             ///< accepted steps along the assembly path(s), fallbacks included
  double residual_position_mm = 0.0;      ///< largest coupling position gap
  double residual_orientation_rad = 0.0;  ///< largest coupling orientation gap
  double residual_dimensionless = 0.0;    ///< the norm the tolerance is on
  double solve_time_us = 0.0;
  double elastic_energy_nmm = 0.0;
  /// The path crossed a fold/bifurcation, or (never seen) a step whose
  /// spectrum could not be computed, so whether it crossed one is unknown;
  /// or the documented path failed and a fallback (path_outcome) found the
  /// equilibrium: another path could have ended elsewhere.
  bool branch_ambiguous = false;
  double ambiguous_at_t = 0.0;  ///< path parameter where it did
  /// How the equilibrium was reached; anything but kRegular also sets
  /// branch_ambiguous. On a cold solve that did not converge: kRegular, and
  /// the residuals are the smallest any strategy reached (the unknowns left
  /// in the workspace are that point's).
  PathOutcome path_outcome = PathOutcome::kRegular;
  bool warm_started = false;

  /// One line: "converged in 4 it / 20 sweeps, residual 1e-12 mm ...".
  std::string briefReport() const;
};

}  // namespace ccr
