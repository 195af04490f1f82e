// Internal to the solver's files (not installed): the workspace every piece of
// the coupled solve works in, Workspace::Impl, and the helpers they share.
// Where each piece lives, in the order a solve uses them:
//  - solver_evaluate.cpp: setupRobots (actuation -> rod pieces in solver
//    units, SND or unscaled); evaluate (unknowns x at path parameter t ->
//    point loads in every robot's local frame -> backward/forward sweeps ->
//    residual, docs/model.md); the forward-difference Jacobian
//  - solver_loads.cpp: a coupling's transfer and wrenches (couplingLoads),
//    and the Jacobian lanes' cache of them (three or more couplings: a lane
//    moves one coupling's unknowns)
//  - solver_corrector.cpp: lm, Levenberg-Marquardt with Marquardt scaling on
//    x at fixed t (the corrector of the path and the whole of a warm solve)
//  - solver_path.cpp: followAssemblyPath, predictor-corrector continuation in
//    t from the free robots (t = 0, x known exactly) to the assembled system
//    (t = 1)
//  - solver_branch.cpp: the branch checks along the path (spectrum of J,
//    tangent turn and trapezoid mismatch of a step, the ambiguity flag)
//  - solver.cpp: the public API (solve, extractSolution,
//    addActuationTangent) and the state's unit conversions
//  - jacobian.cpp: tipJacobian (jacobian.hpp), central differences about a
//    solve and the implicit function theorem
#pragma once

#include <Eigen/Cholesky>
#include <Eigen/LU>
#include <Eigen/SVD>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <vector>

#include "ccr/solver.hpp"
#include "rod/rod.hpp"
#include "rod/rod_cosserat.hpp"
#include "rod/rod_cosserat_lanes.hpp"
#include "rod/rod_lanes.hpp"

namespace ccr {
// What the solver's files share and nothing else uses: in a named namespace
// (a header), pulled into ccr below for the Impl that uses it unqualified.
namespace solver_internal {

/// Solver units: lengths in L, forces in EI/L^2, moments in EI/L (eq. 12).
struct Scales {
  double length_mm = 1.0;
  double rigidity_nmm2 = 1.0;
  double force_n() const { return rigidity_nmm2 / (length_mm * length_mm); }
  double moment_nmm() const { return rigidity_nmm2 / length_mm; }
};

/// The SND scales of a solve at q (System::sndLengthScale_mm: they belong to
/// the question, so an answer depends on q alone).
inline Scales sndScales(const System& system, const SolveOptions& options, const std::vector<Actuation>& q) {
  Scales s;
  s.length_mm = options.length_scale_mm > 0.0 ? options.length_scale_mm : system.sndLengthScale_mm(q);
  s.rigidity_nmm2 =
      options.rigidity_scale_nmm2 > 0.0 ? options.rigidity_scale_nmm2 : system.sndRigidityScale_nmm2();
  return s;
}

inline Scales solverScales(const System& system, const SolveOptions& options,
                           const std::vector<Actuation>& q) {
  if (options.formulation == Formulation::kUnscaled) return Scales{};
  return sndScales(system, options, q);
}

/// Forward-difference columns swept together (rod_lanes.hpp): eight fill one
/// AVX-512 register of doubles: a full register sweeps in little more than
/// one single sweep's time, and a partly filled one costs more, not less.
constexpr int kLanes = 8;

struct RobotWork {
  std::vector<RodPiece> pieces;
  std::vector<rod::LaneJump<kLanes>> lane_jumps;
  rod::LaneSweep<kLanes> lanes;
  std::vector<Vec6> jumps;            // per piece end, local frame, solver units
  std::vector<int> segment_piece;     // piece whose distal end is segment j's end
  std::vector<Transform> saved_ends;  // poses at piece ends of the base point (FD)
  RodSweep sweep;
  Transform base;
  int piece_count = 0;
  bool extensible = false;  // a Cosserat segment: rod_cosserat.hpp's sweeps
  // The lanes of an extensible robot (rod_cosserat_lanes.hpp; `lanes` is
  // for Kirchhoff robots). Last, so that the members before it stay put.
  rod::CosseratLaneSweep<kLanes> cosserat_lanes;

