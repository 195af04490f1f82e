// The reachable set (the robot's workspace: the gRPC Workspace RPC and `ccr
// workspace` serve it) and dexterity (paper Sec. IV-B, Figs. 4-5; docs/cli.md
// `ccr workspace`).
//
// The reachable set: the tip positions over a structured grid of the actuation inside
// its limits, walked as a serpentine (boustrophedon) path. Which equilibrium
// a sample gives is ReachableSetOptions::answer:
//
// - kCold (the default): every sample is the cold solve at its
//   actuation, the very call `ccr solve` and the Solve RPC make there, so a
//   sample's tip is the one they give (to the last bit: a cold solve does
//   not depend on what the workspace solved before), whatever the sampling
//   order, the step or the other samples. The cold solve's fallbacks
//   (solver_fallbacks.cpp) leave next to no sample without an answer; one
//   that has none is reported (ReachableSetResult::unanswered, with the
//   smallest residual any strategy reached), never dropped silently.
//   A warm start from a neighbour was not kept even where a cheap check
//   accepts it: a warm move can stay on a branch the cold path at that
//   actuation leaves by a fold (README, "One answer per question"), and no
//   check short of the cold solve tells.
//
// - kFollowPath: continuation along the sampling path, which keeps the
//   closed chain on the branch of the first sample (docs/model.md): the
//   equilibria a robot moved along that path passes, not the cold ones. The
//   warm solve starts at a prediction of the sample's unknowns from its
//   neighbours: when every grid point is sampled, the previous row's state
//   at the same column plus the difference between the two rows
//   extrapolated along the row; else extrapolation along the row. On the
//   paper's CCR that start is mostly within the tolerance already (1.5
//   sweeps per sample). A corrector that lands more than half the predicted
//   move away from the prediction is redone from the predecessor itself (it
//   may have changed branch). A sample whose warm solve fails is retried in
//   sub-steps from the last converged sample, then cold; if that fails too
//   it is reported in `unanswered`.
//
// Dexterity: at a fixed tip position, the tip directions reached while the
// redundant inputs (by default every input of the robots other than the tip
// robot) sweep a grid and IK on the tip robot's own inputs holds the tip on
// the point.
#pragma once

#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "ccr/actuation.hpp"
#include "ccr/ik.hpp"
#include "ccr/solver.hpp"

