// A system as ROS 2 tools look at it: the TF tree (tf2_msgs/TFMessage on
// rt/tf and rt/tf_static) and the markers (visualization_msgs/MarkerArray),
// in ROS units (m; quaternions x, y, z, w). Preallocated like the Path
// buffers of dds_convert.hpp: filled per solve without allocating once the
// first fill has sized them; the samples point into buffers owned here
// (valid until the next fill; Cyclone copies on write).
//
// The tree of one system S (F is the configured fixed frame, dds.frame_id):
//   F -> S/R/base                 static: robot R's entry frame (the case's base)
//   S/R/base -> S/R/s1 -> ... -> S/R/sN -> S/R/tip
//                                 per solve: N stations along R, then the tip
//   F -> S/O                      per solve: object O's pose
//   F -> S/tracker                static: the tracker's frame (the case's
//                                 tracker.registration), only when the case
//                                 states one
#pragma once

#include <array>
#include <optional>
#include <string>
#include <vector>

#include "ccr/solver.hpp"
#include "ccr/system.hpp"
#include "ros2.h"

namespace ccr::dds {

/// "<system>/<robot>/<leaf>": leaf "base", "tip" or "s<k>" (k from 1).
std::string robotFrame(const std::string& system_id, const std::string& robot, const std::string& leaf);
/// "<system>/<object>".
std::string objectFrame(const std::string& system_id, const std::string& object);
/// "<system>/tracker".
std::string trackerFrame(const std::string& system_id);

/// A Transform in ROS units from a pose in ccr's (mm, quaternion w, x, y, z).
geometry_msgs_msg_dds__Transform_ rosTransform(const Transform& pose_mm);
/// b in a's frame: a^-1 b.
Transform relative(const PoseResult& a, const PoseResult& b);

/// The stations of one robot: arc lengths where TF frames s1..sN sit.
/// stations 0: each segment's distal end (N = segment count, the last at the
/// tip); N > 0: N equally spaced along the active length (insertion plus the
/// distal segments), the last at the tip.
std::vector<double> stationArcLengths(const Robot& robot, const Actuation& q, int stations);

/// The TF transforms of one system.
class TfBuffers {
 public:
  /// `stations` per robot as stationArcLengths counts them (0: segment ends);
  /// `world_from_tracker` the tracker frame in the world (the case's
  /// registration), none when the case states no registration.
  void prepare(const System& system, const std::string& system_id, const std::string& frame_id, int stations,
               const std::optional<Transform>& world_from_tracker = std::nullopt);
  /// F -> S/R/base for every robot and F -> S/tracker when there is a
  /// registration, appended to `out` (all systems' static frames go out in
  /// one TFMessage: /tf_static keeps only the last).
  void appendStatic(std::vector<geometry_msgs_msg_dds__TransformStamped_>& out, int64_t stamp_ns) const;
  /// Station count of robot r (the frames s1..sN it publishes).
  int stationCount(int robot) const { return static_cast<int>(station_frames_[robot].size()); }
  /// The per-solve message: `stations[r]` the poses at robot r's stations
  /// (world frame, mm; stationCount(r) of them, the last at the tip),
  /// `solution` for the tips and the objects.
  const tf2_msgs_msg_dds__TFMessage_& fill(const std::vector<std::vector<PoseResult>>& stations,
                                           const Solution& solution, int64_t stamp_ns);

