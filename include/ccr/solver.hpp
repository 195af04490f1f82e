// The coupled kineto-static solve: Levenberg-Marquardt on the coupling
// unknowns (paper Algorithm 2), reached from the free robots along the
// assembly path of docs/model.md for a cold solve, or plainly from a warm
// state / a given initial wrench.
//
//   ccr::System system = ccr::System::build(spec);   // immutable, shareable
//   ccr::Workspace ws(system);                         // one per thread
//   ccr::SolveSummary s = ccr::solve(system, q, options, ws);
//   ccr::Solution full = ccr::extractSolution(system, q, options, ws, 50);
//
// solve() allocates nothing once the workspace has seen the same options.
#pragma once

#include <Eigen/Core>
#include <memory>
#include <string>
#include <vector>

#include "ccr/case.hpp"
#include "ccr/options.hpp"
#include "ccr/system.hpp"

namespace ccr {

/// The unknowns of a converged (or last) solve in physical units, so that it
/// can seed a later solve with other options or a nearby actuation.
struct SolverState {
  /// Per UnknownBlock, 6 entries: coupling (N in N, M in N*mm, [axial angle
  /// in rad for AXIAL_REVOLUTE; for SPHERICAL the relative rotation vector
  /// in rad instead of M]); world load (force N, moment N*mm, local frame).
  Eigen::VectorXd unknowns;
  /// The coupling Jacobian at that state (solver units of the scales below),
  /// so that a warm start near it needs no forward-difference Jacobian;
  /// converted to the warm solve's length scale (which follows its
  /// actuation), used only with the same rigidity scale.
  Eigen::MatrixXd jacobian;
  double length_scale_mm = 0.0;
  double rigidity_scale_nmm2 = 0.0;
  /// The actuation the unknowns belong to (one entry per robot).
  std::vector<Actuation> actuation;
  /// Empty, or d unknowns / d actuation at `actuation`: rows as `unknowns`,
  /// columns per robot its insertion (mm), rotation (rad) and knob curvature
  /// (1/mm); whole from addActuationTangent, from Workspace::state() with
  /// zero columns where a column would need a sweep. A warm solve at q then
  /// starts from the first-order prediction unknowns + this * (q - actuation):
  /// after a 1 mm move of the paper pair, 2 LM iterations instead of 4.
  Eigen::MatrixXd unknowns_per_actuation;
  bool valid() const { return unknowns.size() > 0; }
  bool hasTangent() const { return unknowns_per_actuation.size() > 0; }
};

struct ShapeSample {
  double s_mm = 0.0;
  Vec3 position_mm = Vec3::Zero();
  Quat orientation = Quat::Identity();
  Vec3 force_n = Vec3::Zero();     ///< internal force, world frame
  Vec3 moment_nmm = Vec3::Zero();  ///< internal moment, world frame
};

struct PoseResult {
  Vec3 position_mm = Vec3::Zero();
  Quat orientation = Quat::Identity();
};

struct RobotResult {
  std::string name;
  PoseResult tip;
  std::vector<ShapeSample> shape;
  /// Wrench the clamp exerts on the rod at the base... expressed as the
  /// internal force/moment at s = 0+, world frame (moment about the base point).
  Vec3 base_force_n = Vec3::Zero();
  Vec3 base_moment_nmm = Vec3::Zero();
};

struct CouplingResult {
  Vec3 force_n = Vec3::Zero();     ///< on point b, world frame
  Vec3 moment_nmm = Vec3::Zero();  ///< on point b, about b, world frame
};

struct ObjectResult {
  std::string name;
  PoseResult pose;
};

struct Solution {
  SolveSummary summary;
  std::vector<RobotResult> robots;
  std::vector<CouplingResult> couplings;
  std::vector<ObjectResult> objects;
  SolverState state;
};

/// Per-thread scratch space of the solver: rod buffers, LM matrices, the
/// current unknowns. Tied to one System (same unknown layout).
class Workspace {
 public:
  explicit Workspace(const System& system);
  ~Workspace();
  Workspace(Workspace&&) noexcept;
  Workspace& operator=(Workspace&&) noexcept;

  /// The state of the last solve, physical units. After a converged solve
  /// it carries the part of its actuation tangent that costs no sweep (the
  /// rotation columns, and the insertion columns where the step layout
  /// keeps; the knob columns zero): about 1 us, and a warm start after an
  /// insertion or rotation move then starts from the first-order
  /// prediction (2 LM iterations instead of 4 after a 1 mm move of the paper
  /// pair). addActuationTangent() makes the whole tangent.
  SolverState state() const;
  /// The state without any tangent into `out`, reusing its buffers: no
  /// allocation once `out` has held a state of this system (for loops that
  /// keep the last good state).
  void saveState(SolverState& out) const;

  struct Impl;
  Impl& impl() { return *impl_; }
  const Impl& impl() const { return *impl_; }

 private:
  std::unique_ptr<Impl> impl_;
};

/// Solves the system at actuation q (one entry per robot; check it first with
/// System::checkActuation). With `warm` valid: plain LM from that state at
/// full load (no continuation). Else with options.initial_wrench: plain LM from
/// it. Else: the assembly path from the free robots.
SolveSummary solve(const System& system, const std::vector<Actuation>& q, const SolveOptions& options,
                   Workspace& ws, const SolverState* warm = nullptr);

/// Adds to `state` (saved from `ws` right after its solve, with the same
/// options) the actuation tangent that lets a later warm start from it begin
/// at a first-order prediction, and replaces its Jacobian by an exact one:
/// F_x by one forward-difference lane sweep, F_q by forward differences (a
/// sweep of one robot per knob input; a rotation turns the rod rigidly and
/// an insertion usually only changes the partial step at the base, neither
/// needs a sweep), dx/dq = -F_x^-1 F_q: 20 us on the paper case. For caches
/// whose entries seed many solves; a no-op for a system without unknowns.
/// Leaves `ws` as the solve left it.
void addActuationTangent(const System& system, const SolveOptions& options, Workspace& ws,
                         SolverState& state);

/// The full answer of the last solve in `ws` (which must have been made with
/// the same q and options): poses, shapes with `shape_points` samples per
/// robot (0: none), wrenches, objects, energy. Allocates; not for hot loops.
Solution extractSolution(const System& system, const std::vector<Actuation>& q, const SolveOptions& options,
                         Workspace& ws, int shape_points);

/// The tip pose of `robot` in the last solve in `ws`, from its own sweep: no
/// allocation (IK and workspace loops read this, not extractSolution).
PoseResult tipPose(const System& system, const Workspace& ws, int robot);

/// The pose of the distal end of segment `segment` of `robot` in the last
/// solve in `ws`, from its own sweep (the last segment's end is the tip): no
/// allocation (the DDS bridge's TF frames read this).
PoseResult segmentEndPose(const System& system, const Workspace& ws, int robot, int segment);

/// Convenience: build-free one-shot solve of a case (cold, per its options).
Solution solveCase(const CaseSpec& spec);

}  // namespace ccr
