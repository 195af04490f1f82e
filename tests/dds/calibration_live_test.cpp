// Recording and calibration from the live bridge, as processes: a real ccrd
// --dds (--record), ccr record, the real ccr-sim-driver and ccr-sim-tracker,
// on loopback only. Domains 161-169 are this file's, one per test.
#include <google/protobuf/struct.pb.h>
#include <google/protobuf/util/json_util.h>

#include "ccr/case_io.hpp"
#include "ccr/recording.hpp"
#include "ccr_client.hpp"
#include "dds_harness.hpp"

namespace ccr::test {
namespace {

using std::chrono::seconds;

class CalibrationLiveTest : public ServerTest {};

/// One line of the recording format, as a test reads it.
struct RecordedLine {
  double time_s = 0;
  std::vector<Actuation> actuation;
  std::string robot;
  Vec3 position_mm = Vec3::Zero();
  bool has_orientation = false;
  Quat orientation = Quat::Identity();
};

std::vector<RecordedLine> readRecording(const fs::path& path) {
  std::vector<RecordedLine> out;
  std::istringstream lines(readFile(path));
  for (std::string text; std::getline(lines, text);) {
    google::protobuf::Struct line;
    EXPECT_TRUE(google::protobuf::util::JsonStringToMessage(text, &line).ok()) << text;
    const auto& f = line.fields();
    RecordedLine r;
    r.time_s = f.at("time_s").number_value();
    for (const auto& q : f.at("actuation").list_value().values()) {
      const auto& a = q.struct_value().fields();
      r.actuation.push_back({a.at("insertion_mm").number_value(), a.at("rotation_rad").number_value(),
                             a.at("curvature_per_mm").number_value()});
    }
    const auto& tracked = f.at("tracked").list_value().values();
    EXPECT_EQ(tracked.size(), 1) << text;
    const auto& t = tracked.at(0).struct_value().fields();
    r.robot = t.at("robot").string_value();
    const auto& p = t.at("position_mm").list_value().values();
    r.position_mm = Vec3(p.at(0).number_value(), p.at(1).number_value(), p.at(2).number_value());
    if (t.count("orientation_wxyz")) {
      const auto& o = t.at("orientation_wxyz").list_value().values();
      r.has_orientation = true;
      r.orientation = Quat(o.at(0).number_value(), o.at(1).number_value(), o.at(2).number_value(),
                           o.at(3).number_value());
    }
    out.push_back(r);
  }
  return out;
}

/// The sensor (at `on_tip_mm` in the tip frame of robot `robot`) where the
/// library puts it for each recorded actuation, in order and warm from the
/// previous one as the bridge solves; the distance to the recorded position.
std::vector<double> modelDistances(const std::vector<RecordedLine>& recording, int robot,
                                   const Vec3& on_tip_mm) {
  const CaseSpec spec = defaultSystemCase();
  const System system = System::build(spec);
  Workspace ws(system);
  SolverState warm;
  std::vector<double> distances;
  for (const RecordedLine& line : recording) {
    SolveSummary s = solve(system, line.actuation, spec.solver, ws, warm.valid() ? &warm : nullptr);
    if (!s.converged) s = solve(system, line.actuation, spec.solver, ws, nullptr);
    if (!s.converged) continue;
    ws.saveState(warm);
    const PoseResult tip = tipPose(system, ws, robot);
    distances.push_back(
        (tip.orientation.toRotationMatrix() * on_tip_mm + tip.position_mm - line.position_mm).norm());
  }
  return distances;
}

double median(std::vector<double> v) {
  if (v.empty()) return NAN;
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}

TEST_F(CalibrationLiveTest, CcrdRecordAndCcrRecordWriteTheMatchedSamples) {
  const int domain = 161;
  writeFile(dir_ / "ccrd.json", R"({"dds": {"systems": [{"system": "default",
      "sensors": [{"sensor_id": "aurora-1", "robot": "operative", "position_mm": [0, 0, 2]}]}]}})");
  std::vector<std::string> args = bridgeArgs(domain, dir_ / "ccrd.json");
  args.insert(args.end(), {"--record", (dir_ / "ccrd.jsonl").string(), "--record-max", "100"});
  Ccrd ccrd(dir_, args);
  ASSERT_TRUE(ccrd.ok());
  BridgePeer peer(domain);
  Process driver(driverArgs(domain, 100, 0), dir_ / "driver.out", dir_ / "driver.err");
  ASSERT_TRUE(peer.waitUntil([&] { return peer.shapes.size() >= 5; }, seconds(20))) << ccrd.log();
  // The tool records beside ccrd, from the same topics.
  Process record(
      {CCR_CLI, "record", "--dds-domain", std::to_string(domain), "--sensors", "aurora-1=operative", "--out",
       (dir_ / "tool.jsonl").string(), "--duration-s", sanitizerBuild() ? "8" : "4"},
      dir_ / "record.out", dir_ / "record.err");
  // No noise and no perturbation: the tracked pose is the model's sensor.
  Process tracker(
      {CCR_SIM_TRACKER, "--dds-domain", std::to_string(domain), "--sensor-id", "aurora-1", "--robot",
       "operative", "--sensor-position-mm", "0,0,2", "--perturb-mm", "0,0,0", "--noise-mm", "0",
       "--noise-deg", "0", "--rate-hz", "40", "--duration-s", sanitizerBuild() ? "5" : "2.5"},
      dir_ / "tracker.out", dir_ / "tracker.err");
  ASSERT_TRUE(peer.waitUntil([&] { return !tracker.running(); }, seconds(60)));
  ASSERT_EQ(record.wait(seconds(60)), 0) << readFile(dir_ / "record.err");
  peer.collectFor(std::chrono::milliseconds(300));
  ASSERT_GE(peer.errors.size(), 40u) << ccrd.log();

  for (const char* file : {"ccrd.jsonl", "tool.jsonl"}) {
    SCOPED_TRACE(file);
    const std::vector<RecordedLine> recording = readRecording(dir_ / file);
    ASSERT_GE(recording.size(), 40u);
    // What ccr calibrate reads.
    EXPECT_EQ(loadRecordingFile((dir_ / file).string(), defaultSystemCase()).samples.size(),
              recording.size());
    for (size_t k = 0; k < recording.size(); ++k) {
      EXPECT_EQ(recording[k].actuation.size(), 2u);
      EXPECT_EQ(recording[k].robot, "operative");
      EXPECT_TRUE(recording[k].has_orientation);
      if (k > 0) {
        EXPECT_GE(recording[k].time_s, recording[k - 1].time_s);
      }
    }
    // The actuation recorded with each pose is the one the tracker measured:
    // the library's sensor at it is the tracked position.
    const std::vector<double> d = modelDistances(recording, 0, Vec3(0, 0, 2));
    ASSERT_GE(d.size(), recording.size() - 2);
    EXPECT_LT(median(d), 0.01);
  }
  // Every sample ccrd matched went to the file; it published as many errors.
  EXPECT_EQ(readRecording(dir_ / "ccrd.jsonl").size(), peer.errors.size());
}