 private:
  std::string frame_id_;
  std::vector<Transform> bases_;
  std::optional<Transform> tracker_;
  std::string tracker_frame_;
  std::vector<std::string> base_frames_, tip_frames_, object_frames_;
  std::vector<std::vector<std::string>> station_frames_;
  std::vector<geometry_msgs_msg_dds__TransformStamped_> transforms_;
  tf2_msgs_msg_dds__TFMessage_ msg_{};
};

/// The markers of one system (namespaces "<system>/tube", "<system>/tip",
/// "<system>/coupling", "<system>/object"), all in the fixed frame:
/// - tube: per robot and segment a LINE_STRIP of the shape samples in that
///   segment, its width (scale.x) the segment's outer diameter
///   (kDefaultDiameterMm where the case gives none);
/// - tip: per robot a SPHERE at the tip, 1.6 times the last diameter;
/// - coupling: per coupling a SPHERE at point b (1.25 times its diameter);
/// - object: per object a CUBE at its pose (kObjectSizeMm);
/// - tracker (namespace "<system>/tracker", own arrays from fillTracker):
///   per sensor k a SPHERE at the measured sensor position (id 3k), an
///   ARROW from the model's sensor position to the measured one, the error
///   (id 3k+1), and a TEXT_VIEW_FACING with the error in mm and degrees
///   (id 3k+2).
/// The first message after prepare() starts with a DELETEALL, so a viewer
/// drops what an earlier run left (another robot count, other segments);
/// deleteAll() is the message to send when the bridge stops.
class MarkerBuffers {
 public:
  static constexpr double kDefaultDiameterMm = 1.5;
  static constexpr double kObjectSizeMm = 6.0;

  void prepare(const System& system, const std::string& system_id, const std::string& frame_id,
               int shape_points);
  /// `couplings_mm[c]`: point b of coupling c in the world (mm).
  const visualization_msgs_msg_dds__MarkerArray_& fill(const Solution& solution,
                                                       const std::vector<Vec3>& couplings_mm,
                                                       int64_t stamp_ns);
  const visualization_msgs_msg_dds__MarkerArray_& deleteAll(int64_t stamp_ns);

  /// The tracker markers' sensors (their ids label the error text).
  void prepareTracker(const std::vector<std::string>& sensor_ids);
  /// Sensor k's markers: measured and model sensor positions (world, mm),
  /// the errors (mm, degrees), stamped with the tracker's time.
  const visualization_msgs_msg_dds__MarkerArray_& fillTracker(int sensor, const Vec3& measured_mm,
                                                              const Vec3& model_mm, double error_mm,
                                                              double error_deg, int64_t stamp_ns);

 private:
  void setHeader(visualization_msgs_msg_dds__Marker_& m, int64_t stamp_ns);
  std::string frame_id_, tube_ns_, tip_ns_, coupling_ns_, object_ns_;
  std::vector<double> diameters_mm_;  ///< per robot and segment, flattened
  std::vector<int> first_segment_;    ///< per robot: its first entry of diameters_mm_
  const System* system_ = nullptr;
  bool first_ = true;
  std::vector<visualization_msgs_msg_dds__Marker_> markers_;
  std::vector<std::vector<geometry_msgs_msg_dds__Point_>> points_;  ///< per tube
  visualization_msgs_msg_dds__MarkerArray_ msg_{};
  std::string tracker_ns_;
  std::vector<std::string> sensor_ids_;
  std::vector<std::array<char, 96>> tracker_text_;  ///< per sensor
  std::array<geometry_msgs_msg_dds__Point_, 2> arrow_{};
  std::array<visualization_msgs_msg_dds__Marker_, 3> tracker_markers_{};
  visualization_msgs_msg_dds__MarkerArray_ tracker_msg_{};
};

/// `ccr dds-echo`'s JSON of the ROS 2 topics, in the messages' own units
/// (m, quaternions x, y, z, w), "received_ns" when > 0.
std::string tfToJson(const tf2_msgs_msg_dds__TFMessage_& msg, int64_t received_ns);
std::string markersToJson(const visualization_msgs_msg_dds__MarkerArray_& msg, int64_t received_ns);
std::string pathToJson(const nav_msgs_msg_dds__Path_& msg, int64_t received_ns);
std::string poseStampedToJson(const geometry_msgs_msg_dds__PoseStamped_& msg, int64_t received_ns);

}  // namespace ccr::dds
