// The paper's catheter (the paper's Table I: SteeroCath-T ablation
// catheter), as case building blocks: for tests, reports and examples that
// assemble CCRs in code rather than from a case file.
#pragma once

#include <string>

#include "ccr/case.hpp"

namespace ccr {

inline SegmentSpec makeSegment(const std::string& name, double length_mm, double ei1_nmm2, double ei2_nmm2,
                               double gj_nmm2, bool steerable = false) {
  SegmentSpec s;
  s.name = name;
  s.length_mm = length_mm;
  s.ei1_nmm2 = ei1_nmm2;
  s.ei2_nmm2 = ei2_nmm2;
  s.gj_nmm2 = gj_nmm2;
  s.steerable = steerable;
  return s;
}

/// SteeroCath-T, base to tip: proximal shaft (up to 1000 mm inserted),
/// steerable distal segment (77 mm), stiff electrode tip (20 mm); base at
/// `base_mm` with the default orientation (insertion along world +z).
inline RobotSpec steeroCathT(const std::string& name, const Vec3& base_mm, const Actuation& actuation) {
  RobotSpec r;
  r.name = name;
  r.base.position_mm = base_mm;
  r.segments = {makeSegment("proximal", 1000.0, 620.0, 810.0, 540.0),
                makeSegment("distal", 77.0, 190.0, 420.0, 230.0, true),
                makeSegment("tip", 20.0, 1850.0, 2420.0, 1160.0)};
  r.actuation = actuation;
  return r;
}

}  // namespace ccr
