#include "dds/dds_ros_publisher.hpp"

#include "ccr_dds/dds_convert.hpp"
#include "ccr_dds/dds_topics.hpp"

namespace ccr::server {

struct RosScenePublisher::SystemOut {
  std::string id;
  const System* system = nullptr;
  dds::TfBuffers tf;
  dds::MarkerBuffers markers;
  std::unique_ptr<dds::Topic> markers_topic;
  dds::Writer<visualization_msgs_msg_dds__MarkerArray_> markers_writer;
  std::vector<std::vector<PoseResult>> stations;  ///< per robot
  std::vector<Vec3> couplings_mm;                 ///< point b of each coupling
};

RosScenePublisher::RosScenePublisher(const dds::Participant& participant, const RosSceneOptions& options)
    : participant_(participant), options_(options) {
  if (options_.tf) {
    tf_topic_ =
        std::make_unique<dds::Topic>(participant_, tf2_msgs_msg_dds__TFMessage__desc, dds::kRosTfTopic);
    tf_static_topic_ =
        std::make_unique<dds::Topic>(participant_, tf2_msgs_msg_dds__TFMessage__desc, dds::kRosTfStaticTopic);
    tf_writer_ = dds::Writer<tf2_msgs_msg_dds__TFMessage_>(participant_, *tf_topic_, dds::tfQos());
    tf_static_writer_ =
        dds::Writer<tf2_msgs_msg_dds__TFMessage_>(participant_, *tf_static_topic_, dds::tfStaticQos());
  }
}

RosScenePublisher::~RosScenePublisher() {
  if (!options_.markers) return;
  const int64_t now = dds::nowNs();
  for (auto& s : systems_)
    if (s->markers_writer) s->markers_writer.write(s->markers.deleteAll(now));
  for (auto& s : systems_)
    if (s->markers_writer) s->markers_writer.waitForAcks(DDS_MSECS(200));
}

int RosScenePublisher::addSystem(const std::string& system_id, const System& system,
                                 const std::vector<std::string>& sensor_ids) {
  auto out = std::make_unique<SystemOut>();
  out->id = system_id;
  out->system = &system;
  out->tf.prepare(system, system_id, options_.frame_id, options_.stations);
  out->stations.resize(system.robots().size());
  for (size_t r = 0; r < system.robots().size(); ++r)
    out->stations[r].resize(static_cast<size_t>(out->tf.stationCount(static_cast<int>(r))));
  out->couplings_mm.resize(system.couplings().size());
  if (options_.markers) {
    out->markers.prepare(system, system_id, options_.frame_id, options_.shape_points);
    out->markers.prepareTracker(sensor_ids);
    out->markers_topic = std::make_unique<dds::Topic>(
        participant_, visualization_msgs_msg_dds__MarkerArray__desc, dds::rosMarkersTopic(system_id));
    out->markers_writer = dds::Writer<visualization_msgs_msg_dds__MarkerArray_>(
        participant_, *out->markers_topic, dds::ros2Qos());
  }
  systems_.push_back(std::move(out));
  return static_cast<int>(systems_.size()) - 1;
}

void RosScenePublisher::replaceSystem(int index, const System& system) {
  SystemOut& out = *systems_[static_cast<size_t>(index)];
  out.system = &system;
  out.tf.prepare(system, out.id, options_.frame_id, options_.stations);
  out.stations.assign(system.robots().size(), {});
  for (size_t r = 0; r < system.robots().size(); ++r)
    out.stations[r].resize(static_cast<size_t>(out.tf.stationCount(static_cast<int>(r))));
  out.couplings_mm.assign(system.couplings().size(), Vec3::Zero());
  if (options_.markers) out.markers.prepare(system, out.id, options_.frame_id, options_.shape_points);
}

void RosScenePublisher::start(int64_t stamp_ns) {
  if (!options_.tf) return;
  std::vector<geometry_msgs_msg_dds__TransformStamped_> frames;
  for (const auto& s : systems_) s->tf.appendStatic(frames, stamp_ns);
  tf2_msgs_msg_dds__TFMessage_ msg{};
  msg.transforms_._buffer = frames.data();
  msg.transforms_._length = msg.transforms_._maximum = static_cast<uint32_t>(frames.size());
  msg.transforms_._release = false;
  tf_static_writer_.write(msg);
}

void RosScenePublisher::publish(int index, const std::vector<Actuation>& q, const SolveOptions& options,
                                Workspace& ws, const Solution& solution, int64_t stamp_ns) {
  SystemOut& out = *systems_[static_cast<size_t>(index)];
  const System& system = *out.system;
  if (options_.tf) {
    if (options_.stations <= 0) {
      // One frame at each segment's distal end, from the solve's own sweep.
      for (size_t r = 0; r < system.robots().size(); ++r)
        for (size_t j = 0; j < out.stations[r].size(); ++j)
          out.stations[r][j] = segmentEndPose(system, ws, static_cast<int>(r), static_cast<int>(j));
    } else {
      // N equally spaced: the shape at N + 1 points, base to tip (a re-sweep).
      const Solution at = extractSolution(system, q, options, ws, options_.stations + 1);
      for (size_t r = 0; r < system.robots().size(); ++r)
        for (size_t k = 0; k < out.stations[r].size(); ++k)
          out.stations[r][k] = {at.robots[r].shape[k + 1].position_mm, at.robots[r].shape[k + 1].orientation};
    }
    tf_writer_.write(out.tf.fill(out.stations, solution, stamp_ns));
  }
  if (options_.markers) {
    for (size_t c = 0; c < system.couplings().size(); ++c) {
      const PointRef& b = system.couplings()[c].b;
      out.couplings_mm[c] = b.isObject() ? solution.objects[static_cast<size_t>(b.object)].pose.position_mm
                                         : segmentEndPose(system, ws, b.robot, b.segment).position_mm;
    }
    out.markers_writer.write(out.markers.fill(solution, out.couplings_mm, stamp_ns));
  }
}

void RosScenePublisher::publishTracker(int index, int sensor, const Vec3& measured_mm, const Vec3& model_mm,
                                       double error_mm, double error_deg, int64_t stamp_ns) {
  if (!options_.markers) return;
  SystemOut& out = *systems_[static_cast<size_t>(index)];
  out.markers_writer.write(
      out.markers.fillTracker(sensor, measured_mm, model_mm, error_mm, error_deg, stamp_ns));
}

}  // namespace ccr::server