  const Transform& segmentEnd(int segment) const { return sweep.pieces[segment_piece[segment]].pose_end; }
};

/// Robot i's actuation input a (0 insertion mm, 1 rotation rad, 2 knob 1/mm).
template <class Actuations>
auto& actuationInput(Actuations& q, int i, int a) {
  return a == 0 ? q[i].insertion_mm : a == 1 ? q[i].rotation_rad : q[i].curvature_per_mm;
}

/// Sets qp and qm (copies of q) to the two sides of a difference of step h
/// in robot i's input a: q + h and q - h (central), or q + h and q itself
/// (forward). One-sided where the model's insertion would leave [0, shaft
/// length] (Robot::commandedInsertionRange_mm). Returns qp's input minus qm's.
inline double actuationDifference(const System& system, const std::vector<Actuation>& q, int i, int a,
                                  double h, bool central, std::vector<Actuation>& qp,
                                  std::vector<Actuation>& qm) {
  qp = q;
  qm = q;
  double& vp = actuationInput(qp, i, a);
  double& vm = actuationInput(qm, i, a);
  const double v = vp;
  if (a != 0) {
    vp = v + h;
    if (central) vm = v - h;
  } else {
    const Range shaft = system.robots()[i].commandedInsertionRange_mm();
    const double hi = shaft.hi;
    if (central) {
      vp = std::min(hi, v + h);
      vm = std::max(shaft.lo, v - h);
    } else if (v + h <= hi) {
      vp = v + h;
    } else {
      vm = v - h;
    }
  }
  return vp - vm;
}

/// The inserted shaft's layout (setupRobots): whole steps of max_step_mm
/// from its distal end, their total length returned here, and one partial
/// step at the base for what is left, if anything is.
inline double shaftWholeSteps_mm(double length_mm, double max_step_mm) {
  return std::floor(length_mm / max_step_mm + 1e-12) * max_step_mm;
}
inline bool shaftHasPartialStep(double length_mm, double max_step_mm) {
  const double whole = shaftWholeSteps_mm(length_mm, max_step_mm);
  return whole > 0.0 && length_mm - whole > 1e-12 * max_step_mm;
}

/// Actuation steps of the differences: small against each input's range,
/// large against the rounding of one sweep.
constexpr double kActuationSteps[3] = {1e-4, 1e-6, 1e-7};  // mm, rad, 1/mm

}  // namespace solver_internal
using namespace solver_internal;

struct Workspace::Impl {
  const System* system = nullptr;
  int n = 0;
  std::vector<RobotWork> robots;
  Scales scales;
  Scales snd;  // for the formulation-independent convergence measure
  Integrator integrator = Integrator::kMagnus;
  double t = 1.0;

  // Path data, per coupling (solver units).
  std::vector<Vec3> gap_position_free;
  std::vector<Vec3> gap_orientation_free;  // free robots: log((R_a R_rel)^T R_b), or the revolute swing
  // exp((1 - t) gap_orientation_free) at open_rotation_t: the same for every
  // lane and corrector iteration at one t, so computed once per t.
  std::vector<Mat3> open_rotation;
  double open_rotation_t = NAN;
  std::vector<Mat3> transfer_R;       // prescribed relative rotation of b in a's frame
  std::vector<Vec3> transfer_r;       // prescribed offset of b in a's frame
  std::vector<Mat3> lane_transfer_R;  // the same per lane of evaluateLanes: [lane * couplings + c]
  std::vector<Vec3> lane_transfer_r;
  std::vector<Vec6> wrench_on_b;    // (N, M), b's frame, solver units
  std::vector<Vec6> object_wrench;  // on each object, object frame, about its origin
  // Objects' poses (solver units): a free object's is set from x by
  // residual() (mutable: the residual is where x is read as a pose), the
  // fast path's by updateObjectPoses().
  mutable std::vector<Transform> object_pose;
  std::vector<uint64_t> block_robots;  // robots each unknown block acts on
  std::vector<int> load_block_offset;  // per load: its block's offset, -1 if LOCAL

  Eigen::VectorXd x, r, x_trial, r_trial, x_start, x_pred, tangent, tangent_before, path_curvature, g, dx,
      diag, weights, r_t;
  Eigen::MatrixXd J, A;
  // The power of the length scale in each residual row's and each unknown's
  // solver unit (a length 1, a force -2, a moment -1, an angle 0: at a fixed
  // rigidity scale): what a Jacobian made at another length scale needs.
  std::vector<int> row_length_power, unknown_length_power;
  Eigen::VectorXd row_rescale, unknown_rescale;  // adoptJacobian's factors
  Eigen::MatrixXd lane_residuals;                // n x kLanes
  Eigen::LDLT<Eigen::MatrixXd> ldlt;
  Eigen::MatrixXd cholesky;  // ldltSolveInPlace's factor
  Eigen::PartialPivLU<Eigen::MatrixXd> lu;
  // spectrum(): J's copy (overwritten) and its eigenvalues.
  Eigen::MatrixXd spectrum_scratch;
  Eigen::VectorXd eigen_re, eigen_im;

