// The case: a CCR problem as the user states it (docs/case-format.md), in physical
// units, before any validation or precomputation. ccr::System is built from
// it; the JSON/protobuf layer (case_io.hpp) reads and writes it.
#pragma once

#include <optional>
#include <string>
#include <vector>

#include "ccr/math.hpp"
#include "ccr/options.hpp"

namespace ccr {

struct PoseSpec {
  Vec3 position_mm = Vec3::Zero();
  Quat orientation = Quat::Identity();  ///< as given; normalised by System
};

struct SegmentSpec {
  std::string name;
  double length_mm = 0.0;
  double ei1_nmm2 = 0.0;
  double ei2_nmm2 = 0.0;
  double gj_nmm2 = 0.0;
  Vec3 precurvature_per_mm = Vec3::Zero();  ///< (k1, k2, tau)
  bool steerable = false;                   ///< the knob adds (0, kappa, 0) here
  /// Axial rigidity EA and shear rigidity GA (both shear directions), N:
  /// given together, the segment is a Cosserat rod that stretches and
  /// shears; left out (both), the paper's inextensible, unshearable
  /// Kirchhoff rod. One without the other is rejected (validate.hpp).
  std::optional<double> ea_n = std::nullopt;
  std::optional<double> ga_n = std::nullopt;
  /// Outer diameter of the tube, mm (> 0, finite), for what viewers draw
  /// (markers, the browser view, OpenIGTLink); the mechanics do not use it.
  std::optional<double> outer_diameter_mm = std::nullopt;
};

/// The three inputs of one catheter.
struct Actuation {
  double insertion_mm = 0.0;      ///< length of the first segment in use
  double rotation_rad = 0.0;      ///< axial rotation about the base's d3
  double curvature_per_mm = 0.0;  ///< knob: precurvature of the steerable part
};

struct Range {
  double lo = 0.0;
  double hi = 0.0;
};

/// Limits for IK and workspace sampling; unset ones take the contract's
/// defaults (see System::limits()).
struct ActuationLimitsSpec {
  std::optional<Range> insertion_mm;
  std::optional<Range> rotation_rad;
  std::optional<Range> curvature_per_mm;
};

struct RobotSpec {
  std::string name;
  PoseSpec base;
  std::vector<SegmentSpec> segments;
  Actuation actuation;         ///< commanded, as a driver sends it
  ActuationLimitsSpec limits;  ///< on the commanded values
  /// How the commanded actuation maps to the model's (a calibration fits
  /// them; the defaults are the identity): the model's insertion is
  /// commanded + insertion_offset_mm, its rotation commanded +
  /// rotation_offset_rad, its knob curvature knob_gain * commanded +
  /// knob_offset_per_mm (tendon friction and slack make a knob give less
  /// curvature than its reading says).
  double knob_gain = 1.0;
  double knob_offset_per_mm = 0.0;
  double insertion_offset_mm = 0.0;
  double rotation_offset_rad = 0.0;
};

/// A point of the system: the end of a robot's segment, or an object.
struct PointSpec {
  std::string robot;        ///< set for a robot point
  std::string segment_end;  ///< segment name; "tip" of the last one is the tip
  std::string object;       ///< set for an object (then robot is empty)
  bool isObject() const { return !object.empty(); }
};

/// How a coupling joins point b to point a (docs/model.md): kWeld fixes all
/// six relative degrees of freedom; kAxialRevolute leaves the rotation about
/// the shared axis free (no axial moment); kSpherical fixes the position of
/// b's point and leaves every rotation free (no moment at all: the pivot is
/// point b).
enum class CouplingKind { kWeld, kAxialRevolute, kSpherical };

/// The case format's spelling of a kind ("WELD", "AXIAL_REVOLUTE", "SPHERICAL").
inline const char* couplingKindName(CouplingKind kind) {
  switch (kind) {
    case CouplingKind::kAxialRevolute:
      return "AXIAL_REVOLUTE";
    case CouplingKind::kSpherical:
      return "SPHERICAL";
    default:
      return "WELD";
  }
}

struct CouplingSpec {
  CouplingKind kind = CouplingKind::kWeld;
  PointSpec a;
  PointSpec b;
  Vec3 offset_mm = Vec3::Zero();                 ///< a's centreline to b's, a's frame
  Quat relative_orientation = Quat::Identity();  ///< R_b = R_a * R_rel
};

enum class LoadFrame { kWorld, kLocal };

struct LoadSpec {
  PointSpec at;
  Vec3 point_mm = Vec3::Zero();  ///< on an object: where, in the object frame
  Vec3 force_n = Vec3::Zero();
  Vec3 moment_nmm = Vec3::Zero();
  LoadFrame frame = LoadFrame::kWorld;
};

struct ObjectSpec {
  std::string name;
};

/// Where a tracker's sensor sits on a robot: its frame in the robot's tip
/// (material) frame, R_tip_sensor and p_tip_sensor.
struct SensorMountSpec {
  std::string robot;
  PoseSpec on_tip;
};

/// A pose tracker (an electromagnetic or optical one) as it relates to the
/// model: its frame in the world, p_world = R p_tracker + t, and its sensors
/// on the robots. Left out, the tracker frame is the world frame and each
/// sensor sits at its robot's tip frame. Only the tracked poses of a live
/// bridge and a calibration use it; a solve does not.
struct TrackerSetupSpec {
  std::optional<PoseSpec> registration;  ///< absent: the identity (a calibration then guesses one)
  std::vector<SensorMountSpec> sensors;  ///< at most one per robot; a robot left out: identity
  bool empty() const { return !registration && sensors.empty(); }
  /// The mount of `robot`'s sensor, or null (the identity).
  const SensorMountSpec* sensorOf(const std::string& robot) const {
    for (const SensorMountSpec& s : sensors)
      if (s.robot == robot) return &s;
    return nullptr;
  }
};

struct CaseSpec {
  std::vector<RobotSpec> robots;
  std::vector<ObjectSpec> objects;
  std::vector<CouplingSpec> couplings;
  std::vector<LoadSpec> loads;
  SolveOptions solver;
  int shape_points = 0;      ///< samples per robot in the result's shape
  TrackerSetupSpec tracker;  ///< empty: no tracker stated (identity everywhere)
};

/// A rejected input: `path` names the field the way the contract prints it
/// (e.g. "robots[1].actuation.insertion_mm"), `reason` says why.
struct FieldError {
  std::string path;
  std::string reason;
  std::string message() const { return path.empty() ? reason : path + ": " + reason; }
};

/// Thrown by System::build and friends on bad input; nothing is changed.
class InvalidInput : public std::exception {
 public:
  explicit InvalidInput(FieldError e) : error_(std::move(e)), text_(error_.message()) {}
  const FieldError& error() const { return error_; }
  const char* what() const noexcept override { return text_.c_str(); }

 private:
  FieldError error_;
  std::string text_;
};

}  // namespace ccr
