// Between ccr's model types and the DDS samples (idl/ccr/ccr.idl, the ROS 2
// messages of idl/ros2/ros2.idl): the bridge's preallocated output buffers
// (filled per solve without allocating once the first solve has sized them),
// the JointState joint names, and the JSON of `ccr dds-echo`.
#pragma once

#include <string>
#include <vector>

#include "ccr.h"
#include "ccr/actuation.hpp"
#include "ccr/solver.hpp"
#include "ros2.h"

namespace ccr::dds {

/// One robot's input as a shape reports it.
struct InputRecord {
  Actuation q;
  int64_t source_ns = 0;
  uint64_t sequence = 0;
};

/// A SolvedShape whose sequences point into buffers owned here (valid until
/// the next fill; Cyclone copies on write).
class ShapeBuffers {
 public:
  void prepare(const System& system, const std::string& system_id, int shape_points);
  void setInput(int robot, const InputRecord& input);
  ccr_SolvedShape& fill(const Solution& solution, const SolveSummary& summary, int64_t actuation_ns,
                        uint64_t sequence);

 private:
  ccr_SolvedShape msg_{};
  std::string system_id_;
  std::vector<std::string> names_;
  std::vector<ccr_RobotShape> robots_;
  std::vector<std::vector<ccr_ShapeSample>> samples_;
  std::vector<ccr_Wrench> couplings_;
};

/// nav_msgs/Path per robot and geometry_msgs/PoseStamped of a tip, in ROS
/// units (m; quaternion x, y, z, w) with the configured frame_id.
class RosPathBuffers {
 public:
  void prepare(const System& system, const std::string& frame_id, int shape_points);
  const nav_msgs_msg_dds__Path_& fillPath(const Solution& solution, int robot, int64_t stamp_ns);
  const geometry_msgs_msg_dds__PoseStamped_& fillTip(const Solution& solution, int robot, int64_t stamp_ns);

 private:
  std::string frame_id_;
  std::vector<std::vector<geometry_msgs_msg_dds__PoseStamped_>> poses_;
  nav_msgs_msg_dds__Path_ path_{};
  geometry_msgs_msg_dds__PoseStamped_ tip_{};
};

/// ROS time from nanoseconds of CLOCK_REALTIME, and back.
builtin_interfaces_msg_dds__Time_ rosTime(int64_t ns);
int64_t rosTimeNs(const builtin_interfaces_msg_dds__Time_& t);

/// A JointState name "<robot>/insertion", "<robot>/rotation" or
/// "<robot>/knob_curvature"; robot -1 when it is none of these.
struct JointName {
  int robot = -1;
  ActuationInput input = ActuationInput::kInsertion;
};
JointName parseJointName(const System& system, const char* name);
/// Sets one input from a JointState position in SI units: insertion in m,
/// rotation in rad, knob curvature in 1/m (ccr's inputs are mm, rad, 1/mm).
void applyJoint(Actuation& q, ActuationInput input, double position_si);

/// A shape as the contract's result document, plus "system_id", "sequence",
/// "actuation_timestamp_ns", "published_ns", "received_ns" (when > 0) and
/// "inputs": per robot its actuation, source timestamp and driver sequence.
std::string shapeToJson(const ccr_SolvedShape& shape, int64_t received_ns);
/// {"system_id", "sequence", "converged", "actuation_timestamp_ns", "published_ns", "received_ns"}:
/// what a latency measurement needs, cheap enough to print at 1 kHz.
std::string shapeBriefJson(const ccr_SolvedShape& shape, int64_t received_ns);
std::string errorToJson(const ccr_ModelError& error, int64_t received_ns);
std::string statusToJson(const ccr_BridgeStatus& status, int64_t received_ns);
const char* stateName(ccr_BridgeState state);

/// The JSON texts of `ccr dds-echo`'s lines: a string literal (quotes and
/// backslashes escaped, control characters dropped) and a number with every
/// digit a double holds.
std::string jsonQuoted(const char* s);
std::string jsonNumber(double v);

}  // namespace ccr::dds
