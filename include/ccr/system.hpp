// The immutable description of a CCR: robots with their segments, couplings,
// loads, objects, the SND scales and the layout of the solver's unknowns.
// Built once from a CaseSpec (validated there), then shared read-only by any
// number of threads, each with its own ccr::Workspace (solver.hpp).
#pragma once

#include <string>
#include <vector>

#include "ccr/case.hpp"
#include "ccr/math.hpp"

namespace ccr {

struct Segment {
  std::string name;
  double length_mm = 0.0;    ///< full length; the first segment's in-use length is the insertion
  Vec3 stiffness_nmm2;       ///< diag(EI1, EI2, GJ)
  Vec3 precurvature_per_mm;  ///< u0 before the knob is added
  bool steerable = false;
  /// A Cosserat segment (the case gave ea_n and ga_n): it stretches and
  /// shears with K_se = diag(GA, GA, EA). Otherwise inextensible, unshearable.
  bool extensible = false;
  Vec3 shear_stiffness_n = Vec3::Zero();  ///< (GA, GA, EA) of an extensible segment
  /// Outer diameter of the tube for viewers; 0 when the case gave none.
  double outer_diameter_mm = 0.0;
};

struct ActuationLimits {
  Range insertion_mm;
  Range rotation_rad;
  Range curvature_per_mm;
};

struct Robot {
  std::string name;
  Transform base;  ///< entry point; d3 of base.R is the insertion direction
  std::vector<Segment> segments;
  Actuation nominal_actuation;  ///< the case's actuation
  ActuationLimits limits;
  /// Length beyond the first (inserted) segment: the active length is the
  /// insertion plus this.
  double distal_length_mm = 0.0;
  /// The case's map from the commanded actuation to the model's
  /// (RobotSpec::knob_gain ...). The solver applies it where an actuation
  /// becomes rod geometry, and nowhere else: requests, limits, states and
  /// Jacobian columns all stay in commanded values.
  double knob_gain = 1.0;
  double knob_offset_per_mm = 0.0;
  double insertion_offset_mm = 0.0;
  double rotation_offset_rad = 0.0;

  /// The model's actuation for a commanded one.
  Actuation modelActuation(const Actuation& commanded) const {
    return {commanded.insertion_mm + insertion_offset_mm, commanded.rotation_rad + rotation_offset_rad,
            knob_gain * commanded.curvature_per_mm + knob_offset_per_mm};
  }
  /// The model's insertion for a commanded one.
  double modelInsertion_mm(double commanded_mm) const { return commanded_mm + insertion_offset_mm; }
  /// The commanded insertions whose model insertion lies on the shaft,
  /// [0, first segment's length] shifted by the offset.
  Range commandedInsertionRange_mm() const {
    return {0.0 - insertion_offset_mm,
            segments.front().length_mm - insertion_offset_mm};  // +0 with no offset
  }
};

/// A point of the system, resolved to indices.
struct PointRef {
  int robot = -1;    ///< >= 0 for a robot point
  int segment = -1;  ///< the point is the distal end of this segment
  int object = -1;   ///< >= 0 for an object
  bool isObject() const { return object >= 0; }
};

struct Coupling {
  CouplingKind kind = CouplingKind::kWeld;
  PointRef a, b;
  Vec3 offset_mm = Vec3::Zero();  ///< r: a's centreline to b's, a's frame
  Mat3 R_rel = Mat3::Identity();  ///< R_b = R_a R_rel at the joint
  /// For an object's first coupling the object frame is defined by it, and
  /// its wrench follows from the object's equilibrium: no unknowns (the
  /// WELD fast path; see Object::free_pose).
  bool defines_object = false;
  /// a is an object with a free pose: along the assembly path the joint is
  /// a spring of compliance (1 - t) c (SystemOptions::path_joint_compliance),
  /// rigid at t = 1. (Fast-path objects keep the rigid path of before.)
  bool holds_free_object = false;
};

struct Load {
  PointRef at;
  Vec3 point_mm = Vec3::Zero();  ///< object loads: application point, object frame
  Vec3 force_n = Vec3::Zero();
  Vec3 moment_nmm = Vec3::Zero();
  LoadFrame frame = LoadFrame::kWorld;
  /// WORLD loads on an object act about its origin (point_mm is zero): the
  /// case's forces F_k at object points p_k enter as sum F_k p_k^T, because
  /// their moment about the origin, sum (R p_k) x F_k, turns with the object
  /// (R): it is sum_j R.col(j) x lever.col(j). Zero on robot points.
  Mat3 lever_nmm = Mat3::Zero();

