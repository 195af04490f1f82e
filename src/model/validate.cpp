// Every semantic check of a case, first problem wins (validate.hpp). The
// messages quote values the way the user wrote them and name the field the
// way the case document spells it.
#include "ccr/validate.hpp"

#include <array>
#include <cmath>
#include <map>
#include <string>

#include "numerics/number_text.hpp"

namespace ccr {
namespace {

std::string indexed(const std::string& path, size_t index) {
  return path + "[" + std::to_string(index) + "]";
}
std::string member(const std::string& path, const char* field) { return path + "." + field; }
std::string quoted(const std::string& name) { return "\"" + name + "\""; }

using Check = std::optional<FieldError>;

Check finite(double value, const std::string& path) {
  if (std::isfinite(value)) return std::nullopt;
  return FieldError{path, numberText(value) + " is not a finite number"};
}

Check finitePositive(double value, const std::string& path) {
  if (auto error = finite(value, path)) return error;
  if (value > 0.0) return std::nullopt;
  return FieldError{path, numberText(value) + " is not positive"};
}

/// Positive and at most `max`: far beyond any catheter, but finite enough
/// for the SND scales built from it (1e300 mm overflows them into NaN).
Check positiveAtMost(double value, double max, const std::string& path) {
  if (auto error = finitePositive(value, path)) return error;
  if (value <= max) return std::nullopt;
  return FieldError{path, numberText(value) + " is above " + numberText(max)};
}
constexpr double kMaxLengthMm = 1e5;        // 100 m
constexpr double kMaxStiffnessNmm2 = 1e15;  // a steel bar of 0.4 m diameter
constexpr double kMaxKnobGain = 1e3;        // a knob a thousand times off is a unit error, not friction
constexpr double kMaxRigidityN = 1e15;      // EA, GA: far stiffer than any rod (a 1 m^2 steel bar is 2e11 N)

Check finiteVec3(const Vec3& v, const std::string& path) {
  for (int i = 0; i < 3; ++i)
    if (auto error = finite(v[i], indexed(path, i))) return error;
  return std::nullopt;
}

/// Finite and far enough from zero to be normalised into a rotation.
Check rotationQuat(const Quat& q, const std::string& path) {
  const double wxyz[4] = {q.w(), q.x(), q.y(), q.z()};
  for (int i = 0; i < 4; ++i)
    if (auto error = finite(wxyz[i], indexed(path, i))) return error;
  if (!(q.norm() > 1e-12))
    return FieldError{path, "has norm " + numberText(q.norm()) + "; a rotation needs a non-zero quaternion"};
  return std::nullopt;
}

/// A rotation given by the tracker setup: finite and of unit norm (to
/// 1e-3: printed quaternions carry a few digits); a registration far from
/// unit length is a mistake, not a rounding.
Check unitQuat(const Quat& q, const std::string& path) {
  if (auto error = rotationQuat(q, path)) return error;
  if (std::abs(q.norm() - 1.0) <= 1e-3) return std::nullopt;
  return FieldError{path, "has norm " + numberText(q.norm()) + "; a rotation needs a unit quaternion"};
}

Check range(const std::optional<Range>& r, const std::string& path) {
  if (!r) return std::nullopt;
  if (auto error = finite(r->lo, indexed(path, 0))) return error;
  if (auto error = finite(r->hi, indexed(path, 1))) return error;
  if (r->lo > r->hi) return FieldError{path, "lo " + numberText(r->lo) + " is above hi " + numberText(r->hi)};
  return std::nullopt;
}

Check countLimit(size_t count, int limit, const char* what) {
  if (count <= static_cast<size_t>(limit)) return std::nullopt;
  return FieldError{what,
                    std::to_string(count) + " " + what + " exceed the limit of " + std::to_string(limit)};
}

Check checkRobot(const RobotSpec& robot, const std::string& path) {
  if (robot.segments.empty())
    return FieldError{member(path, "segments"), "a robot needs at least one segment"};
  if (robot.segments.size() > static_cast<size_t>(kMaxSegmentsPerRobot))
    return FieldError{member(path, "segments"), std::to_string(robot.segments.size()) +
                                                    " segments exceed the limit of " +
                                                    std::to_string(kMaxSegmentsPerRobot)};
  std::map<std::string, size_t> segment_index;
  std::optional<size_t> steerable_segment;
  for (size_t i = 0; i < robot.segments.size(); ++i) {
    const SegmentSpec& segment = robot.segments[i];
    const std::string segment_path = indexed(member(path, "segments"), i);
    const std::string name_path = member(segment_path, "name");
    if (segment.name.empty()) return FieldError{name_path, "is empty; a point names its segment"};
    // "tip" names the last segment's end; a segment may carry that name only
    // if it is the last one (then both mean the same point).
    if (segment.name == "tip" && i + 1 != robot.segments.size())
      return FieldError{name_path, "\"tip\" is reserved for the last segment's end, but this is segment " +
                                       std::to_string(i) + " of " + std::to_string(robot.segments.size())};
    if (auto [it, inserted] = segment_index.emplace(segment.name, i); !inserted)
      return FieldError{name_path, "duplicate segment name " + quoted(segment.name) + " (also segments[" +
                                       std::to_string(it->second) + "])"};
    if (auto error = positiveAtMost(segment.length_mm, kMaxLengthMm, member(segment_path, "length_mm")))
      return error;
    if (auto error = positiveAtMost(segment.ei1_nmm2, kMaxStiffnessNmm2, member(segment_path, "ei1_nmm2")))
      return error;
    if (auto error = positiveAtMost(segment.ei2_nmm2, kMaxStiffnessNmm2, member(segment_path, "ei2_nmm2")))
      return error;
    if (auto error = positiveAtMost(segment.gj_nmm2, kMaxStiffnessNmm2, member(segment_path, "gj_nmm2")))
      return error;
    if (auto error = finiteVec3(segment.precurvature_per_mm, member(segment_path, "precurvature_per_mm")))
      return error;
    // A Cosserat segment needs both rigidities: one alone would leave the
    // other strain undefined (and a half-Kirchhoff rod is no model we state).
    if (segment.ea_n.has_value() != segment.ga_n.has_value()) {
      const bool has_ea = segment.ea_n.has_value();
      return FieldError{
          member(segment_path, has_ea ? "ga_n" : "ea_n"),
          std::string("is missing: ") + (has_ea ? "ea_n" : "ga_n") +
              " was given, and a stretching, shearing (Cosserat) segment needs both ea_n and ga_n"};
    }
    if (segment.ea_n) {
      if (auto error = positiveAtMost(*segment.ea_n, kMaxRigidityN, member(segment_path, "ea_n")))
        return error;
      if (auto error = positiveAtMost(*segment.ga_n, kMaxRigidityN, member(segment_path, "ga_n")))
        return error;
    }
    if (segment.outer_diameter_mm)
      if (auto error = positiveAtMost(*segment.outer_diameter_mm, kMaxLengthMm,
                                      member(segment_path, "outer_diameter_mm")))
        return error;
    if (segment.steerable) {
      // The knob and its default limits (contract: [-pi/L, pi/L]) refer to
      // "the" steerable segment: two would be ambiguous.
      if (steerable_segment)
        return FieldError{member(segment_path, "steerable"),
                          "robot already has a steerable segment (segments[" +
                              std::to_string(*steerable_segment) + "]); the knob drives one"};
      steerable_segment = i;
    }
  }

  const std::string base_path = member(path, "base");
  if (auto error = finiteVec3(robot.base.position_mm, member(base_path, "position_mm"))) return error;
  if (auto error = rotationQuat(robot.base.orientation, member(base_path, "orientation_wxyz"))) return error;

  // The map from commanded to model actuation (a calibration's fit).
  if (auto error = positiveAtMost(robot.knob_gain, kMaxKnobGain, member(path, "knob_gain"))) return error;
  if (auto error = finite(robot.knob_offset_per_mm, member(path, "knob_offset_per_mm"))) return error;
  if (auto error = finite(robot.insertion_offset_mm, member(path, "insertion_offset_mm"))) return error;
  if (auto error = finite(robot.rotation_offset_rad, member(path, "rotation_offset_rad"))) return error;

  const std::string actuation_path = member(path, "actuation");
  const std::string insertion_path = member(actuation_path, "insertion_mm");
  const double insertion_mm = robot.actuation.insertion_mm;
  const double first_length_mm = robot.segments.front().length_mm;
  // Commanded values; the model's insertion (plus the offset) must lie on the shaft.
  const double offset_mm = robot.insertion_offset_mm;
  const double lo_mm = 0.0 - offset_mm, hi_mm = first_length_mm - offset_mm;  // 0 - 0 is +0, not -0
  const std::string shifted =
      offset_mm == 0.0 ? "" : " (+ insertion_offset_mm " + numberText(offset_mm) + ")";
  if (auto error = finite(insertion_mm, insertion_path)) return error;
  if (insertion_mm < lo_mm)
    return FieldError{insertion_path, numberText(insertion_mm) + shifted + " is below 0"};
  if (insertion_mm > hi_mm)
    return FieldError{insertion_path, numberText(insertion_mm) + shifted +
                                          " is above the first segment's length " +
                                          numberText(first_length_mm)};
  if (auto error = finite(robot.actuation.rotation_rad, member(actuation_path, "rotation_rad"))) return error;
  if (auto error = finite(robot.actuation.curvature_per_mm, member(actuation_path, "curvature_per_mm")))
    return error;
  // The knob bends the steerable segment and nothing else: on a robot
  // without one a non-zero knob would be ignored, so it is a mistake in the case.
  if (!steerable_segment && robot.actuation.curvature_per_mm != 0.0)
    return FieldError{member(actuation_path, "curvature_per_mm"),
                      numberText(robot.actuation.curvature_per_mm) +
                          " is not 0, but the robot has no steerable segment for the knob to bend"};

  const std::string limits_path = member(path, "actuation_limits");
  const std::string insertion_limits_path = member(limits_path, "insertion_mm");
  if (auto error = range(robot.limits.insertion_mm, insertion_limits_path)) return error;
  if (robot.limits.insertion_mm &&
      (robot.limits.insertion_mm->lo < lo_mm || robot.limits.insertion_mm->hi > hi_mm))
    return FieldError{insertion_limits_path, "[" + numberText(robot.limits.insertion_mm->lo) + ", " +
                                                 numberText(robot.limits.insertion_mm->hi) + "] leaves [" +
                                                 numberText(lo_mm) + ", " + numberText(hi_mm) +
                                                 "], the first segment's length" +
                                                 (offset_mm == 0.0 ? "" : " less insertion_offset_mm")};
  if (auto error = range(robot.limits.rotation_rad, member(limits_path, "rotation_rad"))) return error;
  if (auto error = range(robot.limits.curvature_per_mm, member(limits_path, "curvature_per_mm")))
    return error;
  return std::nullopt;
}

/// A point resolved to indices; equal ones are the same physical point.
struct ResolvedPoint {
  int robot = -1;
  int segment = -1;
  int object = -1;
  bool operator==(const ResolvedPoint& o) const {
    return robot == o.robot && segment == o.segment && object == o.object;
  }
};

class Names {
 public:
  explicit Names(const CaseSpec& spec) : spec_(spec) {
    for (size_t i = 0; i < spec.robots.size(); ++i) robots_.emplace(spec.robots[i].name, static_cast<int>(i));
    for (size_t i = 0; i < spec.objects.size(); ++i)
      objects_.emplace(spec.objects[i].name, static_cast<int>(i));
  }