  std::vector<Actuation> q_solved;  // the actuation of the last solve
  RodSweep base_step;               // insertedResidual(): the base's partial step
  Eigen::VectorXd x_predicted;      // a warm state's prediction, physical units
  double max_step_mm = 0.0;         // the step layout of the last setupRobots
  // motionTangent()'s scratch
  Eigen::MatrixXd motion_rates, motion_tangent;
  Eigen::VectorXd r_moved;
  Eigen::VectorXd dq;  // q - the warm state's actuation

  SolveSummary summary;
  bool jacobian_fresh = false;
  int probe_robot = -1;              // tipJacobian: an extra tip load on this robot
  Vec6 probe_wrench = Vec6::Zero();  // local frame, solver units  // J is an exact forward difference at x

  explicit Impl(const System& sys);

  const SolveOptions* active_options = nullptr;  // the solve in progress

  bool stopRequested() const {
    if (!active_options) return false;
    if (active_options->cancel && active_options->cancel->load(std::memory_order_relaxed)) return true;
    return active_options->deadline != std::chrono::steady_clock::time_point::max() &&
           std::chrono::steady_clock::now() >= active_options->deadline;
  }

  // ---- set-up for one actuation and options --------------------------------

  /// Rod pieces of every robot in solver units: one piece per segment, or, for
  /// shape output, segments split at the sample points `samples_mm`.
  void setupRobots(const std::vector<Actuation>& q, const SolveOptions& options,
                   const std::vector<double>* samples_mm = nullptr);

  /// The scales of a solve at q. `solver_length_factor` stretches the
  /// solver's length unit only (the last cold fallback's second attempt);
  /// the stopping test stays in the SND units of q.
  void setupScales(const SolveOptions& options, const std::vector<Actuation>& q,
                   double solver_length_factor = 1.0);

  // ---- the residual --------------------------------------------------------

  static Vec6 wrench(const Vec3& f, const Vec3& m) {
    Vec6 w;
    w << f, m;
    return w;
  }

  void addJump(const PointRef& p, const Vec6& w) {
    RobotWork& work = robots[p.robot];
    work.jumps[work.segment_piece[p.segment]] += w;
  }

  const Transform& pointPose(const PointRef& p) const {
    return p.isObject() ? object_pose[p.object] : robots[p.robot].segmentEnd(p.segment);
  }

  /// Point loads of every robot in local frames, from x and t. Fills the
  /// prescribed relative poses (transfer_R/r) used to pass a coupling wrench
  /// from b to a: the joint is a rigid massless link with the pose the path
  /// prescribes (docs/model.md, "The assembly path"); at t = 1 it is (R_rel, r).
  void assembleLoads(const Eigen::VectorXd& xv);
  void couplingLoads(int c, const Vec6& xb, double open, Mat3& R_ab, Vec3& r_ab, Vec6& on_b,
                     Vec6& on_a) const;
  void assembleCouplingCached(int c, const Vec6& xb, double open);

  /// The local-frame components of WORLD load `load_index` (its unknown block).
  Vec6 worldLoadLocal(const Eigen::VectorXd& xv, int load_index) const {
    return xv.segment<6>(load_block_offset[load_index]);
  }

  void sweepRobots(uint64_t mask);
  /// sweepRobots() of a system with a Cosserat segment (any_extensible):
  /// each robot alone in the scalar code of rod_cosserat.hpp, or, for its
  /// Kirchhoff robots, in rod.hpp's. Out of line, so that sweepRobots'
  /// Kirchhoff code is what it was.
  void sweepRobotsExtensible(uint64_t mask);

  /// Objects follow the point of their defining coupling.
  void updateObjectPoses();

  /// A free object's pose from its block of x.
  Transform freeObjectPose(const Eigen::VectorXd& xv, const UnknownBlock& block) const {
    Transform O;
    O.p = xv.segment<3>(block.offset);
    O.R = so3Exp(xv.segment<3>(block.offset + 3));
    return O;
  }

  /// Free objects: the pose that best fits the points of the robots that
  /// hold them, as the robots stand (the start of the assembly path and of
  /// plain LM), written to x and object_pose. Rotation: the chordal mean of
  /// the rotations its WELD and AXIAL_REVOLUTE joints give it
  /// (R_b R_rel^T), or, with SPHERICAL joints only, the Kabsch fit of its
  /// attachment points to the robots' points; position: the mean of
  /// P_b - R r over its joints. If a WELD holds it, the first WELD's pose
  /// exactly (its gap is zero, as on the fast path).
  void fitObjectPoses();

