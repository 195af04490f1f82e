#include "ccr_record.hpp"

#include <cstdio>
#include <deque>
#include <iostream>

#include "ccr/case_io.hpp"
#include "ccr_dds/dds_convert.hpp"
#include "ccr_dds/dds_topics.hpp"
#include "engine/live_recordings.hpp"

namespace ccr::server {
extern const char* const kDefaultSystemJson;
}

namespace ccr::cli {
namespace {

/// Actuation samples kept per robot: 0.5 s of a 1 kHz driver, the time a
/// tracker sample may lag behind (as ccrd's bridge waits).
constexpr size_t kActuationHistory = 512;
constexpr int64_t kTrackerWaitNs = 500'000'000;

struct Stamped {
  int64_t t_ns;
  Actuation q;
};

struct Pending {
  int robot;
  int64_t t_ns;
  Vec3 position_mm;
  Quat orientation;
  int64_t arrived_ns;
};

/// A robot's actuation at t: linear between the samples around it; held at
/// the newest one when none is after t yet and `hold` (the wait is over).
/// False when t is before the history or the sample after is still due.
bool actuationAt(const std::deque<Stamped>& history, int64_t t, bool hold, Actuation* q) {
  if (history.empty() || history.front().t_ns > t) return false;
  for (size_t k = 1; k < history.size(); ++k) {
    const Stamped& b = history[k];
    if (b.t_ns < t) continue;
    const Stamped& a = history[k - 1];
    const double w =
        b.t_ns > a.t_ns ? static_cast<double>(t - a.t_ns) / static_cast<double>(b.t_ns - a.t_ns) : 1.0;
    *q = {(1.0 - w) * a.q.insertion_mm + w * b.q.insertion_mm,
          (1.0 - w) * a.q.rotation_rad + w * b.q.rotation_rad,
          (1.0 - w) * a.q.curvature_per_mm + w * b.q.curvature_per_mm};
    return true;
  }
  if (history.back().t_ns != t && !hold) return false;
  *q = history.back().q;
  return true;
}

}  // namespace

int runRecord(const CommandLine& line) {
  rejectUnknownOptions(
      line, {"--out", "--case", "--dds-domain", "--robot-ids", "--sensors", "--samples", "--duration-s"});
  if (!line.positional.empty())
    throw UsageError{"record: unexpected argument \"" + line.positional[0] + "\""};
  const auto out_path = line.option("--out");
  if (!out_path || out_path->empty()) throw UsageError{"--out: give the recording's file"};
  const CaseSpec spec =
      line.has("--case") ? loadCaseFile(*line.option("--case")) : parseCaseJson(server::kDefaultSystemJson);
  const int domain = parseCount("--dds-domain", line.option("--dds-domain").value_or("0"), 0, 232);
  std::vector<std::string> ids;
  for (const RobotSpec& r : spec.robots) ids.push_back(r.name);
  if (auto list = line.option("--robot-ids")) {
    const std::vector<std::string> given = splitList(*list);
    if (given.size() != ids.size())
      throw UsageError{"--robot-ids: " + std::to_string(given.size()) + " ids for " +
                       std::to_string(ids.size()) + " robots"};
    ids = given;
  }
  // --sensors ID=ROBOT,...: which sensor is on which robot (default tip=FIRST).
  struct SensorOf {
    std::string id;
    int robot;
  };
  std::vector<SensorOf> sensors;
  for (const std::string& item : splitList(line.option("--sensors").value_or("tip=" + spec.robots[0].name))) {
    const size_t eq = item.find('=');
    if (eq == std::string::npos || eq == 0) throw UsageError{"--sensors: \"" + item + "\" is not ID=ROBOT"};
    int robot = -1;
    for (size_t r = 0; r < spec.robots.size(); ++r)
      if (spec.robots[r].name == item.substr(eq + 1)) robot = static_cast<int>(r);
    if (robot < 0) throw UsageError{"--sensors: \"" + item.substr(eq + 1) + "\" is not a robot of the case"};
    sensors.push_back({item.substr(0, eq), robot});
  }
  const long long max_samples =
      line.has("--samples") ? parseCount("--samples", *line.option("--samples"), 1, 1 << 30) : 0;
  double duration_s = 0.0;
  if (auto text = line.option("--duration-s")) {
    duration_s = parseNumbers("--duration-s", *text, 1, "S")[0];
    if (!(duration_s > 0.0)) throw UsageError{"--duration-s: " + *text + " must be > 0"};
  }
  if (max_samples == 0 && duration_s == 0.0) throw UsageError{"--samples / --duration-s: give when to stop"};

  const std::string temp = *out_path + ".tmp";
  std::FILE* file = std::fopen(temp.c_str(), "w");
  if (file == nullptr) throw UsageError{"--out " + *out_path + ": cannot write the file"};

  const dds::Participant participant(static_cast<dds_domainid_t>(domain));
  const dds::Topic actuator_topic(participant, ccr_ActuatorState_desc, dds::kActuatorTopic);
  const dds::Topic tracker_topic(participant, ccr_TrackerPose_desc, dds::kTrackerTopic);
  const dds::Reader<ccr_ActuatorState> actuators(participant, actuator_topic, dds::actuatorQos());
  const dds::Reader<ccr_TrackerPose> trackers(participant, tracker_topic, dds::trackerQos());
  dds::WaitSet waitset(participant);
  waitset.attachData(actuators.handle());
  waitset.attachData(trackers.handle());

  std::vector<std::deque<Stamped>> history(ids.size());
  std::deque<Pending> pending;
  server::LiveSample sample;
  sample.actuation.resize(ids.size());
  std::string text;
  long long written = 0, unmatched = 0;
  const int64_t start = dds::nowNs();
  const int64_t until = duration_s > 0.0 ? start + static_cast<int64_t>(duration_s * 1e9) : INT64_MAX;
  double last_time_s = -1e300;
  while ((max_samples == 0 || written < max_samples) && dds::nowNs() < until) {
    waitset.wait(DDS_MSECS(20));
    actuators.takeEach(
        [&](const ccr_ActuatorState& s, const dds_sample_info_t&) {
          for (size_t r = 0; r < ids.size(); ++r) {
            if (s.robot_id == nullptr || ids[r] != s.robot_id) continue;
            std::deque<Stamped>& h = history[r];
            if (!h.empty() && s.source_timestamp_ns < h.back().t_ns) continue;  // out of order: not a history
            h.push_back({s.source_timestamp_ns, {s.insertion_mm, s.rotation_rad, s.curvature_per_mm}});
            if (h.size() > kActuationHistory) h.pop_front();
          }
        },
        1 << 20);
    const int64_t now = dds::nowNs();
    trackers.takeEach(
        [&](const ccr_TrackerPose& s, const dds_sample_info_t&) {
          if (!s.visible || s.sensor_id == nullptr) return;
          for (const SensorOf& sensor : sensors) {
            if (sensor.id != s.sensor_id) continue;
            const Quat o(s.orientation_wxyz[0], s.orientation_wxyz[1], s.orientation_wxyz[2],
                         s.orientation_wxyz[3]);
            if (!(o.norm() > 1e-9)) return;
            pending.push_back({sensor.robot, s.timestamp_ns,
                               Vec3(s.position_mm[0], s.position_mm[1], s.position_mm[2]), o.normalized(),
                               now});
          }
        },
        1 << 20);
    while (!pending.empty() && (max_samples == 0 || written < max_samples)) {
      const Pending& p = pending.front();
      const bool hold = now - p.arrived_ns >= kTrackerWaitNs;
      bool ready = true, lost = false;
      for (size_t r = 0; r < ids.size() && ready; ++r) {
        if (actuationAt(history[r], p.t_ns, hold, &sample.actuation[r])) continue;
        ready = false;
        lost = hold || (!history[r].empty() && history[r].front().t_ns > p.t_ns);
      }
      if (!ready && !lost) break;  // the actuation after it is still due: the later ones wait too
      const double time_s = static_cast<double>(p.t_ns) * 1e-9;
      if (ready && time_s >= last_time_s) {
        sample.time_s = time_s;
        sample.robot = spec.robots[p.robot].name;
        sample.position_mm = p.position_mm;
        sample.orientation = p.orientation;
        server::recordingLine(sample, &text);
        text += '\n';
        std::fwrite(text.data(), 1, text.size(), file);
        std::fflush(file);
        last_time_s = time_s;
        ++written;
      } else {
        ++unmatched;
      }
      pending.pop_front();
    }
  }
  const bool ok = std::fclose(file) == 0;
  if (!ok || std::rename(temp.c_str(), out_path->c_str()) != 0)
    throw UsageError{"--out " + *out_path + ": cannot write the file"};
  std::cerr << "ccr record: " << written << " samples to " << *out_path << " (" << unmatched
            << " tracker samples without actuation around them)\n";
  return written > 0 ? 0 : 1;
}

}  // namespace ccr::cli
