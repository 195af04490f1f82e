#include "ccr/actuation.hpp"

#include <algorithm>

namespace ccr {

const char* inputName(ActuationInput input) {
  switch (input) {
    case ActuationInput::kInsertion:
      return "insertion_mm";
    case ActuationInput::kRotation:
      return "rotation_rad";
    case ActuationInput::kCurvature:
      return "curvature_per_mm";
  }
  return "?";
}

std::string actuationName(const System& system, const ActuationRef& ref) {
  return system.robots()[ref.robot].name + "." + inputName(ref.input);
}

std::vector<ActuationRef> allActuations(const System& system) {
  std::vector<ActuationRef> all;
  for (int i = 0; i < static_cast<int>(system.robots().size()); ++i)
    for (int k = 0; k < 3; ++k) all.push_back({i, static_cast<ActuationInput>(k)});
  return all;
}

std::vector<ActuationRef> movableActuations(const System& system) {
  std::vector<ActuationRef> movable;
  for (const ActuationRef& ref : allActuations(system)) {
    const Range r = actuationLimit(system, ref);
    if (r.lo < r.hi) movable.push_back(ref);
  }
  return movable;
}

std::vector<ActuationRef> parseActuationList(const System& system, const std::string& list,
                                             const std::string& field) {
  std::vector<ActuationRef> refs;
  auto add = [&](const ActuationRef& ref) {
    if (std::find(refs.begin(), refs.end(), ref) == refs.end()) refs.push_back(ref);
  };
  std::string robots;
  for (const Robot& r : system.robots()) robots += (robots.empty() ? "" : ", ") + r.name;
  size_t start = 0;
  for (;;) {
    const size_t comma = list.find(',', start);
    const std::string name =
        list.substr(start, comma == std::string::npos ? std::string::npos : comma - start);
    if (name.empty())
      throw InvalidInput({field, "empty actuation name in \"" + list +
                                     "\" (expected ROBOT.insertion_mm, "
                                     "ROBOT.rotation_rad or "
                                     "ROBOT.curvature_per_mm)"});
    const int whole_robot = system.robotIndex(name);
    if (whole_robot >= 0) {
      for (int k = 0; k < 3; ++k) add({whole_robot, static_cast<ActuationInput>(k)});
    } else {
      const size_t dot = name.rfind('.');
      const int robot = dot == std::string::npos ? -1 : system.robotIndex(name.substr(0, dot));
      const std::string input = dot == std::string::npos ? "" : name.substr(dot + 1);
      int k = -1;
      for (int j = 0; j < 3; ++j)
        if (input == inputName(static_cast<ActuationInput>(j))) k = j;
      if (robot < 0 || k < 0)
        throw InvalidInput({field, "unknown actuation \"" + name +
                                       "\" (expected ROBOT.insertion_mm, ROBOT.rotation_rad or "
                                       "ROBOT.curvature_per_mm with ROBOT one of: " +
                                       robots + ")"});
      add({robot, static_cast<ActuationInput>(k)});
    }
    if (comma == std::string::npos) break;
    start = comma + 1;
  }
  std::sort(refs.begin(), refs.end(),
            [](const ActuationRef& a, const ActuationRef& b) { return a.column() < b.column(); });
  return refs;
}

double actuationValue(const std::vector<Actuation>& q, const ActuationRef& ref) {
  const Actuation& a = q[ref.robot];
  switch (ref.input) {
    case ActuationInput::kInsertion:
      return a.insertion_mm;
    case ActuationInput::kRotation:
      return a.rotation_rad;
    case ActuationInput::kCurvature:
      return a.curvature_per_mm;
  }
  return a.insertion_mm;
}

double& actuationValue(std::vector<Actuation>& q, const ActuationRef& ref) {
  Actuation& a = q[ref.robot];
  switch (ref.input) {
    case ActuationInput::kInsertion:
      return a.insertion_mm;
    case ActuationInput::kRotation:
      return a.rotation_rad;
    case ActuationInput::kCurvature:
      return a.curvature_per_mm;
  }
  return a.insertion_mm;
}

Range actuationLimit(const System& system, const ActuationRef& ref) {
  const ActuationLimits& l = system.robots()[ref.robot].limits;
  switch (ref.input) {
    case ActuationInput::kInsertion:
      return l.insertion_mm;
    case ActuationInput::kRotation:
      return l.rotation_rad;
    case ActuationInput::kCurvature:
      return l.curvature_per_mm;
  }
  return l.insertion_mm;
}

std::vector<Actuation> clampToLimits(const System& system, std::vector<Actuation> q) {
  for (const ActuationRef& ref : allActuations(system)) {
    const Range r = actuationLimit(system, ref);
    double& v = actuationValue(q, ref);
    v = std::clamp(v, r.lo, r.hi);
  }
  return q;
}

bool withinLimits(const System& system, const std::vector<Actuation>& q, double slack) {
  for (const ActuationRef& ref : allActuations(system)) {
    const Range r = actuationLimit(system, ref);
    const double v = actuationValue(q, ref);
    const double tolerance = slack * (r.hi - r.lo);
    if (!(v >= r.lo - tolerance && v <= r.hi + tolerance)) return false;
  }
  return true;
}

}  // namespace ccr
