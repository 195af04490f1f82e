// The DDS bridge of ccrd (issue 15): robot drivers publish ActuatorState (or
// ROS 2 JointState), trackers TrackerPose; the bridge solves each system as
// its actuation arrives, warm from its previous live solution, and
// publishes SolvedShape, ModelError (model tip vs tracker), BridgeStatus and
// the ROS 2 Path / PoseStamped topics. It shares ccrd's SystemRegistry but
// has its own worker thread and workspaces: Cyclone's receive threads only
// validate and store the newest sample per robot (no queue to fall behind
// in), so a live stream never waits for gRPC solves and vice versa.
#pragma once

#include <memory>
#include <string>

#include "config.hpp"
#include "systems.hpp"

namespace ccr::server {

class DdsBridge {
 public:
  /// Joins the domain and starts the worker. Throws ConfigError for a bad
  /// "dds" section (unknown system or robot, duplicate ids, unreadable
  /// Cyclone file) and ccr::dds::DdsError when DDS cannot start. Registers
  /// the systems the section gives as case files.
  DdsBridge(const ccrd::Config& config, SystemRegistry& registry);
  ~DdsBridge();
  DdsBridge(const DdsBridge&) = delete;
  DdsBridge& operator=(const DdsBridge&) = delete;

  /// One line for ccrd's banner: domain, systems, ids.
  std::string describe() const;

  struct Impl;

 private:
  std::unique_ptr<Impl> impl_;
};

}  // namespace ccr::server
