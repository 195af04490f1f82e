// ROS 2 on the wire: the bytes ccrd puts on rt/ccr/<system>/<robot>/path and
// rt/ccr/<system>/tip_pose, and what it takes from rt/ccr/<system>/joint_states,
// checked against an encoder/decoder that is not ours (Foxglove's
// rosmsg2-serialization under Debian's node: tests/dds/ros2/ros2_wire.js). The
// JointState comes in as that encoder's bytes, written raw; the test's
// readers and writers use the types without type information (idlc -t), as
// rmw_cyclonedds does. Domains 140-149 are this file's.
#include <dds/ddsi/ddsi_serdata.h>

#include <cstring>

#include "ccr/case_io.hpp"
#include "ccr_dds/dds_ros_scene.hpp"
#include "dds_harness.hpp"

namespace ccr::test {
namespace {

using std::chrono::seconds;

const fs::path kWireScript = fs::path(CCR_SOURCE_DIR) / "tests/dds/ros2/ros2_wire.js";

/// node and the pinned npm packages (deploy/install-deps.sh runs npm ci).
bool haveNode(std::string* why) {
  if (!fs::exists("/usr/bin/node")) {
    *why = "/usr/bin/node is missing (apt install nodejs)";
    return false;
  }
  if (!fs::exists(kWireScript.parent_path() / "node_modules/@foxglove/rosmsg2-serialization")) {
    *why = "tests/dds/ros2/node_modules is missing (deploy/install-deps.sh runs npm ci there)";
    return false;
  }
  return true;
}

/// Takes one sample as its serialised bytes (encapsulation header first).
std::vector<uint8_t> takeBytes(dds_entity_t reader) {
  ddsi_serdata* sample = nullptr;
  dds_sample_info_t info;
  if (dds_takecdr(reader, &sample, 1, &info, DDS_ANY_STATE) <= 0) return {};
  std::vector<uint8_t> bytes(ddsi_serdata_size(sample));
  ddsi_serdata_to_ser(sample, 0, bytes.size(), bytes.data());
  ddsi_serdata_unref(sample);
  return bytes;
}

std::vector<uint8_t> waitForBytes(dds_entity_t reader, std::chrono::seconds timeout) {
  const Clock::time_point until = Clock::now() + timeout * (sanitizerBuild() ? 4 : 1);
  while (Clock::now() < until) {
    std::vector<uint8_t> bytes = takeBytes(reader);
    if (!bytes.empty()) return bytes;
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  return {};
}

std::string num(double v) {
  std::ostringstream out;
  out.precision(17);
  out << v;
  return out.str();
}

std::string rosPoseJson(const Vec3& p_mm, const Quat& q) {
  return "{\"position\":{\"x\":" + num(p_mm.x() * 1e-3) + ",\"y\":" + num(p_mm.y() * 1e-3) +
         ",\"z\":" + num(p_mm.z() * 1e-3) + "},\"orientation\":{\"x\":" + num(q.x()) +
         ",\"y\":" + num(q.y()) + ",\"z\":" + num(q.z()) + ",\"w\":" + num(q.w()) + "}}";
}

std::string headerJson(int32_t sec, uint32_t nanosec) {
  return "{\"stamp\":{\"sec\":" + std::to_string(sec) + ",\"nanosec\":" + std::to_string(nanosec) +
         "},\"frame_id\":\"lab\"}";
}

class Ros2WireTest : public ServerTest {};

TEST_F(Ros2WireTest, JointStateFromAForeignEncoderInPathAndTipPoseOutByteForByte) {
  std::string why;
  if (!haveNode(&why)) {
    if (std::getenv("CI") != nullptr) FAIL() << why;
    GTEST_SKIP() << why;
  }
  const int domain = 140;
  writeFile(dir_ / "ccrd.json",
            R"({"dds": {"frame_id": "lab", "stale_after_ms": 600000, "shape_points": 12}})");
  Ccrd ccrd(dir_, bridgeArgs(domain, dir_ / "ccrd.json"));
  ASSERT_TRUE(ccrd.ok());

  const dds::Participant participant(domain);
  const dds::Topic path_topic(participant, nav_msgs_msg_dds__Path__desc,
                              dds::rosPathTopic("default", "operative"));
  const dds::Topic tip_topic(participant, geometry_msgs_msg_dds__PoseStamped__desc,
                             dds::rosTipTopic("default"));
  const dds::Topic joint_topic(participant, sensor_msgs_msg_dds__JointState__desc,
                               dds::rosJointStateTopic("default"));
  // ROS 2's default QoS on every side, as a plain ROS 2 node has it.
  const dds::Reader<nav_msgs_msg_dds__Path_> path_reader(participant, path_topic, dds::ros2Qos());
  const dds::Reader<geometry_msgs_msg_dds__PoseStamped_> tip_reader(participant, tip_topic, dds::ros2Qos());
  const dds::Writer<sensor_msgs_msg_dds__JointState_> joint_writer(participant, joint_topic, dds::ros2Qos());
  ASSERT_TRUE(joint_writer.waitForReaders(1, std::chrono::seconds(20))) << ccrd.log();

  // The JointState, encoded by Foxglove's writer (SI units: m, rad, 1/m); a
  // subset of the joints, the rest keep the system's actuation.
  const int32_t sec = 1797000000;
  const uint32_t nanosec = 123456789;
  writeFile(dir_ / "joint_state.json",
            "{\"header\":" + headerJson(sec, nanosec) +
                ",\"name\":[\"operative/insertion\",\"supportive/insertion\",\"operative/knob_curvature\"],"
                "\"position\":[0.105,0.038,15.0],\"velocity\":[],\"effort\":[]}");
  const ProgramRun encode =
      runProgram(dir_, {"/usr/bin/node", kWireScript.string(), "encode", "sensor_msgs/JointState",
                        (dir_ / "joint_state.json").string(), (dir_ / "joint_state.bin").string()});
  ASSERT_EQ(encode.status, 0) << encode.err;
  const std::string encoded = readFile(dir_ / "joint_state.bin");
  ASSERT_GT(encoded.size(), 4u);

  // Written as those bytes: a serdata of the writer's type from them.
  {
    // Cyclone interns one sertype per type: a probe topic of the same type
    // yields it from a sample it reads back.
    const dds::Topic probe_topic(participant, sensor_msgs_msg_dds__JointState__desc,
                                 "ccr_test/joint_state_probe");
    const dds::Writer<sensor_msgs_msg_dds__JointState_> probe_writer(participant, probe_topic,
                                                                     dds::ros2Qos());
    const dds::Reader<sensor_msgs_msg_dds__JointState_> probe_reader(participant, probe_topic,
                                                                     dds::ros2Qos());
    sensor_msgs_msg_dds__JointState_ empty{};
    char frame[] = "";
    empty.header_.frame_id_ = frame;
    ASSERT_EQ(probe_writer.write(empty), DDS_RETCODE_OK);
    ddsi_serdata* probe = nullptr;
    dds_sample_info_t info;
    const Clock::time_point until = Clock::now() + seconds(10);
    while (dds_takecdr(probe_reader.handle(), &probe, 1, &info, DDS_ANY_STATE) <= 0 && Clock::now() < until)
      std::this_thread::sleep_for(std::chrono::milliseconds(2));
    ASSERT_NE(probe, nullptr);
    ddsrt_iovec_t iov;
    iov.iov_base = const_cast<char*>(encoded.data());
    iov.iov_len = static_cast<ddsrt_iov_len_t>(encoded.size());
    ddsi_serdata* raw = ddsi_serdata_from_ser_iov(probe->type, SDK_DATA, 1, &iov, encoded.size());
    ddsi_serdata_unref(probe);
    ASSERT_NE(raw, nullptr);
    ASSERT_EQ(dds_writecdr(joint_writer.handle(), raw), DDS_RETCODE_OK);  // takes the reference
  }

  // The library's answer for that actuation (the bridge's first solve is
  // cold, like this one).
  const CaseSpec spec = defaultSystemCase();
  const System system = System::build(spec);
  std::vector<Actuation> q = system.nominalActuation();
  q[0].insertion_mm = 0.105 * 1e3;
  q[1].insertion_mm = 0.038 * 1e3;
  q[0].curvature_per_mm = 15.0 * 1e-3;
  Workspace ws(system);
  ASSERT_TRUE(solve(system, q, spec.solver, ws).converged);
  const Solution expected = extractSolution(system, q, spec.solver, ws, 12);

  const std::vector<uint8_t> path = waitForBytes(path_reader.handle(), seconds(20));
  ASSERT_FALSE(path.empty()) << "no Path; ccrd:\n" << ccrd.log();
  const std::vector<uint8_t> tip = waitForBytes(tip_reader.handle(), seconds(5));
  ASSERT_FALSE(tip.empty());
  writeFile(dir_ / "path.bin", std::string(path.begin(), path.end()));
  writeFile(dir_ / "tip.bin", std::string(tip.begin(), tip.end()));

  // Expected, as ROS 2 has it: metres, x y z w, the JointState's stamp, frame "lab", base to tip.
  std::string poses;
  for (const ShapeSample& s : expected.robots[0].shape)
    poses += (poses.empty() ? "" : ",") + std::string("{\"header\":") + headerJson(sec, nanosec) +
             ",\"pose\":" + rosPoseJson(s.position_mm, s.orientation) + "}";
  writeFile(dir_ / "path.json", "{\"header\":" + headerJson(sec, nanosec) + ",\"poses\":[" + poses + "]}");
  writeFile(dir_ / "tip.json",
            "{\"header\":" + headerJson(sec, nanosec) + ",\"pose\":" +
                rosPoseJson(expected.robots[0].tip.position_mm, expected.robots[0].tip.orientation) + "}");
  const ProgramRun check_path =
      runProgram(dir_, {"/usr/bin/node", kWireScript.string(), "check", "nav_msgs/Path",
                        (dir_ / "path.bin").string(), (dir_ / "path.json").string()});
  EXPECT_EQ(check_path.status, 0) << check_path.err << check_path.out;
  EXPECT_NE(check_path.out.find("\"poses\":12"), std::string::npos) << check_path.out;
  const ProgramRun check_tip =
      runProgram(dir_, {"/usr/bin/node", kWireScript.string(), "check", "geometry_msgs/PoseStamped",
                        (dir_ / "tip.bin").string(), (dir_ / "tip.json").string()});
  EXPECT_EQ(check_tip.status, 0) << check_tip.err << check_tip.out;
}

/// The numbers of `"key":[a,b,...]` in a line of JSON.
std::vector<double> jsonArray(const std::string& json, const std::string& key) {
  std::vector<double> out;
  const size_t at = json.find("\"" + key + "\":[");
  if (at == std::string::npos) return out;
  const char* c = json.c_str() + at + key.size() + 4;
  while (*c && *c != ']') {
    char* end = nullptr;
    out.push_back(std::strtod(c, &end));
    if (end == c) break;
    c = *end == ',' ? end + 1 : end;
  }
  return out;
}

/// Waits until `reader` has matched a writer.
bool waitForWriter(dds_entity_t reader, seconds timeout) {
  const Clock::time_point until = Clock::now() + timeout * (sanitizerBuild() ? 4 : 1);
  while (Clock::now() < until) {
    dds_subscription_matched_status_t status{};
    if (dds_get_subscription_matched_status(reader, &status) == DDS_RETCODE_OK && status.current_count > 0)
      return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  return false;
}

/// The stamp (ns) of the first transform of a TFMessage's CDR bytes: after
/// the encapsulation (4 bytes) and the sequence length (4), Time is int32
/// sec, uint32 nanosec (little-endian, as CDR_LE says).
int64_t firstStampNs(const std::vector<uint8_t>& bytes) {
  if (bytes.size() < 16) return -1;
  int32_t sec;
  uint32_t nanosec;
  std::memcpy(&sec, bytes.data() + 8, 4);
  std::memcpy(&nanosec, bytes.data() + 12, 4);
  return int64_t{sec} * 1'000'000'000 + nanosec;
}

TEST_F(Ros2WireTest, TfTreeAndMarkersDecodeForeignlyAndEveryTipComposesToTheLibrarysTip) {
  std::string why;
  if (!haveNode(&why)) {
    if (std::getenv("CI") != nullptr) FAIL() << why;
    GTEST_SKIP() << why;
  }
  const int domain = 141;
  // The paper pair with outer diameters (one segment left without: drawn at
  // the markers' default width), registered from a case file as "pair".
  CaseSpec spec = defaultSystemCase();
  const double diameters[2][3] = {{2.0, 1.8, 1.6}, {3.2, 3.0, 0.0}};
  for (size_t r = 0; r < spec.robots.size(); ++r)
    for (size_t j = 0; j < spec.robots[r].segments.size() && j < 3; ++j)
      if (diameters[r][j] > 0) spec.robots[r].segments[j].outer_diameter_mm = diameters[r][j];
  writeFile(dir_ / "pair.json", caseToJson(spec));
  writeFile(dir_ / "ccrd.json", R"({"dds": {"frame_id": "lab", "stale_after_ms": 600000, "shape_points": 12,
    "coalesce_us": 500000, "systems": [{"system": "pair", "case_file": ")" +
                                    (dir_ / "pair.json").string() + R"("}]}})");
  Ccrd ccrd(dir_, bridgeArgs(domain, dir_ / "ccrd.json"));
  ASSERT_TRUE(ccrd.ok());

  BridgePeer peer(domain);
  const dds::Participant& participant = peer.participant();
  const dds::Topic tf_topic(participant, tf2_msgs_msg_dds__TFMessage__desc, dds::kRosTfTopic);
  const dds::Topic markers_topic(participant, visualization_msgs_msg_dds__MarkerArray__desc,
                                 dds::rosMarkersTopic("pair"));
  // As a tf2 listener and RViz's marker display ask.
  const dds::Reader<tf2_msgs_msg_dds__TFMessage_> tf_reader(participant, tf_topic, dds::tfQos());
  const dds::Reader<visualization_msgs_msg_dds__MarkerArray_> markers_reader(participant, markers_topic,
                                                                             dds::ros2Qos());
  ASSERT_TRUE(peer.waitForBridge()) << ccrd.log();
  ASSERT_TRUE(waitForWriter(tf_reader.handle(), seconds(20)));
  ASSERT_TRUE(waitForWriter(markers_reader.handle(), seconds(20)));

  const System system = System::build(spec);
  std::vector<Actuation> q = system.nominalActuation();
  q[0].insertion_mm -= 7.5;
  q[0].rotation_rad = 0.4;
  q[0].curvature_per_mm = 0.004;
  q[1].insertion_mm -= 3.0;
  peer.write("operative", q[0], 1);
  peer.write("supportive", q[1], 1);
  ASSERT_TRUE(peer.waitUntil([&] { return !peer.shapes.empty(); }, std::chrono::seconds(20))) << ccrd.log();
  const ShapeCopy shape = peer.shapes.front();
  ASSERT_TRUE(shape.converged);
  for (size_t r = 0; r < 2; ++r)
    ASSERT_EQ(shape.inputs[r].q.insertion_mm, q[r].insertion_mm) << "one solve of both";

  // The library's answer (cold, as the bridge's first solve).
  Workspace ws(system);
  ASSERT_TRUE(solve(system, q, spec.solver, ws).converged);
  const Solution expected = extractSolution(system, q, spec.solver, ws, 12);

  // The dynamic TF of that solve, stamped with its actuation's time.
  std::vector<uint8_t> tf;
  for (const Clock::time_point until = Clock::now() + seconds(10); Clock::now() < until;) {
    std::vector<uint8_t> bytes = waitForBytes(tf_reader.handle(), seconds(5));
    if (bytes.empty() || firstStampNs(bytes) == shape.actuation_ns) {
      tf = std::move(bytes);
      break;
    }
  }
  ASSERT_FALSE(tf.empty()) << "no TFMessage stamped " << shape.actuation_ns;
  writeFile(dir_ / "tf.bin", std::string(tf.begin(), tf.end()));

  // /tf_static to a subscriber that joins now, long after it was written.
  const dds::Participant late(domain);
  const dds::Topic static_topic(late, tf2_msgs_msg_dds__TFMessage__desc, dds::kRosTfStaticTopic);
  const dds::Reader<tf2_msgs_msg_dds__TFMessage_> static_reader(late, static_topic, dds::tfStaticQos());
  const std::vector<uint8_t> tf_static = waitForBytes(static_reader.handle(), seconds(20));
  ASSERT_FALSE(tf_static.empty()) << "the static frames did not reach a late joiner";
  writeFile(dir_ / "tf_static.bin", std::string(tf_static.begin(), tf_static.end()));

  // Foxglove decodes both, byte for byte; the tree's names as documented.
  const int64_t sec = shape.actuation_ns / 1'000'000'000, nanosec = shape.actuation_ns % 1'000'000'000;
  std::string static_expected, dynamic_expected;
  for (size_t r = 0; r < system.robots().size(); ++r) {
    const std::string name = "pair/" + system.robots()[r].name + "/";
    const Robot& robot = system.robots()[r];
    static_expected += std::string(r ? "," : "") + R"({"header":{"frame_id":"lab"},"child_frame_id":")" +
                       name + R"(base","transform":{"translation":{"x":)" + num(robot.base.p.x() * 1e-3) +
                       R"(,"y":)" + num(robot.base.p.y() * 1e-3) + R"(,"z":)" + num(robot.base.p.z() * 1e-3) +
                       "}}}";
    std::string parent = name + "base";
    for (size_t k = 1; k <= robot.segments.size(); ++k) {
      const std::string child = name + "s" + std::to_string(k);
      dynamic_expected += std::string(dynamic_expected.empty() ? "" : ",") + R"({"header":{"stamp":{"sec":)" +
                          std::to_string(sec) + R"(,"nanosec":)" + std::to_string(nanosec) +
                          R"(},"frame_id":")" + parent + R"("},"child_frame_id":")" + child + "\"}";
      parent = child;
    }
    dynamic_expected += R"(,{"header":{"frame_id":")" + parent + R"("},"child_frame_id":")" + name + "tip\"}";
  }
  writeFile(dir_ / "tf_static.json", "{\"transforms\":[" + static_expected + "]}");
  writeFile(dir_ / "tf.json", "{\"transforms\":[" + dynamic_expected + "]}");
  for (const char* which : {"tf_static", "tf"}) {
    const ProgramRun check =
        runProgram(dir_, {"/usr/bin/node", kWireScript.string(), "check", "tf2_msgs/TFMessage",
                          (dir_ / (std::string(which) + ".bin")).string(),
                          (dir_ / (std::string(which) + ".json")).string()});
    EXPECT_EQ(check.status, 0) << which << ": " << check.err << check.out;
  }

