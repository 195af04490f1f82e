// Recording and calibration from the live bridge, as processes: a real ccrd
// --dds (--record), ccr record, the real ccr-sim-driver and ccr-sim-tracker,
// on loopback only. Domains 161-169 are this file's, one per test.
#include <google/protobuf/struct.pb.h>
#include <google/protobuf/util/json_util.h>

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

}  // namespace
}  // namespace ccr::test