  void residual(const Eigen::VectorXd& xv, Eigen::VectorXd& out) const;

  /// r(x, t) with robot i turned by a further `angle` (rad) about its base's
  /// axis, from its current poses and without a sweep: the loads of the
  /// backward sweep are all local, so an axial rotation of the whole catheter
  /// turns the swept rod rigidly (its base point and axis fixed). Leaves
  /// robot i's poses turned (restorePoses() undoes it).
  void turnedResidual(int i, double angle, Eigen::VectorXd& out);

  /// r(x, t) with robot i's commanded insertion moved from `from_commanded_mm` to `to_commanded_mm`, from
  /// its current sweep, when only the partial step at the base changes with
  /// it (see setupRobots: whole steps from the shaft's distal end, one
  /// partial step at the base, no load at its end). Then the local-frame
  /// sweep of every other piece is unchanged: that one step is redone and
  /// the rest of the rod moves rigidly with its end, as the forward
  /// composition would move it. Returns false, changing nothing, when the
  /// layout changes in another way (a whole step more or less, no partial
  /// step): then a full sweep is needed. Leaves robot i's poses moved
  /// (restorePoses() undoes it).
  bool insertedResidual(int i, double from_commanded_mm, double to_commanded_mm, double step,
                        Eigen::VectorXd& out);

  /// Full evaluation: r(x, t). Returns false if a sweep went non-finite.
  bool evaluate(const Eigen::VectorXd& xv, Eigen::VectorXd& out, uint64_t mask = ~uint64_t{0}) {
    assembleLoads(xv);
    sweepRobots(mask);
    ++summary.sweeps;
    residual(xv, out);
    return out.allFinite();
  }

  double measure(const Eigen::VectorXd& res) const {
    return n == 0 ? 0.0 : res.cwiseProduct(weights).cwiseAbs().maxCoeff();
  }

  void savePoses() {
    for (RobotWork& w : robots)
      for (int p = 0; p < w.piece_count; ++p) w.saved_ends[p] = w.sweep.pieces[p].pose_end;
  }
  void restorePoses(uint64_t mask) {
    for (size_t i = 0; i < robots.size(); ++i) {
      if (!(mask >> i & 1u)) continue;
      RobotWork& w = robots[i];
      for (int p = 0; p < w.piece_count; ++p) w.sweep.pieces[p].pose_end = w.saved_ends[p];
    }
  }

  /// A perturbation per lane for evaluateLanes: lane l moves the unknown
  /// columns[first + l] by deltas[first + l], except lane t_lane (if >= 0),
  /// which moves the path parameter *t by dt instead.
  struct ColumnSteps {
    const int* columns;
    const double* deltas;
    int first = 0;
    int t_lane = -1;
    double* t = nullptr;
    double dt = 0.0;
    double saved = 0.0;
    /// The same steps from entry `by` on (lanes of a later batch).
    ColumnSteps shifted(int by) const {
      ColumnSteps s = *this;
      s.first = by;
      return s;
    }
    void apply(Eigen::VectorXd& xv, int l) {
      if (l == t_lane) {
        saved = *t;
        *t = saved + dt;
        return;
      }
      saved = xv(columns[first + l]);
      xv(columns[first + l]) = saved + deltas[first + l];
    }
    void undo(Eigen::VectorXd& xv, int l) {
      if (l == t_lane)
        *t = saved;
      else
        xv(columns[first + l]) = saved;
    }
  };

