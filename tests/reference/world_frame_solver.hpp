// An independent reference formulation of the CCR statics (docs/model.md),
// used by the tests to check the main solver. It shares no numerical code
// with src/: it is written in the WORLD frame and shoots from the bases.
//
// Along each rod, with no distributed load (world-frame form of docs/model.md's
// rod, n_w = R n, m_w = R m):
//     P' = R v,    R' = R û,   u = K⁻¹ Rᵀ m_w + u⁰,
//     n_w' = 0,    m_w' = −P' × n_w,
// with v = e3 for the Kirchhoff rod and v = K_se⁻¹ Rᵀ n_w + e3 on a Cosserat
// segment (K_se = diag(GA, GA, EA): it stretches and shears), plus the
// elastic energy E' = ½ (u − u⁰)ᵀ K (u − u⁰) + ½ (v − e3)ᵀ K_se (v − e3). It is integrated from
// the base (clamped pose, unknown internal wrench) to the tip with an adaptive
// Dormand–Prince 5(4) method, piece by piece between segment ends, where the
// point wrenches make n_w, m_w jump: n(s⁺) = n(s⁻) − F, m(s⁺) = m(s⁻) − L.
//
// Objects are placed one of two ways:
//   placed:  by its *defining* coupling, the first that names it: a WELD, or
//            an AXIAL_REVOLUTE with one free angle (the co-manipulated pair);
//   free:    its pose is 6 unknowns with its 6 balance equations, and every
//            coupling holding it is a gap condition of its kind. An object
//            is free when held by three or more couplings (a platform), when
//            its first coupling is SPHERICAL, or always with
//            ReferenceOptions::free_objects (ccr's weld_fast_path = false).
//
// Unknowns (physical units; layout of `unknowns` below):
//   for each robot i:     base internal wrench (n_w(0⁺), m_w(0⁺)), 6 values;
//   for each coupling c:  wrench (f_c, l_c) the joint exerts on point b,
//                         world frame, moment about b, 6 values;
//   for each object, in order: a placed object whose defining coupling is
//                         AXIAL_REVOLUTE: the free axial angle of that joint,
//                         1 value; a free object: its position P_o (mm,
//                         world) and a rotation vector θ (rad, world) with
//                         R_o = exp(θ)·R_start (R_start: the start fit
//                         below, so θ stays small and far from |θ| = π),
//                         6 values.
// Conditions:
//   each robot tip:       n_w, m_w beyond the tip (after its point wrenches) = 0;
//   each coupling, except the one that places an object (its gap is zero by
//   construction): position gap R_aᵀ(P_a + R_a r − P_b) = (1 − t)·free gap;
//   WELD: rotation gap log((R_a R_rel)ᵀ R_b) = (1 − t)·free gap;
//   SPHERICAL: l_c = 0 (every relative rotation free);
//   AXIAL_REVOLUTE: split (R_a R_rel)ᵀ R_b = Rz(φ)·S (twist φ about the
//   joint axis first, then the swing S, whose rotation vector is normal to
//   e3); the swing's two components = (1 − t)·free swing, φ free (not an
//   unknown: it is whatever the poses make it), and l_c · (R_b e3) = 0 (no
//   axial moment in b's local frame);
//   each object:          force and moment balance about its origin: its
//                         loads (scaled by t; a WORLD load at point p of the
//                         object frame has the moment (R_o p) × F, a LOCAL
//                         one is turned by R_o) and the joints' reactions
//                         (plus, for a placed object, the zero axial moment
//                         of a revolute defining coupling).
// The joint is a rigid massless link: the wrench on a is −f_c and
// −l_c − d × f_c about a, with d = P_b − P_a; on robot a the arm is taken from
// the position condition, d = R_a (r − (1 − t)·free gap), which is the actual
// offset wherever that condition holds; on an object it is the actual
// P_b − P_o.
//
// The assembly path (docs/model.md): t = 0 is the free, unloaded system
// (every wrench zero), loads are scaled by t and gaps held at (1 − t) times
// their free value; N uniform steps, each a tangent predictor and a Newton
// corrector (forward-difference Jacobian, carried between recomputations by
// Broyden updates), then a polish at t = 1 with fresh Jacobians.
//
// A free object's path, chosen independently of ccr's:
//   start pose: the least-squares rigid fit (Kabsch) of its attachment
//   points (offsets r, object frame) onto the free robots' points that hold
//   them, for every joint kind, when three or more are not on one line
//   (a platform); else (a pair) the rotation its first WELD or
//   AXIAL_REVOLUTE joint gives it, R_b R_relᵀ, and the position that fits
//   all attachment points best for it (their mean). The gaps of every joint
//   are measured from that pose. (ccr: the first WELD's pose, the chordal
//   mean of the revolute joints' rotations, Kabsch for ball joints only.)
//   regularisation: every robot that holds a free object stretches and
//   shears along the path, its strain compliance K_se⁻¹ (zero for a
//   Kirchhoff rod) raised by (1 − t)·c/F̄ on all three axes
//   (ReferenceOptions::path_rod_compliance, c = 0.25; F̄ the force scale).
//   Why: at t = 0 the legs of a platform are straight and, Kirchhoff,
//   unstretchable, so the self-stressed sets of axial leg forces (three for
//   six legs) move nothing and ∂F/∂x is singular; with the path's own
//   stretch it is regular from t = 0. It is a distributed compliance in the
//   rods, where ccr's is a spring at each joint ((1 − t)·0.1 SND): the two
//   paths differ, both vanish at t = 1, and the answers must agree there.
//   c = 0.05 gives the same answer (reference_parallel_test).
//
// Why the swing: the public revolute case (tests/data/public-revolute-3d.json)
// has at least three equilibria, and which one the path reaches depends on
// how the revolute gap is measured while it is open. The swing above lands
// on the published answer for any step count; the literal first two
// components of log((R_a R_rel)ᵀ R_b) (RevoluteGap::kLogHead) reach other
// equilibria with 20 steps (E = 16.59 N·mm) and 40-80 steps (E = 15.42 N·mm),
// the published one (E = 22.97 N·mm) only with 5-10 steps.
//
// Free objects checked against ccr's cold solve
// (tests/unit/reference_parallel_test.cpp): the peer's
// Stewart-Gough platform, Cosserat and Kirchhoff twin, 1.3e-8 mm; with a
// WELD, a SPHERICAL and four revolute joints under WORLD and LOCAL loads
// 1.9e-8 mm; generated platforms of 3 and 6 legs (revolute and ball joints,
// 0 and 0.4 N, Kirchhoff and Cosserat) 1e-12 to 2.8e-8 mm; public-comanip
// as a free object 9e-10 mm, with its first joint AXIAL_REVOLUTE 7.5e-10 mm
// (ccr at 0.5 mm steps); every rotation within 6e-11 rad. The rest is ccr's
// fixed grid (it falls 13-16 times when ccr's step halves). Without the path
// regularisation the six-leg path does not leave t = 0; c = 0.05, 0.25 and 1
// reach the same answer to 2e-12 mm.
//
// Efficiency is not a goal; agreement to ~1e-9 mm is.
#pragma once