TEST_F(CalibrationLiveTest, RecordFlagsAreChecked) {
  for (const std::vector<std::string>& bad :
       {std::vector<std::string>{"--record", (dir_ / "r.jsonl").string()},
        std::vector<std::string>{"--dds", "--record-max", "0"},
        std::vector<std::string>{"--dds", "--record", (dir_ / "r.jsonl").string(), "--record-system", "nope"},
        std::vector<std::string>{"--dds", "--record", (dir_ / "no-such-dir" / "r.jsonl").string()}}) {
    std::vector<std::string> argv = {CCRD_BIN, "--listen", "127.0.0.1:0"};
    argv.insert(argv.end(), bad.begin(), bad.end());
    Process ccrd(argv, dir_ / "bad.out", dir_ / "bad.err");
    EXPECT_EQ(ccrd.wait(seconds(30)), 2) << bad[bad.size() - 2] << ": " << readFile(dir_ / "bad.err");
    EXPECT_NE(readFile(dir_ / "bad.err").find("--record"), std::string::npos) << readFile(dir_ / "bad.err");
  }
}

/// A trajectory for the sim driver that moves every input of both robots
/// (insertion, rotation, knob), each at its own period, for `seconds`.
std::string richTrajectory(double seconds) {
  std::ostringstream out;
  out << "# t_s,robot,insertion_mm,rotation_rad,curvature_per_mm\n";
  for (double t = 0.0; t <= seconds; t += 0.25) {
    out << t << ",operative," << 100.0 + 8.0 * std::sin(2 * M_PI * t / 3.1) << ","
        << 0.3 * std::sin(2 * M_PI * t / 4.3) << "," << 0.018 + 0.008 * std::sin(2 * M_PI * t / 2.3) << "\n";
    out << t << ",supportive," << 40.0 + 4.0 * std::sin(2 * M_PI * t / 3.7) << ","
        << 0.2 * std::sin(2 * M_PI * t / 5.1) << "," << -0.018 + 0.006 * std::sin(2 * M_PI * t / 2.9) << "\n";
  }
  return out.str();
}