  /// Resolves `point` or says which of its fields is wrong (`path` is where
  /// its fields live: "couplings[0].a", or "loads[2]" whose fields are flat).
  Check resolve(const PointSpec& point, const std::string& path, ResolvedPoint* out) const {
    const bool names_robot_point = !point.robot.empty() || !point.segment_end.empty();
    if (point.isObject()) {
      if (names_robot_point)
        return FieldError{path, "names both object " + quoted(point.object) +
                                    " and a robot point; give either object or robot and segment_end"};
      auto it = objects_.find(point.object);
      if (it == objects_.end())
        return FieldError{member(path, "object"), "unknown object " + quoted(point.object)};
      out->object = it->second;
      return std::nullopt;
    }
    if (!names_robot_point) return FieldError{path, "names no point; give robot and segment_end, or object"};
    if (point.robot.empty())
      return FieldError{member(path, "robot"), "is missing (segment_end needs its robot)"};
    auto it = robots_.find(point.robot);
    if (it == robots_.end()) return FieldError{member(path, "robot"), "unknown robot " + quoted(point.robot)};
    const RobotSpec& robot = spec_.robots[it->second];
    if (point.segment_end.empty())
      return FieldError{member(path, "segment_end"),
                        "is missing; name a segment of robot " + quoted(point.robot) + " or \"tip\""};
    const int segment = resolveSegmentEnd(robot, point.segment_end);
    if (segment < 0)
      return FieldError{member(path, "segment_end"),
                        "robot " + quoted(point.robot) + " has no segment " + quoted(point.segment_end)};
    out->robot = it->second;
    out->segment = segment;
    return std::nullopt;
  }