  /// Residuals of up to kLanes perturbed problems (`perturb.apply(x, l)` /
  /// `undo`, acting on the robots in `mask` only), swept as lanes (Magnus
  /// integrator): residual l to out.col(l), and the pose of robot
  /// tip_robot's tip (if tips) to tips[l]. Leaves the robots in `mask`
  /// holding the last lane's poses (restorePoses() undoes it) and the loads
  /// of x. Returns false if a residual is not finite.
  template <class Perturbation>
  bool evaluateLanes(Perturbation& perturb, int count, uint64_t mask, Eigen::MatrixXd& out,
                     int tip_robot = -1, Transform* tips = nullptr) {
    if (__builtin_expect(any_extensible, false))
      return evaluateLanesOf<true>(perturb, count, mask, out, tip_robot, tips);
    return evaluateLanesOf<false>(perturb, count, mask, out, tip_robot, tips);
  }
  /// evaluateLanes() for a system with (Extensible) or without a Cosserat
  /// robot: the Kirchhoff systems' code is what it was.
  template <bool Extensible, class Perturbation>
  bool evaluateLanesOf(Perturbation& perturb, int count, uint64_t mask, Eigen::MatrixXd& out, int tip_robot,
                       Transform* tips) {
    const size_t couplings = system->couplings().size();
    const size_t objects = system->objects().size();
    lane_loads = !coupling_loads.empty();
    for (int l = 0; l < kLanes; ++l) {
      // Lanes past `count` repeat the last one: valid numbers, results unused.
      const int source = std::min(l, count - 1);
      perturb.apply(x, source);
      assembleLoads(x);
      perturb.undo(x, source);
      for (size_t i = 0; i < robots.size(); ++i) {
        if (!(mask >> i & 1u)) continue;
        RobotWork& work = robots[i];
        for (int p = 0; p < work.piece_count; ++p)
          for (int k = 0; k < 6; ++k) work.lane_jumps[p].w[k][l] = work.jumps[p][k];
      }
      for (size_t c = 0; c < couplings; ++c) {
        lane_transfer_R[l * couplings + c] = transfer_R[c];
        lane_transfer_r[l * couplings + c] = transfer_r[c];
      }
      for (size_t o = 0; o < objects; ++o) lane_object_wrench[l * objects + o] = object_wrench[o];
    }
    lane_loads = false;
    for (size_t i = 0; i < robots.size(); ++i) {
      if (!(mask >> i & 1u)) continue;
      RobotWork& work = robots[i];
      if (Extensible && work.extensible) {
        rod::sweepBackwardCosseratLanes<kLanes>(work.pieces.data(), work.piece_count, work.lane_jumps.data(),
                                                work.cosserat_lanes);
        rod::sweepForwardCosseratLanes<kLanes>(work.pieces.data(), work.piece_count, work.base,
                                               work.cosserat_lanes);
        continue;
      }
      rod::sweepBackwardLanes<kLanes>(work.pieces.data(), work.piece_count, work.lane_jumps.data(),
                                      work.lanes);
      rod::sweepForwardLanes<kLanes>(work.pieces.data(), work.piece_count, work.base, work.lanes);
    }
    summary.sweeps += count;
    bool finite = true;
    for (int l = 0; l < count; ++l) {
      for (size_t i = 0; i < robots.size(); ++i) {
        if (!(mask >> i & 1u)) continue;
        RobotWork& work = robots[i];
        if (Extensible && work.extensible)
          for (int p = 0; p < work.piece_count; ++p)
            work.sweep.pieces[p].pose_end = work.cosserat_lanes.end(p, l);
        else
          for (int p = 0; p < work.piece_count; ++p) work.sweep.pieces[p].pose_end = work.lanes.end(p, l);
      }
      for (size_t c = 0; c < couplings; ++c) {
        transfer_R[c] = lane_transfer_R[l * couplings + c];
        transfer_r[c] = lane_transfer_r[l * couplings + c];
      }
      for (size_t o = 0; o < objects; ++o) object_wrench[o] = lane_object_wrench[l * objects + o];
      updateObjectPoses();
      perturb.apply(x, l);
      residual(x, r_trial);
      perturb.undo(x, l);
      finite &= r_trial.allFinite();
      out.col(l) = r_trial;
      if (tips) tips[l] = robots[tip_robot].sweep.pieces[robots[tip_robot].piece_count - 1].pose_end;
    }
    assembleLoads(x);
    return finite;
  }

  /// Forward-difference Jacobian at (x, t) with r = r(x, t) already known;
  /// each column re-sweeps only the robots its block acts on, the six
  /// columns of a block as lanes of one sweep (Magnus integrator).
  bool jacobian(bool with_t_rate = false);

  /// Largest angle between the predicted and the exact tangent at the end of
  /// an accepted path step. Measured against paths of 512 equal steps on
  /// 2 x 3000 random actuations of the paper pair: without the check 1 draw
  /// ended on another equilibrium unflagged and 1 flagged; at 45 degrees none
  /// unflagged and 1 flagged, for 8% more time on those draws (none on the
  /// paper case); 30 degrees costs 23%.
  static constexpr double kMaxTangentTurnDeg = 45.0;

