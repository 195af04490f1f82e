// Single rods against closed-form answers (docs/model.md, "Checks anyone can repeat"): exact arcs and
// helices under a pure tip moment or a precurvature, the large-deflection
// elastica (Bisshopp & Drucker 1945, evaluated here from elliptic integrals),
// the small-deflection cantilever, and the exact rigid motions that the base
// rotation actuation and the base orientation must produce.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <iostream>
#include <string>
#include <vector>

#include "ccr/case.hpp"
#include "ccr/options.hpp"
#include "ccr/solver.hpp"
#include "ccr/system.hpp"

namespace ccr {
namespace {

// ----------------------------------------------------------------- helpers

SegmentSpec segment(const std::string& name, double length_mm, const Vec3& stiffness_nmm2,
                    const Vec3& precurvature_per_mm = Vec3::Zero(), bool steerable = false) {
  SegmentSpec s;
  s.name = name;
  s.length_mm = length_mm;
  s.ei1_nmm2 = stiffness_nmm2.x();
  s.ei2_nmm2 = stiffness_nmm2.y();
  s.gj_nmm2 = stiffness_nmm2.z();
  s.precurvature_per_mm = precurvature_per_mm;
  s.steerable = steerable;
  return s;
}

/// One robot made of one uniform segment of length L (fully inserted).
CaseSpec uniformRod(double length_mm, const Vec3& stiffness_nmm2,
                    const Vec3& precurvature_per_mm = Vec3::Zero()) {
  CaseSpec spec;
  RobotSpec robot;
  robot.name = "rod";
  robot.segments = {segment("body", length_mm, stiffness_nmm2, precurvature_per_mm)};
  robot.actuation.insertion_mm = length_mm;
  spec.robots = {robot};
  return spec;
}

LoadSpec tipLoad(const Vec3& force_n, const Vec3& moment_nmm, LoadFrame frame) {
  LoadSpec load;
  load.at.robot = "rod";
  load.at.segment_end = "tip";
  load.force_n = force_n;
  load.moment_nmm = moment_nmm;
  load.frame = frame;
  return load;
}

/// The exact pose at arc length s of a rod with constant curvature u (local
/// frame) from an identity base at the origin: R(s) = exp(s û) is a rotation
/// by |u| s about the fixed axis a = u/|u|, and P(s) = ∫ R e3 integrates in
/// closed form (a helix; a circular arc when a ⟂ e3). Written independently
/// of the library's SE(3) exponential.
struct Pose {
  Vec3 p;
  Mat3 R;
};

Pose constantCurvaturePose(const Vec3& u, double s) {
  const Vec3 e3(0.0, 0.0, 1.0);
  const double w = u.norm();
  if (w == 0.0) return {s * e3, Mat3::Identity()};
  const Vec3 a = u / w;
  const double ws = w * s;
  const Mat3 R = Eigen::AngleAxisd(ws, a).toRotationMatrix();
  // t(s) = e3 cos ws + (a x e3) sin ws + a (a.e3)(1 - cos ws)
  const Vec3 p = e3 * (std::sin(ws) / w) + a.cross(e3) * ((1.0 - std::cos(ws)) / w) +
                 a * a.dot(e3) * (s - std::sin(ws) / w);
  return {p, R};
}

double rotationError(const Mat3& A, const Mat3& B) { return (A - B).cwiseAbs().maxCoeff(); }

Mat3 rotationOf(const Quat& q) { return q.normalized().toRotationMatrix(); }

// ------------------------------------------------------- pure tip moments

struct MomentCase {
  const char* name;
  Vec3 stiffness;  // (EI1, EI2, GJ)
  Vec3 moment;     // LOCAL tip moment, an eigenvector of K so that u = K^-1 m is constant
};

class PureMomentArc : public ::testing::TestWithParam<MomentCase> {};

TEST_P(PureMomentArc, MagnusIsExact) {
  const MomentCase& c = GetParam();
  const double L = 100.0;
  CaseSpec spec = uniformRod(L, c.stiffness);
  spec.loads = {tipLoad(Vec3::Zero(), c.moment, LoadFrame::kLocal)};
  const Solution sol = solveCase(spec);
  ASSERT_TRUE(sol.summary.converged);
  const Vec3 u = c.moment.cwiseQuotient(c.stiffness);
  const Pose exact = constantCurvaturePose(u, L);
  const RobotResult& rod = sol.robots[0];
  std::cout << c.name << ": tip position error " << (rod.tip.position_mm - exact.p).norm()
            << " mm, orientation error " << rotationError(rotationOf(rod.tip.orientation), exact.R) << "\n";
  EXPECT_LE((rod.tip.position_mm - exact.p).norm(), 1e-9 * L) << rod.tip.position_mm.transpose();
  EXPECT_LE(rotationError(rotationOf(rod.tip.orientation), exact.R), 1e-9);
  // The base wrench is the tip moment carried unchanged (world frame = local at the base).
  EXPECT_LE(rod.base_force_n.norm(), 1e-12);
  EXPECT_LE((rod.base_moment_nmm - c.moment).norm(), 1e-9 * c.moment.norm());
}

INSTANTIATE_TEST_SUITE_P(
    Analytic, PureMomentArc,
    ::testing::Values(
        // Planar arcs about each bending axis of an anisotropic rod: 1.2 rad and -0.9 rad of bend.
        MomentCase{"about_d2", Vec3(190.0, 420.0, 230.0), Vec3(0.0, 1.2 * 420.0 / 100.0, 0.0)},
        MomentCase{"about_d1", Vec3(190.0, 420.0, 230.0), Vec3(-0.9 * 190.0 / 100.0, 0.0, 0.0)},
        // Pure twist: the centreline stays straight, the frame turns 2 rad.
        MomentCase{"about_d3", Vec3(190.0, 420.0, 230.0), Vec3(0.0, 0.0, 2.0 * 230.0 / 100.0)},
        // Transversely isotropic rod, oblique bending moment: still an arc, out of both planes.
        MomentCase{"oblique_isotropic_section", Vec3(300.0, 300.0, 230.0), Vec3(2.1, -3.3, 0.0)},
        // Fully isotropic K: any moment is an eigenvector; bending + twist is an exact helix.
        MomentCase{"helix_isotropic", Vec3(250.0, 250.0, 250.0), Vec3(1.5, -2.0, 4.0)}),
    [](const ::testing::TestParamInfo<MomentCase>& info) { return std::string(info.param.name); });

/// A 3-D placement: an anisotropic rod whose base is turned and moved
/// arbitrarily, bent about its local d1 (a principal axis): the arc of the
/// identity-base rod carried rigidly by the base pose.
TEST(Analytic, PureMomentArcFromAnArbitraryBasePose) {
  const double L = 140.0;
  const Vec3 K(620.0, 810.0, 540.0);
  CaseSpec spec = uniformRod(L, K);
  const Quat base = Quat(Eigen::AngleAxisd(0.7, Vec3(1.0, -2.0, 0.5).normalized()));
  spec.robots[0].base.orientation = base;
  spec.robots[0].base.position_mm = Vec3(12.0, -7.5, 3.0);
  const Vec3 moment(0.8 * 620.0 / L * 1.0, 0.0, 0.0);  // 0.8 rad of bend about d1
  spec.loads = {tipLoad(Vec3::Zero(), moment, LoadFrame::kLocal)};
  const Solution sol = solveCase(spec);
  ASSERT_TRUE(sol.summary.converged);
  const Pose local = constantCurvaturePose(moment.cwiseQuotient(K), L);
  const Mat3 B = base.toRotationMatrix();
  const Vec3 p = spec.robots[0].base.position_mm + B * local.p;
  EXPECT_LE((sol.robots[0].tip.position_mm - p).norm(), 1e-9 * L);
  EXPECT_LE(rotationError(rotationOf(sol.robots[0].tip.orientation), B * local.R), 1e-9);
}

/// The same arc with the moment given in the WORLD frame: the tip frame turns
/// about d2 = world y, so the world moment (0, M, 0) is the local one. This
/// goes through the solver's world-load unknowns and the assembly path.
TEST(Analytic, PureWorldMomentArc) {
  const double L = 100.0;
  const Vec3 K(190.0, 420.0, 230.0);
  const double M = 1.5 * K.y() / L;  // 1.5 rad of bend
  CaseSpec spec = uniformRod(L, K);
  spec.loads = {tipLoad(Vec3::Zero(), Vec3(0.0, M, 0.0), LoadFrame::kWorld)};
  const Solution sol = solveCase(spec);
  ASSERT_TRUE(sol.summary.converged);
  const Pose exact = constantCurvaturePose(Vec3(0.0, M / K.y(), 0.0), L);
  EXPECT_LE((sol.robots[0].tip.position_mm - exact.p).norm(), 1e-9 * L);
  EXPECT_LE(rotationError(rotationOf(sol.robots[0].tip.orientation), exact.R), 1e-9);
}

/// RK4 (quaternion pose) and the paper's explicit Euler converge to the exact
/// arc: RK4 within 1e-6 mm at 1 mm steps; Euler is first order, its error
/// halves when the element count doubles.
TEST(Analytic, PureMomentArcOtherIntegratorsConverge) {
  const double L = 100.0;
  const Vec3 K(190.0, 420.0, 230.0);
  const Vec3 moment(0.0, 1.2 * K.y() / L, 0.0);
  const Pose exact = constantCurvaturePose(moment.cwiseQuotient(K), L);
  CaseSpec spec = uniformRod(L, K);
  spec.loads = {tipLoad(Vec3::Zero(), moment, LoadFrame::kLocal)};

  spec.solver.integrator = Integrator::kRk4;
  spec.solver.max_step_mm = 1.0;
  const Solution rk4 = solveCase(spec);
  ASSERT_TRUE(rk4.summary.converged);
  const double rk4_error = (rk4.robots[0].tip.position_mm - exact.p).norm();
  std::cout << "RK4, 1 mm steps: tip error " << rk4_error << " mm\n";
  EXPECT_LE(rk4_error, 1e-6);
  EXPECT_LE(rotationError(rotationOf(rk4.robots[0].tip.orientation), exact.R), 1e-8);

  spec.solver.integrator = Integrator::kEuler;
  double previous = 0.0;
  for (int elements : {50, 100, 200, 400}) {
    spec.solver.euler_elements_per_rod = elements;
    const Solution euler = solveCase(spec);
    ASSERT_TRUE(euler.summary.converged);
    const double error = (euler.robots[0].tip.position_mm - exact.p).norm();
    std::cout << "Euler, " << elements << " elements: tip error " << error << " mm\n";
    // First order: the Euler polygon's tip is off by about h/2 * (bend
    // angle), h = L/elements, 1.2 rad here (measured 0.94 of that).
    EXPECT_LE(error, 0.5 * 1.2 * L / elements);
    if (previous > 0.0) {
      EXPECT_GT(previous / error, 1.9);
      EXPECT_LT(previous / error, 2.1);
    }
    previous = error;
    // The frame is rotated by exp(h u) per element, exactly.
    EXPECT_LE(rotationError(rotationOf(euler.robots[0].tip.orientation), exact.R), 1e-12);
  }
}

// ---------------------------------------------------------- precurvature

/// A catheter (straight shaft, steerable segment, straight stiff tip) with no
/// load: the shaft is straight, the steerable part an exact arc of the knob's
/// curvature bending toward local +d1, the tip straight along its end tangent.
TEST(Analytic, KnobCurvatureGivesAnExactArc) {
  CaseSpec spec;
  RobotSpec robot;
  robot.name = "rod";
  robot.segments = {segment("proximal", 1000.0, Vec3(620.0, 810.0, 540.0)),
                    segment("distal", 77.0, Vec3(190.0, 420.0, 230.0), Vec3::Zero(), true),
                    segment("tip", 20.0, Vec3(1850.0, 2420.0, 1160.0))};
  const double a = 30.0, kappa = 0.02;
  robot.actuation = {a, 0.0, kappa};
  spec.robots = {robot};
  for (Integrator integrator : {Integrator::kMagnus, Integrator::kRk4}) {
    spec.solver.integrator = integrator;
    spec.solver.max_step_mm = 1.0;
    const Solution sol = solveCase(spec);
    ASSERT_TRUE(sol.summary.converged);
    const Pose arc = constantCurvaturePose(Vec3(0.0, kappa, 0.0), 77.0);
    const Vec3 p_arc_end = Vec3(0.0, 0.0, a) + arc.p;
    EXPECT_GT(arc.p.x(), 0.0);  // toward +d1 = world +x
    const Vec3 p_tip = p_arc_end + 20.0 * arc.R.col(2);
    const double tol = integrator == Integrator::kMagnus ? 1e-9 * 127.0 : 1e-6;
    EXPECT_LE((sol.robots[0].tip.position_mm - p_tip).norm(), tol) << static_cast<int>(integrator);
    EXPECT_LE(rotationError(rotationOf(sol.robots[0].tip.orientation), arc.R), 1e-9);
    EXPECT_NEAR(sol.summary.elastic_energy_nmm, 0.0, 1e-15);
    EXPECT_LE(sol.robots[0].base_force_n.norm() + sol.robots[0].base_moment_nmm.norm(), 0.0);
  }
}

/// Precurvature with torsion (k1, k2, tau) on a segment, with the knob adding
/// to k2: the unloaded rod is the exact helix of u0 = (k1, k2 + kappa, tau).
TEST(Analytic, PrecurvatureWithTorsionGivesAnExactHelix) {
  const double L = 150.0;
  const Vec3 u0(0.01, -0.015, 0.03);
  const double kappa = 0.012;
  CaseSpec spec;
  RobotSpec robot;
  robot.name = "rod";
  robot.segments = {segment("body", L, Vec3(190.0, 420.0, 230.0), u0, true)};
  robot.actuation = {L, 0.0, kappa};
  spec.robots = {robot};
  const Solution sol = solveCase(spec);
  ASSERT_TRUE(sol.summary.converged);
  const Vec3 u = u0 + Vec3(0.0, kappa, 0.0);
  for (double s_frac : {1.0}) {
    const Pose exact = constantCurvaturePose(u, s_frac * L);
    EXPECT_LE((sol.robots[0].tip.position_mm - exact.p).norm(), 1e-9 * L);
    EXPECT_LE(rotationError(rotationOf(sol.robots[0].tip.orientation), exact.R), 1e-9);
  }
  // The whole shape: samples along the helix.
  spec.shape_points = 7;
  const Solution shaped = solveCase(spec);
  ASSERT_EQ(shaped.robots[0].shape.size(), 7u);
  for (const ShapeSample& sample : shaped.robots[0].shape) {
    const Pose exact = constantCurvaturePose(u, sample.s_mm);
    EXPECT_LE((sample.position_mm - exact.p).norm(), 1e-9 * L) << "s = " << sample.s_mm;
    EXPECT_LE(rotationError(rotationOf(sample.orientation), exact.R), 1e-9) << "s = " << sample.s_mm;
  }
}

// ------------------------------------------------------------- elastica

/// The cantilever elastica under a transverse dead tip load (force
/// perpendicular to the undeformed axis), alpha = P L^2 / EI. With the tip
/// angle theta0 and k^2 = (1 + sin theta0)/2, sin(phi1) = 1/(k sqrt 2):
///   sqrt(alpha)            = K(k) - F(phi1, k)
///   deflection / L         = 1 - (2/sqrt(alpha)) (E(k) - E(phi1, k))
///   axial projection / L   = sqrt(2 (2k^2 - 1) / alpha)
/// (substituting 1 + sin theta = 2 k^2 sin^2 phi in EI theta'' = -P cos theta).
struct Elastica {
  double deflection = 0.0;  // / L
  double shortening = 0.0;  // / L
};

Elastica exactElastica(double alpha) {
  auto lengthResidual = [&](double k) {
    const double phi1 = std::asin(1.0 / (k * std::sqrt(2.0)));
    return std::comp_ellint_1(k) - std::ellint_1(k, phi1) - std::sqrt(alpha);
  };
  // K(k) - F(phi1, k) grows monotonically from 0 (k = 1/sqrt 2) to infinity (k -> 1).
  double lo = 1.0 / std::sqrt(2.0) + 1e-15, hi = 1.0 - 1e-15;
  for (int i = 0; i < 200; ++i) {
    const double mid = 0.5 * (lo + hi);
    (lengthResidual(mid) > 0.0 ? hi : lo) = mid;
  }
  const double k = 0.5 * (lo + hi);
  const double phi1 = std::asin(1.0 / (k * std::sqrt(2.0)));
  Elastica e;
  e.deflection = 1.0 - 2.0 / std::sqrt(alpha) * (std::comp_ellint_2(k) - std::ellint_2(k, phi1));
  e.shortening = 1.0 - std::sqrt(2.0 * (2.0 * k * k - 1.0) / alpha);
  return e;
}

struct ElasticaRow {
  double alpha, deflection, shortening;  // the elastica's table, 5 decimals
};

class ElasticaTable : public ::testing::TestWithParam<ElasticaRow> {};

TEST_P(ElasticaTable, TipDeflectionAndShortening) {
  const ElasticaRow row = GetParam();
  // Our elliptic-integral evaluation agrees with the published table to its rounding.
  const Elastica exact = exactElastica(row.alpha);
  EXPECT_NEAR(exact.deflection, row.deflection, 0.5e-5 + 1e-12);
  EXPECT_NEAR(exact.shortening, row.shortening, 0.5e-5 + 1e-12);

  // Bending about d2 (EI2) in the x-z plane; the torsion and the other
  // bending axis stay unloaded. WORLD force along +x: a dead load.
  const double L = 100.0;
  const Vec3 K(620.0, 810.0, 540.0);
  CaseSpec spec = uniformRod(L, K);
  const double P = row.alpha * K.y() / (L * L);
  spec.loads = {tipLoad(Vec3(P, 0.0, 0.0), Vec3::Zero(), LoadFrame::kWorld)};
  // Step L/200 = 0.5 mm. The scheme is 4th order, its error ~(h*kappa)^4 with
  // the largest curvature at the base (about 4.5/L at alpha = 10). Measured
  // at alpha = 10: shortening off by 1e-7 relative at the default 2.5 mm,
  // 1.5e-6 at 5 mm, below 2e-10 at L/200. So L/200 puts the discretisation
  // five orders under the 1e-5 bar, and the check measures the model and
  // the solve (the world-load unknowns, the path), not the step size.
  spec.solver.max_step_mm = L / 200.0;
  const Solution sol = solveCase(spec);
  ASSERT_TRUE(sol.summary.converged) << sol.summary.briefReport();
  const Vec3 tip = sol.robots[0].tip.position_mm;
  const double deflection = tip.x() / L, shortening = 1.0 - tip.z() / L;
  std::cout << "alpha " << row.alpha << ": deflection/L " << deflection << " (exact " << exact.deflection
            << ", rel err " << std::abs(deflection / exact.deflection - 1.0) << "), shortening/L "
            << shortening << " (exact " << exact.shortening << ", rel err "
            << std::abs(shortening / exact.shortening - 1.0) << ")\n";
  EXPECT_NEAR(deflection, exact.deflection, 1e-5 * exact.deflection);
  EXPECT_NEAR(shortening, exact.shortening, 1e-5 * exact.shortening);
  // Tighter, at what this step size achieves (measured <= 2e-10): catches a
  // loss of integration order that the 1e-5 bar would let through.
  EXPECT_NEAR(deflection, exact.deflection, 1e-8 * exact.deflection);
  EXPECT_NEAR(shortening, exact.shortening, 1e-8 * exact.shortening);
  // Stays in the plane, to the solve tolerance (the world load's local
  // components are unknowns converged to 1e-10 of the force scale).
  EXPECT_NEAR(tip.y(), 0.0, 1e-9 * L);
  // The base carries the load: force P along x, moment P * (axial projection)
  // about y. Measured 1e-9 relative at alpha = 10: the local-frame force
  // n(s) turned to the world frame is constant only up to the difference of
  // the backward (RK4) and forward (Magnus) discretisations.
  EXPECT_LE((sol.robots[0].base_force_n - Vec3(P, 0.0, 0.0)).norm(), 1e-8 * P);
  EXPECT_NEAR(sol.robots[0].base_moment_nmm.y(), P * tip.z(), 1e-6 * P * L);
}

INSTANTIATE_TEST_SUITE_P(Analytic, ElasticaTable,
                         ::testing::Values(ElasticaRow{1.0, 0.30172, 0.05643},
                                           ElasticaRow{2.0, 0.49346, 0.16064},
                                           ElasticaRow{5.0, 0.71379, 0.38763},
                                           ElasticaRow{10.0, 0.81061, 0.55500}),
                         [](const ::testing::TestParamInfo<ElasticaRow>& info) {
                           return "alpha_" + std::to_string(static_cast<int>(info.param.alpha));
                         });

/// Small deflection (alpha = 1e-4): delta = P L^3 / (3 EI); the nonlinear
/// correction is O(alpha^2) relative (~1e-9), far below the 1e-6 bar. The
/// shortening is the second-order alpha^2/15.
TEST(Analytic, SmallDeflectionCantilever) {
  const double L = 120.0;
  const Vec3 K(190.0, 420.0, 230.0);
  const double alpha = 1e-4;
  // Bend about d1 this time: a force along world -y bends toward -y with EI1.
  const double P = alpha * K.x() / (L * L);
  CaseSpec spec = uniformRod(L, K);
  spec.loads = {tipLoad(Vec3(0.0, -P, 0.0), Vec3::Zero(), LoadFrame::kWorld)};
  const Solution sol = solveCase(spec);
  ASSERT_TRUE(sol.summary.converged);
  const double delta = P * L * L * L / (3.0 * K.x());
  const Vec3 tip = sol.robots[0].tip.position_mm;
  std::cout << "small deflection: " << -tip.y() << " vs " << delta << ", rel err "
            << std::abs(-tip.y() / delta - 1.0) << "\n";
  EXPECT_NEAR(-tip.y(), delta, 1e-6 * delta);
  EXPECT_NEAR(tip.x(), 0.0, 1e-12);
  EXPECT_NEAR((L - tip.z()) / L, alpha * alpha / 15.0, 1e-3 * alpha * alpha / 15.0);
  // Tip slope P L^2 / (2 EI) about world x (negative: d3 turns toward -y).
  const Mat3 R = rotationOf(sol.robots[0].tip.orientation);
  EXPECT_NEAR(R(1, 2), -P * L * L / (2.0 * K.x()), 1e-6 * P * L * L / (2.0 * K.x()));
  // Energy of the linear cantilever: P^2 L^3 / (6 EI).
  const double energy = P * P * L * L * L / (6.0 * K.x());
  EXPECT_NEAR(sol.summary.elastic_energy_nmm, energy, 1e-6 * energy);
}

// ------------------------------------------------------ rigid motions

/// A 3-D loaded catheter: shaft, steerable segment with torsional
/// precurvature, stiff tip; LOCAL or WORLD tip load.
CaseSpec loadedCatheter(LoadFrame frame, const Vec3& force_n, const Vec3& moment_nmm) {
  CaseSpec spec;
  RobotSpec robot;
  robot.name = "rod";
  robot.segments = {segment("proximal", 1000.0, Vec3(620.0, 810.0, 540.0)),
                    segment("distal", 77.0, Vec3(190.0, 420.0, 230.0), Vec3(0.004, 0.0, 0.01), true),
                    segment("tip", 20.0, Vec3(1850.0, 2420.0, 1160.0))};
  robot.actuation = {45.0, 0.0, 0.018};
  spec.robots = {robot};
  spec.loads = {tipLoad(force_n, moment_nmm, frame)};
  spec.shape_points = 21;
  // Tighter than the default 1e-10 so that the WORLD-load variants compare
  // two converged answers near round-off rather than at the solve tolerance.
  spec.solver.tolerance = 1e-12;
  return spec;
}

void expectRigidImage(const Solution& moved, const Solution& original, const Mat3& Q, const Vec3& origin,
                      const Vec3& image_origin, double tol_mm, double tol_rad) {
  ASSERT_EQ(moved.robots[0].shape.size(), original.robots[0].shape.size());
  double worst_mm = 0.0, worst_rad = 0.0;
  for (size_t k = 0; k < moved.robots[0].shape.size(); ++k) {
    const ShapeSample& a = moved.robots[0].shape[k];
    const ShapeSample& b = original.robots[0].shape[k];
    const double e_mm = (a.position_mm - (image_origin + Q * (b.position_mm - origin))).norm();
    const double e_rad = rotationError(rotationOf(a.orientation), Q * rotationOf(b.orientation));
    worst_mm = std::max(worst_mm, e_mm);
    worst_rad = std::max(worst_rad, e_rad);
    EXPECT_LE(e_mm, tol_mm) << "s = " << a.s_mm;
    EXPECT_LE(e_rad, tol_rad) << "s = " << a.s_mm;
    EXPECT_LE((a.force_n - Q * b.force_n).norm(), 1e-9 * (1.0 + b.force_n.norm())) << "s = " << a.s_mm;
  }
  std::cout << "rigid image: worst shape error " << worst_mm << " mm, " << worst_rad
            << " (rotation entries)\n";
  EXPECT_LE(
      (moved.robots[0].tip.position_mm - (image_origin + Q * (original.robots[0].tip.position_mm - origin)))
          .norm(),
      tol_mm);
  EXPECT_NEAR(moved.summary.elastic_energy_nmm, original.summary.elastic_energy_nmm,
              1e-9 * original.summary.elastic_energy_nmm);
}

/// rotation_rad turns the robot about its base's d3 axis: with the tip load
/// in the tip's LOCAL frame the whole shape turns rigidly, exactly.
TEST(Analytic, RotationActuationRotatesTheShapeAboutTheBaseAxis) {
  const Vec3 F(0.05, -0.03, 0.02), M(1.0, 2.0, -0.5);
  CaseSpec spec = loadedCatheter(LoadFrame::kLocal, F, M);
  const Quat base(Eigen::AngleAxisd(0.4, Vec3(0.3, 1.0, -0.2).normalized()));
  spec.robots[0].base.orientation = base;
  spec.robots[0].base.position_mm = Vec3(5.0, -3.0, 2.0);
  const Solution original = solveCase(spec);
  ASSERT_TRUE(original.summary.converged);
  const Mat3 B = base.toRotationMatrix();
  const Vec3 p0 = spec.robots[0].base.position_mm;
  for (double phi : {0.7, -2.5, M_PI}) {
    spec.robots[0].actuation.rotation_rad = phi;
    const Solution turned = solveCase(spec);
    ASSERT_TRUE(turned.summary.converged);
    const Mat3 Q = B * Eigen::AngleAxisd(phi, Vec3::UnitZ()).toRotationMatrix() * B.transpose();
    expectRigidImage(turned, original, Q, p0, p0, 1e-11, 1e-13);
    EXPECT_GT((turned.robots[0].tip.position_mm - original.robots[0].tip.position_mm).norm(), 1.0);
  }
}

/// The same with a WORLD load turned with the robot: the solver's world-load
/// unknowns and assembly path give the turned answer (measured 7e-12 mm at
/// tolerance 1e-12).
TEST(Analytic, RotationActuationWithATurnedWorldLoad) {
  const Vec3 F(0.05, -0.03, 0.02), M(1.0, 2.0, -0.5);
  CaseSpec spec = loadedCatheter(LoadFrame::kWorld, F, M);
  const Solution original = solveCase(spec);
  ASSERT_TRUE(original.summary.converged);
  const double phi = 1.1;
  const Mat3 Q = Eigen::AngleAxisd(phi, Vec3::UnitZ()).toRotationMatrix();
  spec.robots[0].actuation.rotation_rad = phi;
  spec.loads[0].force_n = Q * F;
  spec.loads[0].moment_nmm = Q * M;
  const Solution turned = solveCase(spec);
  ASSERT_TRUE(turned.summary.converged);
  expectRigidImage(turned, original, Q, Vec3::Zero(), Vec3::Zero(), 1e-10, 1e-12);
}

/// A base orientation quaternion (not normalised: System normalises it) and
/// a base position move the whole answer rigidly; a WORLD load must be turned
/// with it, a LOCAL one follows by itself.
TEST(Analytic, BaseOrientationRotatesTheWorldShape) {
  const Vec3 F(0.05, -0.03, 0.02), M(1.0, 2.0, -0.5);
  const Quat q(Eigen::AngleAxisd(2.2, Vec3(-0.4, 0.9, 0.3).normalized()));
  const Mat3 Q = q.toRotationMatrix();
  const Vec3 p(-20.0, 15.0, 8.0);
  for (LoadFrame frame : {LoadFrame::kLocal, LoadFrame::kWorld}) {
    CaseSpec spec = loadedCatheter(frame, F, M);
    spec.robots[0].actuation.rotation_rad = 0.3;
    const Solution original = solveCase(spec);
    ASSERT_TRUE(original.summary.converged);
    Quat scaled = q;
    scaled.coeffs() *= 3.0;
    spec.robots[0].base.orientation = scaled;
    spec.robots[0].base.position_mm = p;
    if (frame == LoadFrame::kWorld) {
      spec.loads[0].force_n = Q * F;
      spec.loads[0].moment_nmm = Q * M;
    }
    const Solution moved = solveCase(spec);
    ASSERT_TRUE(moved.summary.converged);
    const bool local = frame == LoadFrame::kLocal;
    expectRigidImage(moved, original, Q, Vec3::Zero(), p, local ? 1e-11 : 1e-10, local ? 1e-13 : 1e-12);
  }
}

}  // namespace
}  // namespace ccr