 private:
  const CaseSpec& spec_;
  std::map<std::string, int> robots_;
  std::map<std::string, int> objects_;
};

Check checkCouplings(const CaseSpec& spec, const Names& names) {
  std::vector<bool> object_held(spec.objects.size(), false);
  // Per object: how many couplings of each kind (WELD, AXIAL_REVOLUTE, SPHERICAL) hold it.
  std::vector<std::array<int, 3>> held_by(spec.objects.size(), std::array<int, 3>{0, 0, 0});
  for (size_t i = 0; i < spec.couplings.size(); ++i) {
    const CouplingSpec& coupling = spec.couplings[i];
    const std::string path = indexed("couplings", i);
    ResolvedPoint a, b;
    if (auto error = names.resolve(coupling.a, member(path, "a"), &a)) return error;
    if (auto error = names.resolve(coupling.b, member(path, "b"), &b)) return error;
    if (b.object >= 0)
      return FieldError{member(path, "b.object"),
                        "an object must be end a of a coupling; offsets are in its frame"};
    if (a == b) return FieldError{path, "joins a point to itself"};
    if (a.object >= 0) {
      object_held[a.object] = true;
      ++held_by[a.object][static_cast<int>(coupling.kind)];
    }
    if (auto error = finiteVec3(coupling.offset_mm, member(path, "offset_mm"))) return error;
    if (auto error = rotationQuat(coupling.relative_orientation, member(path, "relative_orientation_wxyz")))
      return error;
  }
  for (size_t i = 0; i < spec.objects.size(); ++i) {
    if (!object_held[i])
      return FieldError{indexed("objects", i),
                        "object " + quoted(spec.objects[i].name) + " is held by no coupling"};
    // Without a WELD the object's rotation must still be fixed by its joints:
    // one AXIAL_REVOLUTE leaves it free about the axis, SPHERICAL joints at
    // fewer than three points (two, or all on one line) about their line.
    const auto& kinds = held_by[i];
    if (kinds[0] > 0) continue;
    const std::string name = quoted(spec.objects[i].name);
    if (kinds[1] + kinds[2] == 1)
      return FieldError{indexed("objects", i), "object " + name +
                                                   " is held by one joint that is not a WELD: it could turn "
                                                   "freely about it"};
    if (kinds[1] == 0) {
      std::vector<Vec3> points;
      for (const CouplingSpec& coupling : spec.couplings)
        if (coupling.a.isObject() && coupling.a.object == spec.objects[i].name)
          points.push_back(coupling.offset_mm);
      bool spread = false;  // some three points not on one line
      for (size_t p = 1; p < points.size() && !spread; ++p)
        for (size_t q = p + 1; q < points.size() && !spread; ++q) {
          const Vec3 u = points[p] - points[0], v = points[q] - points[0];
          spread = u.cross(v).norm() > 1e-9 * std::max(1.0, u.norm() * v.norm());
        }
      if (!spread)
        return FieldError{indexed("objects", i),
                          "object " + name +
                              " is held by SPHERICAL joints only, at points (offset_mm) on one line: it "
                              "could turn freely about that line"};
    }
  }
  return std::nullopt;
}

Check checkLoads(const CaseSpec& spec, const Names& names) {
  for (size_t i = 0; i < spec.loads.size(); ++i) {
    const LoadSpec& load = spec.loads[i];
    const std::string path = indexed("loads", i);
    ResolvedPoint at;
    if (auto error = names.resolve(load.at, path, &at)) return error;
    if (auto error = finiteVec3(load.point_mm, member(path, "point_mm"))) return error;
    // An application point elsewhere than the point itself is only defined
    // in an object's frame; on a robot point it would be silently ignored.
    if (!load.at.isObject() && !load.point_mm.isZero(0.0))
      return FieldError{member(path, "point_mm"), "only a load on an object has an application point"};
    if (auto error = finiteVec3(load.force_n, member(path, "force_n"))) return error;
    if (auto error = finiteVec3(load.moment_nmm, member(path, "moment_nmm"))) return error;
  }
  return std::nullopt;
}

Check checkSolver(const CaseSpec& spec) {
  const SolveOptions& options = spec.solver;
  const std::string wrench_path = "solver.initial_wrench";
  if (!options.initial_wrench.empty() && options.initial_wrench.size() != spec.couplings.size())
    return FieldError{wrench_path, "has " + std::to_string(options.initial_wrench.size()) +
                                       " entries, expected " + std::to_string(spec.couplings.size()) +
                                       " (one per coupling)"};
  for (size_t i = 0; i < options.initial_wrench.size(); ++i) {
    if (auto error =
            finiteVec3(options.initial_wrench[i].force_n, member(indexed(wrench_path, i), "force_n")))
      return error;
    if (auto error =
            finiteVec3(options.initial_wrench[i].moment_nmm, member(indexed(wrench_path, i), "moment_nmm")))
      return error;
  }
  // SolveOptions::validate() says "field: reason" in the options' own terms.
  const std::string problem = options.validate();
  if (problem.empty()) return std::nullopt;
  const size_t colon = problem.find(": ");
  if (colon == std::string::npos) return FieldError{"solver", problem};
  std::string field = problem.substr(0, colon);
  if (field.rfind("solver.", 0) != 0) field = "solver." + field;
  return FieldError{field, problem.substr(colon + 2)};
}

Check checkTracker(const CaseSpec& spec) {
  const TrackerSetupSpec& tracker = spec.tracker;
  if (tracker.registration) {
    const std::string path = "tracker.registration";
    if (auto error = finiteVec3(tracker.registration->position_mm, member(path, "position_mm"))) return error;
    if (auto error = unitQuat(tracker.registration->orientation, member(path, "orientation_wxyz")))
      return error;
  }
  std::map<std::string, size_t> mounted;
  for (size_t i = 0; i < tracker.sensors.size(); ++i) {
    const SensorMountSpec& sensor = tracker.sensors[i];
    const std::string path = indexed("tracker.sensors", i);
    bool known = false;
    for (const RobotSpec& robot : spec.robots) known = known || robot.name == sensor.robot;
    if (!known) return FieldError{member(path, "robot"), "unknown robot " + quoted(sensor.robot)};
    if (auto [it, inserted] = mounted.emplace(sensor.robot, i); !inserted)
      return FieldError{member(path, "robot"), "robot " + quoted(sensor.robot) +
                                                   " already has a sensor (tracker.sensors[" +
                                                   std::to_string(it->second) + "])"};
    const std::string on_tip = member(path, "on_tip");
    if (auto error = finiteVec3(sensor.on_tip.position_mm, member(on_tip, "position_mm"))) return error;
    if (auto error = unitQuat(sensor.on_tip.orientation, member(on_tip, "orientation_wxyz"))) return error;
  }
  return std::nullopt;
}

}  // namespace

int resolveSegmentEnd(const RobotSpec& robot, const std::string& segment_end) {
  if (robot.segments.empty()) return -1;
  if (segment_end == "tip") return static_cast<int>(robot.segments.size()) - 1;
  for (size_t i = 0; i < robot.segments.size(); ++i)
    if (robot.segments[i].name == segment_end) return static_cast<int>(i);
  return -1;
}

std::optional<FieldError> validateCase(const CaseSpec& spec) {
  if (spec.robots.empty()) return FieldError{"robots", "a case needs at least one robot"};
  if (auto error = countLimit(spec.robots.size(), kMaxRobots, "robots")) return error;
  if (auto error = countLimit(spec.objects.size(), kMaxObjects, "objects")) return error;
  if (auto error = countLimit(spec.couplings.size(), kMaxCouplings, "couplings")) return error;
  if (auto error = countLimit(spec.loads.size(), kMaxLoads, "loads")) return error;

  std::map<std::string, size_t> robot_index;
  for (size_t i = 0; i < spec.robots.size(); ++i) {
    const std::string path = indexed("robots", i);
    const std::string& name = spec.robots[i].name;
    if (name.empty()) return FieldError{member(path, "name"), "is empty; couplings and loads name robots"};
    if (auto [it, inserted] = robot_index.emplace(name, i); !inserted)
      return FieldError{member(path, "name"), "duplicate robot name " + quoted(name) + " (also robots[" +
                                                  std::to_string(it->second) + "])"};
    if (auto error = checkRobot(spec.robots[i], path)) return error;
  }

  std::map<std::string, size_t> object_index;
  for (size_t i = 0; i < spec.objects.size(); ++i) {
    const std::string path = member(indexed("objects", i), "name");
    const std::string& name = spec.objects[i].name;
    if (name.empty()) return FieldError{path, "is empty; couplings and loads name objects"};
    if (auto [it, inserted] = object_index.emplace(name, i); !inserted)
      return FieldError{path, "duplicate object name " + quoted(name) + " (also objects[" +
                                  std::to_string(it->second) + "])"};
  }

  const Names names(spec);
  if (auto error = checkCouplings(spec, names)) return error;
  if (auto error = checkLoads(spec, names)) return error;
  if (auto error = checkSolver(spec)) return error;
  if (auto error = checkShapePoints(spec.shape_points)) return error;
  return checkTracker(spec);
}

std::optional<FieldError> checkShapePoints(int shape_points) {
  if (shape_points < 0 || shape_points > kMaxShapePoints)
    return FieldError{"shape_points", std::to_string(shape_points) + " is outside [0, " +
                                          std::to_string(kMaxShapePoints) + "]"};
  return std::nullopt;
}

}  // namespace ccr