  // Every robot's tip, and each segment end, composed through the tree
  // (Foxglove's decoding, the script's quaternion algebra) = the library's.
  for (size_t r = 0; r < system.robots().size(); ++r) {
    const std::string name = "pair/" + system.robots()[r].name + "/";
    const ProgramRun composed =
        runProgram(dir_, {"/usr/bin/node", kWireScript.string(), "tf-compose", "lab", name + "tip",
                          (dir_ / "tf_static.bin").string(), (dir_ / "tf.bin").string()});
    ASSERT_EQ(composed.status, 0) << composed.err;
    const std::vector<double> p = jsonArray(composed.out, "translation");
    const std::vector<double> o = jsonArray(composed.out, "rotation_xyzw");
    ASSERT_EQ(p.size(), 3u) << composed.out;
    ASSERT_EQ(o.size(), 4u) << composed.out;
    const PoseResult& tip = expected.robots[r].tip;
    for (int i = 0; i < 3; ++i) EXPECT_NEAR(p[i] * 1e3, tip.position_mm[i], 1e-6) << name << "tip " << i;
    const Quat got(o[3], o[0], o[1], o[2]);
    EXPECT_LT(got.angularDistance(tip.orientation), 1e-9) << name << "tip";
    EXPECT_NE(composed.out.find("\"hops\":" + std::to_string(system.robots()[r].segments.size() + 2)),
              std::string::npos)
        << composed.out;
  }