  /// Largest mismatch, relative to the step's move, between the move x1 - x0
  /// of an accepted path step and the trapezoidal rule on the exact tangents
  /// at its ends, (t1 - t0) (x0' + x1') / 2. A smooth piece of one branch
  /// keeps it small (0.003-0.13 on the steps of the draw the test pins); a
  /// step past a fold lands on a branch whose tangent has nothing to do
  /// with the one it left (2.8 there), and the spectrum need not see it.
  /// At the smallest step it is a snap-through, and flagged. On 2 x 3000
  /// random draws of the paper pair: no change where a path of 512 equal
  /// steps converges, except one more flag on a draw that ends on its
  /// equilibrium; of the 25 draws where that path fails at a fold, one
  /// that ended unflagged is flagged now (the only unflagged answer left
  /// that the reference could not confirm), and one flagged answer became a
  /// failure.
  static constexpr double kMaxTrapezoidMismatch = 0.5;

  /// Forward-difference step in the path parameter for dr/dt.
  static constexpr double kTangentStep = 1e-7;
  bool t_rate_done = false;  // the last jacobian(true) left dr/dt in r_t

  // ---- Levenberg-Marquardt ---------------------------------------------------

  static constexpr double kCloseLambda = 1e-9;  // start near a solution
  static constexpr double kBlindLambda = 1e-3;  // start from a guess
  struct LmResult {
    bool converged = false;
    Termination termination = Termination::kMaxIterations;
    int iterations = 0;
  };

  /// LM at fixed t from x (r must be r(x, t)). Damping lambda * D with D the
  /// running max of diag(J^T J) (Marquardt scaling, More's safeguard).
  /// `lambda0`: small when x is known to be close (a path corrector, a warm
  /// start), the textbook 1e-3 from a blind guess. With `jacobian_valid` the
  /// J in the workspace is reused; after every step J gets Broyden's rank-1
  /// update, and a fresh forward-difference J is taken only when a step is
  /// rejected or the residual fell by less than half: most iterations then
  /// cost one sweep instead of n + 1.
  LmResult lm(double tolerance, int max_iterations, double lambda0, bool jacobian_valid);

  /// lm() with the unknown count N fixed at compile time (or Eigen::Dynamic).
  template <int N>
  LmResult lmSized(double tolerance, int max_iterations, double lambda0, bool jacobian_valid);

  // ---- the assembly path ------------------------------------------------------

  /// The free robots (no wrench, no load) give the gaps the path closes and,
  /// for AXIAL_REVOLUTE joints, the starting axial angle. x <- x(0) exactly.
  void startPath();

  /// Exact path tangent at the current point: dx/dt = -J^-1 dr/dt, with a
  /// fresh forward-difference J (also left in `lu`) and dr/dt by a forward
  /// difference in t at fixed x. Leaves the workspace describing (x, t).
  bool exactTangent();

  /// Where J's eigenvalues lie: how many have a negative real part, and how
  /// many of those are real. A real eigenvalue crossing zero (a fold or a
  /// bifurcation: det J changes sign) changes both counts alike, and so do two
  /// crossing within one step (both bending axes of a nearly isotropic column
  /// buckling close together), which the sign of det J cannot see. A complex
  /// pair crossing the imaginary axis changes only the first, a pair meeting
  /// on the negative real axis only the second (by two); neither is a
  /// singular point (both happen on the public cases). An odd change of the
  /// real count is a sign change of det J whatever else happened in the
  /// step: some real eigenvalue crossed zero (with a pair meeting on the
  /// real axis, the counts change by -1 and +1), or the step jumped to
  /// another branch; on random actuations of the paper pair both happen.
  struct Spectrum {
    bool known = true;      // false: the QR iteration did not converge
    int negative = 0;       // eigenvalues with negative real part
    int real_negative = 0;  // real eigenvalues below zero
    bool crossedFrom(const Spectrum& before) const {
      const int d_all = negative - before.negative, d_real = real_negative - before.real_negative;
      return d_real % 2 != 0 || (d_real != 0 && d_all == d_real);
    }
  };
  Spectrum spectrum();

  void flagAmbiguous(double at_t);

  /// Whether an accepted path step from (x_start, t0, tangent_before) to
  /// (x, t1, tangent) is one smooth piece of a branch. The path is retried
  /// with half the step when it is not; at the smallest step a jump is a
  /// snap-through, and flagged.
  struct StepContinuity {
    /// The exact tangent at t1 turned more than kMaxTangentTurnDeg from the
    /// one the second-order predictor expected there.
    bool turned_too_far = false;
    /// The move disagrees with the trapezoidal rule on the end tangents by
    /// more than kMaxTrapezoidMismatch of itself.
    bool jumped = false;
  };
  StepContinuity stepContinuity(double t0, double t1, bool have_curvature);