TEST_F(CalibrationLiveTest, CalibrateWithApplyOverTheLiveLoopBringsTheErrorDownToTheNoise) {
  const int domain = 162;
  // The robot as it is: the operative catheter's knob gives 85 % of the
  // curvature it reads (tendon friction), the tracker is mounted 10 mm and
  // 5 degrees off the world frame.
  CaseSpec truth = defaultSystemCase();
  truth.robots[0].knob_gain = 0.85;
  PoseSpec registration;
  registration.position_mm = Vec3(6.0, -8.0, 0.0);
  registration.orientation = Quat(Eigen::AngleAxisd(5.0 * M_PI / 180.0, Vec3(0.6, 0.0, 0.8)));
  truth.tracker.registration = registration;
  SensorMountSpec mount;
  mount.robot = "operative";
  mount.on_tip.position_mm = Vec3(0, 0, 2);
  truth.tracker.sensors.push_back(mount);
  writeFile(dir_ / "truth.json", caseToJson(truth, true));
  writeFile(dir_ / "trajectory.csv", richTrajectory(600.0));
  writeFile(dir_ / "ccrd.json", R"({"dds": {"systems": [{"system": "default",
      "sensors": [{"sensor_id": "aurora-1", "robot": "operative", "position_mm": [0, 0, 2]}]}]}})");
  std::vector<std::string> args = bridgeArgs(domain, dir_ / "ccrd.json");
  args.insert(args.end(), {"--record-max", "300"});
  Ccrd ccrd(dir_, args);
  ASSERT_TRUE(ccrd.ok());
  BridgePeer peer(domain);
  std::vector<std::string> driver_args = driverArgs(domain, 100, 0);
  driver_args.insert(driver_args.end(), {"--trajectory", (dir_ / "trajectory.csv").string()});
  Process driver(driver_args, dir_ / "driver.out", dir_ / "driver.err");
  ASSERT_TRUE(peer.waitUntil([&] { return peer.shapes.size() >= 5; }, seconds(20))) << ccrd.log();
  Process tracker({CCR_SIM_TRACKER, "--dds-domain", std::to_string(domain), "--sensor-id", "aurora-1",
                   "--robot", "operative", "--true-case", (dir_ / "truth.json").string(), "--noise", "aurora",
                   "--rate-hz", "50", "--duration-s", "0"},
                  dir_ / "tracker.out", dir_ / "tracker.err");
  // Samples over two periods of every input.
  ASSERT_TRUE(peer.waitUntil([&] { return peer.errors.size() >= 300; }, seconds(120)))
      << ccrd.log() << readFile(dir_ / "tracker.err");
  std::vector<double> before;
  for (const ErrorCopy& e : peer.errors) before.push_back(e.position_error_mm);
  const double median_before = median(before);
  EXPECT_GT(median_before, 3.0) << "the truth should be far from the nominal model";

  Client client(ccrd.clientOptions());
  v1::CalibrateRequest request;
  request.set_system_id("default");
  for (const char* p : {"tracker", "operative.knob_gain"}) request.add_fit(p);
  request.set_apply(true);
  v1::CalibrateResult result;
  // A call stopped before its end (here its deadline) registers nothing.
  const grpc::Status stopped = client.calibrate(request, &result, nullptr, std::chrono::milliseconds(1));
  EXPECT_FALSE(stopped.ok());
  v1::ListSystemsResponse unchanged;
  ASSERT_TRUE(client.listSystems(&unchanged).ok());
  EXPECT_EQ(unchanged.systems(0).version(), 1) << stopped.error_message();
  result.Clear();
  long long progress = 0;
  const grpc::Status status = client.calibrate(
      request, &result, [&](long long, double) { ++progress; }, std::chrono::minutes(10));
  ASSERT_TRUE(status.ok()) << status.error_message() << ccrd.log();
  EXPECT_GE(progress, 1);
  EXPECT_TRUE(result.applied());
  EXPECT_EQ(result.version(), 2);
  EXPECT_EQ(result.samples(), 300);
  // The knob's gain is found: within 3 standard errors of its truth.
  google::protobuf::Struct report;
  ASSERT_TRUE(google::protobuf::util::JsonStringToMessage(result.report_json(), &report).ok());
  bool found = false;
  for (const auto& value : report.fields().at("parameters").list_value().values()) {
    const auto& p = value.struct_value().fields();
    if (p.at("name").string_value() != "operative.knob_gain") continue;
    found = true;
    EXPECT_TRUE(p.at("identified").bool_value());
    EXPECT_NEAR(p.at("fitted").number_value(), 0.85, 3 * p.at("std_error").number_value())
        << result.report_json();
  }
  EXPECT_TRUE(found) << result.report_json();
  v1::ListSystemsResponse systems;
  ASSERT_TRUE(client.listSystems(&systems).ok()) << ccrd.log();
  ASSERT_EQ(systems.systems(0).id(), "default");
  EXPECT_EQ(systems.systems(0).version(), 2);
  EXPECT_EQ(systems.systems(0).hash(), result.system_hash());

  // The bridge goes on with the calibrated system: its errors come down to
  // the tracker's noise (0.48 mm RMS).
  peer.poll();
  peer.errors.clear();
  ASSERT_TRUE(peer.waitUntil([&] { return peer.errors.size() >= 150; }, seconds(60))) << ccrd.log();
  std::vector<double> after;
  for (size_t k = 50; k < peer.errors.size(); ++k) after.push_back(peer.errors[k].position_error_mm);
  const double median_after = median(after);
  EXPECT_LT(median_after, 1.5 * 0.48)
      << "before: " << median_before << " mm; report: " << result.report_json();
  EXPECT_NE(ccrd.log().find("now version 2"), std::string::npos) << ccrd.log();
  // The CLI fits again without apply: the case file it writes loads, the
  // version stays.
  Process cli({CCR_CLI, "--server", ccrd.target(), "calibrate", "default", "--fit", "tracker", "--out",
               (dir_ / "calibrated.json").string()},
              dir_ / "cli.out", dir_ / "cli.err");
  ASSERT_EQ(cli.wait(seconds(300)), 0) << readFile(dir_ / "cli.err");
  EXPECT_NE(readFile(dir_ / "cli.out").find("\"applied\": false, \"version\": 2"), std::string::npos)
      << readFile(dir_ / "cli.out");
  const CaseSpec written = loadCaseFile((dir_ / "calibrated.json").string());
  EXPECT_TRUE(written.tracker.registration.has_value());
  EXPECT_NEAR(written.robots[0].knob_gain, 0.85, 0.05);
  std::cerr << "median position error: nominal " << median_before << " mm, calibrated " << median_after
            << " mm\n";
}