  // The markers: a DELETEALL first (this run's first array), then each
  // segment a LINE_STRIP of its diameter, the tips, the coupling points.
  const std::vector<uint8_t> markers = waitForBytes(markers_reader.handle(), seconds(10));
  ASSERT_FALSE(markers.empty());
  writeFile(dir_ / "markers.bin", std::string(markers.begin(), markers.end()));
  std::string entries = R"({"ns":"pair/tube","action":3})";
  int id = 0;
  for (size_t r = 0; r < system.robots().size(); ++r)
    for (size_t j = 0; j < system.robots()[r].segments.size(); ++j, ++id) {
      const double d = diameters[r][j] > 0 ? diameters[r][j] : dds::MarkerBuffers::kDefaultDiameterMm;
      entries += R"(,{"header":{"frame_id":"lab"},"ns":"pair/tube","id":)" + std::to_string(id) +
                 R"(,"type":4,"action":0,"scale":{"x":)" + num(d * 1e-3) + "}}";
    }
  for (size_t r = 0; r < system.robots().size(); ++r) {
    const Vec3& t = expected.robots[r].tip.position_mm;
    entries += R"(,{"ns":"pair/tip","id":)" + std::to_string(r) + R"(,"type":2,"pose":{"position":{"x":)" +
               num(t.x() * 1e-3) + R"(,"y":)" + num(t.y() * 1e-3) + R"(,"z":)" + num(t.z() * 1e-3) + "}}}";
  }
  for (size_t c = 0; c < system.couplings().size(); ++c)
    entries += R"(,{"ns":"pair/coupling","id":)" + std::to_string(c) + R"(,"type":2})";
  writeFile(dir_ / "markers.json", "{\"markers\":[" + entries + "]}");
  const ProgramRun check_markers =
      runProgram(dir_, {"/usr/bin/node", kWireScript.string(), "check", "visualization_msgs/MarkerArray",
                        (dir_ / "markers.bin").string(), (dir_ / "markers.json").string()});
  EXPECT_EQ(check_markers.status, 0) << check_markers.err << check_markers.out;

