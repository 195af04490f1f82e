// Naming and bounding the actuation inputs of a system: each robot has three
// (insertion mm, rotation rad, knob curvature 1/mm), named
// "ROBOT.insertion_mm", "ROBOT.rotation_rad", "ROBOT.curvature_per_mm" as the
// Jacobian's columns are (jacobian.hpp). Inverse kinematics, workspace and
// dexterity sampling choose subsets of them and keep them inside
// System::robots()[i].limits (docs/case-format.md, `ActuationLimits`).
#pragma once

#include <string>
#include <vector>

#include "ccr/case.hpp"
#include "ccr/system.hpp"

namespace ccr {

enum class ActuationInput { kInsertion = 0, kRotation = 1, kCurvature = 2 };

/// One actuation input of a system: robot index and which of its three.
struct ActuationRef {
  int robot = 0;
  ActuationInput input = ActuationInput::kInsertion;
  /// Column of this input in TipJacobian::actuation.
  int column() const { return 3 * robot + static_cast<int>(input); }
  bool operator==(const ActuationRef& o) const { return robot == o.robot && input == o.input; }
};

/// "insertion_mm", "rotation_rad" or "curvature_per_mm".
const char* inputName(ActuationInput input);

/// "operative.insertion_mm".
std::string actuationName(const System& system, const ActuationRef& ref);

/// Every input of every robot, in Jacobian column order.
std::vector<ActuationRef> allActuations(const System& system);

/// The inputs whose limits leave room to move (lo < hi), in column order.
std::vector<ActuationRef> movableActuations(const System& system);

/// Parses a comma-separated list of names ("operative.insertion_mm,..."); a
/// bare robot name stands for its three inputs. Duplicates are dropped, the
/// order is column order. An unknown or empty name throws InvalidInput whose
/// path is `field` (e.g. "--free").
std::vector<ActuationRef> parseActuationList(const System& system, const std::string& list,
                                             const std::string& field);

double actuationValue(const std::vector<Actuation>& q, const ActuationRef& ref);
double& actuationValue(std::vector<Actuation>& q, const ActuationRef& ref);

/// The resolved limits of one input (contract defaults filled in).
Range actuationLimit(const System& system, const ActuationRef& ref);

/// q with every input clamped into its limits.
std::vector<Actuation> clampToLimits(const System& system, std::vector<Actuation> q);

/// True if every input of q lies within its limits (up to `slack` times the
/// width of the range, for rounding).
bool withinLimits(const System& system, const std::vector<Actuation>& q, double slack = 0.0);

}  // namespace ccr