TEST_F(CalibrationLiveTest, AnAppliedCalibrationRepublishesTheStaticTfAndRedrawsTheMarkers) {
  const int domain = 164;
  // The case states a tracker registration 10 mm and some degrees from the
  // tracker's true one: the fit moves it, and the bridge's /tf_static with it.
  CaseSpec nominal = defaultSystemCase();
  PoseSpec stated;
  stated.position_mm = Vec3(-2.0, 1.0, 1.5);
  stated.orientation = Quat(Eigen::AngleAxisd(2.0 * M_PI / 180.0, Vec3(0.0, 1.0, 0.0)));
  nominal.tracker.registration = stated;
  SensorMountSpec mount;
  mount.robot = "operative";
  mount.on_tip.position_mm = Vec3(0, 0, 2);
  nominal.tracker.sensors.push_back(mount);
  CaseSpec truth = nominal;
  PoseSpec registration;
  registration.position_mm = Vec3(6.0, -8.0, 0.0);
  registration.orientation = Quat(Eigen::AngleAxisd(5.0 * M_PI / 180.0, Vec3(0.6, 0.0, 0.8)));
  truth.tracker.registration = registration;
  writeFile(dir_ / "pair.json", caseToJson(nominal, true));
  writeFile(dir_ / "truth.json", caseToJson(truth, true));
  writeFile(dir_ / "trajectory.csv", richTrajectory(600.0));
  writeFile(dir_ / "ccrd.json", R"({"dds": {"systems": [{"system": "pair", "case_file": ")" +
                                    (dir_ / "pair.json").string() + R"(",
      "sensors": [{"sensor_id": "aurora-1", "robot": "operative", "position_mm": [0, 0, 2]}]}]}})");
  std::vector<std::string> args = bridgeArgs(domain, dir_ / "ccrd.json");
  args.insert(args.end(), {"--record-max", "80"});
  Ccrd ccrd(dir_, args);
  ASSERT_TRUE(ccrd.ok());
  BridgePeer peer(domain);
  const dds::Participant& participant = peer.participant();
  const dds::Topic static_topic(participant, tf2_msgs_msg_dds__TFMessage__desc, dds::kRosTfStaticTopic);
  const dds::Reader<tf2_msgs_msg_dds__TFMessage_> static_reader(participant, static_topic,
                                                                dds::tfStaticQos());
  const dds::Topic markers_topic(participant, visualization_msgs_msg_dds__MarkerArray__desc,
                                 dds::rosMarkersTopic("pair"));
  // Every array kept (deep enough for the whole test): their order is checked.
  const dds::Reader<visualization_msgs_msg_dds__MarkerArray_> markers_reader(
      participant, markers_topic, dds::Qos().reliable().keepLast(1 << 20).volatileDurability().xcdr1());
  ASSERT_TRUE(peer.waitForBridge()) << ccrd.log();
  // The markers' first actions of each array: 'D' a DELETEALL alone, 'F' a
  // DELETEALL then markers, 'A' markers only.
  std::string arrays;
  auto takeMarkers = [&] {
    markers_reader.takeEach(
        [&](const visualization_msgs_msg_dds__MarkerArray_& m, const dds_sample_info_t&) {
          const bool clears = m.markers_._length > 0 && m.markers_._buffer[0].action_ == 3 &&
                              std::string(m.markers_._buffer[0].ns_) == "pair/tube";
          arrays += clears ? (m.markers_._length == 1 ? 'D' : 'F') : 'A';
        },
        1 << 20);
  };
  auto waitForTracker = [&](const PoseSpec& expected, std::map<std::string, StaticFrame>* frames) {
    return peer.waitUntil(
        [&] {
          std::map<std::string, StaticFrame> now = takeStaticFrames(static_reader);
          if (now.count("pair/tracker") &&
              poseGap(now.at("pair/tracker"), expected.position_mm, expected.orientation.normalized()) < 1e-9)
            *frames = std::move(now);
          return !frames->empty();
        },
        seconds(30));
  };
  std::map<std::string, StaticFrame> before;
  ASSERT_TRUE(waitForTracker(stated, &before)) << "no world -> pair/tracker at the stated registration";
  EXPECT_EQ(before.at("pair/tracker").parent, "world");

  std::vector<std::string> driver_args = driverArgs(domain, 100, 0);
  driver_args.insert(driver_args.end(), {"--trajectory", (dir_ / "trajectory.csv").string()});
  Process driver(driver_args, dir_ / "driver.out", dir_ / "driver.err");
  Process tracker({CCR_SIM_TRACKER, "--dds-domain", std::to_string(domain), "--sensor-id", "aurora-1",
                   "--robot", "operative", "--true-case", (dir_ / "truth.json").string(), "--noise", "aurora",
                   "--rate-hz", "50", "--duration-s", "0"},
                  dir_ / "tracker.out", dir_ / "tracker.err");
  ASSERT_TRUE(peer.waitUntil([&] { return peer.errors.size() >= 80; }, seconds(120)))
      << ccrd.log() << readFile(dir_ / "tracker.err");
  takeMarkers();
  ASSERT_FALSE(arrays.empty());
  EXPECT_EQ(arrays[0], 'F') << "the run's first array clears the display";
  EXPECT_EQ(arrays.find('D'), std::string::npos) << arrays;
  const size_t drawn_before = arrays.size();

  Client client(ccrd.clientOptions());
  v1::CalibrateRequest request;
  request.set_system_id("pair");
  request.add_fit("tracker");
  request.set_apply(true);
  v1::CalibrateResult result;
  const grpc::Status status = client.calibrate(request, &result, nullptr, std::chrono::minutes(5));
  ASSERT_TRUE(status.ok()) << status.error_message() << ccrd.log();
  ASSERT_TRUE(result.applied());
  EXPECT_EQ(result.version(), 2);
  const CaseSpec calibrated = caseFromProto(result.calibrated());
  ASSERT_TRUE(calibrated.tracker.registration.has_value());
  const PoseSpec& fitted = *calibrated.tracker.registration;
  ASSERT_GT((fitted.position_mm - stated.position_mm).norm(), 1.0) << "the fit should move the tracker";

  // /tf_static again, with the calibrated tracker frame and the new
  // version's base frames (to a late joiner as well: it is the newest).
  std::map<std::string, StaticFrame> after;
  ASSERT_TRUE(waitForTracker(fitted, &after)) << ccrd.log();
  const dds::Participant late(domain);
  const dds::Topic late_topic(late, tf2_msgs_msg_dds__TFMessage__desc, dds::kRosTfStaticTopic);
  const dds::Reader<tf2_msgs_msg_dds__TFMessage_> late_reader(late, late_topic, dds::tfStaticQos());
  std::map<std::string, StaticFrame> joined;
  ASSERT_TRUE(peer.waitUntil(
      [&] {
        joined = takeStaticFrames(late_reader);
        return !joined.empty();
      },
      seconds(30)));
  for (const auto* frames : {&after, &joined}) {
    ASSERT_EQ(frames->count("pair/tracker"), 1u);
    EXPECT_LT(poseGap(frames->at("pair/tracker"), fitted.position_mm, fitted.orientation.normalized()), 1e-9);
    for (const RobotSpec& robot : calibrated.robots) {
      const std::string base = "pair/" + robot.name + "/base";
      ASSERT_EQ(frames->count(base), 1u) << base;
      EXPECT_LT(poseGap(frames->at(base), robot.base.position_mm, robot.base.orientation.normalized()), 1e-9)
          << base;
    }
  }

  // The markers: cleared at the version change (a DELETEALL alone), then
  // drawn anew from a fresh start (a DELETEALL then the markers), once.
  ASSERT_TRUE(peer.waitUntil(
      [&] {
        takeMarkers();
        const size_t cleared = arrays.find('D', drawn_before);
        return cleared != std::string::npos && arrays.find('A', cleared) != std::string::npos;
      },
      seconds(30)))
      << arrays.substr(drawn_before);
  const size_t cleared = arrays.find('D', drawn_before);
  EXPECT_EQ(arrays.find('D', cleared + 1), std::string::npos) << arrays.substr(drawn_before);
  EXPECT_EQ(arrays.find('F', drawn_before), cleared + 1) << arrays.substr(drawn_before);
  EXPECT_NE(ccrd.log().find("pair: now version 2"), std::string::npos) << ccrd.log();
}

