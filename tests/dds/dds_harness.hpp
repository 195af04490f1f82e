// Harness of the DDS bridge tests: a real ccrd with --dds, the real sim
// tools, and this test process as one more Cyclone participant, all pinned to
// the loopback interface by CYCLONEDDS_URI (deploy/cyclonedds-loopback.xml,
// set by ctest). Every test has its own DDS domain id, so tests running in
// parallel never hear each other.
#pragma once

#include <gtest/gtest.h>

#include <algorithm>
#include <functional>
#include <map>
#include <mutex>

#include "../integration/server_harness.hpp"
#include "ccr_dds/dds_convert.hpp"
#include "ccr_dds/dds_topics.hpp"

namespace ccr::test {

/// Loopback only, also when the binary is run by hand without ctest's
/// CYCLONEDDS_URI (a given one is kept): Cyclone would otherwise pick the
/// host's other interface and multicast on it.
inline const bool kLoopbackPinned = [] {
  ::setenv("CYCLONEDDS_URI", "file://" CCR_SOURCE_DIR "/deploy/cyclonedds-loopback.xml", 0);
  return true;
}();

/// What the tests keep of a SolvedShape.
struct ShapeCopy {
  uint64_t sequence = 0;
  bool converged = false;
  bool warm_started = false;
  int64_t actuation_ns = 0, published_ns = 0, received_ns = 0;
  std::vector<dds::InputRecord> inputs;
  std::vector<PoseResult> tips;
  std::vector<std::vector<Vec3>> shape;
};

struct StatusCopy {
  ccr_BridgeState state = ccr_NO_INPUT;
  uint64_t received = 0, rejected = 0, unknown_ids = 0, solved = 0, superseded = 0, consumed = 0,
           published = 0, not_converged = 0, tracker_dropouts = 0, tracker_unmatched = 0,
           errors_published = 0;
  std::string last_problem;
  int64_t received_ns = 0;
};

struct ErrorCopy {
  double position_error_mm = 0, orientation_error_deg = 0;
  int64_t tracker_ns = 0, received_ns = 0;
};

/// The test's own participant: writes actuation, reads shapes, states, errors.
class BridgePeer {
 public:
  explicit BridgePeer(int domain)
      : participant_(static_cast<dds_domainid_t>(domain)),
        actuator_topic_(participant_, ccr_ActuatorState_desc, dds::kActuatorTopic),
        shape_topic_(participant_, ccr_SolvedShape_desc, dds::kShapeTopic),
        status_topic_(participant_, ccr_BridgeStatus_desc, dds::kStatusTopic),
        error_topic_(participant_, ccr_ModelError_desc, dds::kErrorTopic),
        actuator_writer_(participant_, actuator_topic_, dds::actuatorQos()),
        shape_reader_(participant_, shape_topic_, dds::Qos(dds::shapeQos()).keepLast(64)),
        status_reader_(participant_, status_topic_, dds::Qos(dds::statusQos()).keepLast(64)),
        error_reader_(participant_, error_topic_, dds::Qos(dds::errorQos()).keepLast(64)) {}

  const dds::Participant& participant() const { return participant_; }

  void write(const std::string& robot_id, const Actuation& q, uint64_t sequence) {
    ccr_ActuatorState s{};
    s.robot_id = const_cast<char*>(robot_id.c_str());
    s.insertion_mm = q.insertion_mm;
    s.rotation_rad = q.rotation_rad;
    s.curvature_per_mm = q.curvature_per_mm;
    s.sequence_number = sequence;
    s.source_timestamp_ns = dds::nowNs();
    ASSERT_EQ(actuator_writer_.write(s), DDS_RETCODE_OK);
  }
  /// Until ccrd's reader has matched our writer (discovery takes ~0.3 s).
  bool waitForBridge(std::chrono::milliseconds timeout = std::chrono::seconds(20)) {
    return actuator_writer_.waitForReaders(1, timeout);
  }

  /// Takes whatever arrived into the copies below.
  void poll() {
    const int64_t now = dds::nowNs();
    shape_reader_.takeEach(
        [&](const ccr_SolvedShape& s, const dds_sample_info_t&) {
          ShapeCopy c;
          c.sequence = s.sequence_number;
          c.converged = s.converged;
          c.warm_started = s.warm_started;
          c.actuation_ns = s.actuation_timestamp_ns;
          c.published_ns = s.published_ns;
          c.received_ns = now;
          for (uint32_t r = 0; r < s.robots._length; ++r) {
            const ccr_RobotShape& rs = s.robots._buffer[r];
            c.inputs.push_back({{rs.input.insertion_mm, rs.input.rotation_rad, rs.input.curvature_per_mm},
                                rs.input.source_timestamp_ns,
                                rs.input.sequence_number});
            PoseResult tip;
            tip.position_mm = Vec3(rs.tip.position_mm[0], rs.tip.position_mm[1], rs.tip.position_mm[2]);
            tip.orientation = Quat(rs.tip.orientation_wxyz[0], rs.tip.orientation_wxyz[1],
                                   rs.tip.orientation_wxyz[2], rs.tip.orientation_wxyz[3]);
            c.tips.push_back(tip);
            std::vector<Vec3> points;
            for (uint32_t k = 0; k < rs.shape._length; ++k)
              points.emplace_back(rs.shape._buffer[k].position_mm[0], rs.shape._buffer[k].position_mm[1],
                                  rs.shape._buffer[k].position_mm[2]);
            c.shape.push_back(std::move(points));
          }
          shapes.push_back(std::move(c));
        },
        1 << 20);
    status_reader_.takeEach(
        [&](const ccr_BridgeStatus& s, const dds_sample_info_t&) {
          StatusCopy c;
          c.state = s.state;
          c.received = s.received;
          c.rejected = s.rejected;
          c.unknown_ids = s.unknown_ids;
          c.solved = s.solved;
          c.superseded = s.superseded;
          c.consumed = s.consumed;
          c.published = s.published;
          c.not_converged = s.not_converged;
          c.tracker_dropouts = s.tracker_dropouts;
          c.tracker_unmatched = s.tracker_unmatched;
          c.errors_published = s.errors_published;
          c.last_problem = s.last_problem ? s.last_problem : "";
          c.received_ns = now;
          statuses.push_back(c);
        },
        1 << 20);
    error_reader_.takeEach(
        [&](const ccr_ModelError& e, const dds_sample_info_t&) {
          errors.push_back({e.position_error_mm, e.orientation_error_deg, e.tracker_timestamp_ns, now});
        },
        1 << 20);
  }

