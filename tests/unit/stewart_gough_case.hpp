// Generated Stewart-Gough platforms of straight steel legs: shared
// by parallel_robot_test.cpp (ccr's cold solve against plain LM from a nearby
// guess) and reference_parallel_test.cpp (against the independent reference),
// with the cold solve both compare.
#pragma once

#include <cmath>
#include <string>
#include <vector>

#include "ccr/case.hpp"
#include "ccr/solver.hpp"
#include "ccr/system.hpp"

namespace ccr::test {

/// The case solved cold at its own actuation (the assembly path), whole.
inline Solution coldSolve(const CaseSpec& spec, const SystemOptions& options = SystemOptions{}) {
  const System system = System::build(spec, options);
  Workspace ws(system);
  const std::vector<Actuation> q = system.nominalActuation();
  solve(system, q, spec.solver, ws);
  return extractSolution(system, q, spec.solver, ws, 0);
}

/// A Stewart-Gough platform of straight legs (1.3 mm steel rods) on the
/// peer's hexagonal hole patterns (radius 87 mm, major angle 100 degrees;
/// 3 legs: every other hole), joined by `kind` (R_rel = I: the legs' axes are
/// the platform's normal at a revolute joint). Leg i is inserted
/// 480 + 6 sin(2i) mm, so the platform tilts and the legs bend; `load_n`
/// pushes the platform sideways and down.
inline CaseSpec stewartGough(int legs, CouplingKind kind, double load_n, bool cosserat) {
  const double E = 207e3, radius = 0.65, G = E / 2.61;
  const double A = M_PI * radius * radius, I = M_PI * std::pow(radius, 4) / 4.0;
  const double major = 100.0 * M_PI / 180.0, minor = 120.0 * M_PI / 180.0 - major;
  CaseSpec spec;
  spec.objects = {ObjectSpec{"platform"}};
  for (int i = 0; i < legs; ++i) {
    // Hole j of the pattern: pairs `minor` apart on the base, `major` apart on the platform.
    const int j = legs == 6 ? i : 2 * i;
    const double base_angle = (-minor + ((j + 1) - (j + 1) % 2) * minor + (j - j % 2) * major) / 2.0;
    const double top_angle = (-major + ((j + 1) - (j + 1) % 2) * major + (j - j % 2) * minor) / 2.0;
    RobotSpec r;
    r.name = "leg" + std::to_string(i);
    r.base.position_mm = 87.0 * Vec3(std::cos(base_angle), std::sin(base_angle), 0.0);
    SegmentSpec s;
    s.name = "rod";
    s.length_mm = 1000.0;
    s.ei1_nmm2 = s.ei2_nmm2 = E * I;
    s.gj_nmm2 = G * 2.0 * I;
    if (cosserat) {
      s.ea_n = E * A;
      s.ga_n = G * A;
    }
    r.segments = {s};
    r.actuation.insertion_mm = 480.0 + 6.0 * std::sin(2.0 * i);
    spec.robots.push_back(r);
    CouplingSpec joint;
    joint.kind = kind;
    joint.a.object = "platform";
    joint.b = {r.name, "tip", ""};
    joint.offset_mm = 87.0 * Vec3(std::cos(top_angle), std::sin(top_angle), 0.0);
    spec.couplings.push_back(joint);
  }
  if (load_n != 0.0) {
    LoadSpec load;
    load.at.object = "platform";
    load.point_mm = Vec3(10.0, 0.0, 0.0);
    load.force_n = load_n * Vec3(0.3, 0.2, -1.0);
    spec.loads.push_back(load);
  }
  spec.solver.tolerance = 1e-13;  // compare equilibria, not two stops of LM
  return spec;
}

}  // namespace ccr::test