  // ccr dds-echo decodes the ROS topics too (a late joiner of /tf_static as well).
  const ProgramRun echo_static =
      runProgram(dir_, {CCR_CLI, "dds-echo", "--dds-domain", std::to_string(domain), "--topic", "tf_static",
                        "--count", "1", "--timeout-s", "20"});
  EXPECT_EQ(echo_static.status, 0) << echo_static.err;
  EXPECT_NE(echo_static.out.find(R"("child_frame_id":"pair/supportive/base")"), std::string::npos)
      << echo_static.out;
  // The case states no tracker registration: no tracker frame.
  EXPECT_EQ(echo_static.out.find(R"("child_frame_id":"pair/tracker")"), std::string::npos) << echo_static.out;

  // A stopping ccrd clears what it drew: its last array is one DELETEALL.
  EXPECT_EQ(ccrd.stop(), 0) << ccrd.log();
  bool cleared = false;
  markers_reader.takeEach([&](const visualization_msgs_msg_dds__MarkerArray_& m, const dds_sample_info_t&) {
    cleared = m.markers_._length == 1 && m.markers_._buffer[0].action_ == 3 &&
              std::string(m.markers_._buffer[0].ns_) == "pair/tube";
  });
  EXPECT_TRUE(cleared) << "no DELETEALL when ccrd stopped";
}

