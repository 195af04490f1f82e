// The JSON documents of the analysis commands (jacobian, ik, workspace,
// dexterity; docs/case-format.md), written in one place for both front
// ends: ccr_main.cpp fills the views below from the library's results,
// remote.cpp from the server's replies, and the same bytes come out.
#pragma once

#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "ccr/math.hpp"

namespace ccr::cli {

/// Model outputs at full precision (17 significant digits round-trip);
/// null if not finite.
std::string jsonExact(double value);
/// Timings and rates: 6 significant digits; null if not finite.
std::string jsonNumber(double value);
std::string jsonString(const std::string& text);
const char* jsonBool(bool value);
/// [a, b, ...]: n values at full precision.
std::string jsonArray(const double* values, int n);
/// A position or direction; null when there is none (a reply without it).
std::string jsonVec3(const std::optional<Vec3>& v);
/// A rotation as the unit quaternion [w, x, y, z].
std::string jsonQuat(const Quat& q);

struct JacobianView {
  bool converged = false;
  std::string robot;
  std::vector<std::string> columns;
  std::vector<std::vector<double>> jacobian;    ///< rows px py pz rx ry rz, one value per column
  std::vector<std::vector<double>> compliance;  ///< the 6 x 6, by rows
  std::optional<Vec3> tip_position_mm;
  Quat tip_orientation = Quat::Identity();
};
std::string jacobianJson(const JacobianView& j);

struct ActuationView {
  std::string robot;
  double insertion_mm = 0.0, rotation_rad = 0.0, curvature_per_mm = 0.0;
};

struct IkView {
  bool converged = false;
  std::string termination;
  std::vector<ActuationView> actuation;
  double position_error_mm = 0.0, orientation_error_rad = 0.0;
  std::optional<Vec3> tip_position_mm;
  Quat tip_orientation = Quat::Identity();
  long long iterations = 0, solves = 0, jacobians = 0, restarts = 0;
  double time_us = 0.0;
};
std::string ikJson(const IkView& s);

/// A workspace sample without an equilibrium.
struct UnansweredView {
  long long sample = 0;  ///< index in sampling order
  std::string termination;
  double residual_position_mm = 0.0, residual_orientation_rad = 0.0;
  std::vector<ActuationView> actuation;
};

struct WorkspaceView {
  long long samples = 0, converged = 0;
  /// Printed when set: "FOLLOW_PATH" (the default, each sample cold, prints nothing).
  std::optional<std::string> answer;
  /// Printed when not empty ("not_converged" counts them in every document).
  std::vector<UnansweredView> unanswered;
  std::optional<Vec3> min_mm, max_mm;  ///< printed only if a sample converged
  double volume_mm3 = 0.0;
  std::string robot;
  std::vector<std::pair<std::string, long long>> grid;  ///< varied input, grid points along it
  long long cold_solves = 0, sweeps = 0;
  double time_s = 0.0;
};
std::string workspaceJson(const WorkspaceView& w);

struct DexterityView {
  long long samples = 0, converged = 0;
  std::optional<Vec3> point_mm;
  std::string robot;
  std::vector<Vec3> directions;
  std::optional<Vec3> cone_axis;
  double cone_half_angle_deg = 0.0;
  /// The tip robot alone at the same point; absent for a one-robot case.
  struct SingleRobot {
    bool converged = false;
    std::optional<Vec3> direction;  ///< printed only if converged
  };
  std::optional<SingleRobot> single_robot;
  double time_s = 0.0;
};
std::string dexterityJson(const DexterityView& d);

}  // namespace ccr::cli