  /// A fold or bifurcation found within a longer step is located by crossing
  /// it again in steps of at most this. Fine, because a path that passes
  /// close to a bifurcation without crossing it (a nearly planar pair: an
  /// imperfect pitchfork) seems to cross it in coarse steps: on 3000 random
  /// actuations of the paper pair, 1/32 flagged 6 such paths that a path of
  /// 512 equal steps follows without a crossing, 1/256 one.
  static constexpr double kLocateStep = 1.0 / 256.0;

  /// Predictor-corrector continuation from t = 0 to 1 with an adaptive step.
  /// Predictor: the secant through the last two path points (free), or the
  /// exact tangent at the start and after a rejected step. Corrector: LM at
  /// the new t. Branch check: the corrector must land near the predicted
  /// point (within half the predictor's move), else the step is retried with
  /// an exact tangent, then halved. Fold/bifurcation detection: the sign of
  /// det J between accepted points (a sign change is confirmed with a fresh
  /// J), and a corrector that still jumps at the smallest step.
  ///
  /// The path is followed on a grid path_step_coarsening times coarser than
  /// the answer's (the same branch, at a fraction of the sweeps); the point
  /// reached at t = 1 is then polished on the full grid.
  LmResult followAssemblyPath(const std::vector<Actuation>& q, const SolveOptions& options);

  // ---- when the assembly path fails (solver_fallbacks.cpp) -------------------

  /// How an open AXIAL_REVOLUTE gap is measured along a path: the swing of
  /// twistSwing() (the documented path), or the first two components of
  /// log Q with the axial angle as the third (an alternate path; the two
  /// agree at t = 1, so both end on equilibria of the same system).
  enum class RevoluteSplit { kSwing, kLogHead };
  RevoluteSplit revolute_split = RevoluteSplit::kSwing;

  /// The last accepted path points (columns, solver units, on the path's
  /// grid) of the paths tried, newest at restart_next - 1: the starts of the
  /// last-resort restarts. Filled by every path; read only after one failed.
  static constexpr int kRestartPoints = 8;
  Eigen::MatrixXd restart_points;
  int restart_count = 0, restart_next = 0;
  void recordPathPoint();

  /// A cold solve at q once the robots are set up: the documented path, and
  /// coldFallbacks() where it fails (its total counts the path's iterations).
  LmResult coldChain(const std::vector<Actuation>& q, const SolveOptions& options, bool last_resort = true);
  /// After the documented path failed: follow it around its fold
  /// (followThroughFolds), then the alternate path (regular, then through
  /// folds), then LM at t = 1 from the recorded path points, then the lines
  /// in actuation (followActuationLine) and, as a last resort, all of it at
  /// twice the solver's length unit (solver_fallbacks.cpp's list). Sets
  /// summary.path_outcome and the flag on success; on failure leaves x at
  /// the point of smallest residual at t = 1 on the full grid. `regular` is
  /// what the documented path returned; `last_resort`: when every strategy
  /// failed, all of them once more at another solver length unit.
  LmResult coldFallbacks(const std::vector<Actuation>& q, const SolveOptions& options,
                         const LmResult& regular, bool last_resort = true);
  /// Pseudo-arclength continuation of the path of the current
  /// revolute_split in (x, t) from t = 0: through a fold t turns back, and
  /// on along the branch until it reaches t = 1 again (or the step budget
  /// runs out). Ends polished on the full grid like followAssemblyPath.
  LmResult followThroughFolds(const std::vector<Actuation>& q, const SolveOptions& options);
  /// J and dr/dt at (x, t), r = r(x, t) known: jacobian(true), with a
  /// separate difference in t when no lane was left for it.
  bool jacobianAndRate();
  /// The polish of a path's end at t = 1 on the full grid (after a path on
  /// the coarse one); `coarse` says whether the path was.
  LmResult polishOnFullGrid(const std::vector<Actuation>& q, const SolveOptions& options, bool coarse);
  /// The documented path at a start actuation, then LM along the straight
  /// line in actuation from there to q (steps halved where LM fails). Ends at
  /// q on the full grid, converged or not. Where the line starts: the middle
  /// of every input's limits, or q with each insertion moved a hundredth of
  /// its range towards the middle.
  enum class LineStart { kMiddleOfLimits, kNearby };
  LmResult followActuationLine(const std::vector<Actuation>& q, const SolveOptions& options,
                               LineStart from = LineStart::kMiddleOfLimits);
  std::vector<Actuation> q_between;     // followActuationLine's actuation on the way
  std::vector<Actuation> q_line_start;  // followActuationLine's start
  // followThroughFolds()'s scratch: the bordered matrix [J r_t; v^T] and
  // the unit tangents v in (x, t), one entry more than x.
  Eigen::MatrixXd bordered;
  Eigen::PartialPivLU<Eigen::MatrixXd> bordered_lu;
  Eigen::VectorXd bordered_rhs, arc_tangent, arc_tangent_next, arc_start, arc_pred, best_x;

