// Parallel robots against the independent reference, which
// has free objects of its own: ccr's cold solve of objects with a free pose (local
// frame, SND, LM, adaptive path with a joint compliance) against the
// world-frame shooting reference with free objects of its own (its own pose
// parametrisation, start fit and path regularisation: see its header), on
// the peer's Stewart-Gough platform (Cosserat legs and their Kirchhoff twin),
// generated platforms (3 and 6 legs, AXIAL_REVOLUTE and SPHERICAL joints,
// with and without a platform load), the peer's platform with mixed joints
// and load frames, the SPHERICAL supportive pair, and public-comanip as a
// free object (without the WELD fast path, or with its first joint
// AXIAL_REVOLUTE).
//
// The bar: every tip and the object within 1e-6 mm, every orientation within
// 1e-8 rad, joint forces within 1e-7 N. What a wrong answer looks like: the
// other equilibria of a closed chain lie millimetres to metres away (a path
// that crossed a fold, a start on another branch); a changed load or joint
// model moves the platform far beyond the bar (NotVacuous: 2.5% more
// platform load 0.46 mm, ball joints for the revolute ones 100 mm). What is
// left of the difference is ccr's fixed grid (WhatIsLeftIsCcrsGridError).
//
// Under the sanitizers (25 s there for everything): the reference at 5
// path steps; the peer's Kirchhoff twin, two 3-leg platforms (revolute with
// load, ball joints without), public-comanip as a free object and
// NotVacuous's load and joint checks.
#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <iostream>
#include <string>

#include "ccr/case.hpp"
#include "ccr/case_io.hpp"
#include "ccr/solver.hpp"
#include "ccr/system.hpp"
#include "reference/world_frame_solver.hpp"
#include "sanitizer_build.hpp"
#include "stewart_gough_case.hpp"