#include <Eigen/Dense>
#include <vector>

#include "ccr/case.hpp"
#include "ccr/math.hpp"

namespace ccr::reference {

/// How an open AXIAL_REVOLUTE gap is measured along the assembly path (the
/// two definitions agree when the gap is closed, i.e. at t = 1).
enum class RevoluteGap {
  /// Swing S of (R_a R_rel)ᵀ R_b = Rz(φ)·S; reaches the published answers.
  kSwing,
  /// First two components of log((R_a R_rel)ᵀ R_b); for comparison only.
  kLogHead,
};

struct ReferenceOptions {
  /// Uniform steps along the assembly path t ∈ [0, 1] (docs/model.md).
  int path_steps = 20;
  /// Relative tolerance of the adaptive Dormand–Prince 5(4) integrator; the
  /// absolute tolerance is the same number times each quantity's scale.
  double rtol = 1e-12;
  /// Newton stops when every dimensionless residual is below this (positions
  /// divided by the length scale, angles in rad, forces and moments divided
  /// by the rigidity scale over the length scale squared / to the first power).
  double newton_tol = 1e-11;
  int max_newton_iterations = 40;
  /// Forward-difference step in dimensionless unknowns.
  double fd_step = 1e-7;
  /// If a corrector fails, the step is halved up to this many times.
  int max_step_halvings = 6;
  RevoluteGap revolute_gap = RevoluteGap::kSwing;
  /// Every object's pose is an unknown (free object), as ccr's
  /// SystemOptions::weld_fast_path = false; otherwise only objects held by
  /// three or more couplings, or first by a SPHERICAL joint, are free.
  bool free_objects = false;
  /// The path's regularisation for free objects (header comment): each
  /// robot holding one stretches and shears along the path with the extra
  /// strain compliance (1 − t)·c per force scale (c dimensionless), gone at
  /// t = 1.
  double path_rod_compliance = 0.25;
  /// Given (physical units, layout of ReferenceResult::unknowns): plain
  /// Newton at t = 1 from it, no assembly path; it stays on the branch of the
  /// guess, e.g. to check another equilibrium or a warm start.
  Eigen::VectorXd initial_unknowns;
};

struct ReferenceResult {
  bool converged = false;
  std::vector<Vec3> tip_position_mm;                        ///< per robot, world
  std::vector<Mat3> tip_rotation;                           ///< per robot, world
  std::vector<Vec3> coupling_force_n, coupling_moment_nmm;  ///< on b, world, about b
  std::vector<Vec3> base_force_n, base_moment_nmm;          ///< internal wrench at s = 0⁺, world
  std::vector<Vec3> object_position_mm;
  std::vector<Mat3> object_rotation;
  std::vector<bool> object_free_pose;  ///< per object: its pose was an unknown
  /// Per object: R_start of a free object (θ in `unknowns` is relative to
  /// it: R_o = exp(θ)·R_start), the identity for a placed one.
  std::vector<Mat3> object_start_rotation;
  double max_residual = 0.0;  ///< largest dimensionless residual at the end