TEST_F(CalibrationLiveTest, CalibrateRefusesBadRequestsAndChangesNothing) {
  const int domain = 163;
  Ccrd ccrd(dir_, bridgeArgs(domain));
  ASSERT_TRUE(ccrd.ok());
  Client client(ccrd.clientOptions());
  v1::CalibrateResult result;
  auto call = [&](const std::function<void(v1::CalibrateRequest*)>& edit) {
    v1::CalibrateRequest request;
    request.set_system_id("default");
    request.add_fit("tracker");
    request.set_apply(true);
    edit(&request);
    return client.calibrate(request, &result);
  };
  grpc::Status s = call([](v1::CalibrateRequest* r) { r->clear_fit(); });
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_EQ(s.error_message().rfind("fit", 0), 0u) << s.error_message();
  s = call([](v1::CalibrateRequest* r) { r->set_holdout(1.5); });
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_EQ(s.error_message().rfind("holdout", 0), 0u) << s.error_message();
  s = call([](v1::CalibrateRequest* r) { r->set_system_id("nope"); });
  EXPECT_EQ(s.error_code(), grpc::StatusCode::NOT_FOUND) << s.error_message();
  // No tracker sample matched yet: nothing to fit.
  s = call([](v1::CalibrateRequest*) {});
  EXPECT_EQ(s.error_code(), grpc::StatusCode::FAILED_PRECONDITION) << s.error_message();
  // The CLI: a bad flag is exit 2 naming it; the refusal exit 1.
  Process bad(
      {CCR_CLI, "--server", ccrd.target(), "calibrate", "default", "--fit", "tracker", "--holdout", "2"},
      dir_ / "bad.out", dir_ / "bad.err");
  EXPECT_EQ(bad.wait(seconds(30)), 2);
  EXPECT_NE(readFile(dir_ / "bad.err").find("--holdout"), std::string::npos) << readFile(dir_ / "bad.err");
  Process refused({CCR_CLI, "--server", ccrd.target(), "calibrate", "default", "--fit", "tracker", "--apply"},
                  dir_ / "refused.out", dir_ / "refused.err");
  EXPECT_EQ(refused.wait(seconds(30)), 1) << readFile(dir_ / "refused.err");
  v1::ListSystemsResponse systems;
  ASSERT_TRUE(client.listSystems(&systems).ok()) << ccrd.log();
  EXPECT_EQ(systems.systems(0).version(), 1);
}

}  // namespace
}  // namespace ccr::test
