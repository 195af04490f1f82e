// Seeded random systems beyond the paper pair, for the path study
// (path_study.cpp) and for the tests that pin its draws: the same generator
// in both, so that a draw the study lists is the draw a test rebuilds.
//
// Every draw starts from two or three of the paper's catheters (the
// paper's Table I) with random actuations in the ranges of the path study
// (insertions 60-140 / 20-80 mm, rotations within 0.5 rad, knobs within
// 0.035 /mm), and differs by kind:
//  - kPaperWeld: the paper pair as published, WELD at the operative's
//    proximal end, offset (2.4, 0, 0) mm (the first study);
//  - kRevolute: the same pair joined by an AXIAL_REVOLUTE joint whose offset
//    is drawn (x 1.5-4 mm, y and z within 2 mm) and whose joint frame is
//    turned by the robots' rotation difference, as in the public revolute
//    case (R_rel = Rz(rotation_b - rotation_a));
//  - kWeldInterior: a WELD at an interior point: the supportive tip to the
//    operative's distal segment end instead of its proximal one, offset
//    drawn as for kRevolute;
//  - kThreeRobots: a third catheter (base at (20, 35, 0) mm) welded by its
//    tip to the operative's proximal end as well: two loops;
//  - kComanipulation: two catheters holding an object by their tips (the
//    public co-manipulation case's geometry) under a random world load.
#pragma once

#include <cmath>
#include <cstdint>
#include <random>
#include <string>
#include <vector>

#include "ccr/case.hpp"