namespace ccr {
// Named, not anonymous: the unit tests are built as unity files.
namespace reference_parallel_test {

CaseSpec loadCase(const std::string& name) {
  return loadCaseFile(std::string(CCR_TEST_DATA_DIR) + "/" + name);
}

/// The Kirchhoff twin of a case: the same rods without EA and GA.
CaseSpec kirchhoffTwin(CaseSpec spec) {
  for (RobotSpec& robot : spec.robots)
    for (SegmentSpec& segment : robot.segments) {
      segment.ea_n.reset();
      segment.ga_n.reset();
    }
  return spec;
}

double secondsSince(std::chrono::steady_clock::time_point start) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
}

using test::coldSolve;  // tests/unit/stewart_gough_case.hpp

reference::ReferenceOptions referenceOptions() {
  reference::ReferenceOptions options;
  // Under the sanitizers 5 steps: the same equilibria (to 1e-12 mm on these
  // regular paths), a third of the cost.
  if (test::sanitizerBuild()) options.path_steps = 5;
  return options;
}

double angleBetween(const Mat3& a, const Mat3& b) { return Eigen::AngleAxisd(a.transpose() * b).angle(); }

/// Largest difference between ccr's answer and the reference's: positions
/// (tips, objects), rotations (tips, objects), joint forces and moments.
struct Agreement {
  double position_mm = 0.0, rotation_rad = 0.0, force_n = 0.0, moment_nmm = 0.0;
};

Agreement agreement(const Solution& ours, const reference::ReferenceResult& ref) {
  Agreement d;
  for (size_t i = 0; i < ours.robots.size(); ++i) {
    d.position_mm = std::max(d.position_mm, (ours.robots[i].tip.position_mm - ref.tip_position_mm[i]).norm());
    d.rotation_rad = std::max(
        d.rotation_rad, angleBetween(ours.robots[i].tip.orientation.toRotationMatrix(), ref.tip_rotation[i]));
  }
  for (size_t o = 0; o < ours.objects.size(); ++o) {
    d.position_mm =
        std::max(d.position_mm, (ours.objects[o].pose.position_mm - ref.object_position_mm[o]).norm());
    d.rotation_rad =
        std::max(d.rotation_rad,
                 angleBetween(ours.objects[o].pose.orientation.toRotationMatrix(), ref.object_rotation[o]));
  }
  for (size_t c = 0; c < ours.couplings.size(); ++c) {
    d.force_n = std::max(d.force_n, (ours.couplings[c].force_n - ref.coupling_force_n[c]).norm());
    d.moment_nmm = std::max(d.moment_nmm, (ours.couplings[c].moment_nmm - ref.coupling_moment_nmm[c]).norm());
  }
  return d;
}

/// ccr's cold solve and the reference's agree on `spec` within the bar
/// (above); `free_objects`: the reference takes every object's pose as an
/// unknown. Returns the agreement for the caller's own checks.
Agreement expectAgreement(const CaseSpec& spec, const std::string& name,
                          const SystemOptions& ccr_options = SystemOptions{}, bool free_objects = false) {
  const auto start = std::chrono::steady_clock::now();
  const Solution ours = coldSolve(spec, ccr_options);
  const double ccr_s = secondsSince(start);
  reference::ReferenceOptions options = referenceOptions();
  options.free_objects = free_objects;
  const auto ref_start = std::chrono::steady_clock::now();
  const reference::ReferenceResult ref = reference::solveReference(spec, options);
  const double ref_s = secondsSince(ref_start);
  EXPECT_TRUE(ours.summary.converged) << name << ": " << ours.summary.briefReport();
  EXPECT_FALSE(ours.summary.branch_ambiguous) << name;
  EXPECT_TRUE(ref.converged) << name << ": reference residual " << ref.max_residual;
  EXPECT_TRUE(ref.jacobian_sign_change_t.empty()) << name << ": the reference's path crossed a fold";
  const Agreement d = agreement(ours, ref);
  std::cout << name << ": " << d.position_mm << " mm, " << d.rotation_rad << " rad, " << d.force_n << " N, "
            << d.moment_nmm << " N mm; ccr " << ours.summary.continuation_steps << " steps " << ccr_s * 1e3
            << " ms, reference " << ref.newton_iterations << " Newton " << ref_s * 1e3 << " ms\n";
  EXPECT_LT(d.position_mm, 1e-6) << name;
  EXPECT_LT(d.rotation_rad, 1e-8) << name;
  EXPECT_LT(d.force_n, 1e-7) << name;
  EXPECT_LT(d.moment_nmm, 1e-6) << name;
  EXPECT_NEAR(ours.summary.elastic_energy_nmm, ref.elastic_energy_nmm, 1e-8 * (1.0 + ref.elastic_energy_nmm))
      << name;
  for (size_t o = 0; o < spec.objects.size(); ++o) {
    int holders = 0;
    for (const CouplingSpec& c : spec.couplings) holders += c.a.object == spec.objects[o].name;
    // A platform (three or more joints) is a free object in the reference too.
    EXPECT_TRUE(ref.object_free_pose[o] || !(free_objects || holders >= 3)) << name;
  }
  return d;
}

TEST(ReferenceParallel, PeerStewartGoughCosseratAndKirchhoffTwin) {
  const CaseSpec peer = loadCase("peer-stewart-gough.json");
  {
    const System system = System::build(peer);
    ASSERT_TRUE(system.objects()[0].free_pose) << "six AXIAL_REVOLUTE legs: a free object in ccr";
  }
  expectAgreement(kirchhoffTwin(peer), "peer Stewart-Gough, Kirchhoff twin");
  if (!test::sanitizerBuild()) expectAgreement(peer, "peer Stewart-Gough, Cosserat");
}

TEST(ReferenceParallel, GeneratedPlatforms) {
  struct Platform {
    int legs;
    CouplingKind kind;
    double load_n;
    bool cosserat;
  };
  // 0.4 N: below the sway buckling load of 3 legs pinned at the platform.
  const Platform platforms[] = {
      {3, CouplingKind::kAxialRevolute, 0.4, false}, {3, CouplingKind::kSpherical, 0.0, false},
      {6, CouplingKind::kSpherical, 0.4, false},     {6, CouplingKind::kAxialRevolute, 0.0, false},
      {3, CouplingKind::kSpherical, 0.4, true},      {6, CouplingKind::kAxialRevolute, 0.4, true},
  };
  int k = 0;
  for (const Platform& p : platforms) {
    // Under the sanitizers: the second (NotVacuous solves the first there).
    if (test::sanitizerBuild() && k++ != 1) continue;
    const std::string name = std::to_string(p.legs) + " legs, " + couplingKindName(p.kind) + ", " +
                             std::to_string(p.load_n) + " N, " + (p.cosserat ? "Cosserat" : "Kirchhoff");
    expectAgreement(test::stewartGough(p.legs, p.kind, p.load_n, p.cosserat), name);
  }
}

TEST(ReferenceParallel, SphericalSupportivePairAndComanipAsAFreeObject) {
  // No object: a SPHERICAL joint between two catheters (the reference: l_c = 0).
  // (Under the sanitizers IndependentAgreement.SphericalJointWithTipLoad has it.)
  if (!test::sanitizerBuild()) {
    CaseSpec spherical = loadCase("spherical-supportive-3d.json");
    spherical.solver.tolerance = 1e-13;
    spherical.solver.max_step_mm = 0.5;  // ccr's fixed grid: its discretisation error below the bar
    expectAgreement(spherical, "spherical-supportive-3d");
  }

  CaseSpec comanip = loadCase("public-comanip.json");
  comanip.solver.tolerance = 1e-13;
  comanip.solver.max_step_mm = 0.5;
  SystemOptions free_pose;
  free_pose.weld_fast_path = false;
  ASSERT_TRUE(System::build(comanip, free_pose).objects()[0].free_pose);
  // ccr's free pose against the reference's free pose, and against its
  // object placed by the first WELD (its formulation before free objects).
  expectAgreement(comanip, "public-comanip, free pose in both", free_pose, /*free_objects=*/true);
  if (test::sanitizerBuild()) return;
  expectAgreement(comanip, "public-comanip, ccr free, reference placed", free_pose);

  // Its first joint AXIAL_REVOLUTE: a free object in ccr even on the fast
  // path; in the reference placed by that joint with its free axial angle,
  // or free.
  comanip.couplings[0].kind = CouplingKind::kAxialRevolute;
  ASSERT_TRUE(System::build(comanip).objects()[0].free_pose);
  expectAgreement(comanip, "public-comanip, first joint revolute, reference placed");
  expectAgreement(comanip, "public-comanip, first joint revolute, free pose in both", SystemOptions{}, true);
}

/// Every joint kind on one platform and both load frames: the peer's
/// platform (Kirchhoff twin) with its first joint a WELD (ccr takes the free
/// pose for three or more legs even so) and its fourth SPHERICAL, a WORLD
/// load with a moment off the platform's centre and a LOCAL one (turning
/// with the platform) elsewhere.
TEST(ReferenceParallel, MixedJointsAndLoadFramesOnThePeerPlatform) {
  if (test::sanitizerBuild())
    GTEST_SKIP() << "6 s under the sanitizers; the peer's Kirchhoff twin stands for it";
  CaseSpec spec = kirchhoffTwin(loadCase("peer-stewart-gough.json"));
  spec.couplings[0].kind = CouplingKind::kWeld;
  spec.couplings[3].kind = CouplingKind::kSpherical;
  LoadSpec world;
  world.at.object = "platform";
  world.point_mm = Vec3(20.0, -10.0, 5.0);
  world.force_n = Vec3(0.05, -0.1, -0.3);
  world.moment_nmm = Vec3(2.0, 0.0, -3.0);
  LoadSpec local = world;
  local.frame = LoadFrame::kLocal;
  local.point_mm = Vec3(-30.0, 15.0, 0.0);
  local.force_n = Vec3(-0.04, 0.02, -0.1);
  local.moment_nmm = Vec3(0.0, 1.5, 1.0);
  spec.loads = {world, local};
  spec.solver.tolerance = 1e-13;
  ASSERT_TRUE(System::build(spec).objects()[0].free_pose);
  expectAgreement(spec, "peer platform, WELD + SPHERICAL + 4 AXIAL_REVOLUTE, WORLD and LOCAL loads");
}

/// What is left of the disagreement is ccr's fixed grid (4th order Magnus,
/// max_step_mm): halving its step divides it by about 16, so the two
/// formulations differ by nothing else (by hand: 1.6e-10 mm with ccr at
/// 0.625 mm steps and the reference at rtol 1e-13).
TEST(ReferenceParallel, WhatIsLeftIsCcrsGridError) {
  if (test::sanitizerBuild()) GTEST_SKIP() << "a property of the numerics, not of memory: Release only";
  const CaseSpec spec = test::stewartGough(6, CouplingKind::kAxialRevolute, 0.0, false);
  const reference::ReferenceResult ref = reference::solveReference(spec, referenceOptions());
  ASSERT_TRUE(ref.converged);
  double previous_mm = 0.0;
  for (double step_mm : {2.5, 1.25}) {
    CaseSpec finer = spec;
    finer.solver.max_step_mm = step_mm;
    const Solution ours = coldSolve(finer);
    ASSERT_TRUE(ours.summary.converged);
    const double d_mm = agreement(ours, ref).position_mm;
    std::cout << "ccr at " << step_mm << " mm steps: " << d_mm << " mm from the reference\n";
    if (previous_mm > 0.0) {
      EXPECT_LT(d_mm, previous_mm / 8.0);  // fourth order: 16
    }
    previous_mm = d_mm;
  }
}

/// The comparison can fail: the platform load changed by 2.5% moves the
/// reference's answer 0.46 mm (half a million times the bar) from ccr's
/// answer to the original case, ball joints for the revolute ones 100 mm;
/// and the reference's path regularisation does not move the answer.
TEST(ReferenceParallel, NotVacuous) {
  const CaseSpec spec = test::stewartGough(3, CouplingKind::kAxialRevolute, 0.4, false);
  const Solution ours = coldSolve(spec);
  ASSERT_TRUE(ours.summary.converged);
  const reference::ReferenceResult ref = reference::solveReference(spec, referenceOptions());
  ASSERT_TRUE(ref.converged);
  EXPECT_LT(agreement(ours, ref).position_mm, 1e-6);

  CaseSpec heavier = spec;
  heavier.loads[0].force_n *= 1.025;
  const reference::ReferenceResult moved = reference::solveReference(heavier, referenceOptions());
  ASSERT_TRUE(moved.converged);
  const Agreement d = agreement(ours, moved);
  std::cout << "2.5% more platform load: " << d.position_mm << " mm, " << d.rotation_rad << " rad\n";
  EXPECT_GT(d.position_mm, 1e-3);
  EXPECT_GT(d.rotation_rad, 1e-5);

  // A formulation that lost the revolute joints' bending moments (ball
  // joints instead) puts the platform 100 mm away.
  CaseSpec balls = spec;
  for (CouplingSpec& c : balls.couplings) c.kind = CouplingKind::kSpherical;
  const reference::ReferenceResult pinned = reference::solveReference(balls, referenceOptions());
  ASSERT_TRUE(pinned.converged);
  const double balls_mm = agreement(ours, pinned).position_mm;
  std::cout << "ball joints for the revolute ones: " << balls_mm << " mm\n";
  EXPECT_GT(balls_mm, 1.0);
  if (test::sanitizerBuild()) return;  // below: 6 s there, and numerics rather than memory

  // Without its regularisation the reference's path of six straight
  // Kirchhoff legs starts singular (the self-stressed sets of axial leg
  // forces): no step converges. With it, c = 0.05 (below), 0.25 and 1
  // (by hand) reach the same answer to 2e-12 mm.
  reference::ReferenceOptions rigid = referenceOptions();
  rigid.path_rod_compliance = 0.0;
  EXPECT_FALSE(
      reference::solveReference(test::stewartGough(6, CouplingKind::kAxialRevolute, 0.0, false), rigid)
          .converged);

  reference::ReferenceOptions stiffer = referenceOptions();
  stiffer.path_rod_compliance = 0.05;
  const reference::ReferenceResult other_path = reference::solveReference(spec, stiffer);
  ASSERT_TRUE(other_path.converged);
  EXPECT_LT((other_path.object_position_mm[0] - ref.object_position_mm[0]).norm(), 1e-8);
}

}  // namespace reference_parallel_test
}  // namespace ccr
