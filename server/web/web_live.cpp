#include "web/web_live.hpp"

#include <algorithm>
#include <sstream>

#include "ccr.h"
#include "web/web_protocol.hpp"

namespace ccr::server::web {
namespace {

template <size_t N>
void vec(std::ostringstream& out, const std::array<double, N>& v) {
  out << "[";
  for (size_t i = 0; i < N; ++i) out << (i ? "," : "") << jsonNumber(v[i]);
  out << "]";
}

const char* stateName(int state) {
  switch (state) {
    case ccr_RUNNING:
      return "RUNNING";
    case ccr_STALE:
      return "STALE";
    default:
      return "NO_INPUT";
  }
}

}  // namespace

LiveState::System& LiveState::systemLocked(const std::string& id) { return systems_[id]; }

void LiveState::solvedShape(const ccr_SolvedShape& s, const Solution& solution, int64_t system_version) {
  auto shape = std::make_shared<LiveShape>();
  shape->sequence = s.sequence_number;
  shape->system_version = system_version;
  shape->converged = s.converged;
  shape->warm_started = s.warm_started;
  shape->branch_ambiguous = s.branch_ambiguous;
  shape->termination = s.termination;
  shape->iterations = s.iterations;
  shape->solve_time_us = s.solve_time_us;
  shape->residual_position_mm = s.residual_position_mm;
  shape->elastic_energy_nmm = s.elastic_energy_nmm;
  shape->actuation_timestamp_ns = s.actuation_timestamp_ns;
  shape->published_ns = s.published_ns;
  shape->robots.resize(s.robots._length);
  for (uint32_t r = 0; r < s.robots._length; ++r) {
    const ccr_RobotShape& in = s.robots._buffer[r];
    LiveShape::Robot& out = shape->robots[r];
    out.name = in.name ? in.name : "";
    out.input = {in.input.insertion_mm, in.input.rotation_rad, in.input.curvature_per_mm};
    out.input_sequence = in.input.sequence_number;
    for (int k = 0; k < 3; ++k) out.tip_position_mm[k] = in.tip.position_mm[k];
    for (int k = 0; k < 4; ++k) out.tip_orientation_wxyz[k] = in.tip.orientation_wxyz[k];
    out.s_mm.resize(in.shape._length);
    out.points_mm.resize(in.shape._length);
    for (uint32_t k = 0; k < in.shape._length; ++k) {
      const ccr_ShapeSample& sample = in.shape._buffer[k];
      out.s_mm[k] = sample.s_mm;
      out.points_mm[k] = {sample.position_mm[0], sample.position_mm[1], sample.position_mm[2]};
    }
  }
  for (const ObjectResult& object : solution.objects) {
    LiveShape::Object out;
    out.name = object.name;
    for (int k = 0; k < 3; ++k) out.position_mm[k] = object.pose.position_mm[k];
    const Quat& q = object.pose.orientation;
    out.orientation_wxyz = {q.w(), q.x(), q.y(), q.z()};
    shape->objects.push_back(std::move(out));
  }
  const std::string id = s.system_id ? s.system_id : "";
  std::lock_guard<std::mutex> lock(mutex_);
  systemLocked(id).shape = std::move(shape);
  ++version_;
}

void LiveState::modelError(const ccr_ModelError& e, int64_t system_version) {
  auto error = std::make_shared<LiveError>();
  error->robot = e.robot ? e.robot : "";
  error->system_version = system_version;
  error->position_error_mm = e.position_error_mm;
  error->orientation_error_deg = e.orientation_error_deg;
  for (int k = 0; k < 3; ++k) {
    error->model_position_mm[k] = e.model_position_mm[k];
    error->tracker_position_mm[k] = e.tracker_position_mm[k];
  }
  error->tracker_timestamp_ns = e.tracker_timestamp_ns;
  const std::string id = e.system_id ? e.system_id : "", sensor = e.sensor_id ? e.sensor_id : "";
  std::lock_guard<std::mutex> lock(mutex_);
  auto& slot = systemLocked(id).errors[sensor];
  error->count = (slot ? slot->count : 0) + 1;
  slot = std::move(error);
  ++version_;
}

void LiveState::bridgeStatus(const ccr_BridgeStatus& s) {
  auto status = std::make_shared<LiveStatus>();
  status->state = s.state;
  status->received = s.received;
  status->rejected = s.rejected;
  status->solved = s.solved;
  status->published = s.published;
  status->not_converged = s.not_converged;
  status->errors_published = s.errors_published;
  status->timestamp_ns = s.timestamp_ns;
  status->last_problem = s.last_problem ? s.last_problem : "";
  const std::string id = s.system_id ? s.system_id : "";
  std::lock_guard<std::mutex> lock(mutex_);
  systemLocked(id).status = std::move(status);
  ++version_;
}

void LiveState::trackerPose(const std::string& system_id, const std::string& sensor_id, const Vec3& p,
                            const Quat& o, int64_t timestamp_ns) {
  auto tracker = std::make_shared<LiveTracker>();
  tracker->position_mm = {p.x(), p.y(), p.z()};
  tracker->orientation_wxyz = {o.w(), o.x(), o.y(), o.z()};
  tracker->timestamp_ns = timestamp_ns;
  std::lock_guard<std::mutex> lock(mutex_);
  auto& slot = systemLocked(system_id).trackers[sensor_id];
  tracker->count = (slot ? slot->count : 0) + 1;
  slot = std::move(tracker);
  ++version_;
}

uint64_t LiveState::version() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return version_;
}