TEST_F(Ros2WireTest, ACaseTrackerRegistrationIsTheStaticTrackerFrame) {
  const int domain = 144;
  // Two systems from case files: "reg" states a tracker registration, "bare"
  // none (its tracker would be the identity, which is no known frame).
  CaseSpec with = defaultSystemCase();
  PoseSpec registration;
  registration.position_mm = Vec3(12.5, -7.25, 3.0);
  registration.orientation = Quat(Eigen::AngleAxisd(0.3, Vec3(0.2, -0.5, 0.84).normalized()));
  with.tracker.registration = registration;
  writeFile(dir_ / "reg.json", caseToJson(with));
  writeFile(dir_ / "bare.json", caseToJson(defaultSystemCase()));
  // Distinct driver ids: the two systems have the same robot names.
  writeFile(dir_ / "ccrd.json", R"({"dds": {"frame_id": "lab", "systems": [
    {"system": "reg", "case_file": ")" +
                                    (dir_ / "reg.json").string() +
                                    R"(", "robots": [{"driver_id": "reg_op", "robot": "operative"},
      {"driver_id": "reg_sup", "robot": "supportive"}]},
    {"system": "bare", "case_file": ")" +
                                    (dir_ / "bare.json").string() +
                                    R"(", "robots": [{"driver_id": "bare_op", "robot": "operative"},
      {"driver_id": "bare_sup", "robot": "supportive"}]}]}})");
  Ccrd ccrd(dir_, bridgeArgs(domain, dir_ / "ccrd.json"));
  ASSERT_TRUE(ccrd.ok());

  // A late joiner of /tf_static, as tf2's static listener.
  const dds::Participant participant(domain);
  const dds::Topic static_topic(participant, tf2_msgs_msg_dds__TFMessage__desc, dds::kRosTfStaticTopic);
  const dds::Reader<tf2_msgs_msg_dds__TFMessage_> static_reader(participant, static_topic,
                                                                dds::tfStaticQos());
  std::map<std::string, StaticFrame> frames;
  const Clock::time_point until = Clock::now() + seconds(sanitizerBuild() ? 80 : 20);
  while (frames.empty() && Clock::now() < until) {
    frames = takeStaticFrames(static_reader);
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  ASSERT_FALSE(frames.empty()) << ccrd.log();
  ASSERT_EQ(frames.count("reg/tracker"), 1u) << ccrd.log();
  const StaticFrame& tracker = frames.at("reg/tracker");
  EXPECT_EQ(tracker.parent, "lab");
  EXPECT_LT(poseGap(tracker, registration.position_mm, registration.orientation.normalized()), 1e-9)
      << tracker.position_mm.transpose() << " " << tracker.orientation.coeffs().transpose();
  EXPECT_EQ(frames.count("bare/tracker"), 0u);
  // Both systems' base frames beside it, in the same message.
  for (const char* system : {"reg", "bare"})
    for (const RobotSpec& robot : with.robots) {
      const std::string base = std::string(system) + "/" + robot.name + "/base";
      ASSERT_EQ(frames.count(base), 1u) << base;
      EXPECT_LT(poseGap(frames.at(base), robot.base.position_mm, robot.base.orientation.normalized()), 1e-9)
          << base;
    }
}