namespace ccr::study {

enum class DrawKind { kPaperWeld, kRevolute, kWeldInterior, kThreeRobots, kComanipulation };

inline const char* drawKindName(DrawKind kind) {
  switch (kind) {
    case DrawKind::kPaperWeld:
      return "paper-weld";
    case DrawKind::kRevolute:
      return "revolute";
    case DrawKind::kWeldInterior:
      return "weld-interior";
    case DrawKind::kThreeRobots:
      return "three-robots";
    case DrawKind::kComanipulation:
      return "comanipulation";
  }
  return "?";
}

/// The paper's SteeroCath-T catheter (the paper's Table I).
inline RobotSpec paperCatheter(const std::string& name, const Vec3& base_mm, const Actuation& actuation) {
  RobotSpec r;
  r.name = name;
  r.base.position_mm = base_mm;
  SegmentSpec proximal{"proximal", 1000.0, 620.0, 810.0, 540.0};
  SegmentSpec distal{"distal", 77.0, 190.0, 420.0, 230.0};
  distal.steerable = true;
  SegmentSpec tip{"tip", 20.0, 1850.0, 2420.0, 1160.0};
  r.segments = {proximal, distal, tip};
  r.actuation = actuation;
  return r;
}

inline PointSpec robotEnd(const std::string& robot, const std::string& segment_end) {
  PointSpec p;
  p.robot = robot;
  p.segment_end = segment_end;
  return p;
}

/// A pair joined supportive tip -> operative point `a_end`: the paper pair's
/// topology with the joint's kind, offset and frame given.
inline CaseSpec pairCase(const Actuation& operative, const Actuation& supportive, CouplingKind kind,
                         const std::string& a_end, const Vec3& offset_mm, const Quat& relative) {
  CaseSpec spec;
  spec.robots = {paperCatheter("operative", Vec3::Zero(), operative),
                 paperCatheter("supportive", Vec3(40.0, 0.0, 0.0), supportive)};
  CouplingSpec c;
  c.kind = kind;
  c.a = robotEnd("operative", a_end);
  c.b = robotEnd("supportive", "tip");
  c.offset_mm = offset_mm;
  c.relative_orientation = relative;
  spec.couplings = {c};
  return spec;
}

/// An AXIAL_REVOLUTE pair of kRevolute with its joint frame turned by the
/// robots' rotation difference.
inline CaseSpec revolutePairCase(const Actuation& operative, const Actuation& supportive,
                                 const Vec3& offset_mm) {
  const Quat relative(Eigen::AngleAxisd(supportive.rotation_rad - operative.rotation_rad, Vec3::UnitZ()));
  return pairCase(operative, supportive, CouplingKind::kAxialRevolute, "proximal", offset_mm, relative);
}

/// Draw `index` of kind `kind` from stream `seed`: independent of the draws
/// before it, so that one draw can be rebuilt alone.
inline CaseSpec drawCase(DrawKind kind, uint64_t seed, int index) {
  std::mt19937_64 rng(seed * 1000003u + static_cast<uint64_t>(index) * 7919u + static_cast<uint64_t>(kind));
  std::uniform_real_distribution<double> operative_insertion(60.0, 140.0), support_insertion(20.0, 80.0),
      rotation(-0.5, 0.5), curvature(-0.035, 0.035), offset_x(1.5, 4.0), offset_yz(-2.0, 2.0),
      unit(-1.0, 1.0);
  auto actuation = [&](std::uniform_real_distribution<double>& insertion) {
    Actuation a;
    a.insertion_mm = insertion(rng);
    a.rotation_rad = rotation(rng);
    a.curvature_per_mm = curvature(rng);
    return a;
  };
  const Actuation operative = actuation(operative_insertion);
  const Actuation supportive = actuation(support_insertion);
  const Vec3 offset(offset_x(rng), offset_yz(rng), offset_yz(rng));
  switch (kind) {
    case DrawKind::kPaperWeld:
      return pairCase(operative, supportive, CouplingKind::kWeld, "proximal", Vec3(2.4, 0.0, 0.0),
                      Quat::Identity());
    case DrawKind::kRevolute:
      return revolutePairCase(operative, supportive, offset);
    case DrawKind::kWeldInterior:
      return pairCase(operative, supportive, CouplingKind::kWeld, "distal", offset, Quat::Identity());
    case DrawKind::kThreeRobots: {
      CaseSpec spec = pairCase(operative, supportive, CouplingKind::kWeld, "proximal", Vec3(2.4, 0.0, 0.0),
                               Quat::Identity());
      spec.robots.push_back(paperCatheter("third", Vec3(20.0, 35.0, 0.0), actuation(support_insertion)));
      CouplingSpec c = spec.couplings[0];
      c.b = robotEnd("third", "tip");
      c.offset_mm = Vec3(0.0, 2.4, 0.0);
      spec.couplings.push_back(c);
      return spec;
    }
    case DrawKind::kComanipulation: {
      // The public co-manipulation case: tips 6 mm apart on the object,
      // each tilted by 0.3 rad about y; insertions and knobs drawn smaller,
      // as two catheters 40 mm apart must reach one point.
      std::uniform_real_distribution<double> insertion(45.0, 75.0), knob(-0.012, 0.012), load(-0.05, 0.05);
      CaseSpec spec;
      spec.robots = {
          paperCatheter("left", Vec3::Zero(), {insertion(rng), rotation(rng) * 0.2, knob(rng)}),
          paperCatheter("right", Vec3(40.0, 0.0, 0.0), {insertion(rng), rotation(rng) * 0.2, knob(rng)})};
      spec.objects = {ObjectSpec{"probe"}};
      PointSpec object;
      object.object = "probe";
      for (int side = 0; side < 2; ++side) {
        CouplingSpec c;
        c.kind = CouplingKind::kWeld;
        c.a = object;
        c.b = robotEnd(side == 0 ? "left" : "right", "tip");
        c.offset_mm = Vec3(side == 0 ? -3.0 : 3.0, 0.0, 0.0);
        c.relative_orientation = Quat(Eigen::AngleAxisd(side == 0 ? 0.3 : -0.3, Vec3::UnitY()));
        spec.couplings.push_back(c);
      }
      LoadSpec l;
      l.at = object;
      l.point_mm = Vec3(0.0, 0.0, 5.0);
      l.force_n = Vec3(load(rng), load(rng), load(rng));
      l.moment_nmm = Vec3(unit(rng), unit(rng), unit(rng));
      l.frame = LoadFrame::kWorld;
      spec.loads = {l};
      return spec;
    }
  }
  return {};
}

/// A far start for IK: every insertion 15% short, every knob 30% low.
inline std::vector<Actuation> farIkStart(std::vector<Actuation> q) {
  for (Actuation& a : q) {
    a.insertion_mm *= 0.85;
    a.curvature_per_mm *= 0.7;
  }
  return q;
}

}  // namespace ccr::study