  // Extras (not needed for comparisons, useful for diagnosis):
  double max_position_gap_mm = 0.0;      ///< largest coupling position gap at t = 1
  double max_orientation_gap_rad = 0.0;  ///< largest coupling rotation gap at t = 1
  double elastic_energy_nmm = 0.0;       ///< ½∫(u − u⁰)ᵀK(u − u⁰) ds over all robots
  int path_steps_taken = 0;              ///< corrector solves along the path
  int newton_iterations = 0;             ///< summed over the path and the polish
  /// Path parameters where det(∂F/∂x) changed sign between two steps: a fold
  /// or bifurcation was crossed (docs/model.md). Empty on a clean path.
  std::vector<double> jacobian_sign_change_t;
  /// The converged unknowns, physical units, layout as described above.
  Eigen::VectorXd unknowns;
};

/// Follows the assembly path to t = 1 and returns the assembled equilibrium.
/// Throws std::invalid_argument if the case cannot be resolved (unknown
/// robot/segment/object names, an object no coupling holds or places).
ReferenceResult solveReference(const CaseSpec& spec, const ReferenceOptions& options = {});

/// The state of the system for a fixed set of unknowns at path parameter t.
struct ReferenceEvaluation {
  std::vector<Vec3> tip_position_mm;
  std::vector<Mat3> tip_rotation;
  std::vector<Vec3> object_position_mm;
  std::vector<Mat3> object_rotation;
  /// Dimensionless residual of the conditions above (zero at an equilibrium).
  Eigen::VectorXd residual;
  double elastic_energy_nmm = 0.0;
};

/// Number of unknowns of the formulation for this case.
int referenceUnknownCount(const CaseSpec& spec);

/// One shooting pass with the given unknowns (physical units) at path
/// parameter t: e.g. a single rod's tip pose for a given base wrench.
/// Note: free gaps are those of the free system (all wrenches zero, free
/// objects at their start pose).
ReferenceEvaluation evaluateReference(const CaseSpec& spec, const Eigen::VectorXd& unknowns, double t = 1.0,
                                      const ReferenceOptions& options = {});

/// One sample along a robot, world frame. At a segment end the internal
/// wrench is the one just proximal (s⁻) of that end's point wrenches, so at
/// a free tip it equals the applied tip load.
struct ReferenceShapeSample {
  double s_mm = 0.0;
  Vec3 position_mm = Vec3::Zero();
  Mat3 rotation = Mat3::Identity();
  Vec3 force_n = Vec3::Zero();
  Vec3 moment_nmm = Vec3::Zero();
};

/// Samples robot `robot` at the arc lengths `s_mm` (ascending, within the
/// robot's active length), for the given unknowns at t = 1 (e.g. a
/// ReferenceResult's `unknowns`).
std::vector<ReferenceShapeSample> sampleReferenceShape(const CaseSpec& spec, const Eigen::VectorXd& unknowns,
                                                       int robot, const std::vector<double>& s_mm,
                                                       const ReferenceOptions& options = {});

}  // namespace ccr::reference
