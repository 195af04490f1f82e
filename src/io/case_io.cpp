// JSON <-> ccr.v1 messages <-> CaseSpec / Solution (docs/case-format.md).
//
// Parsing is protobuf's (JsonStringToMessage, unknown fields rejected); this
// file adds what it lacks. Before it, scanJson (json_scan.hpp) reads the
// document once for what protobuf either refuses with only a text snippet
// (syntax errors, a bare NaN / Infinity, a number beyond double range, 1e999)
// or accepts silently (a key given twice, the last kept; a number written as
// a string, even "0x64"), naming the field path. Protobuf accepts "NaN" /
// "Infinity" strings for doubles, so after it a reflective walk finds every
// non-finite number.
#include "ccr/case_io.hpp"

#include <google/protobuf/util/json_util.h>

#include <cctype>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <optional>
#include <stdexcept>
#include <vector>

#include "ccr/v1/ccr.pb.h"
#include "io/json_scan.hpp"
#include "numerics/number_text.hpp"

namespace ccr {
namespace {

namespace pb = google::protobuf;

[[noreturn]] void fail(std::string path, std::string reason) {
  throw InvalidInput(FieldError{std::move(path), std::move(reason)});
}

std::string indexed(const std::string& path, int index) { return path + "[" + std::to_string(index) + "]"; }

std::string member(const std::string& path, const std::string& field) {
  return path.empty() ? field : path + "." + field;
}

/// Collapses every run of whitespace (newlines included) into one space: the
/// CLI prints errors as exactly one line.
std::string oneLine(const std::string& text) {
  std::string out;
  bool pending_space = false;
  for (char c : text) {
    if (std::isspace(static_cast<unsigned char>(c))) {
      pending_space = !out.empty();
    } else {
      if (pending_space) out += ' ';
      pending_space = false;
      out += c;
    }
  }
  return out;
}

/// The names an enum field of the case format takes, for its messages.
constexpr const char* kCouplingKinds = "a coupling kind (WELD, AXIAL_REVOLUTE, SPHERICAL)";
constexpr const char* kLoadFrames = "a load frame (WORLD, LOCAL)";
constexpr const char* kFormulations = "a formulation (SND, UNSCALED)";
constexpr const char* kIntegrators = "an integrator (MAGNUS, RK4, EULER)";

/// Which of those an enum field at `path` ("couplings[0].kind") is; null if none.
const char* enumFieldWhat(const std::string& path) {
  auto endsWith = [&](const std::string& field) {
    return path.size() >= field.size() && path.compare(path.size() - field.size(), field.size(), field) == 0;
  };
  if (path.rfind("couplings[", 0) == 0 && endsWith(".kind")) return kCouplingKinds;
  if (path.rfind("loads[", 0) == 0 && endsWith(".frame")) return kLoadFrames;
  if (path == "solver.formulation") return kFormulations;
  if (path == "solver.integrator") return kIntegrators;
  return nullptr;
}

/// Protobuf's error "(robots[0]) bogus: Cannot find field." or
/// "(solver.max_iterations): invalid value 1.5 ..." as a FieldError.
FieldError protobufError(const std::string& status_message) {
  std::string message = oneLine(status_message);
  FieldError error{"", message};
  if (!message.empty() && message[0] == '(') {
    const size_t close = message.find(')');
    if (close != std::string::npos) {
      std::string path = message.substr(1, close - 1);
      std::string rest = message.substr(close + 1);
      if (!rest.empty() && rest[0] == ':') {
        rest = rest.substr(1);
      } else {
        // "(parent) field: reason": the field belongs to the path.
        const size_t colon = rest.find(':');
        if (colon != std::string::npos) {
          path = member(path, oneLine(rest.substr(0, colon)));
          rest = rest.substr(colon + 1);
        }
      }
      error = FieldError{path, oneLine(rest)};
    }
  } else {
    // Top-level fields come without the parenthesised parent: "bogus: Cannot find field."
    const size_t colon = message.find(": ");
    if (colon != std::string::npos && message.find(' ') > colon) {
      error = FieldError{message.substr(0, colon), message.substr(colon + 2)};
    }
  }
  if (error.reason == "Cannot find field.") error.reason = "unknown field (not part of the case format)";
  // An enum name that is none of the enum's ("kind": "BALL"): say which
  // names the field takes, as for a number outside the enum.
  // Protobuf says: invalid value "BALL" for type type.googleapis.com/ccr.v1.Coupling.Kind
  const std::string invalid = "invalid value ";
  const size_t enum_type = error.reason.find(" for type ");
  if (error.reason.rfind(invalid, 0) == 0 && enum_type != std::string::npos) {
    if (const char* what = enumFieldWhat(error.path))
      error.reason = error.reason.substr(invalid.size(), enum_type - invalid.size()) + " is not " + what;
  }
  if (error.reason == "Root element must be a message.")
    error.reason = "a case document must be a JSON object";
  return error;
}

/// Every double that protobuf accepted as "NaN" / "Infinity" (a string in
/// the JSON mapping), found by walking the message.
std::optional<FieldError> findNonFinite(const pb::Message& message, const std::string& path) {
  const pb::Reflection* reflection = message.GetReflection();
  std::vector<const pb::FieldDescriptor*> fields;
  reflection->ListFields(message, &fields);
  for (const pb::FieldDescriptor* field : fields) {
    const std::string field_path = member(path, field->name());
    if (field->cpp_type() == pb::FieldDescriptor::CPPTYPE_DOUBLE) {
      if (field->is_repeated()) {
        for (int i = 0; i < reflection->FieldSize(message, field); ++i) {
          const double v = reflection->GetRepeatedDouble(message, field, i);
          if (!std::isfinite(v))
            return FieldError{indexed(field_path, i), numberText(v) + " is not a finite number"};
        }
      } else {
        const double v = reflection->GetDouble(message, field);
        if (!std::isfinite(v)) return FieldError{field_path, numberText(v) + " is not a finite number"};
      }
    } else if (field->cpp_type() == pb::FieldDescriptor::CPPTYPE_MESSAGE) {
      if (field->is_repeated()) {
        for (int i = 0; i < reflection->FieldSize(message, field); ++i) {
          if (auto error =
                  findNonFinite(reflection->GetRepeatedMessage(message, field, i), indexed(field_path, i)))
            return error;
        }
      } else if (auto error = findNonFinite(reflection->GetMessage(message, field), field_path)) {
        return error;
      }
    }
  }
  return std::nullopt;
}

// ---------------------------------------------------------------------------
// ccr.v1 messages -> CaseSpec, checking vector lengths.
// ---------------------------------------------------------------------------
void expectEntries(const pb::RepeatedField<double>& values, int expected, const std::string& path,
                   const char* layout) {
  if (values.size() != expected)
    fail(path, "has " + std::to_string(values.size()) + " entries, expected " + std::to_string(expected) +
                   " " + layout);
}

Vec3 readVec3(const pb::RepeatedField<double>& values, const std::string& path) {
  if (values.empty()) return Vec3::Zero();
  expectEntries(values, 3, path, "[x, y, z]");
  return Vec3(values[0], values[1], values[2]);
}

Quat readQuat(const pb::RepeatedField<double>& values, const std::string& path) {
  if (values.empty()) return Quat::Identity();
  expectEntries(values, 4, path, "[w, x, y, z]");
  return quatFromWxyz(values[0], values[1], values[2], values[3]);
}

std::optional<Range> readRange(const pb::RepeatedField<double>& values, const std::string& path) {
  if (values.empty()) return std::nullopt;
  expectEntries(values, 2, path, "[lo, hi]");
  return Range{values[0], values[1]};
}

PoseSpec readPose(const v1::Pose& pose, const std::string& path) {
  PoseSpec spec;
  spec.position_mm = readVec3(pose.position_mm(), member(path, "position_mm"));
  spec.orientation = readQuat(pose.orientation_wxyz(), member(path, "orientation_wxyz"));
  return spec;
}

RobotSpec readRobot(const v1::Robot& robot, const std::string& path) {
  RobotSpec spec;
  spec.name = robot.name();
  spec.base = readPose(robot.base(), member(path, "base"));
  for (int i = 0; i < robot.segments_size(); ++i) {
    const v1::Segment& segment = robot.segments(i);
    SegmentSpec s;
    s.name = segment.name();
    s.length_mm = segment.length_mm();
    s.ei1_nmm2 = segment.ei1_nmm2();
    s.ei2_nmm2 = segment.ei2_nmm2();
    s.gj_nmm2 = segment.gj_nmm2();
    s.precurvature_per_mm = readVec3(segment.precurvature_per_mm(),
                                     member(indexed(member(path, "segments"), i), "precurvature_per_mm"));
    s.steerable = segment.steerable();
    if (segment.has_ea_n()) s.ea_n = segment.ea_n();
    if (segment.has_ga_n()) s.ga_n = segment.ga_n();
    if (segment.has_outer_diameter_mm()) s.outer_diameter_mm = segment.outer_diameter_mm();
    spec.segments.push_back(std::move(s));
  }
  spec.actuation.insertion_mm = robot.actuation().insertion_mm();
  spec.actuation.rotation_rad = robot.actuation().rotation_rad();
  spec.actuation.curvature_per_mm = robot.actuation().curvature_per_mm();
  const std::string limits_path = member(path, "actuation_limits");
  const v1::ActuationLimits& limits = robot.actuation_limits();
  spec.limits.insertion_mm = readRange(limits.insertion_mm(), member(limits_path, "insertion_mm"));
  spec.limits.rotation_rad = readRange(limits.rotation_rad(), member(limits_path, "rotation_rad"));
  spec.limits.curvature_per_mm =
      readRange(limits.curvature_per_mm(), member(limits_path, "curvature_per_mm"));
  if (robot.has_knob_gain()) spec.knob_gain = robot.knob_gain();
  if (robot.has_knob_offset_per_mm()) spec.knob_offset_per_mm = robot.knob_offset_per_mm();
  if (robot.has_insertion_offset_mm()) spec.insertion_offset_mm = robot.insertion_offset_mm();
  if (robot.has_rotation_offset_rad()) spec.rotation_offset_rad = robot.rotation_offset_rad();
  return spec;
}

TrackerSetupSpec readTracker(const v1::TrackerSetup& tracker, const std::string& path) {
  TrackerSetupSpec spec;
  if (tracker.has_registration())
    spec.registration = readPose(tracker.registration(), member(path, "registration"));
  for (int i = 0; i < tracker.sensors_size(); ++i) {
    const std::string sensor_path = indexed(member(path, "sensors"), i);
    spec.sensors.push_back(SensorMountSpec{
        tracker.sensors(i).robot(), readPose(tracker.sensors(i).on_tip(), member(sensor_path, "on_tip"))});
  }
  return spec;
}

PointSpec readPoint(const v1::PointRef& point) {
  return PointSpec{point.robot(), point.segment_end(), point.object()};
}

/// Proto3 enums are open: a JSON number outside the enum parses and would
/// silently read as the default. `what` ("a coupling kind (...)") is for the message.
void expectEnumValue(bool valid, int value, const std::string& path, const char* what) {
  if (!valid) fail(path, std::to_string(value) + " is not " + what);
}

SolveOptions readSolverOptions(const v1::SolverOptions& solver, const std::string& path) {
  expectEnumValue(v1::SolverOptions::Formulation_IsValid(solver.formulation()), solver.formulation(),
                  member(path, "formulation"), kFormulations);
  expectEnumValue(v1::SolverOptions::Integrator_IsValid(solver.integrator()), solver.integrator(),
                  member(path, "integrator"), kIntegrators);
  SolveOptions options;  // every field left out keeps the library's default
  options.formulation =
      solver.formulation() == v1::SolverOptions::UNSCALED ? Formulation::kUnscaled : Formulation::kSnd;
  switch (solver.integrator()) {
    case v1::SolverOptions::RK4:
      options.integrator = Integrator::kRk4;
      break;
    case v1::SolverOptions::EULER:
      options.integrator = Integrator::kEuler;
      break;
    default:
      options.integrator = Integrator::kMagnus;
      break;
  }
  if (solver.has_max_step_mm()) options.max_step_mm = solver.max_step_mm();
  if (solver.has_max_iterations()) options.max_iterations = solver.max_iterations();
  if (solver.has_tolerance()) options.tolerance = solver.tolerance();
  if (solver.has_length_scale_mm()) options.length_scale_mm = solver.length_scale_mm();
  if (solver.has_rigidity_scale_nmm2()) options.rigidity_scale_nmm2 = solver.rigidity_scale_nmm2();
  if (solver.has_euler_elements_per_rod()) options.euler_elements_per_rod = solver.euler_elements_per_rod();
  if (solver.has_max_continuation_steps()) options.max_continuation_steps = solver.max_continuation_steps();
  if (solver.has_initial_path_step()) options.initial_path_step = solver.initial_path_step();
  if (solver.has_min_path_step()) options.min_path_step = solver.min_path_step();
  for (int i = 0; i < solver.initial_wrench_size(); ++i) {
    const std::string wrench_path = indexed(member(path, "initial_wrench"), i);
    InitialWrench wrench;
    wrench.force_n = readVec3(solver.initial_wrench(i).force_n(), member(wrench_path, "force_n"));
    wrench.moment_nmm = readVec3(solver.initial_wrench(i).moment_nmm(), member(wrench_path, "moment_nmm"));
    options.initial_wrench.push_back(wrench);
  }
  return options;
}

CaseSpec readCase(const v1::Case& message) {
  CaseSpec spec;
  for (int i = 0; i < message.robots_size(); ++i)
    spec.robots.push_back(readRobot(message.robots(i), indexed("robots", i)));
  for (const v1::Object& object : message.objects()) spec.objects.push_back(ObjectSpec{object.name()});
  for (int i = 0; i < message.couplings_size(); ++i) {
    const v1::Coupling& coupling = message.couplings(i);
    const std::string path = indexed("couplings", i);
    expectEnumValue(v1::Coupling::Kind_IsValid(coupling.kind()), coupling.kind(), member(path, "kind"),
                    kCouplingKinds);
    CouplingSpec c;
    switch (coupling.kind()) {
      case v1::Coupling::AXIAL_REVOLUTE:
        c.kind = CouplingKind::kAxialRevolute;
        break;
      case v1::Coupling::SPHERICAL:
        c.kind = CouplingKind::kSpherical;
        break;
      default:
        c.kind = CouplingKind::kWeld;
        break;
    }
    c.a = readPoint(coupling.a());
    c.b = readPoint(coupling.b());
    c.offset_mm = readVec3(coupling.offset_mm(), member(path, "offset_mm"));
    c.relative_orientation =
        readQuat(coupling.relative_orientation_wxyz(), member(path, "relative_orientation_wxyz"));
    spec.couplings.push_back(c);
  }
  for (int i = 0; i < message.loads_size(); ++i) {
    const v1::Load& load = message.loads(i);
    const std::string path = indexed("loads", i);
    expectEnumValue(v1::Load::Frame_IsValid(load.frame()), load.frame(), member(path, "frame"), kLoadFrames);
    LoadSpec l;
    l.at = PointSpec{load.robot(), load.segment_end(), load.object()};
    l.point_mm = readVec3(load.point_mm(), member(path, "point_mm"));
    l.force_n = readVec3(load.force_n(), member(path, "force_n"));
    l.moment_nmm = readVec3(load.moment_nmm(), member(path, "moment_nmm"));
    l.frame = load.frame() == v1::Load::LOCAL ? LoadFrame::kLocal : LoadFrame::kWorld;
    spec.loads.push_back(l);
  }
  spec.solver = readSolverOptions(message.solver(), "solver");
  spec.shape_points = message.shape_points();
  if (message.has_tracker()) spec.tracker = readTracker(message.tracker(), "tracker");
  return spec;
}

// ---------------------------------------------------------------------------
// CaseSpec / Solution -> ccr.v1 messages.
// ---------------------------------------------------------------------------
void writeVec3(const Vec3& v, pb::RepeatedField<double>* out) {
  out->Clear();
  for (int i = 0; i < 3; ++i) out->Add(v[i]);
}

void writeQuat(const Quat& q, pb::RepeatedField<double>* out) {
  out->Clear();
  out->Add(q.w());
  out->Add(q.x());
  out->Add(q.y());
  out->Add(q.z());
}

void writeRange(const std::optional<Range>& range, pb::RepeatedField<double>* out) {
  if (!range) return;
  out->Add(range->lo);
  out->Add(range->hi);
}

void writePoint(const PointSpec& point, v1::PointRef* out) {
  out->set_robot(point.robot);
  out->set_segment_end(point.segment_end);
  out->set_object(point.object);
}

v1::Case writeCase(const CaseSpec& spec) {
  v1::Case message;
  for (const RobotSpec& robot : spec.robots) {
    v1::Robot* r = message.add_robots();
    r->set_name(robot.name);
    writeVec3(robot.base.position_mm, r->mutable_base()->mutable_position_mm());
    writeQuat(robot.base.orientation, r->mutable_base()->mutable_orientation_wxyz());
    for (const SegmentSpec& segment : robot.segments) {
      v1::Segment* s = r->add_segments();
      s->set_name(segment.name);
      s->set_length_mm(segment.length_mm);
      s->set_ei1_nmm2(segment.ei1_nmm2);
      s->set_ei2_nmm2(segment.ei2_nmm2);
      s->set_gj_nmm2(segment.gj_nmm2);
      if (!segment.precurvature_per_mm.isZero(0.0))
        writeVec3(segment.precurvature_per_mm, s->mutable_precurvature_per_mm());
      s->set_steerable(segment.steerable);
      if (segment.ea_n) s->set_ea_n(*segment.ea_n);
      if (segment.ga_n) s->set_ga_n(*segment.ga_n);
      if (segment.outer_diameter_mm) s->set_outer_diameter_mm(*segment.outer_diameter_mm);
    }
    r->mutable_actuation()->set_insertion_mm(robot.actuation.insertion_mm);
    r->mutable_actuation()->set_rotation_rad(robot.actuation.rotation_rad);
    r->mutable_actuation()->set_curvature_per_mm(robot.actuation.curvature_per_mm);
    if (robot.limits.insertion_mm || robot.limits.rotation_rad || robot.limits.curvature_per_mm) {
      v1::ActuationLimits* limits = r->mutable_actuation_limits();
      writeRange(robot.limits.insertion_mm, limits->mutable_insertion_mm());
      writeRange(robot.limits.rotation_rad, limits->mutable_rotation_rad());
      writeRange(robot.limits.curvature_per_mm, limits->mutable_curvature_per_mm());
    }
    // Only when not the identity: a case without them keeps its message
    // (and so ccrd's description hash) as it was.
    if (robot.knob_gain != 1.0) r->set_knob_gain(robot.knob_gain);
    if (robot.knob_offset_per_mm != 0.0) r->set_knob_offset_per_mm(robot.knob_offset_per_mm);
    if (robot.insertion_offset_mm != 0.0) r->set_insertion_offset_mm(robot.insertion_offset_mm);
    if (robot.rotation_offset_rad != 0.0) r->set_rotation_offset_rad(robot.rotation_offset_rad);
  }
  for (const ObjectSpec& object : spec.objects) message.add_objects()->set_name(object.name);
  for (const CouplingSpec& coupling : spec.couplings) {
    v1::Coupling* c = message.add_couplings();
    c->set_kind(coupling.kind == CouplingKind::kAxialRevolute ? v1::Coupling::AXIAL_REVOLUTE
                : coupling.kind == CouplingKind::kSpherical   ? v1::Coupling::SPHERICAL
                                                              : v1::Coupling::WELD);
    writePoint(coupling.a, c->mutable_a());
    writePoint(coupling.b, c->mutable_b());
    writeVec3(coupling.offset_mm, c->mutable_offset_mm());
    writeQuat(coupling.relative_orientation, c->mutable_relative_orientation_wxyz());
  }
  for (const LoadSpec& load : spec.loads) {
    v1::Load* l = message.add_loads();
    l->set_robot(load.at.robot);
    l->set_segment_end(load.at.segment_end);
    l->set_object(load.at.object);
    if (load.at.isObject() || !load.point_mm.isZero(0.0)) writeVec3(load.point_mm, l->mutable_point_mm());
    writeVec3(load.force_n, l->mutable_force_n());
    writeVec3(load.moment_nmm, l->mutable_moment_nmm());
    l->set_frame(load.frame == LoadFrame::kLocal ? v1::Load::LOCAL : v1::Load::WORLD);
  }
  const SolveOptions& options = spec.solver;
  v1::SolverOptions* solver = message.mutable_solver();
  solver->set_formulation(options.formulation == Formulation::kUnscaled ? v1::SolverOptions::UNSCALED
                                                                        : v1::SolverOptions::SND);
  solver->set_integrator(options.integrator == Integrator::kRk4     ? v1::SolverOptions::RK4
                         : options.integrator == Integrator::kEuler ? v1::SolverOptions::EULER
                                                                    : v1::SolverOptions::MAGNUS);
  solver->set_max_step_mm(options.max_step_mm);
  solver->set_max_iterations(options.max_iterations);
  solver->set_tolerance(options.tolerance);
  solver->set_length_scale_mm(options.length_scale_mm);
  solver->set_rigidity_scale_nmm2(options.rigidity_scale_nmm2);
  for (const InitialWrench& wrench : options.initial_wrench) {
    v1::Wrench* w = solver->add_initial_wrench();
    writeVec3(wrench.force_n, w->mutable_force_n());
    writeVec3(wrench.moment_nmm, w->mutable_moment_nmm());
  }
  solver->set_euler_elements_per_rod(options.euler_elements_per_rod);
  solver->set_max_continuation_steps(options.max_continuation_steps);
  solver->set_initial_path_step(options.initial_path_step);
  solver->set_min_path_step(options.min_path_step);
  message.set_shape_points(spec.shape_points);
  if (!spec.tracker.empty()) {
    v1::TrackerSetup* tracker = message.mutable_tracker();
    if (spec.tracker.registration) {
      writeVec3(spec.tracker.registration->position_mm,
                tracker->mutable_registration()->mutable_position_mm());
      writeQuat(spec.tracker.registration->orientation,
                tracker->mutable_registration()->mutable_orientation_wxyz());
    }
    for (const SensorMountSpec& sensor : spec.tracker.sensors) {
      v1::SensorMount* s = tracker->add_sensors();
      s->set_robot(sensor.robot);
      writeVec3(sensor.on_tip.position_mm, s->mutable_on_tip()->mutable_position_mm());
      writeQuat(sensor.on_tip.orientation, s->mutable_on_tip()->mutable_orientation_wxyz());
    }
  }
  return message;
}

void writePose(const PoseResult& pose, v1::Pose* out) {
  writeVec3(pose.position_mm, out->mutable_position_mm());
  writeQuat(pose.orientation, out->mutable_orientation_wxyz());
}

v1::SolveResult writeSolution(const Solution& solution) {
  const SolveSummary& summary = solution.summary;
  v1::SolveResult result;
  result.set_converged(summary.converged);
  result.set_iterations(summary.iterations);
  result.set_sweeps(summary.sweeps);
  result.set_residual_position_mm(summary.residual_position_mm);
  result.set_residual_orientation_rad(summary.residual_orientation_rad);
  result.set_solve_time_us(summary.solve_time_us);
  result.set_continuation_steps(summary.continuation_steps);
  result.set_elastic_energy_nmm(summary.elastic_energy_nmm);
  if (summary.branch_ambiguous) {
    result.set_branch_ambiguous(true);
    result.set_ambiguous_at_t(summary.ambiguous_at_t);
  }
  result.set_termination(terminationName(summary.termination));
  result.set_path_outcome(pathOutcomeName(summary.path_outcome));
  for (const RobotResult& robot : solution.robots) {
    v1::RobotResult* r = result.add_robots();
    r->set_name(robot.name);
    writePose(robot.tip, r->mutable_tip());
    for (const ShapeSample& sample : robot.shape) {
      v1::ShapeSample* s = r->add_shape();
      s->set_s_mm(sample.s_mm);
      writeVec3(sample.position_mm, s->mutable_position_mm());
      writeQuat(sample.orientation, s->mutable_orientation_wxyz());
      writeVec3(sample.force_n, s->mutable_force_n());
      writeVec3(sample.moment_nmm, s->mutable_moment_nmm());
    }
  }
  for (const CouplingResult& coupling : solution.couplings) {
    v1::Wrench* w = result.add_couplings();
    writeVec3(coupling.force_n, w->mutable_force_n());
    writeVec3(coupling.moment_nmm, w->mutable_moment_nmm());
  }
  for (const ObjectResult& object : solution.objects) {
    v1::ObjectResult* o = result.add_objects();
    o->set_name(object.name);
    writePose(object.pose, o->mutable_pose());
  }
  return result;
}

std::string toJson(const pb::Message& message, bool pretty, bool always_print_primitive_fields) {
  pb::util::JsonPrintOptions options;
  options.preserve_proto_field_names = true;
  options.always_print_primitive_fields = always_print_primitive_fields;
  options.add_whitespace = pretty;
  std::string out;
  const auto status = pb::util::MessageToJsonString(message, &out, options);
  // Only a message with unset required fields or a broken descriptor fails
  // to print; neither can happen with ccr.v1, so this is a programming error.
  if (!status.ok())
    throw std::logic_error("printing " + message.GetTypeName() + ": " + oneLine(status.ToString()));
  return out;
}

}  // namespace

v1::Case caseMessageFromJson(const std::string& text) {
  v1::Case message;
  if (auto problem = scanJson(text, v1::Case::descriptor())) throw InvalidInput(*problem);
  pb::util::JsonParseOptions options;
  options.ignore_unknown_fields = false;
  const auto status = pb::util::JsonStringToMessage(text, &message, options);
  if (!status.ok()) throw InvalidInput(protobufError(std::string(status.message())));
  if (auto problem = findNonFinite(message, "")) throw InvalidInput(*problem);
  return message;
}

CaseSpec caseFromProto(const v1::Case& message) {
  // Off the wire a double may be NaN or Infinity directly; JSON documents
  // were checked already, which costs one more walk of a small message.
  if (auto problem = findNonFinite(message, "")) throw InvalidInput(*problem);
  if (!message.system_id().empty())
    fail("system_id", "names a system registered with ccrd; solving in-process needs the full description");
  if (message.actuation_size() > 0)
    fail("actuation",
         "goes with a system_id (ccrd only); give each robot's actuation in robots[i].actuation");
  return readCase(message);
}

SolveOptions solverOptionsFromProto(const v1::SolverOptions& message) {
  if (auto problem = findNonFinite(message, "solver")) throw InvalidInput(*problem);
  return readSolverOptions(message, "solver");
}

CaseSpec parseCaseJson(const std::string& text) { return caseFromProto(caseMessageFromJson(text)); }

v1::Case caseToProto(const CaseSpec& spec) { return writeCase(spec); }

v1::SolveResult solutionToProto(const Solution& solution) { return writeSolution(solution); }

std::string solveResultToJson(const v1::SolveResult& result, bool pretty) {
  return toJson(result, pretty, true);
}

CaseSpec loadCaseFile(const std::string& path) {
  // A case is a few kB; refusing huge files keeps a typo (a binary, a log)
  // from being read into memory whole.
  constexpr std::streamoff kMaxCaseFileBytes = 64 << 20;
  std::error_code ignored;
  if (std::filesystem::is_directory(path, ignored)) fail(path, "is a directory, not a case file");
  std::ifstream file(path, std::ios::binary);
  if (!file) fail(path, "cannot open the case file");
  file.seekg(0, std::ios::end);
  const std::streamoff size = file.tellg();
  if (size < 0) fail(path, "cannot read the case file");
  if (size > kMaxCaseFileBytes) fail(path, "case file is larger than 64 MiB");
  file.seekg(0, std::ios::beg);
  std::string text(static_cast<size_t>(size), '\0');
  if (!file.read(text.data(), size)) fail(path, "cannot read the case file");
  return parseCaseJson(text);
}

std::string caseToJson(const CaseSpec& spec, bool pretty) { return toJson(writeCase(spec), pretty, false); }

std::string solutionToJson(const Solution& solution, bool pretty) {
  return solveResultToJson(writeSolution(solution), pretty);
}

}  // namespace ccr
