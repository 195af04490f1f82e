// ccr-sim-driver: a simulated robot platform. Publishes every robot's
// actuation along a trajectory at a fixed rate, as ccr ActuatorState (or as
// ROS 2 sensor_msgs/JointState with --joint-state SYSTEM).
//
//   ccr-sim-driver [--dds-domain N] [--rate-hz 100] [--duration-s 10] [--trajectory FILE]
//                  [--case CASE.json] [--robot-ids a,b] [--joint-state SYSTEM]
//
// Trajectory file (CSV, '#' comments): lines "t_s,robot,insertion_mm,rotation_rad,curvature_per_mm",
// piecewise linear in time per robot, held after its last point; a robot
// without lines stays at the case's actuation. Without a file: each robot's
// insertion swings sinusoidally around the case's actuation (robot k by
// 5/(k+1) mm at 0.2/(k+1) Hz), the rest held. Duration 0 runs until SIGTERM.
#include <chrono>
#include <cmath>
#include <fstream>
#include <map>
#include <sstream>
#include <thread>

#include "ccr/system.hpp"
#include "ccr_dds/dds_convert.hpp"
#include "ccr_dds/dds_topics.hpp"
#include "dds_tool.hpp"

namespace {

using namespace ccr;

constexpr const char* kUsage =
    "usage: ccr-sim-driver [--dds-domain N] [--rate-hz 100] [--duration-s 10] [--trajectory FILE]\n"
    "                      [--case CASE.json] [--robot-ids a,b] [--joint-state SYSTEM]\n"
    "Publishes every robot's actuation at the rate, as ccr ActuatorState (topic ccr/actuator_state)\n"
    "or, with --joint-state SYSTEM, as ROS 2 sensor_msgs/JointState on rt/ccr/SYSTEM/joint_states.\n"
    "--trajectory: CSV lines t_s,robot,insertion_mm,rotation_rad,curvature_per_mm (piecewise\n"
    "linear; '#' comments); without it each insertion swings around the case's actuation.\n"
    "--case: the system (default: ccrd's built-in paper pair); --robot-ids: driver ids in robot\n"
    "order (default: the robot names); --duration-s 0: until SIGTERM. Cyclone's configuration\n"
    "from CYCLONEDDS_URI.\n";

struct Waypoint {
  double t_s;
  Actuation q;
};

/// Per robot its waypoints, sorted by time.
std::vector<std::vector<Waypoint>> readTrajectory(const std::string& path, const CaseSpec& spec) {
  std::ifstream file(path);
  if (!file) throw cli::UsageError{"--trajectory " + path + ": cannot open the file"};
  std::vector<std::vector<Waypoint>> out(spec.robots.size());
  std::string text;
  int line_number = 0;
  while (std::getline(file, text)) {
    ++line_number;
    if (const size_t hash = text.find('#'); hash != std::string::npos) text.erase(hash);
    if (text.find_first_not_of(" \t\r") == std::string::npos) continue;
    const std::vector<std::string> fields = cli::splitList(text);
    const std::string at = "--trajectory " + path + ":" + std::to_string(line_number);
    if (fields.size() != 5)
      throw cli::UsageError{at + ": needs t_s,robot,insertion_mm,rotation_rad,curvature_per_mm"};
    int robot = -1;
    for (size_t r = 0; r < spec.robots.size(); ++r)
      if (spec.robots[r].name == fields[1]) robot = static_cast<int>(r);
    if (robot < 0) throw cli::UsageError{at + ": robot \"" + fields[1] + "\" is not in the case"};
    double v[4];
    const int index[4] = {0, 2, 3, 4};
    const char* names[4] = {"t_s", "insertion_mm", "rotation_rad", "curvature_per_mm"};
    for (int k = 0; k < 4; ++k) {
      std::istringstream in(fields[index[k]]);
      if (!(in >> v[k]) || !std::isfinite(v[k]))
        throw cli::UsageError{at + ": " + names[k] + " \"" + fields[index[k]] + "\" is not a finite number"};
    }
    out[robot].push_back({v[0], {v[1], v[2], v[3]}});
  }
  for (auto& w : out)
    std::stable_sort(w.begin(), w.end(), [](const Waypoint& a, const Waypoint& b) { return a.t_s < b.t_s; });
  return out;
}

Actuation at(const std::vector<Waypoint>& w, double t, const Actuation& fallback) {
  if (w.empty()) return fallback;
  if (t <= w.front().t_s) return w.front().q;
  for (size_t k = 1; k < w.size(); ++k) {
    if (t <= w[k].t_s) {
      const double span = w[k].t_s - w[k - 1].t_s;
      const double a = span > 0.0 ? (t - w[k - 1].t_s) / span : 1.0;
      const Actuation& p = w[k - 1].q;
      const Actuation& n = w[k].q;
      return {p.insertion_mm + a * (n.insertion_mm - p.insertion_mm),
              p.rotation_rad + a * (n.rotation_rad - p.rotation_rad),
              p.curvature_per_mm + a * (n.curvature_per_mm - p.curvature_per_mm)};
    }
  }
  return w.back().q;
}

int run(int argc, char** argv) {
  if (tool::printedHelp(argc, argv, kUsage)) return 0;
  const cli::CommandLine line = cli::parseCommandLine(argc, argv, {});
  cli::rejectUnknownOptions(line, {"--dds-domain", "--rate-hz", "--duration-s", "--trajectory", "--case",
                                   "--robot-ids", "--joint-state"});
  if (!line.command.empty()) throw cli::UsageError{"unexpected argument \"" + line.command + "\""};
  const int domain = cli::parseCount("--dds-domain", line.option("--dds-domain").value_or("0"), 0, 232);
  const double rate_hz = tool::positiveNumber(line, "--rate-hz", 100.0);
  const double duration_s = tool::positiveNumber(line, "--duration-s", 10.0, true);
  const CaseSpec spec = tool::loadSystemCase(line);
  const System system = System::build(spec);
  const std::vector<std::string> ids = tool::driverIds(line, spec);
  std::vector<std::vector<Waypoint>> trajectory(spec.robots.size());
  const bool scripted = line.has("--trajectory");
  if (scripted) trajectory = readTrajectory(*line.option("--trajectory"), spec);
  const std::vector<Actuation> nominal = system.nominalActuation();
  auto actuation = [&](size_t r, double t) {
    if (scripted) return at(trajectory[r], t, nominal[r]);
    Actuation q = nominal[r];
    const double k = static_cast<double>(r + 1);
    q.insertion_mm += 5.0 / k * std::sin(2.0 * M_PI * 0.2 / k * t);
    return q;
  };

  tool::stopOnSignals();
  const dds::Participant participant(static_cast<dds_domainid_t>(domain));
  const auto joint_system = line.option("--joint-state");
  std::unique_ptr<dds::Topic> topic;
  dds::Writer<ccr_ActuatorState> actuator_writer;
  dds::Writer<sensor_msgs_msg_dds__JointState_> joint_writer;
  if (joint_system) {
    topic = std::make_unique<dds::Topic>(participant, sensor_msgs_msg_dds__JointState__desc,
                                         dds::rosJointStateTopic(*joint_system));
    joint_writer = dds::Writer<sensor_msgs_msg_dds__JointState_>(participant, *topic, dds::ros2Qos());
  } else {
    topic = std::make_unique<dds::Topic>(participant, ccr_ActuatorState_desc, dds::kActuatorTopic);
    actuator_writer = dds::Writer<ccr_ActuatorState>(participant, *topic, dds::actuatorQos());
  }
  // JointState: every robot's three joints in one message, SI units.
  std::vector<std::string> joint_names;
  for (const RobotSpec& r : spec.robots)
    for (const char* j : {"/insertion", "/rotation", "/knob_curvature"}) joint_names.push_back(r.name + j);
  std::vector<char*> joint_name_ptrs;
  for (std::string& n : joint_names) joint_name_ptrs.push_back(n.data());
  std::vector<double> joint_positions(joint_names.size());
  std::string frame = "world";

  std::cerr << "ccr-sim-driver: domain " << domain << ", " << rate_hz << " Hz, "
            << (duration_s > 0 ? std::to_string(duration_s) + " s" : std::string("until stopped")) << ", "
            << (joint_system ? "JointState on " + dds::rosJointStateTopic(*joint_system)
                             : std::string("ActuatorState"))
            << (scripted ? ", trajectory " + *line.option("--trajectory")
                         : std::string(", built-in trajectory"))
            << std::endl;
  using Clock = std::chrono::steady_clock;
  const Clock::time_point start = Clock::now();
  const auto period =
      std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(1.0 / rate_hz));
  uint64_t sequence = 0;
  for (Clock::time_point tick = start; !tool::g_stop; tick += period) {
    const double t = std::chrono::duration<double>(tick - start).count();
    if (duration_s > 0 && t > duration_s) break;
    std::this_thread::sleep_until(tick);
    ++sequence;
    if (joint_system) {
      for (size_t r = 0; r < spec.robots.size(); ++r) {
        const Actuation q = actuation(r, t);
        joint_positions[3 * r] = q.insertion_mm * 1e-3;
        joint_positions[3 * r + 1] = q.rotation_rad;
        joint_positions[3 * r + 2] = q.curvature_per_mm * 1e3;
      }
      sensor_msgs_msg_dds__JointState_ js{};
      js.header_.stamp_ = dds::rosTime(dds::nowNs());
      js.header_.frame_id_ = frame.data();
      js.name_._buffer = joint_name_ptrs.data();
      js.name_._length = js.name_._maximum = static_cast<uint32_t>(joint_name_ptrs.size());
      js.position_._buffer = joint_positions.data();
      js.position_._length = js.position_._maximum = static_cast<uint32_t>(joint_positions.size());
      joint_writer.write(js);
    } else {
      for (size_t r = 0; r < spec.robots.size(); ++r) {
        const Actuation q = actuation(r, t);
        ccr_ActuatorState s{};
        s.robot_id = const_cast<char*>(ids[r].c_str());
        s.insertion_mm = q.insertion_mm;
        s.rotation_rad = q.rotation_rad;
        s.curvature_per_mm = q.curvature_per_mm;
        s.sequence_number = sequence;
        s.source_timestamp_ns = dds::nowNs();  // just before the write: the latency figures start here
        actuator_writer.write(s);
      }
    }
  }
  if (actuator_writer) actuator_writer.waitForAcks(DDS_MSECS(500));
  if (joint_writer) joint_writer.waitForAcks(DDS_MSECS(500));
  std::cerr << "ccr-sim-driver: " << sequence << " ticks published" << std::endl;
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  return ccr::tool::guarded("ccr-sim-driver", [&] { return run(argc, argv); });
}