namespace ccr {

// ---------------------------------------------------------------- sampling

/// A grid over some actuation inputs, walked as a serpentine path.
struct ActuationGrid {
  std::vector<ActuationRef> inputs;  ///< the varied inputs; the first varies fastest
  std::vector<int> counts;           ///< grid points per input (>= 1)
  std::vector<Actuation> base;       ///< values of the inputs not varied (clamped nominal)
  long long points() const;          ///< product of counts
  /// Grid indices of path position k (0 <= k < points()); consecutive k
  /// differ by one step in exactly one index.
  std::vector<int> indicesAt(long long k) const;
  /// The actuation at path position k.
  std::vector<Actuation> actuationAt(const System& system, long long k) const;
  /// The same into `out` (no allocation once `out` has held an actuation of this system).
  void actuationAt(const System& system, long long k, std::vector<Actuation>& out) const;
};

/// A grid of at least `samples` points over `inputs` (empty: every input
/// whose limits have lo < hi), counts as even as the product allows. With one
/// point in an input its value is the nominal one clamped into the limits.
ActuationGrid makeGrid(const System& system, const std::vector<ActuationRef>& inputs, long long samples);

/// `samples` path positions spread evenly along the grid's path, first and
/// last included (so consecutive ones are at most two grid steps apart when
/// the grid has fewer than twice as many points).
std::vector<long long> pathPositions(const ActuationGrid& grid, long long samples);

// ---------------------------------------------------------------- workspace

/// Which equilibrium a workspace sample gives (see the top of this file).
enum class ReachableSetAnswer {
  kCold,        ///< the cold solve's at the sample's actuation (what `ccr solve` gives)
  kFollowPath,  ///< continuation from the neighbour along the sampling path
};

/// "COLD" / "FOLLOW_PATH".
const char* reachableSetAnswerName(ReachableSetAnswer answer);

struct ReachableSetOptions {
  /// Samples taken: exactly this many (1 .. kMaxWorkspaceSamples).
  long long samples = 1000;
  /// Which equilibrium each sample gives.
  ReachableSetAnswer answer = ReachableSetAnswer::kCold;
  /// kCold: samples solved at once, each thread with a workspace of its own
  /// (the result is the same for any count; progress is reported from the
  /// calling thread). The server keeps 1: its workers are its parallelism.
  int threads = 1;
  /// kCold only: take the part [first_sample, first_sample + sample_count)
  /// of the `samples` sampling (sample_count 0: to its end), for a call split
  /// across servers. Each sample is the one the whole call would take, bit
  /// for bit (its index and actuation come from the whole sampling), so the
  /// parts' tips in order are the whole call's.
  long long first_sample = 0;
  long long sample_count = 0;
  /// Whose tip (robot index).
  int tip_robot = 0;
  /// Inputs to vary; empty: every input whose limits have lo < hi.
  std::vector<ActuationRef> vary;
  /// Called after each sample with (done, total); for progress bars.
  std::function<void(long long, long long)> progress;
  /// kFollowPath: warm solves per sample stop after this many LM iterations
  /// (a neighbour converges in a handful; more means it lost the branch).
  int warm_max_iterations = 30;
  /// kFollowPath: sub-steps (halvings) tried from the last converged sample before a cold solve.
  int max_substep_halvings = 3;
};

/// A sample without an equilibrium: where, and how close the solve came.
struct UnansweredSample {
  long long sample = 0;         ///< index in sampling order (0 .. samples - 1)
  long long path_position = 0;  ///< its grid path position (ActuationGrid::actuationAt)
  Termination termination = Termination::kMaxIterations;
  double residual_position_mm = 0.0;  ///< the smallest reached (SolveSummary)
  double residual_orientation_rad = 0.0;
};

inline constexpr long long kMaxWorkspaceSamples = 10000000;

struct ReachableSetResult {
  long long samples = 0;    ///< taken (a part's: its sample_count)
  long long converged = 0;  ///< of which converged; samples - converged did not
  ReachableSetAnswer answer = ReachableSetAnswer::kCold;
  std::vector<ActuationRef> varied;
  std::vector<int> grid_counts;
  std::vector<Vec3> tips_mm;  ///< converged tips, in path order
  /// Per tip, its grid path position: the actuation is
  /// makeGrid(system, varied, samples).actuationAt(system, tip_path_positions[i]).
  std::vector<long long> tip_path_positions;
  /// Every sample that did not converge (samples - converged of them).
  std::vector<UnansweredSample> unanswered;
  /// Converged samples whose solve was branch_ambiguous (kCold: the cold
  /// path crossed a fold or needed a fallback, as `ccr solve` flags it).
  long long flagged = 0;
  Vec3 min_mm = Vec3::Constant(NAN), max_mm = Vec3::Constant(NAN);
  double hull_volume_mm3 = 0.0;                                     ///< volume of the convex hull of tips_mm
  long long solves = 0, cold_solves = 0, substeps = 0, sweeps = 0;  ///< what continuation cost
  double time_s = 0.0;
};

/// Samples the workspace of `system` (call with a single-robot system for
/// one catheter alone; see singleRobotCase). Throws InvalidInput for bad
/// options (path "workspace_options.<field>").
ReachableSetResult sampleReachableSet(const System& system, const SolveOptions& options,
                                      const ReachableSetOptions& workspace_options, Workspace& ws);

/// Restart seeds for IK (IkOptions::seeds): the converged samples of a
/// serpentine grid of `samples` points over `inputs` (empty: every movable
/// input), the others at `base` (default: the nominal actuation, clamped),
/// each a warm continuation from its neighbour so that they share a branch;
/// with their states and the tip pose of `tip_robot`.
std::vector<IkSeed> buildIkSeeds(const System& system, const SolveOptions& options, long long samples,
                                 int tip_robot, Workspace& ws, const std::vector<ActuationRef>& inputs = {},
                                 const std::vector<Actuation>* base = nullptr);

/// The case with robot `name` alone: no other robots, objects or couplings,
/// only the loads on that robot's points. Throws InvalidInput (path `field`)
/// if there is no such robot.
CaseSpec singleRobotCase(const CaseSpec& spec, const std::string& name, const std::string& field = "robot");

/// Volume of the convex hull of the points (incremental 3-D hull); 0 for
/// fewer than 4 points or points on a plane, line or point.
double convexHullVolume(const std::vector<Vec3>& points);

// ---------------------------------------------------------------- the section plane

/// The plane the paper sections its workspaces by (Fig. 5a): through the
/// first robot's entry point, spanned by its insertion direction (v) and the
/// direction to the second robot's entry point (u; the first robot's base d1
/// when there is no second robot, or it lies on the insertion axis).
struct SectionPlane {
  Vec3 origin = Vec3::Zero();
  Vec3 u = Vec3::UnitX();  ///< lateral axis, in the plane
  Vec3 v = Vec3::UnitZ();  ///< insertion axis, in the plane
  Vec3 normal() const { return u.cross(v); }
  /// In-plane coordinates (mm) of a world point.
  std::pair<double, double> project(const Vec3& p) const { return {u.dot(p - origin), v.dot(p - origin)}; }
};

SectionPlane midPlane(const System& system);

/// The points within the slab |normal . (p - origin)| <= half_width_mm,
/// projected into the plane. half_width_mm < 0 picks 2% of the cloud's
/// bounding-box diagonal (the whole cloud when it lies in the plane).
std::vector<std::pair<double, double>> sectionPoints(const SectionPlane& plane,
                                                     const std::vector<Vec3>& points,
                                                     double half_width_mm = -1.0);

/// Counts of points in the square cells of a plane (the reachable region's
/// density, for the plot).
struct DensityMap {
  double x0 = 0.0, y0 = 0.0;  ///< lower-left corner of cell (0, 0)
  double cell = 1.0;          ///< cell side (the points' units)
  int nx = 0, ny = 0;
  std::vector<int> counts;  ///< nx * ny, cell (ix, iy) at ix + nx * iy
  int at(int ix, int iy) const {
    return ix < 0 || iy < 0 || ix >= nx || iy >= ny ? 0 : counts[static_cast<size_t>(ix + nx * iy)];
  }
};

/// The points' counts in square cells, `cells_across` (>= 1) of them along
/// the longer side of the points' bounding box; empty map for no point.
DensityMap densityMap(const std::vector<std::pair<double, double>>& points, int cells_across);

/// The outline of the occupied cells: every cell edge with a point on one
/// side and none on the other, chained into polylines (closed ones end
/// where they start).
std::vector<std::vector<std::pair<double, double>>> occupiedOutline(const DensityMap& map);

// ---------------------------------------------------------------- dexterity

struct DexterityOptions {
  /// Grid samples of the swept inputs.
  long long samples = 50;
  int tip_robot = 0;
  /// Inputs swept; empty: every movable input of the robots other than the
  /// tip robot. IK moves the tip robot's movable inputs (ik.free empty) or ik.free.
  std::vector<ActuationRef> vary;
  IkOptions ik;
  /// Shapes kept for the plot: this many converged samples spread over the sweep.
  int shapes_kept = 9;
  int shape_points = 60;
  std::function<void(long long, long long)> progress;
};

struct DexteritySample {
  std::vector<Actuation> actuation;
  Vec3 direction = Vec3::UnitZ();  ///< tip tangent d3, world frame
  Vec3 tip_mm = Vec3::Zero();
};

struct DexterityResult {
  long long samples = 0;
  long long converged = 0;
  std::vector<DexteritySample> reached;  ///< converged samples, in path order
  Vec3 cone_axis = Vec3::UnitZ();        ///< axis of the cone holding every direction
  double cone_half_angle_deg = 0.0;
  /// Shapes of up to shapes_kept reached samples: per sample, per robot, the
  /// centreline (mm, world frame).
  std::vector<std::vector<std::vector<Vec3>>> shapes;
  double time_s = 0.0;
};

/// Sweeps the redundancy at point_mm, starting from q_start (IK to the point
/// first). Throws InvalidInput for a non-finite point or bad options.
DexterityResult sampleDexterity(const System& system, const std::vector<Actuation>& q_start,
                                const Vec3& point_mm, const SolveOptions& options,
                                const DexterityOptions& dexterity_options, Workspace& ws);

/// The narrowest cone (approximately: Badoiu-Clarkson on the sphere, started
/// from the mean direction) around unit vectors: its axis and half-angle (rad).
std::pair<Vec3, double> enclosingCone(const std::vector<Vec3>& directions);

/// Centrelines of every robot (mm, world) of the solve in ws at q.
std::vector<std::vector<Vec3>> robotCentrelines(const System& system, const std::vector<Actuation>& q,
                                                const SolveOptions& options, Workspace& ws, int points);

}  // namespace ccr
