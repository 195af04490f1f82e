// The bridge's topics: names and QoS, one place for ccrd, the tools and the
// tests, so that every side offers and requests the same thing. Why each
// QoS: idl/README.md.
#pragma once

#include <string>

#include "ccr.h"
#include "ccr_dds/dds_entities.hpp"
#include "ros2.h"

namespace ccr::dds {

inline constexpr const char* kActuatorTopic = "ccr/actuator_state";
inline constexpr const char* kTrackerTopic = "ccr/tracker_pose";
inline constexpr const char* kShapeTopic = "ccr/solved_shape";
inline constexpr const char* kErrorTopic = "ccr/model_error";
inline constexpr const char* kStatusTopic = "ccr/bridge_status";

/// ActuatorState: reliable, keep last 1 per robot (newest wins: a late
/// sample is worth nothing once a newer one exists), volatile (an old
/// actuation must never be replayed to a restarted ccrd), automatic
/// liveliness with a 1 s lease (a driver that goes away is seen as lost).
/// No deadline: a requested deadline would refuse drivers offering none;
/// ccrd times staleness itself (dds.stale_after_ms).
inline Qos actuatorQos() {
  return Qos().reliable().keepLast(1).volatileDurability().livelinessAutomatic(DDS_SECS(1));
}

/// TrackerPose: reliable, keep last 16 per sensor (40 Hz; every sample is
/// one comparison), volatile.
inline Qos trackerQos() { return Qos().reliable().keepLast(16).volatileDurability(); }

/// SolvedShape: reliable, keep last 1 per system, transient local (a viewer
/// joining late gets the current shape at once). Keep-last writer history:
/// a slow or stopped reader never blocks the writer, it only misses shapes.
inline Qos shapeQos() { return Qos().reliable().keepLast(1).transientLocal(); }

/// ModelError: reliable, keep last 16 per sensor, volatile (loggers want
/// each; a late joiner wants no old ones).
inline Qos errorQos() { return Qos().reliable().keepLast(16).volatileDurability(); }

/// BridgeStatus: reliable, keep last 1 per system, transient local (a
/// monitor joining late learns the state at once).
inline Qos statusQos() { return Qos().reliable().keepLast(1).transientLocal(); }

/// ROS 2's default topic QoS (rmw_qos_profile_default): reliable, volatile,
/// keep last 10, no deadline, automatic liveliness; XCDR1 as rmw_cyclonedds.
inline Qos ros2Qos() { return Qos().reliable().keepLast(10).volatileDurability().xcdr1(); }

/// ROS 2's /tf as tf2_ros's TransformBroadcaster offers it
/// (DynamicBroadcasterQoS): reliable, volatile, keep last 100.
inline Qos tfQos() { return Qos().reliable().keepLast(100).volatileDurability().xcdr1(); }

/// ROS 2's /tf_static as tf2_ros's StaticTransformBroadcaster offers it
/// (StaticBroadcasterQoS): reliable, transient local, keep last 1; each
/// message carries every static frame, so a late joiner gets them all.
inline Qos tfStaticQos() { return Qos().reliable().keepLast(1).transientLocal().xcdr1(); }

inline constexpr const char* kRosTfTopic = "rt/tf";
inline constexpr const char* kRosTfStaticTopic = "rt/tf_static";

/// ROS 2 topic names (ROS "/ccr/S/R/path" is DDS "rt/ccr/S/R/path").
inline std::string rosPathTopic(const std::string& system, const std::string& robot) {
  return "rt/ccr/" + system + "/" + robot + "/path";
}
inline std::string rosTipTopic(const std::string& system) { return "rt/ccr/" + system + "/tip_pose"; }
inline std::string rosMarkersTopic(const std::string& system) { return "rt/ccr/" + system + "/markers"; }
inline std::string rosJointStateTopic(const std::string& system) {
  return "rt/ccr/" + system + "/joint_states";
}

}  // namespace ccr::dds
