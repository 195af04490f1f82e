// ROS 2 on the wire: the bytes ccrd puts on rt/ccr/<system>/<robot>/path and
// rt/ccr/<system>/tip_pose, and what it takes from rt/ccr/<system>/joint_states,
// checked against an encoder/decoder that is not ours (Foxglove's
// rosmsg2-serialization under Debian's node: tests/dds/ros2/ros2_wire.js). The
// JointState comes in as that encoder's bytes, written raw; the test's
// readers and writers use the types without type information (idlc -t), as
// rmw_cyclonedds does. Domains 140-149 are this file's.
#include <dds/ddsi/ddsi_serdata.h>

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

}  // namespace
}  // namespace ccr::test
