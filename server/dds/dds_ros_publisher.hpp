// The bridge's ROS 2 TF and markers (rt/tf, rt/tf_static,
// rt/ccr/<system>/markers): what RViz, Foxglove and tf2 lookups need beside
// the Path and the tip pose. One per bridge; systems are added before
// start(), then publish() runs on the bridge's worker after each solve. The
// tree and the markers: idl/ccr_dds/dds_ros_scene.hpp.
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "ccr/solver.hpp"
#include "ccr_dds/dds_entities.hpp"
#include "ccr_dds/dds_ros_scene.hpp"

namespace ccr::server {

struct RosSceneOptions {
  std::string frame_id = "world";  ///< the fixed frame (dds.frame_id)
  bool tf = true;                  ///< rt/tf and rt/tf_static (dds.tf)
  bool markers = true;             ///< rt/ccr/<system>/markers (dds.markers)
  int stations = 0;                ///< dds.tf_stations: 0 one a segment end, else N equally spaced
  int shape_points = 50;           ///< samples per robot of the solutions published (dds.shape_points)
};

class RosScenePublisher {
 public:
  RosScenePublisher(const dds::Participant& participant, const RosSceneOptions& options);
  /// Clears the markers it published (a DELETEALL per system) and lets
  /// reliable readers have it before the writers go.
  ~RosScenePublisher();
  RosScenePublisher(const RosScenePublisher&) = delete;
  RosScenePublisher& operator=(const RosScenePublisher&) = delete;

  /// Adds a system with its tracker sensors' ids (the bridge's config);
  /// `system` must outlive this. Returns its index.
  int addSystem(const std::string& system_id, const System& system,
                const std::vector<std::string>& sensor_ids);
  /// System `index` is now `system` (a newer registered version, the same
  /// robots): its frames and markers are sized for it and it must outlive
  /// this, as the first one had to. The worker calls it between solves.
  void replaceSystem(int index, const System& system);
  /// Writes rt/tf_static: every system's static frames in one message.
  void start(int64_t stamp_ns);
  /// After a solve of system `index` at q (ws holds it; `solution` was
  /// extracted from it): its transforms on rt/tf and its markers. Runs on
  /// the bridge's worker; allocates nothing once the first call sized the
  /// buffers (with tf_stations > 0, the stations' re-sweep does).
  void publish(int index, const std::vector<Actuation>& q, const SolveOptions& options, Workspace& ws,
               const Solution& solution, int64_t stamp_ns);
  /// After a tracker comparison of system `index`'s sensor `sensor`: its
  /// markers (measured position, the error arrow and text) on the system's
  /// markers topic, in their own array (namespace "<system>/tracker").
  void publishTracker(int index, int sensor, const Vec3& measured_mm, const Vec3& model_mm, double error_mm,
                      double error_deg, int64_t stamp_ns);

 private:
  struct SystemOut;
  const dds::Participant& participant_;
  RosSceneOptions options_;
  std::unique_ptr<dds::Topic> tf_topic_, tf_static_topic_;
  dds::Writer<tf2_msgs_msg_dds__TFMessage_> tf_writer_, tf_static_writer_;
  std::vector<std::unique_ptr<SystemOut>> systems_;
};

}  // namespace ccr::server
