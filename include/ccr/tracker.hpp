// A tracker's poses and the model's: the registration of the tracker frame
// in the world and each sensor's mount on its robot's tip (case.hpp's
// TrackerSetupSpec) as rigid transforms, and the two poses a model error
// compares: the tracked one mapped into the world, and the modelled sensor's.
#pragma once

#include <string>

#include "ccr/case.hpp"
#include "ccr/math.hpp"

namespace ccr {

/// A PoseSpec as a transform (its quaternion normalised).
inline Transform poseTransform(const PoseSpec& pose) {
  return {pose.orientation.normalized().toRotationMatrix(), pose.position_mm};
}

/// The inverse of poseTransform.
inline PoseSpec poseSpec(const Transform& t) {
  PoseSpec pose;
  pose.position_mm = t.p;
  pose.orientation = Quat(t.R).normalized();
  return pose;
}

/// The tracker frame in the world (identity when the case states none).
inline Transform trackerRegistration(const TrackerSetupSpec& tracker) {
  return tracker.registration ? poseTransform(*tracker.registration) : Transform{};
}

/// `robot`'s sensor frame in its tip frame (identity when not stated).
inline Transform sensorMount(const TrackerSetupSpec& tracker, const std::string& robot) {
  const SensorMountSpec* mount = tracker.sensorOf(robot);
  return mount ? poseTransform(mount->on_tip) : Transform{};
}

/// The modelled sensor pose in the world: the tip's pose composed with the mount.
inline Transform modelledSensorPose(const Transform& tip, const Transform& mount) { return tip * mount; }

/// A tracked pose given in the tracker frame, in the world.
inline Transform trackedInWorld(const Transform& registration, const Transform& tracked) {
  return registration * tracked;
}

}  // namespace ccr