  /// Polls until pred() holds, or the timeout (stretched in the sanitizer build).
  bool waitUntil(const std::function<bool()>& pred, std::chrono::milliseconds timeout) {
    const Clock::time_point until =
        Clock::now() +
        std::chrono::milliseconds(static_cast<long>(timeout.count() * (sanitizerBuild() ? 4 : 1)));
    while (true) {
      poll();
      if (pred()) return true;
      if (Clock::now() >= until) return false;
      std::this_thread::sleep_for(std::chrono::milliseconds(2));
    }
  }
  /// Polls for this long, whatever comes.
  void collectFor(std::chrono::milliseconds span) {
    const Clock::time_point until = Clock::now() + span;
    while (Clock::now() < until) {
      poll();
      std::this_thread::sleep_for(std::chrono::milliseconds(2));
    }
  }

  const StatusCopy* lastStatus() const { return statuses.empty() ? nullptr : &statuses.back(); }
  bool lastStateIs(ccr_BridgeState state) const {
    return !statuses.empty() && statuses.back().state == state;
  }

  std::vector<ShapeCopy> shapes;
  std::vector<StatusCopy> statuses;
  std::vector<ErrorCopy> errors;

 private:
  dds::Participant participant_;
  dds::Topic actuator_topic_, shape_topic_, status_topic_, error_topic_;
  dds::Writer<ccr_ActuatorState> actuator_writer_;
  dds::Reader<ccr_SolvedShape> shape_reader_;
  dds::Reader<ccr_BridgeStatus> status_reader_;
  dds::Reader<ccr_ModelError> error_reader_;
};

/// One static frame of /tf_static, back in ccr's units (mm; w, x, y, z).
struct StaticFrame {
  std::string parent;
  Vec3 position_mm = Vec3::Zero();
  Quat orientation = Quat::Identity();
};

/// The frames (by child frame id) of the newest /tf_static sample `reader`
/// holds, taken; empty if it holds none.
inline std::map<std::string, StaticFrame> takeStaticFrames(
    const dds::Reader<tf2_msgs_msg_dds__TFMessage_>& reader) {
  std::map<std::string, StaticFrame> out;
  reader.takeEach([&](const tf2_msgs_msg_dds__TFMessage_& msg, const dds_sample_info_t&) {
    out.clear();
    for (uint32_t k = 0; k < msg.transforms_._length; ++k) {
      const geometry_msgs_msg_dds__TransformStamped_& t = msg.transforms_._buffer[k];
      const auto& p = t.transform_.translation_;
      const auto& q = t.transform_.rotation_;
      out[t.child_frame_id_] = {t.header_.frame_id_, Vec3(p.x_, p.y_, p.z_) * 1e3,
                                Quat(q.w_, q.x_, q.y_, q.z_)};
    }
  });
  return out;
}

/// Distance between two poses as the tests bound it: the larger of the
/// position difference (mm) and the quaternions' component difference (a
/// quaternion and its negative being one rotation).
inline double poseGap(const StaticFrame& frame, const Vec3& position_mm, const Quat& orientation) {
  const Eigen::Vector4d a = frame.orientation.coeffs(), b = orientation.coeffs();
  const double q = std::min((a - b).cwiseAbs().maxCoeff(), (a + b).cwiseAbs().maxCoeff());
  return std::max((frame.position_mm - position_mm).cwiseAbs().maxCoeff(), q);
}

/// ccrd with the bridge on `domain`, plus a config file if given.
inline std::vector<std::string> bridgeArgs(int domain, const fs::path& config = {}) {
  std::vector<std::string> args = {"--dds", "--dds-domain", std::to_string(domain)};
  if (!config.empty()) {
    args.push_back("--config");
    args.push_back(config.string());
  }
  return args;
}

inline std::vector<std::string> driverArgs(int domain, double rate_hz, double duration_s) {
  return {CCR_SIM_DRIVER,          "--dds-domain", std::to_string(domain),    "--rate-hz",
          std::to_string(rate_hz), "--duration-s", std::to_string(duration_s)};
}

/// The paper pair, as ccrd's built-in default system is.
inline CaseSpec defaultSystemCase() { return loadCaseFile(dataFile("paper-supportive.json")); }

}  // namespace ccr::test