  // ---- unit conversion of the state ------------------------------------------

  /// How many of a block's last three entries are angles (rad, never
  /// scaled): the axial angle of an AXIAL_REVOLUTE joint (the sixth), the
  /// relative rotation of a SPHERICAL one (all three); none otherwise.
  int angleEntries(const UnknownBlock& block) const {
    if (block.kind == UnknownBlock::kObjectPose) return 3;
    if (block.kind != UnknownBlock::kCoupling) return 0;
    switch (system->couplings()[block.index].kind) {
      case CouplingKind::kAxialRevolute:
        return 1;
      case CouplingKind::kSpherical:
        return 3;
      default:
        return 0;
    }
  }

  /// Solver -> physical factor of a block's first three entries: a force
  /// (N), or an object's position (mm).
  double headScale(const UnknownBlock& block) const {
    return block.kind == UnknownBlock::kObjectPose ? scales.length_mm : scales.force_n();
  }

  void stateToSolver(const Eigen::VectorXd& physical);
  /// Rows of a derivative of the unknowns from solver units to those of
  /// SolverState::unknowns (N, N*mm, rad).
  void rowsToPhysical(Eigen::MatrixXd& m) const;

  /// saveState() and, for a converged solve, the columns of the actuation
  /// tangent that cost no sweep (motionTangent()).
  SolverState state();

  /// motion_tangent <- d unknowns / d actuation (physical units, columns as
  /// SolverState's) for the inputs whose residual rate needs no sweep: each
  /// robot's rotation (a rigid turn, turnedResidual) and its insertion when
  /// the step layout keeps (insertedResidual); the knobs' columns, and an
  /// insertion that would change the layout, stay zero, so that a warm
  /// start predicts nothing for them, as from a bare state. J is the solve's
  /// (Broyden-updated: a predictor needs a few digits). From the converged
  /// workspace, which it leaves as it found it. About 1 us on the paper
  /// pair; a warm start after a 1 mm insertion move then needs 2 LM
  /// iterations instead of 4.
  bool motionTangent();
  void saveState(SolverState& st) const;

  /// The start of a warm solve: the state's unknowns, moved along its
  /// actuation tangent to q if it has one (to x, solver units).
  void warmStart(const SolverState& warm, const std::vector<Actuation>& q);

  /// Takes a warm state's Jacobian, converted to the current length scale if
  /// it was made at another (the scale follows the actuation); false if its
  /// size or rigidity scale differ.
  bool adoptJacobian(const SolverState& warm);
  void setupLengthPowers();

  /// Plain-LM start from the paper's initial wrench guess: coupling wrenches
  /// as given; world loads rotated into the frames of the robots as they
  /// stand under that guess.
  void startFromInitialWrench(const SolveOptions& options);

  void finishSummary();

  /// Some robot has a Cosserat segment (setupRobots): its sweeps are
  /// rod_cosserat.hpp's and the Jacobian's columns its robots' lanes are
  /// rod_cosserat_lanes.hpp's (rod_lanes.hpp's for its Kirchhoff robots).
  /// Last, so that the layout of the members before it is what it was.
  bool any_extensible = false;
  /// Some object has a free pose (Object::free_pose): residual() sets it from x.
  bool free_objects = false;
  // Last, as any_extensible, so that the layout of the members before them is what it was.
  double joint_compliance = 0.0;         // SystemOptions::path_joint_compliance in solver units
  std::vector<Vec6> lane_object_wrench;  // object_wrench per lane of evaluateLanes: [lane * objects + o]
  /// assembleLoads()'s last transfer of each coupling and the inputs it was
  /// made from (bit for bit); empty below three couplings, where a lane
  /// changes most of them. Last, as the members above.
  struct CouplingLoads {
    static constexpr int kKey = 16;  // xb, 1 - t, L, joint compliance, revolute split, the free gaps
    double key[kKey] = {};
    Mat3 open_rotation = Mat3::Zero();
    bool valid = false;
    Mat3 R_ab = Mat3::Identity();
    Vec3 r_ab = Vec3::Zero();
    Vec6 on_b = Vec6::Zero(), on_a = Vec6::Zero();
  };
  std::vector<CouplingLoads> coupling_loads;
  bool lane_loads = false;  // assembleLoads() takes coupling_loads (evaluateLanes' lanes)
};

}  // namespace ccr