  /// World-frame moment about the load's point when that point's frame is R.
  Vec3 worldMoment(const Mat3& R) const {
    return moment_nmm + R.col(0).cross(lever_nmm.col(0)) + R.col(1).cross(lever_nmm.col(1)) +
           R.col(2).cross(lever_nmm.col(2));
  }
};

struct Object {
  std::string name;
  /// First coupling that holds it; on the WELD fast path it defines the
  /// object's frame (-1 when the pose is free).
  int defining_coupling = -1;
  std::vector<int> couplings;  ///< every coupling that holds it
  /// The pose is an unknown of the solve (6 entries: position, and a
  /// world-frame rotation vector, R = exp(phi)) with the object's 6
  /// equilibrium equations as residual; every coupling holding it has
  /// unknowns of its own. Otherwise its first coupling is a WELD that fixes
  /// the pose to robot b's point and takes the equilibrium's wrench.
  bool free_pose = false;
};

/// How System::build formulates the problem (not part of the case).
struct SystemOptions {
  /// Objects whose first coupling is a WELD, held by at most two couplings
  /// (the co-manipulative framework's pair), take the fast path (the pose
  /// follows that WELD, no pose unknowns). false: every object's pose is an
  /// unknown, as for objects held by other kinds only or by three or more
  /// couplings (same answers; a test compares both).
  bool weld_fast_path = true;
  /// Compliance of every joint holding a free object along the assembly path,
  /// (1 - t) c with c in SND units (length scale / force scale): closing a
  /// gap along a straight inextensible leg meets no stiffness in the axial
  /// direction, and without it a parallel robot's path starts singular. It
  /// vanishes at t = 1, so the answer does not depend on it (tested).
  double path_joint_compliance = 0.1;
};

/// One block of 6 unknowns (and 6 residuals) of the coupled problem.
struct UnknownBlock {
  enum Kind {
    /// A coupling wrench on point b in b's frame (N, M); for AXIAL_REVOLUTE the
    /// sixth entry is the free relative axial angle instead of M3 (= 0); for
    /// SPHERICAL the last three are the free relative rotation phi (rotation
    /// vector, rad: R_b = R_a R_rel exp(phi)) instead of M (= 0).
    /// Residual: the gap to the assembly path's prescribed relative pose.
    kCoupling,
    /// A WORLD-frame point load, expressed in the local frame of its point
    /// (the local-frame sweep needs it there). Residual: R * local - world.
    kWorldLoad,
    /// A free object's pose: position (solver length units) and a world-frame
    /// rotation vector (rad; singular at |phi| = pi). Residual: the net
    /// wrench on the object (object frame, about its origin).
    kObjectPose,
  };
  Kind kind;
  int index;   ///< coupling, load or object index
  int offset;  ///< first of its 6 entries in the unknown vector
};

class System {
 public:
  /// Validates everything and precomputes; throws InvalidInput naming the
  /// offending field. The solver options of the case are not part of it.
  static System build(const CaseSpec& spec, const SystemOptions& options = SystemOptions{});

  const std::vector<Robot>& robots() const { return robots_; }
  const std::vector<Coupling>& couplings() const { return couplings_; }
  /// The case's loads in order, except that the WORLD loads on one robot
  /// point, or on one object, are summed into the first of them (they share
  /// one block of unknowns; see Load::lever_nmm).
  const std::vector<Load>& loads() const { return loads_; }
  const std::vector<Object>& objects() const { return objects_; }
  const std::vector<UnknownBlock>& unknownBlocks() const { return blocks_; }
  int unknownCount() const { return 6 * static_cast<int>(blocks_.size()); }

  /// The case's actuation, one entry per robot.
  std::vector<Actuation> nominalActuation() const;
  /// Empty if q is a valid actuation for this system (finite, one per robot,
  /// the model's insertion within [0, first segment length]); else the offending field,
  /// e.g. "robots[1].actuation.insertion_mm".
  std::optional<FieldError> checkActuation(const std::vector<Actuation>& q) const;

  /// SND length scale of a solve at actuation q: the robots' mean active
  /// length there (each at least 1 mm). It belongs to the question, not to
  /// the System: built from a case, a System would otherwise solve every q at
  /// the scale of that case's actuation, and since the scale weighs the
  /// assembly path's step control and stopping test, one q could end
  /// NO_PROGRESS through one case and RESTART through another of the same
  /// description (ccrd builds one System per description).
  double sndLengthScale_mm(const std::vector<Actuation>& q) const;
  /// SND rigidity scale: mean bending rigidity of the segments.
  double sndRigidityScale_nmm2() const { return snd_rigidity_nmm2_; }

  /// Longest any robot can get (sum of full segment lengths): sizes buffers.
  double maxRobotLength_mm() const { return max_robot_length_mm_; }

  int robotIndex(const std::string& name) const;   ///< -1 if unknown
  int objectIndex(const std::string& name) const;  ///< -1 if unknown

  /// See SystemOptions::path_joint_compliance (SND units).
  double pathJointCompliance() const { return path_joint_compliance_; }

 private:
  std::vector<Robot> robots_;
  std::vector<Coupling> couplings_;
  std::vector<Load> loads_;
  std::vector<Object> objects_;
  std::vector<UnknownBlock> blocks_;
  double snd_rigidity_nmm2_ = 1.0;
  double max_robot_length_mm_ = 0.0;
  double path_joint_compliance_ = 0.1;
};

}  // namespace ccr
