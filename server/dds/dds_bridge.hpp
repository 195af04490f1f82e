// The DDS bridge of ccrd (docs/live.md): robot drivers publish ActuatorState (or
// ROS 2 JointState), trackers TrackerPose; the bridge solves each system as
// its actuation arrives, warm from its previous live solution, and
// publishes SolvedShape, ModelError (model tip vs tracker), BridgeStatus and
// the ROS 2 Path / PoseStamped topics. It shares ccrd's SystemRegistry but
// has its own worker thread and workspaces: Cyclone's receive threads only
// validate and store the newest sample per robot (no queue to fall behind
// in), so a live stream never waits for gRPC solves and vice versa.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "ccr/solver.hpp"
#include "config/config.hpp"
#include "engine/live_recordings.hpp"
#include "engine/systems.hpp"

struct ccr_SolvedShape;
struct ccr_ModelError;
struct ccr_BridgeStatus;

namespace ccr::server {

/// Sees what the bridge publishes (ccrd's web view), in process.
/// Called on the bridge's own threads right after each write, so an
/// implementation must return at once: copy what it needs and never wait
/// for anything slow (a network, a client). The samples are valid only
/// during the call.
class BridgeListener {
 public:
  virtual ~BridgeListener() = default;
  /// The bridge's worker, after each SolvedShape / ModelError / BridgeStatus.
  /// `solution` is the full answer the shape was made from (objects' poses
  /// among it, which SolvedShape does not carry). `system_version` is the
  /// registered version (SystemInfo.version) the shape was solved and the
  /// error compared with, which neither DDS message carries: an applied
  /// calibration's drop shows per version.
  virtual void solvedShape(const ccr_SolvedShape& shape, const Solution& solution,
                           int64_t system_version) = 0;
  virtual void modelError(const ccr_ModelError& error, int64_t system_version) = 0;
  virtual void bridgeStatus(const ccr_BridgeStatus& status) = 0;
  /// Cyclone's receive threads (or the OpenIGTLink client's), for every
  /// visible, valid tracker sample of a configured sensor.
  virtual void trackerPose(const std::string& system_id, const std::string& sensor_id,
                           const Vec3& position_mm, const Quat& orientation, int64_t timestamp_ns) = 0;
};

class DdsBridge {
 public:
  /// Joins the domain and starts the worker. Throws ConfigError for a bad
  /// "dds" section (unknown system or robot, duplicate ids, unreadable
  /// Cyclone file) and ccr::dds::DdsError when DDS cannot start. Registers
  /// the systems the section gives as case files. With `recordings`, every
  /// matched actuation + tracker sample is added to it (it must outlive the
  /// bridge). A system registered anew under a bridged id (an applied
  /// calibration) is taken up by the worker when it next looks.
  DdsBridge(const ccrd::Config& config, SystemRegistry& registry, LiveRecordings* recordings = nullptr);
  ~DdsBridge();
  DdsBridge(const DdsBridge&) = delete;
  DdsBridge& operator=(const DdsBridge&) = delete;

  /// The bridged systems' ids, in the config's order.
  std::vector<std::string> systemIds() const;
  /// One line for ccrd's banner: domain, systems, ids.
  std::string describe() const;

  /// Adds a listener (null: none); it must outlive the bridge or be
  /// removed first. Set it before samples flow or at any time after.
  void setListener(BridgeListener* listener);

  struct Impl;

 private:
  std::unique_ptr<Impl> impl_;
};

}  // namespace ccr::server