TEST_F(Ros2WireTest, ABadFrameIdOrANonRosSystemIdStopsCcrdNamingIt) {
  auto refused = [&](const std::string& config, const std::string& reason) {
    writeFile(dir_ / "ccrd.json", config);
    const ProgramRun run =
        runProgram(dir_, {CCRD_BIN, "--listen", "127.0.0.1:0", "--metrics-listen", "", "--dds",
                          "--dds-domain", "143", "--config", (dir_ / "ccrd.json").string()});
    EXPECT_EQ(run.status, 2) << run.err;
    EXPECT_NE(run.err.find(reason), std::string::npos) << run.err;
  };
  // tf2 refuses a frame id with a leading '/'.
  refused(R"({"dds": {"frame_id": "/world"}})",
          R"(dds.frame_id: "/world" is no ROS frame name (token "" is empty))");
  refused(R"({"dds": {"frame_id": "lab/2nd"}})", R"(token "2nd" starts with a digit)");
  writeFile(dir_ / "pair.json", caseToJson(defaultSystemCase()));
  refused(
      R"({"dds": {"systems": [{"system": "lab-2", "case_file": ")" + (dir_ / "pair.json").string() +
          R"("}]}})",
      R"(cannot register it as "lab-2" (the id has '-', but a ROS name token is letters, digits and '_')");
}

