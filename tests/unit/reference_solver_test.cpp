// Checks of the independent world-frame reference (tests/reference) against
// answers it did not produce: the public cases' answers from another
// independent solver (the answers of the public cases of tests/data), the Bisshopp–Drucker elastica
// and exact arcs (docs/model.md). The main solver's tests then lean on it.
#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <cstdlib>
#include <string>

#include "ccr/case.hpp"
#include "ccr/case_io.hpp"
#include "reference/world_frame_solver.hpp"

namespace ccr::reference {
namespace {

/// Under the sanitizer run (deploy/test.sh sets CCR_SANITIZER_BUILD) the
/// reference runs ~15x slower: it takes 10 path steps instead of 20 (the
/// same equilibrium, see PathStepCountDoesNotChangeTheEquilibrium) and the
/// repetitions below are cut.
bool underSanitizer() { return std::getenv("CCR_SANITIZER_BUILD") != nullptr; }

ReferenceOptions testOptions() {
  ReferenceOptions options;
  if (underSanitizer()) options.path_steps = 10;
  return options;
}

// ------------------------------------------------- the public cases in C++

/// The paper's SteeroCath-T catheter (the paper's Table I).
RobotSpec catheter(const std::string& name, double base_x_mm, double insertion_mm, double rotation_rad,
                   double curvature_per_mm) {
  RobotSpec r;
  r.name = name;
  r.base.position_mm = Vec3(base_x_mm, 0.0, 0.0);
  SegmentSpec proximal{"proximal", 1000.0, 620.0, 810.0, 540.0};
  SegmentSpec distal{"distal", 77.0, 190.0, 420.0, 230.0};
  distal.steerable = true;
  SegmentSpec tip{"tip", 20.0, 1850.0, 2420.0, 1160.0};
  r.segments = {proximal, distal, tip};
  r.actuation = {insertion_mm, rotation_rad, curvature_per_mm};
  return r;
}

PointSpec robotPoint(const std::string& robot, const std::string& segment_end) {
  PointSpec p;
  p.robot = robot;
  p.segment_end = segment_end;
  return p;
}

PointSpec objectPoint(const std::string& object) {
  PointSpec p;
  p.object = object;
  return p;
}

CouplingSpec coupling(CouplingKind kind, const PointSpec& a, const PointSpec& b, const Vec3& offset_mm,
                      const Quat& relative) {
  CouplingSpec c;
  c.kind = kind;
  c.a = a;
  c.b = b;
  c.offset_mm = offset_mm;
  c.relative_orientation = relative;
  return c;
}

/// A supportive pair: b = supportive tip joined to a = end of the operative's proximal shaft.
CaseSpec supportivePair(const RobotSpec& operative, const RobotSpec& supportive, CouplingKind kind,
                        const Quat& relative) {
  CaseSpec spec;
  spec.robots = {operative, supportive};
  spec.couplings = {coupling(kind, robotPoint("operative", "proximal"), robotPoint("supportive", "tip"),
                             Vec3(2.4, 0.0, 0.0), relative)};
  return spec;
}

// Transcribed from tests/data/paper-supportive.json.
CaseSpec paperSupportive() {
  return supportivePair(catheter("operative", 0.0, 100.0, 0.0, 0.02),
                        catheter("supportive", 40.0, 40.0, 0.0, -0.02), CouplingKind::kWeld,
                        Quat::Identity());
}

CaseSpec publicWeld3d() {
  return supportivePair(catheter("operative", 0.0, 124.189, 0.1969, 0.01701),
                        catheter("supportive", 40.0, 37.733, -0.2016, -0.01342), CouplingKind::kWeld,
                        Quat(0.9802153041816569, 0.0, 0.0, -0.19793422505484454));
}

CaseSpec publicRevolute3d() {
  return supportivePair(catheter("operative", 0.0, 74.772, -0.3344, -0.01992),
                        catheter("supportive", 40.0, 46.908, -0.2583, -0.02388), CouplingKind::kAxialRevolute,
                        Quat(0.9992761860846218, 0.0, 0.0, 0.03804081918377147));
}

CaseSpec publicSingleLoaded() {
  CaseSpec spec;
  spec.robots = {catheter("operative", 0.0, 47.809, -0.7814, -0.0057)};
  LoadSpec load;
  load.at = robotPoint("operative", "tip");
  load.frame = LoadFrame::kWorld;
  load.force_n = Vec3(-0.1074, 0.1983, 0.0909);
  load.moment_nmm = Vec3(3.715, -2.842, -3.329);
  spec.loads = {load};
  return spec;
}

CaseSpec publicComanip() {
  CaseSpec spec;
  spec.robots = {catheter("left", 0.0, 65.0, 0.0, 0.006), catheter("right", 40.0, 55.0, 0.0, -0.004)};
  spec.objects = {ObjectSpec{"probe"}};
  spec.couplings = {coupling(CouplingKind::kWeld, objectPoint("probe"), robotPoint("left", "tip"),
                             Vec3(-3.0, 0.0, 0.0), Quat(0.9887710779360422, 0.0, 0.14943813247359922, 0.0)),
                    coupling(CouplingKind::kWeld, objectPoint("probe"), robotPoint("right", "tip"),
                             Vec3(3.0, 0.0, 0.0), Quat(0.9887710779360422, 0.0, -0.14943813247359922, 0.0))};
  LoadSpec load;
  load.at = objectPoint("probe");
  load.point_mm = Vec3(0.0, 0.0, 5.0);
  load.force_n = Vec3(0.02, 0.03, -0.05);
  load.frame = LoadFrame::kWorld;
  spec.loads = {load};
  return spec;
}

/// The public cases' answers by an independent solver (printed to 6 / 8 decimals).
struct PublicAnswer {
  const char* file;
  CaseSpec (*build)();
  Vec3 operative_tip_mm;
  bool has_coupling;
  Vec3 joint_force_n;
};

const PublicAnswer kPublicAnswers[] = {
    {"paper-supportive.json", paperSupportive, Vec3(-64.484824, 0.000000, 166.461684), true,
     Vec3(0.02637430, 0.00000000, -0.26674443)},
    {"public-weld-3d.json", publicWeld3d, Vec3(20.567935, 24.381779, 203.538568), true,
     Vec3(-0.09943594, 0.00826786, -0.03595589)},
    {"public-revolute-3d.json", publicRevolute3d, Vec3(-105.818276, 14.785226, 0.739539), true,
     Vec3(0.18532175, 0.05506250, -0.36288296)},
    {"public-single-loaded.json", publicSingleLoaded, Vec3(-51.247358, 74.685044, 101.581156), false,
     Vec3::Zero()},
    {"public-comanip.json", publicComanip, Vec3(40.140540, 76.060092, 121.880495), true,
     Vec3(0.01319777, 0.02143110, -0.01626940)},
};

// The answers carry 6 decimals (mm) and 8 decimals (N): rounding alone is
// 5e-7 mm and 5e-9 N, so agreement is asked to just above that.
constexpr double kTipToleranceMm = 1e-6;
constexpr double kForceToleranceN = 1e-8;

void expectMatchesPublicAnswer(const ReferenceResult& r, const PublicAnswer& answer) {
  ASSERT_TRUE(r.converged) << answer.file << ": residual " << r.max_residual;
  EXPECT_LT(r.max_residual, 1e-10) << answer.file;
  EXPECT_LT((r.tip_position_mm[0] - answer.operative_tip_mm).lpNorm<Eigen::Infinity>(), kTipToleranceMm)
      << answer.file << ": tip " << r.tip_position_mm[0].transpose();
  if (answer.has_coupling) {
    EXPECT_LT((r.coupling_force_n[0] - answer.joint_force_n).lpNorm<Eigen::Infinity>(), kForceToleranceN)
        << answer.file << ": joint force " << r.coupling_force_n[0].transpose();
    EXPECT_LT(r.max_position_gap_mm, 1e-9) << answer.file;
    EXPECT_LT(r.max_orientation_gap_rad, 1e-10) << answer.file;
  }
  // A proper rotation at the tip.
  EXPECT_LT((r.tip_rotation[0].transpose() * r.tip_rotation[0] - Mat3::Identity()).norm(), 1e-12);
}

TEST(ReferenceSolver, MatchesEveryPublicAnswer) {
  for (const PublicAnswer& answer : kPublicAnswers) {
    SCOPED_TRACE(answer.file);
    const auto start = std::chrono::steady_clock::now();
    const ReferenceResult r = solveReference(answer.build(), testOptions());
    const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    expectMatchesPublicAnswer(r, answer);
    RecordProperty(answer.file, std::to_string(seconds) + " s");
  }
}

TEST(ReferenceSolver, PaperSupportiveJointWrenchAndBaseBalance) {
  // The assembled equilibrium: moment of the joint on the supportive tip ≈ (0, 16.2037, 0) N·mm.
  const ReferenceResult r = solveReference(paperSupportive(), testOptions());
  ASSERT_TRUE(r.converged);
  EXPECT_NEAR(r.coupling_moment_nmm[0].x(), 0.0, 1e-9);
  EXPECT_NEAR(r.coupling_moment_nmm[0].y(), 16.2037, 1e-4);
  EXPECT_NEAR(r.coupling_moment_nmm[0].z(), 0.0, 1e-9);
  // Planar case: nothing leaves the x-z plane.
  EXPECT_NEAR(r.tip_position_mm[1].y(), 0.0, 1e-9);
  // Global balance: the two base reactions and no external load. The base
  // forces sum to zero; the moments about the world origin too.
  const Vec3 force_sum = r.base_force_n[0] + r.base_force_n[1];
  EXPECT_LT(force_sum.norm(), 1e-12);
  const Vec3 moment_sum =
      r.base_moment_nmm[0] + r.base_moment_nmm[1] + Vec3(40.0, 0.0, 0.0).cross(r.base_force_n[1]);
  EXPECT_LT(moment_sum.norm(), 1e-9);
}

TEST(ReferenceSolver, PathStepCountDoesNotChangeTheEquilibrium) {
  // The assembly path: 10, 20 and 40 uniform steps must land on the same branch
  // (under the sanitizer: the revolute case, 10 against 20).
  std::vector<CaseSpec (*)()> cases = {publicRevolute3d};
  std::vector<int> step_counts = {10};
  if (!underSanitizer()) {
    cases = {paperSupportive, publicRevolute3d, publicComanip};
    step_counts = {10, 40};
  }
  for (CaseSpec (*build)() : cases) {
    const CaseSpec spec = build();
    ReferenceOptions options = testOptions();
    options.path_steps = 20;
    const ReferenceResult r20 = solveReference(spec, options);
    ASSERT_TRUE(r20.converged);
    EXPECT_TRUE(r20.jacobian_sign_change_t.empty());
    for (int steps : step_counts) {
      options.path_steps = steps;
      const ReferenceResult r = solveReference(spec, options);
      ASSERT_TRUE(r.converged) << steps << " steps";
      for (std::size_t i = 0; i < r.tip_position_mm.size(); ++i)
        EXPECT_LT((r.tip_position_mm[i] - r20.tip_position_mm[i]).norm(), 1e-9) << steps << " steps";
      for (std::size_t c = 0; c < r.coupling_force_n.size(); ++c)
        EXPECT_LT((r.coupling_force_n[c] - r20.coupling_force_n[c]).norm(), 1e-11) << steps << " steps";
      EXPECT_TRUE(r.jacobian_sign_change_t.empty()) << steps << " steps";
    }
  }
}

TEST(ReferenceSolver, IntegratorToleranceIsConverged) {
  // Loosening rtol by 100x moves nothing beyond the accuracy the tests need.
  const CaseSpec spec = publicRevolute3d();
  ReferenceOptions tight_options = testOptions();
  tight_options.rtol = 1e-12;
  ReferenceOptions loose = tight_options;
  loose.rtol = 1e-10;
  const ReferenceResult tight = solveReference(spec, tight_options);
  const ReferenceResult r = solveReference(spec, loose);
  ASSERT_TRUE(tight.converged && r.converged);
  EXPECT_LT((r.tip_position_mm[0] - tight.tip_position_mm[0]).norm(), 1e-7);
  EXPECT_LT((r.coupling_force_n[0] - tight.coupling_force_n[0]).norm(), 1e-9);
}

TEST(ReferenceSolver, RevoluteJointCarriesNoAxialMoment) {
  const CaseSpec spec = publicRevolute3d();
  const ReferenceResult r = solveReference(spec, testOptions());
  ASSERT_TRUE(r.converged);
  // The supportive tip's d3 is the joint axis ...
  EXPECT_NEAR(r.coupling_moment_nmm[0].dot(r.tip_rotation[1].col(2)), 0.0, 1e-10);
  // ... and it is aligned with the operative's joint axis R_a R_rel e3.
  const double s_joint = spec.robots[0].actuation.insertion_mm;
  const auto at_joint = sampleReferenceShape(spec, r.unknowns, 0, {s_joint}, testOptions());
  ASSERT_EQ(at_joint.size(), 1u);
  const Vec3 joint_axis =
      at_joint[0].rotation * spec.couplings[0].relative_orientation.toRotationMatrix().col(2);
  EXPECT_LT((joint_axis - r.tip_rotation[1].col(2)).norm(), 1e-11);
  // The relative axial rotation is free, and here it is not zero.
  const Mat3 relative =
      (at_joint[0].rotation * spec.couplings[0].relative_orientation.toRotationMatrix()).transpose() *
      r.tip_rotation[1];
  EXPECT_GT(std::abs(std::atan2(relative(1, 0), relative(0, 0))), 1e-3);
}

TEST(ReferenceSolver, RevoluteCaseHasSeveralEquilibria) {
  // The assembly path in practice: measuring the open revolute gap by the first
  // two components of log((R_a R_rel)^T R_b) instead of the swing changes only
  // the path, yet with 40 steps it ends on another exact equilibrium.
  if (underSanitizer()) GTEST_SKIP() << "40-step path: physics, not memory safety";
  const CaseSpec spec = publicRevolute3d();
  ReferenceOptions options = testOptions();
  options.revolute_gap = RevoluteGap::kLogHead;
  options.path_steps = 40;
  const ReferenceResult other = solveReference(spec, options);
  ASSERT_TRUE(other.converged);
  EXPECT_LT((other.tip_position_mm[0] - Vec3(-88.244501, 74.174865, 55.389560)).norm(), 1e-5);
  // Same equations at t = 1: the default formulation sees no residual there.
  EXPECT_LT(evaluateReference(spec, other.unknowns, 1.0, testOptions()).residual.lpNorm<Eigen::Infinity>(),
            1e-10);
  const ReferenceResult assembled = solveReference(spec, testOptions());
  EXPECT_GT((assembled.tip_position_mm[0] - other.tip_position_mm[0]).norm(), 10.0);
  EXPECT_GT(assembled.elastic_energy_nmm, other.elastic_energy_nmm);  // 22.97 vs 15.42 N·mm
}

TEST(ReferenceSolver, ComanipulatedObjectIsInEquilibrium) {
  const CaseSpec spec = publicComanip();
  const ReferenceResult r = solveReference(spec, testOptions());
  ASSERT_TRUE(r.converged);
  ASSERT_EQ(r.object_position_mm.size(), 1u);
  // Object balance from the reported joint wrenches (on the tips; the object
  // receives the opposite, about each tip) and the load.
  const Vec3 load_point = r.object_position_mm[0] + r.object_rotation[0] * spec.loads[0].point_mm;
  Vec3 force = spec.loads[0].force_n;
  Vec3 moment = (load_point - r.object_position_mm[0]).cross(spec.loads[0].force_n);
  for (int c = 0; c < 2; ++c) {
    force -= r.coupling_force_n[c];
    moment -= r.coupling_moment_nmm[c] +
              (r.tip_position_mm[c] - r.object_position_mm[0]).cross(r.coupling_force_n[c]);
  }
  EXPECT_LT(force.norm(), 1e-12);
  EXPECT_LT(moment.norm(), 1e-9);
  // Each tip sits where its coupling puts it: P_b = P_obj + R_obj r, R_b = R_obj R_rel.
  for (int c = 0; c < 2; ++c) {
    const CouplingSpec& k = spec.couplings[c];
    EXPECT_LT((r.object_position_mm[0] + r.object_rotation[0] * k.offset_mm - r.tip_position_mm[c]).norm(),
              1e-9);
    EXPECT_LT((r.object_rotation[0] * k.relative_orientation.toRotationMatrix() - r.tip_rotation[c]).norm(),
              1e-10);
  }
}

TEST(ReferenceSolver, MatchesPublicAnswersFromTheDataFiles) {
  for (const PublicAnswer& answer : kPublicAnswers) {
    SCOPED_TRACE(answer.file);
    const CaseSpec from_file = loadCaseFile(std::string(CCR_TEST_DATA_DIR) + "/" + answer.file);
    // The transcription above is the same case: same free shapes (one pass).
    const CaseSpec transcribed = answer.build();
    const int n = referenceUnknownCount(transcribed);
    ASSERT_EQ(referenceUnknownCount(from_file), n);
    const ReferenceEvaluation a = evaluateReference(from_file, Eigen::VectorXd::Zero(n), 0.0, testOptions());
    const ReferenceEvaluation b =
        evaluateReference(transcribed, Eigen::VectorXd::Zero(n), 0.0, testOptions());
    for (std::size_t i = 0; i < a.tip_position_mm.size(); ++i)
      EXPECT_LT((a.tip_position_mm[i] - b.tip_position_mm[i]).norm(), 1e-12);
    if (!underSanitizer()) expectMatchesPublicAnswer(solveReference(from_file, testOptions()), answer);
  }
}

TEST(ReferenceSolver, PaperSupportiveOtherEquilibriumFromAGuess) {
  // The paper's pair has another equilibrium with the
  // operative tip near (156, 0, 55) mm. Plain Newton at t = 1 from a guess
  // (joint force (0.3, 0, 0.3) N on b) finds it; it is exact, but not the
  // assembled one.
  const CaseSpec spec = paperSupportive();
  ReferenceOptions options = testOptions();
  options.initial_unknowns = Eigen::VectorXd::Zero(referenceUnknownCount(spec));
  options.initial_unknowns.segment<3>(0) = Vec3(-0.3, 0.0, -0.3);  // operative base force
  options.initial_unknowns.segment<3>(6) = Vec3(0.3, 0.0, 0.3);    // supportive base force
  options.initial_unknowns.segment<3>(12) = Vec3(0.3, 0.0, 0.3);   // joint force on b
  const ReferenceResult other = solveReference(spec, options);
  ASSERT_TRUE(other.converged) << other.max_residual;
  EXPECT_EQ(other.path_steps_taken, 0);
  EXPECT_LT((other.tip_position_mm[0] - Vec3(155.319775, 0.0, 58.053883)).norm(), 1e-5)
      << other.tip_position_mm[0].transpose();
  const ReferenceResult assembled = solveReference(spec, testOptions());
  EXPECT_GT(other.elastic_energy_nmm, assembled.elastic_energy_nmm);  // 182.49 vs 9.83 N·mm
  // Started at the assembled equilibrium, Newton stays there.
  options.initial_unknowns = assembled.unknowns;
  const ReferenceResult again = solveReference(spec, options);
  ASSERT_TRUE(again.converged);
  EXPECT_LT((again.tip_position_mm[0] - assembled.tip_position_mm[0]).norm(), 1e-10);
}

// ------------------------------------------------------ analytic checks

/// One uniform straight rod along world +z, clamped at the origin.
CaseSpec uniformCantilever(double length_mm, double ei_nmm2, double gj_nmm2) {
  CaseSpec spec;
  RobotSpec r;
  r.name = "rod";
  r.segments = {SegmentSpec{"rod", length_mm, ei_nmm2, ei_nmm2, gj_nmm2}};
  r.actuation.insertion_mm = length_mm;
  spec.robots = {r};
  return spec;
}

LoadSpec tipLoad(const Vec3& force_n, const Vec3& moment_nmm, LoadFrame frame) {
  LoadSpec load;
  load.at = robotPoint("rod", "tip");
  load.force_n = force_n;
  load.moment_nmm = moment_nmm;
  load.frame = frame;
  return load;
}

TEST(ReferenceSolver, BisshoppDruckerElastica) {
  // The elastica: world transverse tip force P, α = PL²/EI.
  struct Row {
    double alpha, deflection, shortening;
  };
  const Row table[] = {
      {1.0, 0.30172, 0.05643}, {2.0, 0.49346, 0.16064}, {5.0, 0.71379, 0.38763}, {10.0, 0.81061, 0.55500}};
  const double L = 150.0, EI = 700.0;
  for (const Row& row : table) {
    CaseSpec spec = uniformCantilever(L, EI, 500.0);
    spec.loads = {tipLoad(Vec3(row.alpha * EI / (L * L), 0.0, 0.0), Vec3::Zero(), LoadFrame::kWorld)};
    const ReferenceResult r = solveReference(spec, testOptions());
    ASSERT_TRUE(r.converged) << "alpha " << row.alpha;
    const Vec3 tip = r.tip_position_mm[0];
    // The table has 5 decimals.
    EXPECT_NEAR(tip.x() / L, row.deflection, 6e-6) << "alpha " << row.alpha;
    EXPECT_NEAR((L - tip.z()) / L, row.shortening, 6e-6) << "alpha " << row.alpha;
    EXPECT_NEAR(tip.y(), 0.0, 1e-12);
  }
}

TEST(ReferenceSolver, SmallDeflectionMatchesBeamTheory) {
  // δ = PL³/(3EI); the first nonlinear correction is O(α²) relative.
  const double L = 100.0, EI = 1000.0, P = 1e-5;
  CaseSpec spec = uniformCantilever(L, EI, 800.0);
  spec.loads = {tipLoad(Vec3(0.0, P, 0.0), Vec3::Zero(), LoadFrame::kWorld)};
  const ReferenceResult r = solveReference(spec, testOptions());
  ASSERT_TRUE(r.converged);
  const double linear = P * L * L * L / (3.0 * EI);
  EXPECT_NEAR(r.tip_position_mm[0].y(), linear, 1e-6 * linear);
}

TEST(ReferenceSolver, PureTipMomentGivesACircularArc) {
  // A pure tip moment: curvature M/EI, tip at ((1 − cos κL)/κ, 0, sin κL / κ),
  // tip frame rotated by κL about y. κL = 3 rad: almost a half circle.
  const double L = 120.0, EI = 900.0, bend_rad = 3.0;
  const double kappa = bend_rad / L;
  for (LoadFrame frame : {LoadFrame::kWorld, LoadFrame::kLocal}) {
    CaseSpec spec = uniformCantilever(L, EI, 600.0);
    spec.loads = {tipLoad(Vec3::Zero(), Vec3(0.0, kappa * EI, 0.0), frame)};
    const ReferenceResult r = solveReference(spec, testOptions());
    ASSERT_TRUE(r.converged);
    const Vec3 expected((1.0 - std::cos(bend_rad)) / kappa, 0.0, std::sin(bend_rad) / kappa);
    EXPECT_LT((r.tip_position_mm[0] - expected).norm(), 1e-9);
    const Mat3 expected_rotation = Eigen::AngleAxisd(bend_rad, Vec3::UnitY()).toRotationMatrix();
    EXPECT_LT((r.tip_rotation[0] - expected_rotation).norm(), 1e-11);
    // Energy ½ M²L/EI.
    EXPECT_NEAR(r.elastic_energy_nmm, 0.5 * kappa * EI * kappa * L, 1e-9);
    // Shape: every sample on the circle.
    const std::vector<double> s = {0.0, 30.0, 60.0, 90.0, 120.0};
    const auto shape = sampleReferenceShape(spec, r.unknowns, 0, s, testOptions());
    ASSERT_EQ(shape.size(), s.size());
    for (const ReferenceShapeSample& p : shape) {
      const Vec3 on_arc((1.0 - std::cos(kappa * p.s_mm)) / kappa, 0.0, std::sin(kappa * p.s_mm) / kappa);
      EXPECT_LT((p.position_mm - on_arc).norm(), 1e-9) << "s = " << p.s_mm;
      EXPECT_LT((p.moment_nmm - Vec3(0.0, kappa * EI, 0.0)).norm(), 1e-9);
    }
  }
}

TEST(ReferenceSolver, PrecurvedSteerableArcAndBaseRotation) {
  // No load, knob κ on a steerable segment: an arc of radius 1/κ bending
  // toward local +d1, which the base rotation turns about d3.
  const double L = 77.0, kappa = 0.02, rotation = 0.7;
  CaseSpec spec;
  RobotSpec r;
  r.name = "rod";
  SegmentSpec shaft{"shaft", 500.0, 620.0, 810.0, 540.0};
  SegmentSpec bend{"bend", L, 190.0, 420.0, 230.0};
  bend.steerable = true;
  r.segments = {shaft, bend};
  r.actuation = {0.0, rotation, kappa};  // zero insertion: the arc starts at the base
  r.base.position_mm = Vec3(1.0, 2.0, 3.0);
  spec.robots = {r};
  const ReferenceResult result = solveReference(spec, testOptions());
  ASSERT_TRUE(result.converged);
  const Vec3 in_plane((1.0 - std::cos(kappa * L)) / kappa, 0.0, std::sin(kappa * L) / kappa);
  const Vec3 expected = r.base.position_mm + Eigen::AngleAxisd(rotation, Vec3::UnitZ()) * in_plane;
  EXPECT_LT((result.tip_position_mm[0] - expected).norm(), 1e-9);
  EXPECT_NEAR(result.elastic_energy_nmm, 0.0, 1e-15);
}

TEST(ReferenceSolver, EvaluateGivesTipForFixedUnknowns) {
  // A single rod with a given base wrench: the tip residual is the unbalanced
  // wrench; at the solved unknowns it vanishes.
  CaseSpec spec = publicSingleLoaded();
  ASSERT_EQ(referenceUnknownCount(spec), 6);
  const ReferenceResult r = solveReference(spec, testOptions());
  const ReferenceEvaluation e = evaluateReference(spec, r.unknowns, 1.0, testOptions());
  EXPECT_LT((e.tip_position_mm[0] - r.tip_position_mm[0]).norm(), 1e-12);
  EXPECT_LT(e.residual.lpNorm<Eigen::Infinity>(), 1e-10);
  // Base force equals the tip force (no other load): n_w is constant.
  EXPECT_LT((r.base_force_n[0] - spec.loads[0].force_n).norm(), 1e-13);
}

}  // namespace
}  // namespace ccr::reference
