// Semantic checks of a case: everything System::build relies on, so that the
// model never sees an inconsistent description. The path of a FieldError
// names the field as the case document spells it (docs/case-format.md), e.g.
// "robots[1].actuation.insertion_mm" or "couplings[0].b.robot".
#pragma once

#include <optional>

#include "ccr/case.hpp"

namespace ccr {

/// Limits on the size of one request, so a service can refuse oversized
/// ones before allocating for them.
inline constexpr int kMaxRobots = 64;
inline constexpr int kMaxSegmentsPerRobot = 256;
inline constexpr int kMaxObjects = 256;
inline constexpr int kMaxCouplings = 256;
inline constexpr int kMaxLoads = 256;
inline constexpr int kMaxShapePoints = 10000;

/// Empty when the case is valid; otherwise the first problem found, checked
/// in document order (robots, objects, couplings, loads, solver, shape_points,
/// tracker).
std::optional<FieldError> validateCase(const CaseSpec& spec);

/// The check validateCase makes of `shape_points`, on its own: a client that
/// overrides a request's value (ccr --server solve --shape-points N) checks
/// the case's own value first, as an in-process solve does.
std::optional<FieldError> checkShapePoints(int shape_points);

/// The index of the segment whose distal end `segment_end` names on `robot`
/// ("tip" is always the last segment), or -1 if none does.
int resolveSegmentEnd(const RobotSpec& robot, const std::string& segment_end);

}  // namespace ccr
