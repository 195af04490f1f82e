// The main solver (local-frame SND sweeps, LM, adaptive assembly path) against
// the independent world-frame shooting formulation of tests/reference (which
// shares no numerical code with it): same equilibrium to the accuracy bar
// (docs/case-format.md, `SolverOptions`), operative tip within 0.001 mm and joint forces within 1e-5 N, on
// 3-D cases of every kind of coupling and load, and a three-robot case.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <string>

#include "ccr/case_io.hpp"
#include "ccr/catheters.hpp"
#include "ccr/solver.hpp"
#include "reference/world_frame_solver.hpp"

namespace ccr {
namespace {

bool underSanitizer() { return std::getenv("CCR_SANITIZER_BUILD") != nullptr; }

CaseSpec dataCase(const std::string& name) {
  return loadCaseFile(std::string(CCR_TEST_DATA_DIR) + "/" + name);
}

/// Two supportive catheters (bases at +x and +y, each bending towards the
/// operative one) both welded to the end of its shaft, with a world-frame
/// load on the operative tip. (The same case with the +y joint AXIAL_REVOLUTE
/// meets a fold of the assembly path near t = 0.85 in both formulations, so
/// neither converges there.)
CaseSpec threeRobotCase() {
  CaseSpec c;
  c.robots = {steeroCathT("operative", Vec3(0, 0, 0), {110.0, 0.2, 0.012}),
              steeroCathT("right", Vec3(40, 0, 0), {45.0, 0.1, -0.02}),
              steeroCathT("front", Vec3(0, 40, 0), {42.0, M_PI / 2, -0.02})};
  CouplingSpec right;
  right.a = {"operative", "proximal", ""};
  right.b = {"right", "tip", ""};
  right.offset_mm = Vec3(2.4, 0, 0);
  CouplingSpec front = right;
  front.b = {"front", "tip", ""};
  front.offset_mm = Vec3(0, 2.4, 0);
  front.relative_orientation = Quat(Eigen::AngleAxisd(M_PI / 2, Vec3::UnitZ()));
  c.couplings = {right, front};
  LoadSpec load;
  load.at = {"operative", "tip", ""};
  load.frame = LoadFrame::kWorld;
  load.force_n = Vec3(0.05, -0.03, -0.02);
  load.moment_nmm = Vec3(0.5, 0.0, -0.3);
  c.loads = {load};
  return c;
}

void expectAgreement(const CaseSpec& spec) {
  const Solution ours = solveCase(spec);
  ASSERT_TRUE(ours.summary.converged) << ours.summary.briefReport();
  reference::ReferenceOptions options;
  if (underSanitizer()) options.path_steps = 10;
  const reference::ReferenceResult ref = reference::solveReference(spec, options);
  ASSERT_TRUE(ref.converged);
  for (size_t i = 0; i < spec.robots.size(); ++i) {
    EXPECT_LT((ours.robots[i].tip.position_mm - ref.tip_position_mm[i]).norm(), 1e-3)
        << spec.robots[i].name << " tip: ours " << ours.robots[i].tip.position_mm.transpose()
        << ", reference " << ref.tip_position_mm[i].transpose();
    const Mat3 relative = ours.robots[i].tip.orientation.toRotationMatrix().transpose() * ref.tip_rotation[i];
    EXPECT_LT(so3Log(relative).norm(), 1e-5) << spec.robots[i].name << " tip orientation";
  }
  for (size_t c = 0; c < spec.couplings.size(); ++c) {
    EXPECT_LT((ours.couplings[c].force_n - ref.coupling_force_n[c]).norm(), 1e-5)
        << "coupling " << c << " force: ours " << ours.couplings[c].force_n.transpose() << ", reference "
        << ref.coupling_force_n[c].transpose();
    EXPECT_LT((ours.couplings[c].moment_nmm - ref.coupling_moment_nmm[c]).norm(), 1e-3) << "coupling " << c;
  }
  for (size_t o = 0; o < spec.objects.size(); ++o)
    EXPECT_LT((ours.objects[o].pose.position_mm - ref.object_position_mm[o]).norm(), 1e-3);
  // The elastic energies of the two formulations agree too.
  EXPECT_NEAR(ours.summary.elastic_energy_nmm, ref.elastic_energy_nmm, 1e-5 * (1.0 + ref.elastic_energy_nmm));
}

TEST(IndependentAgreement, Weld3d) { expectAgreement(dataCase("public-weld-3d.json")); }
TEST(IndependentAgreement, AxialRevolute3d) { expectAgreement(dataCase("public-revolute-3d.json")); }
TEST(IndependentAgreement, WorldTipLoad) { expectAgreement(dataCase("public-single-loaded.json")); }
TEST(IndependentAgreement, ComanipulationWithObjectLoad) { expectAgreement(dataCase("public-comanip.json")); }
TEST(IndependentAgreement, PaperSupportive) { expectAgreement(dataCase("paper-supportive.json")); }
TEST(IndependentAgreement, ThreeRobotsTwoWeldsAndWorldLoad) { expectAgreement(threeRobotCase()); }

TEST(IndependentAgreement, SphericalJointWithTipLoad) {
  // The reference's ball joint is its own condition: no moment on b (l_c = 0).
  expectAgreement(dataCase("spherical-supportive-3d.json"));
}

TEST(IndependentAgreement, SphericalSecondCouplingOfAnObject) {
  CaseSpec spec = dataCase("public-comanip.json");
  spec.couplings[1].kind = CouplingKind::kSpherical;
  expectAgreement(spec);
}

TEST(IndependentAgreement, CosseratSegmentsStretchAndShear) {
  // Catheter-like EA and GA on every segment and a tip load: the answer
  // moves from the Kirchhoff one by more than the bar (cosserat_rod_test),
  // and both formulations move alike.
  expectAgreement(dataCase("cosserat-supportive-3d.json"));
}

TEST(IndependentAgreement, CosseratAndKirchhoffSegmentsOnASphericalJoint) {
  CaseSpec spec = dataCase("spherical-supportive-3d.json");
  spec.robots[1].segments[1].ea_n = 600.0;
  spec.robots[1].segments[1].ga_n = 120.0;
  spec.robots[0].segments[0].ea_n = 900.0;
  spec.robots[0].segments[0].ga_n = 150.0;
  expectAgreement(spec);
}

TEST(IndependentAgreement, LocalFrameLoadsAndPrecurvature) {
  // LOCAL loads at interior segment ends, torsional precurvature, a rotated base.
  CaseSpec spec = dataCase("public-weld-3d.json");
  spec.robots[1].segments[0].precurvature_per_mm = Vec3(0.0, 0.0, 0.004);
  spec.robots[0].base.orientation = Quat(Eigen::AngleAxisd(0.2, Vec3(1, 1, 0).normalized()));
  LoadSpec load;
  load.at = {"supportive", "distal", ""};
  load.frame = LoadFrame::kLocal;
  load.force_n = Vec3(0.02, 0.01, 0.0);
  load.moment_nmm = Vec3(0.0, 0.4, 0.1);
  spec.loads = {load};
  expectAgreement(spec);
}

TEST(IndependentAgreement, SeveralWorldLoadsOnTheObjectAndATip) {
  // WORLD loads at three points of the object (the solver sums them into
  // one block about the object's origin, the reference applies each where
  // it acts) and two on one tip (summed there).
  CaseSpec spec = dataCase("public-comanip.json");
  ASSERT_EQ(spec.loads.size(), 1u);
  LoadSpec off_axis = spec.loads[0];
  off_axis.point_mm = Vec3(4.0, -2.0, 1.0);
  off_axis.force_n = Vec3(-0.03, 0.01, 0.02);
  off_axis.moment_nmm = Vec3(0.2, 0.0, -0.1);
  LoadSpec at_origin = off_axis;
  at_origin.point_mm = Vec3::Zero();
  at_origin.force_n = Vec3(0.0, -0.02, 0.01);
  LoadSpec on_tip;
  on_tip.at = {spec.robots[1].name, "tip", ""};
  on_tip.frame = LoadFrame::kWorld;
  on_tip.force_n = Vec3(0.01, 0.0, -0.015);
  LoadSpec on_tip_too = on_tip;
  on_tip_too.force_n = Vec3(0.0, 0.01, 0.0);
  on_tip_too.moment_nmm = Vec3(0.0, 0.3, 0.0);
  spec.loads.insert(spec.loads.end(), {off_axis, on_tip, at_origin, on_tip_too});
  expectAgreement(spec);
}

}  // namespace
}  // namespace ccr
