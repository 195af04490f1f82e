#include "ccr_dds/dds_convert.hpp"

#include <cstring>
#include <sstream>

#include "ccr/case_io.hpp"

namespace ccr::dds {
namespace {

void copy3(double out[3], const Vec3& v) {
  for (int k = 0; k < 3; ++k) out[k] = v[k];
}
void copyWxyz(double out[4], const Quat& q) {
  out[0] = q.w();
  out[1] = q.x();
  out[2] = q.y();
  out[3] = q.z();
}
Vec3 vec3(const double v[3]) { return Vec3(v[0], v[1], v[2]); }
Quat quatWxyz(const double q[4]) { return Quat(q[0], q[1], q[2], q[3]); }

void setRosPose(geometry_msgs_msg_dds__Pose_& pose, const Vec3& p_mm, const Quat& q) {
  // REP 103: metres; ROS quaternions are x, y, z, w.
  pose.position_.x_ = p_mm.x() * 1e-3;
  pose.position_.y_ = p_mm.y() * 1e-3;
  pose.position_.z_ = p_mm.z() * 1e-3;
  pose.orientation_.x_ = q.x();
  pose.orientation_.y_ = q.y();
  pose.orientation_.z_ = q.z();
  pose.orientation_.w_ = q.w();
}

}  // namespace

std::string jsonQuoted(const char* s) {
  std::string out = "\"";
  for (const char* c = s ? s : ""; *c; ++c) {
    if (*c == '"' || *c == '\\') out += '\\';
    if (static_cast<unsigned char>(*c) < 0x20) continue;
    out += *c;
  }
  return out + "\"";
}

std::string jsonNumber(double v) {
  std::ostringstream out;
  out.precision(17);
  out << v;
  return out.str();
}

void ShapeBuffers::prepare(const System& system, const std::string& system_id, int shape_points) {
  system_id_ = system_id;
  const size_t robots = system.robots().size();
  names_.resize(robots);
  robots_.assign(robots, ccr_RobotShape{});
  samples_.resize(robots);
  for (size_t r = 0; r < robots; ++r) {
    names_[r] = system.robots()[r].name;
    samples_[r].reserve(static_cast<size_t>(shape_points));
  }
  couplings_.assign(system.couplings().size(), ccr_Wrench{});
  msg_ = ccr_SolvedShape{};
  msg_.system_id = const_cast<char*>(system_id_.c_str());
}

void ShapeBuffers::setInput(int robot, const InputRecord& input) {
  ccr_RobotInput& in = robots_[robot].input;
  in.insertion_mm = input.q.insertion_mm;
  in.rotation_rad = input.q.rotation_rad;
  in.curvature_per_mm = input.q.curvature_per_mm;
  in.source_timestamp_ns = input.source_ns;
  in.sequence_number = input.sequence;
}

ccr_SolvedShape& ShapeBuffers::fill(const Solution& solution, const SolveSummary& summary,
                                    int64_t actuation_ns, uint64_t sequence) {
  msg_.sequence_number = sequence;
  msg_.converged = summary.converged;
  msg_.warm_started = summary.warm_started;
  msg_.branch_ambiguous = summary.branch_ambiguous;
  msg_.termination = static_cast<int32_t>(summary.termination);
  msg_.iterations = summary.iterations;
  msg_.sweeps = summary.sweeps;
  msg_.continuation_steps = summary.continuation_steps;
  msg_.elastic_energy_nmm = solution.summary.elastic_energy_nmm;
  msg_.residual_position_mm = summary.residual_position_mm;
  msg_.residual_orientation_rad = summary.residual_orientation_rad;
  msg_.solve_time_us = summary.solve_time_us;
  msg_.actuation_timestamp_ns = actuation_ns;
  for (size_t r = 0; r < robots_.size() && r < solution.robots.size(); ++r) {
    const RobotResult& result = solution.robots[r];
    ccr_RobotShape& out = robots_[r];
    out.name = const_cast<char*>(names_[r].c_str());
    copy3(out.tip.position_mm, result.tip.position_mm);
    copyWxyz(out.tip.orientation_wxyz, result.tip.orientation);
    std::vector<ccr_ShapeSample>& samples = samples_[r];
    samples.resize(result.shape.size());  // within the reserved capacity
    for (size_t k = 0; k < result.shape.size(); ++k) {
      const ShapeSample& s = result.shape[k];
      samples[k].s_mm = s.s_mm;
      copy3(samples[k].position_mm, s.position_mm);
      copyWxyz(samples[k].orientation_wxyz, s.orientation);
      copy3(samples[k].force_n, s.force_n);
      copy3(samples[k].moment_nmm, s.moment_nmm);
    }
    out.shape._buffer = samples.data();
    out.shape._length = out.shape._maximum = static_cast<uint32_t>(samples.size());
    out.shape._release = false;
  }
  for (size_t c = 0; c < couplings_.size() && c < solution.couplings.size(); ++c) {
    copy3(couplings_[c].force_n, solution.couplings[c].force_n);
    copy3(couplings_[c].moment_nmm, solution.couplings[c].moment_nmm);
  }
  msg_.robots._buffer = robots_.data();
  msg_.robots._length = msg_.robots._maximum = static_cast<uint32_t>(robots_.size());
  msg_.robots._release = false;
  msg_.couplings._buffer = couplings_.data();
  msg_.couplings._length = msg_.couplings._maximum = static_cast<uint32_t>(couplings_.size());
  msg_.couplings._release = false;
  return msg_;
}

void RosPathBuffers::prepare(const System& system, const std::string& frame_id, int shape_points) {
  frame_id_ = frame_id;
  poses_.resize(system.robots().size());
  for (auto& p : poses_) p.reserve(static_cast<size_t>(shape_points));
  path_ = nav_msgs_msg_dds__Path_{};
  tip_ = geometry_msgs_msg_dds__PoseStamped_{};
}

builtin_interfaces_msg_dds__Time_ rosTime(int64_t ns) {
  builtin_interfaces_msg_dds__Time_ t{};
  int64_t sec = ns / 1'000'000'000;
  int64_t rem = ns % 1'000'000'000;
  if (rem < 0) {
    rem += 1'000'000'000;
    --sec;
  }
  t.sec_ = static_cast<int32_t>(sec);
  t.nanosec_ = static_cast<uint32_t>(rem);
  return t;
}

int64_t rosTimeNs(const builtin_interfaces_msg_dds__Time_& t) {
  return int64_t{t.sec_} * 1'000'000'000 + int64_t{t.nanosec_};
}

const nav_msgs_msg_dds__Path_& RosPathBuffers::fillPath(const Solution& solution, int robot,
                                                        int64_t stamp_ns) {
  const builtin_interfaces_msg_dds__Time_ stamp = rosTime(stamp_ns);
  char* frame = const_cast<char*>(frame_id_.c_str());
  path_.header_.stamp_ = stamp;
  path_.header_.frame_id_ = frame;
  std::vector<geometry_msgs_msg_dds__PoseStamped_>& poses = poses_[robot];
  const std::vector<ShapeSample>& shape = solution.robots[robot].shape;
  poses.resize(shape.size());
  for (size_t k = 0; k < shape.size(); ++k) {
    poses[k].header_.stamp_ = stamp;
    poses[k].header_.frame_id_ = frame;
    setRosPose(poses[k].pose_, shape[k].position_mm, shape[k].orientation);
  }
  path_.poses_._buffer = poses.data();
  path_.poses_._length = path_.poses_._maximum = static_cast<uint32_t>(poses.size());
  path_.poses_._release = false;
  return path_;
}

const geometry_msgs_msg_dds__PoseStamped_& RosPathBuffers::fillTip(const Solution& solution, int robot,
                                                                   int64_t stamp_ns) {
  tip_.header_.stamp_ = rosTime(stamp_ns);
  tip_.header_.frame_id_ = const_cast<char*>(frame_id_.c_str());
  setRosPose(tip_.pose_, solution.robots[robot].tip.position_mm, solution.robots[robot].tip.orientation);
  return tip_;
}

JointName parseJointName(const System& system, const char* name) {
  JointName out;
  if (name == nullptr) return out;
  const char* slash = std::strrchr(name, '/');
  if (slash == nullptr) return out;
  const std::string robot(name, static_cast<size_t>(slash - name));
  const char* input = slash + 1;
  if (std::strcmp(input, "insertion") == 0) {
    out.input = ActuationInput::kInsertion;
  } else if (std::strcmp(input, "rotation") == 0) {
    out.input = ActuationInput::kRotation;
  } else if (std::strcmp(input, "knob_curvature") == 0) {
    out.input = ActuationInput::kCurvature;
  } else {
    return out;
  }
  out.robot = system.robotIndex(robot);
  return out;
}

void applyJoint(Actuation& q, ActuationInput input, double position_si) {
  switch (input) {
    case ActuationInput::kInsertion:
      q.insertion_mm = position_si * 1e3;
      break;
    case ActuationInput::kRotation:
      q.rotation_rad = position_si;
      break;
    case ActuationInput::kCurvature:
      q.curvature_per_mm = position_si * 1e-3;
      break;
  }
}

const char* stateName(ccr_BridgeState state) {
  switch (state) {
    case ccr_RUNNING:
      return "RUNNING";
    case ccr_STALE:
      return "STALE";
    case ccr_NO_INPUT:
      return "NO_INPUT";
  }
  return "UNKNOWN";
}

std::string shapeToJson(const ccr_SolvedShape& shape, int64_t received_ns) {
  Solution solution;
  solution.summary.converged = shape.converged;
  solution.summary.warm_started = shape.warm_started;
  solution.summary.branch_ambiguous = shape.branch_ambiguous;
  solution.summary.termination = static_cast<Termination>(shape.termination);
  solution.summary.iterations = shape.iterations;
  solution.summary.sweeps = shape.sweeps;
  solution.summary.continuation_steps = shape.continuation_steps;
  solution.summary.elastic_energy_nmm = shape.elastic_energy_nmm;
  solution.summary.residual_position_mm = shape.residual_position_mm;
  solution.summary.residual_orientation_rad = shape.residual_orientation_rad;
  solution.summary.solve_time_us = shape.solve_time_us;
  for (uint32_t r = 0; r < shape.robots._length; ++r) {
    const ccr_RobotShape& in = shape.robots._buffer[r];
    RobotResult robot;
    robot.name = in.name ? in.name : "";
    robot.tip.position_mm = vec3(in.tip.position_mm);
    robot.tip.orientation = quatWxyz(in.tip.orientation_wxyz);
    for (uint32_t k = 0; k < in.shape._length; ++k) {
      const ccr_ShapeSample& s = in.shape._buffer[k];
      ShapeSample sample;
      sample.s_mm = s.s_mm;
      sample.position_mm = vec3(s.position_mm);
      sample.orientation = quatWxyz(s.orientation_wxyz);
      sample.force_n = vec3(s.force_n);
      sample.moment_nmm = vec3(s.moment_nmm);
      robot.shape.push_back(sample);
    }
    solution.robots.push_back(std::move(robot));
  }
  for (uint32_t c = 0; c < shape.couplings._length; ++c) {
    CouplingResult coupling;
    coupling.force_n = vec3(shape.couplings._buffer[c].force_n);
    coupling.moment_nmm = vec3(shape.couplings._buffer[c].moment_nmm);
    solution.couplings.push_back(coupling);
  }
  std::string json = solutionToJson(solution);
  // The contract's document, then the stream's own fields before its closing brace.
  json.pop_back();
  std::ostringstream extra;
  extra << ",\"system_id\":" << jsonQuoted(shape.system_id) << ",\"sequence\":" << shape.sequence_number
        << ",\"actuation_timestamp_ns\":" << shape.actuation_timestamp_ns
        << ",\"published_ns\":" << shape.published_ns;
  if (received_ns > 0) extra << ",\"received_ns\":" << received_ns;
  extra << ",\"inputs\":[";
  for (uint32_t r = 0; r < shape.robots._length; ++r) {
    const ccr_RobotShape& in = shape.robots._buffer[r];
    extra << (r ? "," : "") << "{\"robot\":" << jsonQuoted(in.name)
          << ",\"insertion_mm\":" << jsonNumber(in.input.insertion_mm)
          << ",\"rotation_rad\":" << jsonNumber(in.input.rotation_rad)
          << ",\"curvature_per_mm\":" << jsonNumber(in.input.curvature_per_mm)
          << ",\"source_timestamp_ns\":" << in.input.source_timestamp_ns
          << ",\"sequence\":" << in.input.sequence_number << "}";
  }
  extra << "]}";
  return json + extra.str();
}

std::string shapeBriefJson(const ccr_SolvedShape& shape, int64_t received_ns) {
  std::ostringstream out;
  out << "{\"system_id\":" << jsonQuoted(shape.system_id) << ",\"sequence\":" << shape.sequence_number
      << ",\"converged\":" << (shape.converged ? "true" : "false")
      << ",\"actuation_timestamp_ns\":" << shape.actuation_timestamp_ns
      << ",\"published_ns\":" << shape.published_ns << ",\"received_ns\":" << received_ns << "}";
  return out.str();
}

std::string errorToJson(const ccr_ModelError& e, int64_t received_ns) {
  std::ostringstream out;
  out << "{\"sensor_id\":" << jsonQuoted(e.sensor_id) << ",\"system_id\":" << jsonQuoted(e.system_id)
      << ",\"robot\":" << jsonQuoted(e.robot) << ",\"position_error_mm\":" << jsonNumber(e.position_error_mm)
      << ",\"orientation_error_deg\":" << jsonNumber(e.orientation_error_deg) << ",\"model_position_mm\":["
      << jsonNumber(e.model_position_mm[0]) << "," << jsonNumber(e.model_position_mm[1]) << ","
      << jsonNumber(e.model_position_mm[2]) << "],\"tracker_position_mm\":["
      << jsonNumber(e.tracker_position_mm[0]) << "," << jsonNumber(e.tracker_position_mm[1]) << ","
      << jsonNumber(e.tracker_position_mm[2]) << "],\"tracker_timestamp_ns\":" << e.tracker_timestamp_ns
      << ",\"model_before_ns\":" << e.model_before_ns << ",\"model_after_ns\":" << e.model_after_ns
      << ",\"tracker_sequence\":" << e.tracker_sequence;
  if (received_ns > 0) out << ",\"received_ns\":" << received_ns;
  out << "}";
  return out.str();
}

std::string statusToJson(const ccr_BridgeStatus& s, int64_t received_ns) {
  std::ostringstream out;
  out << "{\"system_id\":" << jsonQuoted(s.system_id) << ",\"state\":\"" << stateName(s.state)
      << "\",\"received\":" << s.received << ",\"rejected\":" << s.rejected
      << ",\"unknown_ids\":" << s.unknown_ids << ",\"solved\":" << s.solved
      << ",\"superseded\":" << s.superseded << ",\"consumed\":" << s.consumed
      << ",\"published\":" << s.published << ",\"not_converged\":" << s.not_converged
      << ",\"cold_fallbacks\":" << s.cold_fallbacks << ",\"tracker_received\":" << s.tracker_received
      << ",\"tracker_dropouts\":" << s.tracker_dropouts << ",\"tracker_unmatched\":" << s.tracker_unmatched
      << ",\"errors_published\":" << s.errors_published << ",\"timestamp_ns\":" << s.timestamp_ns
      << ",\"last_problem\":" << jsonQuoted(s.last_problem);
  if (received_ns > 0) out << ",\"received_ns\":" << received_ns;
  out << "}";
  return out.str();
}

}  // namespace ccr::dds