TEST_F(Ros2WireTest, EquallySpacedStationsSitAlongTheShapeAndEndAtTheTip) {
  std::string why;
  if (!haveNode(&why)) {
    if (std::getenv("CI") != nullptr) FAIL() << why;
    GTEST_SKIP() << why;
  }
  const int domain = 142;
  const int stations = 5;
  writeFile(dir_ / "ccrd.json",
            R"({"dds": {"stale_after_ms": 600000, "coalesce_us": 500000, "tf_stations": )" +
                std::to_string(stations) + "}}");
  Ccrd ccrd(dir_, bridgeArgs(domain, dir_ / "ccrd.json"));
  ASSERT_TRUE(ccrd.ok());
  BridgePeer peer(domain);
  const dds::Participant& participant = peer.participant();
  const dds::Topic tf_topic(participant, tf2_msgs_msg_dds__TFMessage__desc, dds::kRosTfTopic);
  const dds::Reader<tf2_msgs_msg_dds__TFMessage_> tf_reader(participant, tf_topic, dds::tfQos());
  const dds::Topic static_topic(participant, tf2_msgs_msg_dds__TFMessage__desc, dds::kRosTfStaticTopic);
  const dds::Reader<tf2_msgs_msg_dds__TFMessage_> static_reader(participant, static_topic,
                                                                dds::tfStaticQos());
  ASSERT_TRUE(peer.waitForBridge()) << ccrd.log();
  ASSERT_TRUE(waitForWriter(tf_reader.handle(), seconds(20)));

  const CaseSpec spec = defaultSystemCase();
  const System system = System::build(spec);
  std::vector<Actuation> q = system.nominalActuation();
  q[0].insertion_mm -= 4.0;
  q[0].rotation_rad = -0.3;
  peer.write(system.robots()[0].name, q[0], 1);
  peer.write(system.robots()[1].name, q[1], 1);
  ASSERT_TRUE(peer.waitUntil([&] { return !peer.shapes.empty(); }, std::chrono::seconds(20))) << ccrd.log();
  const ShapeCopy shape = peer.shapes.front();
  ASSERT_TRUE(shape.converged);
  std::vector<uint8_t> tf;
  for (const Clock::time_point until = Clock::now() + seconds(10); Clock::now() < until;) {
    std::vector<uint8_t> bytes = waitForBytes(tf_reader.handle(), seconds(5));
    if (bytes.empty() || firstStampNs(bytes) == shape.actuation_ns) {
      tf = std::move(bytes);
      break;
    }
  }
  ASSERT_FALSE(tf.empty());
  const std::vector<uint8_t> tf_static = waitForBytes(static_reader.handle(), seconds(20));
  ASSERT_FALSE(tf_static.empty());
  writeFile(dir_ / "tf.bin", std::string(tf.begin(), tf.end()));
  writeFile(dir_ / "tf_static.bin", std::string(tf_static.begin(), tf_static.end()));

  // The library's shape at stations + 1 equally spaced points, base to tip:
  // station k is sample k, composed through the tree.
  Workspace ws(system);
  ASSERT_TRUE(solve(system, q, spec.solver, ws).converged);
  const Solution expected = extractSolution(system, q, spec.solver, ws, stations + 1);
  for (size_t r = 0; r < system.robots().size(); ++r) {
    const std::string name = "default/" + system.robots()[r].name + "/";
    for (int k = 1; k <= stations + 1; ++k) {
      const std::string frame = k <= stations ? name + "s" + std::to_string(k) : name + "tip";
      const ProgramRun composed =
          runProgram(dir_, {"/usr/bin/node", kWireScript.string(), "tf-compose", "world", frame,
                            (dir_ / "tf_static.bin").string(), (dir_ / "tf.bin").string()});
      ASSERT_EQ(composed.status, 0) << composed.err;
      const std::vector<double> p = jsonArray(composed.out, "translation");
      ASSERT_EQ(p.size(), 3u) << composed.out;
      const Vec3& at = k <= stations ? expected.robots[r].shape[static_cast<size_t>(k)].position_mm
                                     : expected.robots[r].tip.position_mm;
      for (int i = 0; i < 3; ++i) EXPECT_NEAR(p[i] * 1e3, at[i], 1e-6) << frame << " " << i;
      EXPECT_NE(composed.out.find("\"hops\":" + std::to_string(k + 1)), std::string::npos) << composed.out;
    }
  }
}

}  // namespace
}  // namespace ccr::test