std::string LiveState::frame(uint64_t frame_sequence) const {
  std::map<std::string, System> copy;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    copy = systems_;  // shared pointers only: the records themselves are immutable
  }
  std::ostringstream out;
  out << "{\"type\":\"live\",\"frame\":" << frame_sequence << ",\"systems\":[";
  bool first_system = true;
  for (const auto& [id, sys] : copy) {
    // The system's version: the newest the bridge solved or compared with
    // (0 before either), so a page tells an applied calibration's errors
    // from the nominal model's.
    int64_t version = sys.shape ? sys.shape->system_version : 0;
    for (const auto& entry : sys.errors) version = std::max(version, entry.second->system_version);
    out << (first_system ? "" : ",") << "{\"system\":" << jsonString(id) << ",\"version\":" << version
        << ",\"status\":";
    first_system = false;
    if (const LiveStatus* st = sys.status.get()) {
      out << "{\"state\":\"" << stateName(st->state) << "\",\"received\":" << st->received
          << ",\"rejected\":" << st->rejected << ",\"solved\":" << st->solved
          << ",\"published\":" << st->published << ",\"not_converged\":" << st->not_converged
          << ",\"errors_published\":" << st->errors_published << ",\"timestamp_ns\":" << st->timestamp_ns
          << ",\"last_problem\":" << jsonString(st->last_problem) << "}";
    } else {
      out << "null";
    }
    out << ",\"shape\":";
    if (const LiveShape* sh = sys.shape.get()) {
      out << "{\"sequence\":" << sh->sequence << ",\"system_version\":" << sh->system_version
          << ",\"converged\":" << (sh->converged ? "true" : "false")
          << ",\"warm_started\":" << (sh->warm_started ? "true" : "false")
          << ",\"branch_ambiguous\":" << (sh->branch_ambiguous ? "true" : "false")
          << ",\"termination\":" << sh->termination << ",\"iterations\":" << sh->iterations
          << ",\"solve_time_us\":" << jsonNumber(sh->solve_time_us)
          << ",\"residual_position_mm\":" << jsonNumber(sh->residual_position_mm)
          << ",\"elastic_energy_nmm\":" << jsonNumber(sh->elastic_energy_nmm)
          << ",\"actuation_timestamp_ns\":" << sh->actuation_timestamp_ns
          << ",\"published_ns\":" << sh->published_ns << ",\"robots\":[";
      for (size_t r = 0; r < sh->robots.size(); ++r) {
        const LiveShape::Robot& robot = sh->robots[r];
        out << (r ? "," : "") << "{\"name\":" << jsonString(robot.name)
            << ",\"input\":{\"insertion_mm\":" << jsonNumber(robot.input[0])
            << ",\"rotation_rad\":" << jsonNumber(robot.input[1])
            << ",\"curvature_per_mm\":" << jsonNumber(robot.input[2])
            << ",\"sequence\":" << robot.input_sequence << "},\"tip\":{\"position_mm\":";
        vec(out, robot.tip_position_mm);
        out << ",\"orientation_wxyz\":";
        vec(out, robot.tip_orientation_wxyz);
        out << "},\"s_mm\":[";
        for (size_t k = 0; k < robot.s_mm.size(); ++k) out << (k ? "," : "") << jsonNumber(robot.s_mm[k]);
        out << "],\"points_mm\":[";
        for (size_t k = 0; k < robot.points_mm.size(); ++k) {
          out << (k ? "," : "");
          vec(out, robot.points_mm[k]);
        }
        out << "]}";
      }
      out << "],\"objects\":[";
      for (size_t o = 0; o < sh->objects.size(); ++o) {
        out << (o ? "," : "") << "{\"name\":" << jsonString(sh->objects[o].name)
            << ",\"pose\":{\"position_mm\":";
        vec(out, sh->objects[o].position_mm);
        out << ",\"orientation_wxyz\":";
        vec(out, sh->objects[o].orientation_wxyz);
        out << "}}";
      }
      out << "]}";
    } else {
      out << "null";
    }
    out << ",\"trackers\":[";
    bool first = true;
    for (const auto& [sensor, t] : sys.trackers) {
      out << (first ? "" : ",") << "{\"sensor\":" << jsonString(sensor) << ",\"position_mm\":";
      vec(out, t->position_mm);
      out << ",\"orientation_wxyz\":";
      vec(out, t->orientation_wxyz);
      out << ",\"timestamp_ns\":" << t->timestamp_ns << ",\"count\":" << t->count << "}";
      first = false;
    }
    out << "],\"errors\":[";
    first = true;
    for (const auto& [sensor, e] : sys.errors) {
      out << (first ? "" : ",") << "{\"sensor\":" << jsonString(sensor)
          << ",\"robot\":" << jsonString(e->robot)
          << ",\"position_error_mm\":" << jsonNumber(e->position_error_mm)
          << ",\"orientation_error_deg\":" << jsonNumber(e->orientation_error_deg)
          << ",\"model_position_mm\":";
      vec(out, e->model_position_mm);
      out << ",\"tracker_position_mm\":";
      vec(out, e->tracker_position_mm);
      out << ",\"tracker_timestamp_ns\":" << e->tracker_timestamp_ns
          << ",\"system_version\":" << e->system_version << ",\"count\":" << e->count << "}";
      first = false;
    }
    out << "]}";
  }
  out << "]}";
  return out.str();
}

}  // namespace ccr::server::web
