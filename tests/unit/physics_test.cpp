// Physical consistency of coupled answers: global static balance of the base
// wrenches, mirror symmetry, independence of the SND scales (and of the
// formulation), the elastic energy against closed forms, and the public
// reference equilibria (docs/model.md; the public cases of tests/data).
#include <gtest/gtest.h>

#include <cmath>
#include <iostream>
#include <string>
#include <vector>

#include "case_test_names.hpp"
#include "ccr/case.hpp"
#include "ccr/case_io.hpp"
#include "ccr/catheters.hpp"
#include "ccr/options.hpp"
#include "ccr/solver.hpp"
#include "ccr/system.hpp"

namespace ccr {
namespace {

CaseSpec loadCase(const std::string& name) {
  return loadCaseFile(std::string(CCR_TEST_DATA_DIR) + "/" + name + ".json");
}

PointSpec robotPoint(const std::string& robot, const std::string& segment_end) {
  PointSpec p;
  p.robot = robot;
  p.segment_end = segment_end;
  return p;
}

Mat3 rotationOf(const Quat& q) { return q.normalized().toRotationMatrix(); }

// ------------------------------------------------------- static balance

/// Total wrench of the clamps on the structure, about the world origin: the
/// base wrench of robot i is the internal wrench at s = 0+ (world frame,
/// moment about its base point), i.e. everything applied beyond the base.
struct Wrench {
  Vec3 force = Vec3::Zero();
  Vec3 moment = Vec3::Zero();  // about the world origin
};

Wrench baseWrenchSum(const CaseSpec& spec, const Solution& sol) {
  Wrench w;
  for (size_t i = 0; i < sol.robots.size(); ++i) {
    const Vec3& p = spec.robots[i].base.position_mm;
    w.force += sol.robots[i].base_force_n;
    w.moment += sol.robots[i].base_moment_nmm + p.cross(sol.robots[i].base_force_n);
  }
  return w;
}

/// With no external load every coupling wrench appears twice, equal and
/// opposite (the joint is a rigid massless link), so the base wrenches sum to
/// zero. The local-frame sweep conserves the world-frame internal force only
/// up to its discretisation (backward RK4 on n, m against the forward pose
/// sweep): the imbalance is ~h^4, measured at the default 2.5 mm as 2.6e-7 of
/// the joint force on the paper case and 2.4e-6 on public-revolute-3d,
/// falling 39x from 2.5 mm to 1 mm (2.5^4 = 39). At 0.25 mm it is 1e-10 of
/// the joint force, and the moment balance then sits on the solve's floor
/// (position gap ~1e-8 mm times the joint force).
class UnloadedBalance : public ::testing::TestWithParam<const char*> {};

TEST_P(UnloadedBalance, BaseWrenchesSumToZero) {
  CaseSpec spec = loadCase(GetParam());
  ASSERT_TRUE(spec.loads.empty());
  spec.solver.max_step_mm = 0.25;
  const Solution sol = solveCase(spec);
  ASSERT_TRUE(sol.summary.converged) << sol.summary.briefReport();
  const Wrench w = baseWrenchSum(spec, sol);
  const double force_scale = sol.couplings[0].force_n.norm();
  // Moment scale: the joint force over the system's size, plus the joint moment.
  const System system = System::build(spec);
  const double moment_scale =
      force_scale * system.sndLengthScale_mm(system.nominalActuation()) + sol.couplings[0].moment_nmm.norm();
  std::cout << GetParam() << ": |sum F| = " << w.force.norm() << " N (joint force " << force_scale
            << "), |sum M| = " << w.moment.norm() << " N.mm (scale " << moment_scale << ")\n";
  ASSERT_GT(force_scale, 0.01);  // a real internal load to balance
  EXPECT_LE(w.force.norm(), 1e-9 * force_scale);
  EXPECT_LE(w.moment.norm(), 1e-9 * moment_scale);
}

INSTANTIATE_TEST_SUITE_P(Physics, UnloadedBalance,
                         ::testing::Values("paper-supportive", "public-weld-3d", "public-revolute-3d"),
                         ccr::test::caseTestName);

/// The imbalance is discretisation error of 4th order, not a modelling one:
/// at the default step it is small, and it drops by ~2.5^4 from 2.5 to 1 mm.
TEST(Physics, BalanceErrorIsFourthOrderInTheStep) {
  CaseSpec spec = loadCase("paper-supportive");
  double imbalance[2];
  const double steps[2] = {2.5, 1.0};
  for (int k = 0; k < 2; ++k) {
    spec.solver.max_step_mm = steps[k];
    const Solution sol = solveCase(spec);
    ASSERT_TRUE(sol.summary.converged);
    imbalance[k] = baseWrenchSum(spec, sol).force.norm() / sol.couplings[0].force_n.norm();
  }
  std::cout << "relative force imbalance: " << imbalance[0] << " at 2.5 mm, " << imbalance[1] << " at 1 mm\n";
  EXPECT_LE(imbalance[0], 1e-6);
  EXPECT_GT(imbalance[0] / imbalance[1], 0.6 * std::pow(2.5, 4));
  EXPECT_LT(imbalance[0] / imbalance[1], 1.6 * std::pow(2.5, 4));
}

/// With external loads the clamps balance them: sum of base forces = sum of
/// load forces, sum of base moments about the origin = sum of (M + P x F) of
/// the loads at their application points.
TEST(Physics, BaseWrenchesBalanceTheTipLoad) {
  CaseSpec spec = loadCase("public-single-loaded");
  ASSERT_EQ(spec.loads.size(), 1u);
  ASSERT_EQ(spec.loads[0].frame, LoadFrame::kWorld);
  spec.solver.max_step_mm = 0.25;
  const Solution sol = solveCase(spec);
  ASSERT_TRUE(sol.summary.converged) << sol.summary.briefReport();
  const Wrench w = baseWrenchSum(spec, sol);
  const Vec3 F = spec.loads[0].force_n, M = spec.loads[0].moment_nmm;
  const Vec3 P = sol.robots[0].tip.position_mm;
  const Vec3 expected_moment = M + P.cross(F);
  std::cout << "single-loaded: force error " << (w.force - F).norm() << " N, moment error "
            << (w.moment - expected_moment).norm() << " N.mm\n";
  EXPECT_LE((w.force - F).norm(), 1e-9 * F.norm());
  EXPECT_LE((w.moment - expected_moment).norm(), 1e-9 * expected_moment.norm());
}

TEST(Physics, BaseWrenchesBalanceTheObjectLoad) {
  CaseSpec spec = loadCase("public-comanip");
  ASSERT_EQ(spec.loads.size(), 1u);
  ASSERT_EQ(spec.loads[0].frame, LoadFrame::kWorld);
  ASSERT_EQ(spec.objects.size(), 1u);
  spec.solver.max_step_mm = 0.25;
  spec.solver.tolerance = 1e-10;  // the balance is checked to 1e-9 relative
  const Solution sol = solveCase(spec);
  ASSERT_TRUE(sol.summary.converged) << sol.summary.briefReport();
  const Wrench w = baseWrenchSum(spec, sol);
  const LoadSpec& load = spec.loads[0];
  const Vec3 P =
      sol.objects[0].pose.position_mm + rotationOf(sol.objects[0].pose.orientation) * load.point_mm;
  const Vec3 expected_moment = load.moment_nmm + P.cross(load.force_n);
  std::cout << "comanip: force error " << (w.force - load.force_n).norm() << " N, moment error "
            << (w.moment - expected_moment).norm() << " N.mm\n";
  EXPECT_LE((w.force - load.force_n).norm(), 1e-9 * load.force_n.norm());
  EXPECT_LE((w.moment - expected_moment).norm(), 1e-9 * expected_moment.norm());
  // Each robot's base balances what its own joint puts on it.
  for (size_t i = 0; i < 2; ++i)
    EXPECT_LE((sol.robots[i].base_force_n - sol.couplings[i].force_n).norm(), 1e-9 * load.force_n.norm());
}

/// WORLD loads at one point act as their sum, and share one block of
/// unknowns: the tip load of public-single-loaded split into 256 parts (the
/// most a case may have) gives the same answer with the same 6 unknowns;
/// on an object, loads at different points share one block too (about the
/// object's origin; IndependentAgreement checks loads at several points).
TEST(Physics, WorldLoadsAtOnePointActAsTheirSum) {
  const CaseSpec whole = loadCase("public-single-loaded");
  ASSERT_EQ(whole.loads.size(), 1u);
  CaseSpec split = whole;
  split.loads.assign(256, whole.loads[0]);
  for (size_t k = 0; k < split.loads.size(); ++k) {
    // Unequal parts (weights 1..256) summing to the whole load.
    const double part = static_cast<double>(k + 1) / (256.0 * 257.0 / 2.0);
    split.loads[k].force_n = part * whole.loads[0].force_n;
    split.loads[k].moment_nmm = part * whole.loads[0].moment_nmm;
  }
  const System whole_system = System::build(whole);
  const System split_system = System::build(split);
  EXPECT_EQ(split_system.unknownCount(), whole_system.unknownCount());
  const Solution a = solveCase(whole);
  const Solution b = solveCase(split);
  ASSERT_TRUE(a.summary.converged) << a.summary.briefReport();
  ASSERT_TRUE(b.summary.converged) << b.summary.briefReport();
  EXPECT_LT((a.robots[0].tip.position_mm - b.robots[0].tip.position_mm).norm(), 1e-9);
  EXPECT_LT((a.robots[0].base_force_n - b.robots[0].base_force_n).norm(), 1e-12);

  // On an object: the load split into halves at p + d and p - d, whose
  // moments about p cancel, is the same load, also in one block.
  const CaseSpec comanip = loadCase("public-comanip");
  ASSERT_EQ(comanip.loads.size(), 1u);
  CaseSpec halves = comanip;
  halves.loads.assign(2, comanip.loads[0]);
  for (int k = 0; k < 2; ++k) {
    halves.loads[k].point_mm += (k == 0 ? 1.0 : -1.0) * Vec3(3.0, -2.0, 1.0);
    halves.loads[k].force_n *= 0.5;
    halves.loads[k].moment_nmm *= 0.5;
  }
  EXPECT_EQ(System::build(halves).unknownCount(), System::build(comanip).unknownCount());
  const Solution c = solveCase(comanip);
  const Solution d = solveCase(halves);
  ASSERT_TRUE(c.summary.converged) << c.summary.briefReport();
  ASSERT_TRUE(d.summary.converged) << d.summary.briefReport();
  EXPECT_LT((c.objects[0].pose.position_mm - d.objects[0].pose.position_mm).norm(), 1e-9);
  for (size_t k = 0; k < c.couplings.size(); ++k)
    EXPECT_LT((c.couplings[k].force_n - d.couplings[k].force_n).norm(), 1e-12);
}

// ------------------------------------------------------- mirror symmetry

/// Two catheters at x = -20 and x = +20 holding one object, everything the
/// mirror image in the plane x = 0 (S = diag(-1, 1, 1)): the right robot's
/// rotation and knob are the negatives of the left's (S Rz(phi) S = Rz(-phi),
/// and u0 = (0, k, 0) maps to (0, -k, 0)), the joints are mirrored
/// (offset (-3,0,0) <-> (3,0,0), Ry(b) <-> Ry(-b)), and the object load lies
/// in the mirror plane (force with fx = 0, moment along x: a pseudovector
/// maps as m -> -S m). It is a 3-D case (rotation and an out-of-plane load).
CaseSpec mirroredPair() {
  CaseSpec spec;
  spec.robots = {steeroCathT("left", Vec3(-20.0, 0.0, 0.0), {62.0, 0.35, 0.009}),
                 steeroCathT("right", Vec3(20.0, 0.0, 0.0), {62.0, -0.35, -0.009})};
  spec.objects = {ObjectSpec{"probe"}};
  PointSpec probe;
  probe.object = "probe";
  CouplingSpec left, right;
  left.a = right.a = probe;
  left.b = robotPoint("left", "tip");
  right.b = robotPoint("right", "tip");
  left.offset_mm = Vec3(-3.0, 0.0, 0.0);
  right.offset_mm = Vec3(3.0, 0.0, 0.0);
  left.relative_orientation = Quat(Eigen::AngleAxisd(0.3, Vec3::UnitY()));
  right.relative_orientation = Quat(Eigen::AngleAxisd(-0.3, Vec3::UnitY()));
  spec.couplings = {left, right};
  LoadSpec load;
  load.at = probe;
  load.point_mm = Vec3(0.0, 0.0, 5.0);
  load.force_n = Vec3(0.0, 0.03, -0.05);
  load.moment_nmm = Vec3(0.8, 0.0, 0.0);
  load.frame = LoadFrame::kWorld;
  spec.loads = {load};
  spec.shape_points = 15;
  return spec;
}

TEST(Physics, MirrorSymmetricCaseGivesAMirrorSymmetricAnswer) {
  const CaseSpec spec = mirroredPair();
  const Solution sol = solveCase(spec);
  ASSERT_TRUE(sol.summary.converged) << sol.summary.briefReport();
  EXPECT_FALSE(sol.summary.branch_ambiguous);
  const Mat3 S = Vec3(-1.0, 1.0, 1.0).asDiagonal();
  const RobotResult& L = sol.robots[0];
  const RobotResult& R = sol.robots[1];
  // Not trivially symmetric: the tips are off the xz plane and apart in x.
  EXPECT_GT(std::abs(L.tip.position_mm.y()), 1.0);
  EXPECT_GT(std::abs(L.tip.position_mm.x()), 1.0);

  double worst_mm = 0.0;
  ASSERT_EQ(L.shape.size(), R.shape.size());
  for (size_t k = 0; k < L.shape.size(); ++k) {
    const ShapeSample& a = L.shape[k];
    const ShapeSample& b = R.shape[k];
    worst_mm = std::max(worst_mm, (b.position_mm - S * a.position_mm).norm());
    EXPECT_LE((b.position_mm - S * a.position_mm).norm(), 1e-7) << "s = " << a.s_mm;
    EXPECT_LE((rotationOf(b.orientation) - S * rotationOf(a.orientation) * S).cwiseAbs().maxCoeff(), 1e-9);
    EXPECT_LE((b.force_n - S * a.force_n).norm(), 1e-9) << "s = " << a.s_mm;
    EXPECT_LE((b.moment_nmm + S * a.moment_nmm).norm(), 1e-7) << "s = " << a.s_mm;
  }
  EXPECT_LE((R.tip.position_mm - S * L.tip.position_mm).norm(), 1e-7);
  EXPECT_LE((R.base_force_n - S * L.base_force_n).norm(), 1e-9);
  EXPECT_LE((R.base_moment_nmm + S * L.base_moment_nmm).norm(), 1e-7);
  EXPECT_LE((sol.couplings[1].force_n - S * sol.couplings[0].force_n).norm(), 1e-9);
  EXPECT_LE((sol.couplings[1].moment_nmm + S * sol.couplings[0].moment_nmm).norm(), 1e-7);
  // The object sits in the mirror plane, its frame mirror-invariant.
  EXPECT_NEAR(sol.objects[0].pose.position_mm.x(), 0.0, 1e-7);
  const Mat3 O = rotationOf(sol.objects[0].pose.orientation);
  EXPECT_LE((O - S * O * S).cwiseAbs().maxCoeff(), 1e-9);
  std::cout << "mirror: worst shape asymmetry " << worst_mm << " mm; left tip "
            << L.tip.position_mm.transpose() << ", right tip " << R.tip.position_mm.transpose() << "\n";
}

// ------------------------------------------------------- scale independence

/// The SND scales only change the units the solver works in: the answer is
/// the same for any of them, and for the unscaled formulation, to far below
/// the accuracy bar.
TEST(Physics, AnswerDoesNotDependOnTheSndScales) {
  CaseSpec base = loadCase("paper-supportive");
  // Converged far below the default tolerance (1e-8 leaves differences of
  // ~6e-7 mm between scales): a dependence on the scales would show above
  // the convergence noise of 1e-10.
  base.solver.tolerance = 1e-10;
  const Solution reference = solveCase(base);
  ASSERT_TRUE(reference.summary.converged);
  const Vec3 tip = reference.robots[0].tip.position_mm;
  const Vec3 force = reference.couplings[0].force_n;
  double worst_tip = 0.0, worst_force = 0.0;
  auto check = [&](const CaseSpec& spec, const std::string& label) {
    const Solution sol = solveCase(spec);
    ASSERT_TRUE(sol.summary.converged) << label << ": " << sol.summary.briefReport();
    const double dtip = (sol.robots[0].tip.position_mm - tip).norm();
    const double dforce = (sol.couplings[0].force_n - force).norm();
    worst_tip = std::max(worst_tip, dtip);
    worst_force = std::max(worst_force, dforce);
    EXPECT_LE(dtip, 1e-7) << label;
    EXPECT_LE(dforce, 1e-9) << label;
    EXPECT_FALSE(sol.summary.branch_ambiguous) << label;
  };
  for (double length : {10.0, 100.0, 1000.0}) {
    for (double rigidity : {1.0, 500.0, 1e5}) {
      CaseSpec spec = base;
      spec.solver.length_scale_mm = length;
      spec.solver.rigidity_scale_nmm2 = rigidity;
      check(spec, "SND L=" + std::to_string(length) + " EI=" + std::to_string(rigidity));
    }
  }
  CaseSpec unscaled = base;
  unscaled.solver.formulation = Formulation::kUnscaled;
  check(unscaled, "UNSCALED, cold path");
  std::cout << "scales: worst tip difference " << worst_tip << " mm, worst joint force difference "
            << worst_force << " N\n";
}

// ------------------------------------------------------------ energy

/// Pure tip moment: u - u0 = M/EI all along, so E = L M^2 / (2 EI); over a
/// catheter (shaft, steerable with its knob precurvature, tip) the segments
/// add, each with its own EI, and the precurvature does not enter.
TEST(Physics, ElasticEnergyOfPureMomentArcs) {
  CaseSpec spec;
  spec.robots = {steeroCathT("rod", Vec3::Zero(), {60.0, 0.0, 0.015})};
  LoadSpec load;
  load.at = robotPoint("rod", "tip");
  const double M = 3.0;
  load.moment_nmm = Vec3(0.0, M, 0.0);  // about d2, which stays world y on a planar bend
  load.frame = LoadFrame::kLocal;
  spec.loads = {load};
  const double expected = M * M / 2.0 * (60.0 / 810.0 + 77.0 / 420.0 + 20.0 / 2420.0);
  for (Integrator integrator : {Integrator::kMagnus, Integrator::kRk4}) {
    spec.solver.integrator = integrator;
    const Solution sol = solveCase(spec);
    ASSERT_TRUE(sol.summary.converged);
    EXPECT_NEAR(sol.summary.elastic_energy_nmm, expected, 1e-12 * expected);
  }
  // About d1 of a single uniform rod.
  CaseSpec rod;
  RobotSpec r;
  r.name = "rod";
  r.segments = {makeSegment("body", 90.0, 190.0, 420.0, 230.0)};
  r.actuation.insertion_mm = 90.0;
  rod.robots = {r};
  load.moment_nmm = Vec3(-2.2, 0.0, 0.0);
  rod.loads = {load};
  const Solution sol = solveCase(rod);
  ASSERT_TRUE(sol.summary.converged);
  const double e1 = 90.0 * 2.2 * 2.2 / (2.0 * 190.0);
  EXPECT_NEAR(sol.summary.elastic_energy_nmm, e1, 1e-12 * e1);
}

/// Large deflection: the elastica's bending energy in closed form. With the
/// notation of the elastica (analytic_test.cpp), E = (EI/2) int theta'^2 ds
/// = (EI/L) 2 sqrt(alpha) [(E(k) - E(phi1,k)) - (1 - k^2)(K(k) - F(phi1,k))].
TEST(Physics, ElasticEnergyOfTheElastica) {
  for (double alpha : {1.0, 5.0}) {
    auto lengthResidual = [&](double k) {
      const double phi1 = std::asin(1.0 / (k * std::sqrt(2.0)));
      return std::comp_ellint_1(k) - std::ellint_1(k, phi1) - std::sqrt(alpha);
    };
    double lo = 1.0 / std::sqrt(2.0) + 1e-15, hi = 1.0 - 1e-15;
    for (int i = 0; i < 200; ++i) {
      const double mid = 0.5 * (lo + hi);
      (lengthResidual(mid) > 0.0 ? hi : lo) = mid;
    }
    const double k = 0.5 * (lo + hi), phi1 = std::asin(1.0 / (k * std::sqrt(2.0)));
    const double L = 100.0, EI = 810.0;
    const double dE = std::comp_ellint_2(k) - std::ellint_2(k, phi1);
    const double energy = EI / L * 2.0 * std::sqrt(alpha) * (dE - (1.0 - k * k) * std::sqrt(alpha));

    CaseSpec spec;
    RobotSpec r;
    r.name = "rod";
    r.segments = {makeSegment("body", L, 620.0, EI, 540.0)};
    r.actuation.insertion_mm = L;
    spec.robots = {r};
    LoadSpec load;
    load.at = robotPoint("rod", "tip");
    load.force_n = Vec3(alpha * EI / (L * L), 0.0, 0.0);
    load.frame = LoadFrame::kWorld;
    spec.loads = {load};
    spec.solver.max_step_mm = 0.5;
    const Solution sol = solveCase(spec);
    ASSERT_TRUE(sol.summary.converged);
    std::cout << "elastica alpha " << alpha << ": energy " << sol.summary.elastic_energy_nmm
              << " N.mm, exact " << energy << ", rel err "
              << std::abs(sol.summary.elastic_energy_nmm / energy - 1.0) << "\n";
    EXPECT_NEAR(sol.summary.elastic_energy_nmm, energy, 1e-8 * energy);
  }
}

// ------------------------------------------------- reference equilibria

struct ReferenceAnswer {
  const char* name;
  Vec3 tip_mm;
  Vec3 force_n;  // joint force on b, first coupling (world); NaN: no coupling
};

class ReferenceEquilibrium : public ::testing::TestWithParam<ReferenceAnswer> {};

TEST_P(ReferenceEquilibrium, DefaultSolveLandsOnThePublishedAnswer) {
  const ReferenceAnswer& ref = GetParam();
  const CaseSpec spec = loadCase(ref.name);
  const Solution sol = solveCase(spec);
  ASSERT_TRUE(sol.summary.converged) << sol.summary.briefReport();
  const double dtip = (sol.robots[0].tip.position_mm - ref.tip_mm).norm();
  std::cout << ref.name << ": tip " << sol.robots[0].tip.position_mm.transpose() << " (off by " << dtip
            << " mm)";
  EXPECT_LE(dtip, 1e-3);
  if (std::isfinite(ref.force_n.x())) {
    ASSERT_FALSE(sol.couplings.empty());
    const double dforce = (sol.couplings[0].force_n - ref.force_n).norm();
    std::cout << ", joint force " << sol.couplings[0].force_n.transpose() << " (off by " << dforce << " N)";
    EXPECT_LE(dforce, 1e-5);
  }
  std::cout << ", branch_ambiguous " << sol.summary.branch_ambiguous;
  if (sol.summary.branch_ambiguous) std::cout << " at t = " << sol.summary.ambiguous_at_t;
  std::cout << ", " << sol.summary.continuation_steps << " path steps\n";
  // public-revolute-3d's path passes close to a singular point, where the
  // solver may rightly flag the branch as ambiguous: printed, not asserted.
  if (std::string(ref.name) != "public-revolute-3d") {
    EXPECT_FALSE(sol.summary.branch_ambiguous);
  }
}

const double kNoCoupling = std::nan("");

INSTANTIATE_TEST_SUITE_P(
    Physics, ReferenceEquilibrium,
    ::testing::Values(ReferenceAnswer{"paper-supportive", Vec3(-64.484824, 0.0, 166.461684),
                                      Vec3(0.02637430, 0.0, -0.26674443)},
                      ReferenceAnswer{"public-weld-3d", Vec3(20.567935, 24.381779, 203.538568),
                                      Vec3(-0.09943594, 0.00826786, -0.03595589)},
                      ReferenceAnswer{"public-revolute-3d", Vec3(-105.818276, 14.785226, 0.739539),
                                      Vec3(0.18532175, 0.05506250, -0.36288296)},
                      ReferenceAnswer{"public-single-loaded", Vec3(-51.247358, 74.685044, 101.581156),
                                      Vec3(kNoCoupling, kNoCoupling, kNoCoupling)},
                      ReferenceAnswer{"public-comanip", Vec3(40.140540, 76.060092, 121.880495),
                                      Vec3(0.01319777, 0.02143110, -0.01626940)}),
    [](const ::testing::TestParamInfo<ReferenceAnswer>& info) {
      return ccr::test::testNameOfCase(info.param.name);
    });

/// The paper case in full (docs/model.md): the assembled equilibrium, with
/// the joint moment, planar, and far from the other known one near (156, 0, 55).
TEST(Physics, PaperCaseIsTheAssembledEquilibrium) {
  const Solution sol = solveCase(loadCase("paper-supportive"));
  ASSERT_TRUE(sol.summary.converged);
  EXPECT_LE((sol.robots[0].tip.position_mm - Vec3(-64.484824, 0.0, 166.461684)).norm(), 1e-3);
  EXPECT_LE((sol.couplings[0].force_n - Vec3(0.02637430, 0.0, -0.26674443)).norm(), 1e-5);
  EXPECT_LE((sol.couplings[0].moment_nmm - Vec3(0.0, 16.2037, 0.0)).norm(), 1e-4);
  EXPECT_GT((sol.robots[0].tip.position_mm - Vec3(156.0, 0.0, 55.0)).norm(), 100.0);
  for (const RobotResult& robot : sol.robots) EXPECT_NEAR(robot.tip.position_mm.y(), 0.0, 1e-9);
  EXPECT_GT(sol.summary.continuation_steps, 0);
  EXPECT_GT(sol.summary.elastic_energy_nmm, 0.0);
}

}  // namespace
}  // namespace ccr
