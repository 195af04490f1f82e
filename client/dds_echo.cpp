#include "dds_echo.hpp"

#include <iostream>

#include "ccr_dds/dds_convert.hpp"
#include "ccr_dds/dds_ros_scene.hpp"
#include "ccr_dds/dds_topics.hpp"

namespace ccr::cli {
namespace {

constexpr int kExitTooFew = 4;

template <class T, class Print>
int echo(const dds::Participant& participant, const dds_topic_descriptor_t& descriptor,
         const char* topic_name, const dds::Qos& qos, long long count, double timeout_s, Print print) {
  const dds::Topic topic(participant, descriptor, topic_name);
  const dds::Reader<T> reader(participant, topic, qos);
  dds::WaitSet waitset(participant);
  waitset.attachData(reader.handle());
  const int64_t until = dds::nowNs() + static_cast<int64_t>(timeout_s * 1e9);
  long long seen = 0;
  while (count <= 0 || seen < count) {
    const int64_t left = until - dds::nowNs();
    if (left <= 0) break;
    waitset.wait(left);
    reader.takeEach(
        [&](const T& sample, const dds_sample_info_t&) {
          if (count > 0 && seen >= count) return;
          std::cout << print(sample, dds::nowNs()) << "\n";
          ++seen;
        },
        1 << 20);
    std::cout.flush();
  }
  if (count > 0 && seen < count) {
    std::cerr << "ccr dds-echo: " << seen << " of " << count << " samples on " << topic_name << " within "
              << timeout_s << " s\n";
    return kExitTooFew;
  }
  return 0;
}

}  // namespace

int runDdsEcho(const CommandLine& line) {
  rejectUnknownOptions(
      line, {"--dds-domain", "--topic", "--count", "--timeout-s", "--brief", "--system", "--robot"});
  if (!line.positional.empty())
    throw UsageError{"dds-echo: unexpected argument \"" + line.positional[0] + "\""};
  const int domain = parseCount("--dds-domain", line.option("--dds-domain").value_or("0"), 0, 232);
  const std::string topic = line.option("--topic").value_or("shape");
  const long long count =
      line.has("--count") ? parseCount("--count", *line.option("--count"), 1, 1 << 30) : 0;
  double timeout_s = 10.0;
  if (auto text = line.option("--timeout-s")) {
    timeout_s = parseNumbers("--timeout-s", *text, 1, "T")[0];
    if (!(timeout_s > 0.0)) throw UsageError{"--timeout-s: " + *text + " is not a positive number"};
  }
  const dds::Participant participant(static_cast<dds_domainid_t>(domain));
  if (topic == "shape" && line.has("--brief"))
    return echo<ccr_SolvedShape>(participant, ccr_SolvedShape_desc, dds::kShapeTopic, dds::shapeQos(), count,
                                 timeout_s, dds::shapeBriefJson);
  if (topic == "shape")
    return echo<ccr_SolvedShape>(participant, ccr_SolvedShape_desc, dds::kShapeTopic, dds::shapeQos(), count,
                                 timeout_s, dds::shapeToJson);
  if (topic == "error")
    return echo<ccr_ModelError>(participant, ccr_ModelError_desc, dds::kErrorTopic, dds::errorQos(), count,
                                timeout_s, dds::errorToJson);
  if (topic == "status")
    return echo<ccr_BridgeStatus>(participant, ccr_BridgeStatus_desc, dds::kStatusTopic, dds::statusQos(),
                                  count, timeout_s, dds::statusToJson);
  // The ROS 2 topics, as a ROS node subscribes to them.
  const std::string system = line.option("--system").value_or("default");
  const bool brief = line.has("--brief");
  // --brief: the count and the first stamp only (a cheap subscriber for
  // benchmarks: the full JSON of a MarkerArray costs more than making it).
  auto stampNs = [](const builtin_interfaces_msg_dds__Time_& t) {
    return int64_t{t.sec_} * 1'000'000'000 + t.nanosec_;
  };
  auto tfBrief = [&](const tf2_msgs_msg_dds__TFMessage_& m, int64_t received_ns) {
    const int64_t stamp = m.transforms_._length ? stampNs(m.transforms_._buffer[0].header_.stamp_) : 0;
    return "{\"transforms\":" + std::to_string(m.transforms_._length) +
           ",\"stamp_ns\":" + std::to_string(stamp) + ",\"received_ns\":" + std::to_string(received_ns) + "}";
  };
  auto markersBrief = [&](const visualization_msgs_msg_dds__MarkerArray_& m, int64_t received_ns) {
    const int64_t stamp = m.markers_._length ? stampNs(m.markers_._buffer[0].header_.stamp_) : 0;
    return "{\"markers\":" + std::to_string(m.markers_._length) + ",\"stamp_ns\":" + std::to_string(stamp) +
           ",\"received_ns\":" + std::to_string(received_ns) + "}";
  };
  if (topic == "tf" && brief)
    return echo<tf2_msgs_msg_dds__TFMessage_>(participant, tf2_msgs_msg_dds__TFMessage__desc,
                                              dds::kRosTfTopic, dds::tfQos(), count, timeout_s, tfBrief);
  if (topic == "markers" && brief)
    return echo<visualization_msgs_msg_dds__MarkerArray_>(
        participant, visualization_msgs_msg_dds__MarkerArray__desc, dds::rosMarkersTopic(system).c_str(),
        dds::ros2Qos(), count, timeout_s, markersBrief);
  if (topic == "tf")
    return echo<tf2_msgs_msg_dds__TFMessage_>(participant, tf2_msgs_msg_dds__TFMessage__desc,
                                              dds::kRosTfTopic, dds::tfQos(), count, timeout_s,
                                              dds::tfToJson);
  if (topic == "tf_static")
    return echo<tf2_msgs_msg_dds__TFMessage_>(participant, tf2_msgs_msg_dds__TFMessage__desc,
                                              dds::kRosTfStaticTopic, dds::tfStaticQos(), count, timeout_s,
                                              dds::tfToJson);
  if (topic == "markers")
    return echo<visualization_msgs_msg_dds__MarkerArray_>(
        participant, visualization_msgs_msg_dds__MarkerArray__desc, dds::rosMarkersTopic(system).c_str(),
        dds::ros2Qos(), count, timeout_s, dds::markersToJson);
  if (topic == "tip_pose")
    return echo<geometry_msgs_msg_dds__PoseStamped_>(participant, geometry_msgs_msg_dds__PoseStamped__desc,
                                                     dds::rosTipTopic(system).c_str(), dds::ros2Qos(), count,
                                                     timeout_s, dds::poseStampedToJson);
  if (topic == "path") {
    const auto robot = line.option("--robot");
    if (!robot) throw UsageError{"--robot: --topic path needs the robot whose Path to print"};
    return echo<nav_msgs_msg_dds__Path_>(participant, nav_msgs_msg_dds__Path__desc,
                                         dds::rosPathTopic(system, *robot).c_str(), dds::ros2Qos(), count,
                                         timeout_s, dds::pathToJson);
  }
  throw UsageError{"--topic: \"" + topic +
                   "\" is not shape, error, status, tf, tf_static, markers, path or tip_pose"};
}

}  // namespace ccr::cli
