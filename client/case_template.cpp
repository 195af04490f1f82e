#include "case_template.hpp"

#include <cmath>
#include <sstream>

#include "ccr/catheters.hpp"

namespace ccr::cli {
namespace {

/// A rotation by `angle_rad` about world z, as a case quaternion.
Quat aboutZ(double angle_rad) { return Quat(std::cos(angle_rad / 2), 0.0, 0.0, std::sin(angle_rad / 2)); }

std::string robotName(int index, bool object) {
  if (object) return "arm" + std::to_string(index + 1);
  if (index == 0) return "operative";
  return index == 1 ? "supportive" : "supportive" + std::to_string(index);
}

/// Where supportive catheter k (1 .. n - 1) of n stands around the first.
double supportiveAngle(int k, int n) { return n == 2 ? 0.0 : -M_PI / 3 + (2 * M_PI / 3) * (k - 1) / (n - 2); }

}  // namespace

CaseSpec templateCase(const TemplateOptions& options) {
  CaseSpec spec;
  const int n = options.robots;
  // Supportive pair: the paper's geometry (bases 40 mm apart, each
  // supportive tip welded 2.4 mm beside the operative's shaft end). More
  // supportive catheters stand on the same circle, spread over +-60 degrees
  // on one side, with half the pair's knob: a template must not sit on a
  // symmetric layout, where the chain can buckle either way and the answer
  // comes flagged. Object: the bases on a circle of 20 mm radius, each tip
  // 3 mm from the object's origin.
  const double radius_mm = options.object ? 20.0 : 40.0;
  for (int k = 0; k < n; ++k) {
    Actuation a;
    Vec3 base = Vec3::Zero();
    double angle = 0.0;
    if (options.object) {
      angle = 2.0 * M_PI * k / n;
      base = Vec3(radius_mm * std::cos(angle), radius_mm * std::sin(angle), 0.0);
      a.insertion_mm = 60.0;
      // Toward -d1 (the local d1 points away from the centre), gently: the
      // tips on a regular polygon can buckle either way under a stronger bend.
      a.curvature_per_mm = -0.005;
    } else if (k == 0) {
      a.insertion_mm = 100.0;
      a.curvature_per_mm = 0.02;
    } else {
      angle = supportiveAngle(k, n);
      base = Vec3(radius_mm * std::cos(angle), radius_mm * std::sin(angle), 0.0);
      a.insertion_mm = 40.0;
      a.curvature_per_mm = n == 2 ? -0.02 : -0.01;  // bends toward the operative
    }
    RobotSpec robot = steeroCathT(robotName(k, options.object), base, a);
    robot.base.orientation = aboutZ(angle);
    spec.robots.push_back(robot);
  }
  if (options.object) {
    spec.objects.push_back(ObjectSpec{"probe"});
    for (int k = 0; k < n; ++k) {
      CouplingSpec c;
      // A WELD first coupling fixes the object's frame to that tip: no extra
      // unknowns, and the further tips may use any kind.
      c.kind = k == 0 ? CouplingKind::kWeld : options.kind;
      c.a.object = "probe";
      c.b.robot = spec.robots[k].name;
      c.b.segment_end = "tip";
      const double angle = 2.0 * M_PI * k / n;
      c.offset_mm = Vec3(3.0 * std::cos(angle), 3.0 * std::sin(angle), 0.0);
      c.relative_orientation = aboutZ(angle);
      spec.couplings.push_back(c);
    }
  } else {
    for (int k = 1; k < n; ++k) {
      CouplingSpec c;
      c.kind = options.kind;
      c.a.robot = spec.robots[0].name;
      c.a.segment_end = "proximal";
      c.b.robot = spec.robots[k].name;
      c.b.segment_end = "tip";
      const double angle = supportiveAngle(k, n);
      c.offset_mm = Vec3(2.4 * std::cos(angle), 2.4 * std::sin(angle), 0.0);
      c.relative_orientation = aboutZ(angle);
      spec.couplings.push_back(c);
    }
  }
  spec.shape_points = 20;
  return spec;
}

std::string templateNotes(const TemplateOptions& options) {
  std::ostringstream out;
  out << "# A starting case: " << options.robots << " catheter(s)"
      << (options.robots > 1 ? std::string(", couplings ") + couplingKindName(options.kind) : "")
      << (options.object ? ", the tips holding object \"probe\"" : "") << ".\n"
      << "# Every field: docs/case-format.md; frames, a and b, offsets: docs/model.md;\n"
      << "# from a datasheet to stiffnesses: docs/tutorial-own-catheters.md.\n"
      << "# Change first:\n"
      << "#   robots[i].segments[j].length_mm              each tube's length, mm\n"
      << "#   robots[i].segments[j].ei1_nmm2, ei2_nmm2     bending stiffness E*I, N*mm^2\n"
      << "#   robots[i].segments[j].gj_nmm2                torsional stiffness G*J, N*mm^2\n"
      << "#   robots[i].segments[j].steerable              the one segment the knob bends\n"
      << "#   robots[i].base.position_mm, orientation_wxyz the entry point; local z is the insertion\n"
      << "#   robots[i].actuation                          insertion_mm, rotation_rad, curvature_per_mm\n";
  if (options.robots > 1)
    out << "#   couplings[c].offset_mm                       a's centreline to b's, in a's frame, mm\n"
        << "#   couplings[c].relative_orientation_wxyz       R_b = R_a * R_rel at the joint\n";
  out << "#   shape_points                                 samples per robot in the answer\n";
  return out.str();
}

}  // namespace ccr::cli
