// The case format (case_io.hpp) and its semantic checks (validate.hpp):
// every reference case parses and validates, caseToJson round-trips, and
// every rejected input names its field.
#include <gtest/gtest.h>

#include <cmath>
#include <functional>
#include <string>

#include "ccr/case_io.hpp"
#include "ccr/v1/ccr.pb.h"
#include "ccr/validate.hpp"

namespace ccr {
namespace {

const char* const kReferenceCases[] = {"paper-supportive.json", "public-comanip.json",
                                       "public-revolute-3d.json", "public-single-loaded.json",
                                       "public-weld-3d.json"};

std::string dataPath(const std::string& name) { return std::string(CCR_TEST_DATA_DIR) + "/" + name; }

/// The paper case in a compact form whose fields the parse tests can edit.
const char* const kSmallCase = R"({
  "robots": [
    {"name": "operative", "base": {"position_mm": [0, 0, 0]},
     "segments": [{"name": "proximal", "length_mm": 1000, "ei1_nmm2": 620, "ei2_nmm2": 810, "gj_nmm2": 540},
                  {"name": "distal", "length_mm": 77, "ei1_nmm2": 190, "ei2_nmm2": 420, "gj_nmm2": 230, "steerable": true}],
     "actuation": {"insertion_mm": 100, "rotation_rad": 0, "curvature_per_mm": 0.02}}
  ]
})";

std::string replaceOnce(std::string text, const std::string& from, const std::string& to) {
  const size_t at = text.find(from);
  EXPECT_NE(at, std::string::npos) << from;
  if (at != std::string::npos) text.replace(at, from.size(), to);
  return text;
}

/// Parsing `text` must throw InvalidInput whose path is `path` and whose
/// message (one line) contains `reason_part`.
void expectParseError(const std::string& text, const std::string& path, const std::string& reason_part) {
  try {
    parseCaseJson(text);
    ADD_FAILURE() << "accepted: " << text;
  } catch (const InvalidInput& e) {
    EXPECT_EQ(e.error().path, path) << e.what();
    EXPECT_NE(std::string(e.what()).find(reason_part), std::string::npos) << e.what();
    EXPECT_EQ(std::string(e.what()).find('\n'), std::string::npos) << "not one line: " << e.what();
  }
}

CaseSpec paperCase() { return loadCaseFile(dataPath("paper-supportive.json")); }
CaseSpec comanipCase() { return loadCaseFile(dataPath("public-comanip.json")); }

/// validateCase on the case changed by `edit` must report `path` with a
/// reason containing `reason_part`.
void expectInvalid(CaseSpec spec, const std::function<void(CaseSpec&)>& edit, const std::string& path,
                   const std::string& reason_part) {
  edit(spec);
  const std::optional<FieldError> error = validateCase(spec);
  ASSERT_TRUE(error.has_value()) << "accepted; expected " << path;
  EXPECT_EQ(error->path, path) << error->message();
  EXPECT_NE(error->reason.find(reason_part), std::string::npos) << error->message();
}

void expectEqualCases(const CaseSpec& a, const CaseSpec& b) {
  ASSERT_EQ(a.robots.size(), b.robots.size());
  for (size_t i = 0; i < a.robots.size(); ++i) {
    const RobotSpec &ra = a.robots[i], &rb = b.robots[i];
    EXPECT_EQ(ra.name, rb.name);
    EXPECT_EQ(ra.base.position_mm, rb.base.position_mm);
    EXPECT_EQ(ra.base.orientation.coeffs(), rb.base.orientation.coeffs());
    ASSERT_EQ(ra.segments.size(), rb.segments.size());
    for (size_t j = 0; j < ra.segments.size(); ++j) {
      const SegmentSpec &sa = ra.segments[j], &sb = rb.segments[j];
      EXPECT_EQ(sa.name, sb.name);
      EXPECT_EQ(sa.length_mm, sb.length_mm);
      EXPECT_EQ(sa.ei1_nmm2, sb.ei1_nmm2);
      EXPECT_EQ(sa.ei2_nmm2, sb.ei2_nmm2);
      EXPECT_EQ(sa.gj_nmm2, sb.gj_nmm2);
      EXPECT_EQ(sa.precurvature_per_mm, sb.precurvature_per_mm);
      EXPECT_EQ(sa.steerable, sb.steerable);
      EXPECT_EQ(sa.ea_n, sb.ea_n);
      EXPECT_EQ(sa.ga_n, sb.ga_n);
      EXPECT_EQ(sa.outer_diameter_mm, sb.outer_diameter_mm);
    }
    EXPECT_EQ(ra.actuation.insertion_mm, rb.actuation.insertion_mm);
    EXPECT_EQ(ra.actuation.rotation_rad, rb.actuation.rotation_rad);
    EXPECT_EQ(ra.actuation.curvature_per_mm, rb.actuation.curvature_per_mm);
    for (auto member : {&ActuationLimitsSpec::insertion_mm, &ActuationLimitsSpec::rotation_rad,
                        &ActuationLimitsSpec::curvature_per_mm}) {
      const std::optional<Range>&la = ra.limits.*member, &lb = rb.limits.*member;
      ASSERT_EQ(la.has_value(), lb.has_value());
      if (la) {
        EXPECT_EQ(la->lo, lb->lo);
        EXPECT_EQ(la->hi, lb->hi);
      }
    }
  }
  ASSERT_EQ(a.objects.size(), b.objects.size());
  for (size_t i = 0; i < a.objects.size(); ++i) EXPECT_EQ(a.objects[i].name, b.objects[i].name);
  auto expectEqualPoints = [](const PointSpec& pa, const PointSpec& pb) {
    EXPECT_EQ(pa.robot, pb.robot);
    EXPECT_EQ(pa.segment_end, pb.segment_end);
    EXPECT_EQ(pa.object, pb.object);
  };
  ASSERT_EQ(a.couplings.size(), b.couplings.size());
  for (size_t i = 0; i < a.couplings.size(); ++i) {
    const CouplingSpec &ca = a.couplings[i], &cb = b.couplings[i];
    EXPECT_EQ(ca.kind, cb.kind);
    expectEqualPoints(ca.a, cb.a);
    expectEqualPoints(ca.b, cb.b);
    EXPECT_EQ(ca.offset_mm, cb.offset_mm);
    EXPECT_EQ(ca.relative_orientation.coeffs(), cb.relative_orientation.coeffs());
  }
  ASSERT_EQ(a.loads.size(), b.loads.size());
  for (size_t i = 0; i < a.loads.size(); ++i) {
    const LoadSpec &la = a.loads[i], &lb = b.loads[i];
    expectEqualPoints(la.at, lb.at);
    EXPECT_EQ(la.point_mm, lb.point_mm);
    EXPECT_EQ(la.force_n, lb.force_n);
    EXPECT_EQ(la.moment_nmm, lb.moment_nmm);
    EXPECT_EQ(la.frame, lb.frame);
  }
  const SolveOptions &oa = a.solver, &ob = b.solver;
  EXPECT_EQ(oa.formulation, ob.formulation);
  EXPECT_EQ(oa.integrator, ob.integrator);
  EXPECT_EQ(oa.max_step_mm, ob.max_step_mm);
  EXPECT_EQ(oa.euler_elements_per_rod, ob.euler_elements_per_rod);
  EXPECT_EQ(oa.max_iterations, ob.max_iterations);
  EXPECT_EQ(oa.tolerance, ob.tolerance);
  EXPECT_EQ(oa.length_scale_mm, ob.length_scale_mm);
  EXPECT_EQ(oa.rigidity_scale_nmm2, ob.rigidity_scale_nmm2);
  ASSERT_EQ(oa.initial_wrench.size(), ob.initial_wrench.size());
  for (size_t i = 0; i < oa.initial_wrench.size(); ++i) {
    EXPECT_EQ(oa.initial_wrench[i].force_n, ob.initial_wrench[i].force_n);
    EXPECT_EQ(oa.initial_wrench[i].moment_nmm, ob.initial_wrench[i].moment_nmm);
  }
  EXPECT_EQ(oa.max_continuation_steps, ob.max_continuation_steps);
  EXPECT_EQ(oa.initial_path_step, ob.initial_path_step);
  EXPECT_EQ(oa.min_path_step, ob.min_path_step);
  EXPECT_EQ(a.shape_points, b.shape_points);
}

// --- reading the reference cases -------------------------------------------

TEST(CaseIo, EveryReferenceCaseParsesAndValidates) {
  for (const char* name : kReferenceCases) {
    SCOPED_TRACE(name);
    const CaseSpec spec = loadCaseFile(dataPath(name));
    EXPECT_FALSE(spec.robots.empty());
    const std::optional<FieldError> error = validateCase(spec);
    EXPECT_FALSE(error.has_value()) << error->message();
  }
}

TEST(CaseIo, PaperCaseValuesAndDefaults) {
  const CaseSpec spec = paperCase();
  ASSERT_EQ(spec.robots.size(), 2u);
  const RobotSpec& supportive = spec.robots[1];
  EXPECT_EQ(supportive.name, "supportive");
  EXPECT_EQ(supportive.base.position_mm, Vec3(40, 0, 0));
  EXPECT_EQ(supportive.base.orientation.coeffs(), Quat::Identity().coeffs());  // left out: identity
  ASSERT_EQ(supportive.segments.size(), 3u);
  EXPECT_EQ(supportive.segments[1].name, "distal");
  EXPECT_EQ(supportive.segments[1].length_mm, 77.0);
  EXPECT_EQ(supportive.segments[1].ei2_nmm2, 420.0);
  EXPECT_TRUE(supportive.segments[1].steerable);
  EXPECT_FALSE(supportive.segments[2].steerable);
  EXPECT_EQ(supportive.segments[2].name, "tip");  // a segment named "tip" is the last: fine
  EXPECT_EQ(supportive.segments[0].precurvature_per_mm, Vec3::Zero());
  EXPECT_EQ(supportive.actuation.insertion_mm, 40.0);
  EXPECT_EQ(supportive.actuation.curvature_per_mm, -0.02);
  EXPECT_FALSE(supportive.limits.insertion_mm.has_value());

  ASSERT_EQ(spec.couplings.size(), 1u);
  const CouplingSpec& weld = spec.couplings[0];
  EXPECT_EQ(weld.kind, CouplingKind::kWeld);
  EXPECT_EQ(weld.a.robot, "operative");
  EXPECT_EQ(weld.a.segment_end, "proximal");
  EXPECT_EQ(weld.b.segment_end, "tip");
  EXPECT_FALSE(weld.b.isObject());
  EXPECT_EQ(weld.offset_mm, Vec3(2.4, 0, 0));
  EXPECT_EQ(weld.relative_orientation.coeffs(), Quat::Identity().coeffs());

  // No "solver" in the file: the library's defaults.
  const SolveOptions defaults;
  EXPECT_EQ(spec.solver.formulation, defaults.formulation);
  EXPECT_EQ(spec.solver.integrator, defaults.integrator);
  EXPECT_EQ(spec.solver.max_step_mm, defaults.max_step_mm);
  EXPECT_EQ(spec.solver.max_iterations, defaults.max_iterations);
  EXPECT_EQ(spec.solver.tolerance, defaults.tolerance);
  EXPECT_TRUE(spec.solver.initial_wrench.empty());
  EXPECT_EQ(spec.shape_points, 0);
}

TEST(CaseIo, ObjectsLoadsAndRevoluteParse) {
  const CaseSpec comanip = comanipCase();
  ASSERT_EQ(comanip.objects.size(), 1u);
  EXPECT_EQ(comanip.objects[0].name, "probe");
  EXPECT_TRUE(comanip.couplings[0].a.isObject());
  EXPECT_EQ(comanip.couplings[1].relative_orientation.y(), -0.14943813247359922);
  ASSERT_EQ(comanip.loads.size(), 1u);
  EXPECT_EQ(comanip.loads[0].at.object, "probe");
  EXPECT_EQ(comanip.loads[0].point_mm, Vec3(0, 0, 5));
  EXPECT_EQ(comanip.loads[0].force_n, Vec3(0.02, 0.03, -0.05));
  EXPECT_EQ(comanip.loads[0].frame, LoadFrame::kWorld);

  const CaseSpec revolute = loadCaseFile(dataPath("public-revolute-3d.json"));
  EXPECT_EQ(revolute.couplings[0].kind, CouplingKind::kAxialRevolute);
  const CaseSpec loaded = loadCaseFile(dataPath("public-single-loaded.json"));
  EXPECT_TRUE(loaded.couplings.empty());
  EXPECT_EQ(loaded.loads[0].moment_nmm, Vec3(3.715, -2.842, -3.329));
}

TEST(CaseIo, SolverOptionsAndLimitsParse) {
  const std::string text = replaceOnce(
      replaceOnce(kSmallCase, R"("actuation":)",
                  R"("actuation_limits": {"insertion_mm": [10, 200], "curvature_per_mm": [-0.03, 0.03]},
                     "actuation":)"),
      "\n  ]\n}",
      R"(],
  "shape_points": 12,
  "solver": {"formulation": "UNSCALED", "integrator": "EULER", "max_step_mm": 2.5, "max_iterations": 7,
             "tolerance": 1e-8, "length_scale_mm": 50, "rigidity_scale_nmm2": 300, "euler_elements_per_rod": 40,
             "initial_wrench": [{"force_n": [0.1, 0, 0], "moment_nmm": [0, 2, 0]}]}
})");
  const CaseSpec spec = parseCaseJson(text);
  EXPECT_EQ(spec.solver.formulation, Formulation::kUnscaled);
  EXPECT_EQ(spec.solver.integrator, Integrator::kEuler);
  EXPECT_EQ(spec.solver.max_step_mm, 2.5);
  EXPECT_EQ(spec.solver.max_iterations, 7);
  EXPECT_EQ(spec.solver.tolerance, 1e-8);
  EXPECT_EQ(spec.solver.length_scale_mm, 50.0);
  EXPECT_EQ(spec.solver.rigidity_scale_nmm2, 300.0);
  EXPECT_EQ(spec.solver.euler_elements_per_rod, 40);
  EXPECT_EQ(spec.solver.max_continuation_steps, SolveOptions().max_continuation_steps);
  ASSERT_EQ(spec.solver.initial_wrench.size(), 1u);
  EXPECT_EQ(spec.solver.initial_wrench[0].moment_nmm, Vec3(0, 2, 0));
  EXPECT_EQ(spec.shape_points, 12);
  ASSERT_TRUE(spec.robots[0].limits.insertion_mm.has_value());
  EXPECT_EQ(spec.robots[0].limits.insertion_mm->hi, 200.0);
  EXPECT_FALSE(spec.robots[0].limits.rotation_rad.has_value());
  EXPECT_EQ(spec.robots[0].limits.curvature_per_mm->lo, -0.03);
}

// --- round trip ------------------------------------------------------------

TEST(CaseIo, CaseToJsonRoundTripsEveryReferenceCase) {
  for (const char* name : kReferenceCases) {
    SCOPED_TRACE(name);
    const CaseSpec original = loadCaseFile(dataPath(name));
    expectEqualCases(original, parseCaseJson(caseToJson(original)));
    expectEqualCases(original, parseCaseJson(caseToJson(original, /*pretty=*/true)));
  }
}

TEST(CaseIo, CaseToJsonRoundTripsEveryField) {
  CaseSpec spec = comanipCase();
  RobotSpec& left = spec.robots[0];
  left.base.orientation = Quat(0.5, 0.5, -0.5, 0.5);
  left.base.position_mm = Vec3(1.0 / 3.0, -2e-17, 1e300);
  left.segments[0].precurvature_per_mm = Vec3(0.001, -0.002, 0.1);
  left.limits.insertion_mm = Range{0.5, 99.25};
  left.limits.rotation_rad = Range{-1, 1};
  left.limits.curvature_per_mm = Range{-0.01, 0.02};
  spec.couplings[1].kind = CouplingKind::kAxialRevolute;
  LoadSpec local;
  local.at = PointSpec{"right", "distal", ""};
  local.force_n = Vec3(0.1, 0.2, 0.3);
  local.moment_nmm = Vec3(-1, -2, -3);
  local.frame = LoadFrame::kLocal;
  spec.loads.push_back(local);
  spec.solver.formulation = Formulation::kUnscaled;
  spec.solver.integrator = Integrator::kRk4;
  spec.solver.max_step_mm = 0.75;
  spec.solver.max_iterations = 33;
  spec.solver.tolerance = 3e-9;
  spec.solver.length_scale_mm = 12;
  spec.solver.rigidity_scale_nmm2 = 345;
  spec.solver.euler_elements_per_rod = 17;
  spec.solver.max_continuation_steps = 9;
  spec.solver.initial_path_step = 0.5;
  spec.solver.min_path_step = 0.01;
  spec.solver.initial_wrench = {InitialWrench{Vec3(1, 2, 3), Vec3(4, 5, 6)}, InitialWrench{}};
  spec.shape_points = 42;
  expectEqualCases(spec, parseCaseJson(caseToJson(spec)));
}

TEST(CaseIo, SphericalJointsAndCosseratSegmentsRoundTripThroughJsonAndProto) {
  CaseSpec spec = comanipCase();
  spec.couplings[1].kind = CouplingKind::kSpherical;
  spec.robots[0].segments[1].ea_n = 812.5;
  spec.robots[0].segments[1].ga_n = 1.0 / 3.0;
  spec.robots[1].segments[0].ea_n = 1e9;
  spec.robots[1].segments[0].ga_n = 2.5e3;
  const std::string json = caseToJson(spec);
  EXPECT_NE(json.find(R"("kind":"SPHERICAL")"), std::string::npos) << json;
  EXPECT_NE(json.find(R"("ea_n":812.5)"), std::string::npos) << json;
  expectEqualCases(spec, parseCaseJson(json));
  expectEqualCases(spec, caseFromProto(caseToProto(spec)));
  // A Kirchhoff segment writes neither field, and reads back without them.
  const CaseSpec back = parseCaseJson(json);
  EXPECT_FALSE(back.robots[0].segments[0].ea_n.has_value());
  EXPECT_FALSE(back.robots[0].segments[0].ga_n.has_value());
}

TEST(CaseIo, OuterDiametersRoundTripAndStayOutWhenNotGiven) {
  CaseSpec spec = comanipCase();
  spec.robots[0].segments[0].outer_diameter_mm = 2.5;
  spec.robots[1].segments[1].outer_diameter_mm = 1.0 / 3.0;
  const std::string json = caseToJson(spec);
  EXPECT_NE(json.find(R"("outer_diameter_mm":2.5)"), std::string::npos) << json;
  expectEqualCases(spec, parseCaseJson(json));
  expectEqualCases(spec, caseFromProto(caseToProto(spec)));
  EXPECT_FALSE(parseCaseJson(json).robots[0].segments[1].outer_diameter_mm.has_value());
  const std::string given =
      replaceOnce(kSmallCase, R"("ei1_nmm2": 620,)", R"("ei1_nmm2": 620, "outer_diameter_mm": 3,)");
  EXPECT_EQ(parseCaseJson(given).robots[0].segments[0].outer_diameter_mm, 3.0);
  expectParseError(replaceOnce(given, R"("outer_diameter_mm": 3)", R"("outer_diameter_mm": "NaN")"),
                   "robots[0].segments[0].outer_diameter_mm", "not a finite number");
}

TEST(CaseIoParse, CouplingKindNames) {
  const std::string two_robots = replaceOnce(kSmallCase, "\n  ]\n}",
                                             R"(,
    {"name": "supportive", "base": {"position_mm": [40, 0, 0]},
     "segments": [{"name": "proximal", "length_mm": 1000, "ei1_nmm2": 620, "ei2_nmm2": 810, "gj_nmm2": 540}],
     "actuation": {"insertion_mm": 40}}
  ],
  "couplings": [{"kind": "SPHERICAL", "a": {"robot": "operative", "segment_end": "proximal"},
                 "b": {"robot": "supportive", "segment_end": "tip"}}]
})");
  EXPECT_EQ(parseCaseJson(two_robots).couplings[0].kind, CouplingKind::kSpherical);
  EXPECT_EQ(parseCaseJson(replaceOnce(two_robots, R"("SPHERICAL")", "2")).couplings[0].kind,
            CouplingKind::kSpherical);
  for (const char* name : {"\"BALL\"", "\"spherical\"", "\"\"", "\"SPHERICAL \""}) {
    SCOPED_TRACE(name);
    expectParseError(replaceOnce(two_robots, R"("SPHERICAL")", name), "couplings[0].kind",
                     "is not a coupling kind (WELD, AXIAL_REVOLUTE, SPHERICAL)");
  }
  expectParseError(replaceOnce(two_robots, R"("SPHERICAL")", "3"), "couplings[0].kind",
                   "3 is not a coupling kind (WELD, AXIAL_REVOLUTE, SPHERICAL)");
}

TEST(CaseIoParse, CosseratRigiditiesMustBeFinite) {
  const std::string cosserat =
      replaceOnce(kSmallCase, R"("ei1_nmm2": 620,)", R"("ei1_nmm2": 620, "ea_n": 1500, "ga_n": 300,)");
  const CaseSpec spec = parseCaseJson(cosserat);
  EXPECT_EQ(spec.robots[0].segments[0].ea_n, 1500.0);
  EXPECT_EQ(spec.robots[0].segments[0].ga_n, 300.0);
  expectParseError(replaceOnce(cosserat, R"("ea_n": 1500)", R"("ea_n": "NaN")"), "robots[0].segments[0].ea_n",
                   "not a finite number");
  expectParseError(replaceOnce(cosserat, R"("ga_n": 300)", R"("ga_n": 1e999)"), "robots[0].segments[0].ga_n",
                   "1e999");
  expectParseError(replaceOnce(cosserat, R"("ga_n": 300)", R"("ga_n": "300")"), "robots[0].segments[0].ga_n",
                   "");
}

// --- form errors (parse) ---------------------------------------------------

TEST(CaseIoParse, BareNonFiniteLiteralsNameTheField) {
  // Python's json.dump writes these; protobuf refuses them without a path.
  const std::string path = "robots[0].actuation.insertion_mm";
  for (const char* literal : {"NaN", "Infinity", "-Infinity", "nan", "inf"}) {
    SCOPED_TRACE(literal);
    expectParseError(
        replaceOnce(kSmallCase, R"("insertion_mm": 100)", std::string(R"("insertion_mm": )") + literal), path,
        "not a finite number");
  }
}

TEST(CaseIoParse, EnumNumbersOutsideTheEnumNameTheField) {
  // Proto3 enums are open: a JSON number parses whatever its value, and
  // must not silently read as the default.
  const std::string two_robots = replaceOnce(kSmallCase, "\n  ]\n}",
                                             R"(,
    {"name": "supportive", "base": {"position_mm": [40, 0, 0]},
     "segments": [{"name": "proximal", "length_mm": 1000, "ei1_nmm2": 620, "ei2_nmm2": 810, "gj_nmm2": 540}],
     "actuation": {"insertion_mm": 40}}
  ],
  "couplings": [{"kind": 1, "a": {"robot": "operative", "segment_end": "proximal"},
                 "b": {"robot": "supportive", "segment_end": "tip"}}],
  "loads": [{"robot": "operative", "segment_end": "tip", "force_n": [0, 0, 0.01], "frame": 1}],
  "solver": {"formulation": 1, "integrator": 2}
})");
  EXPECT_NO_THROW(parseCaseJson(two_robots));  // every value in its enum
  expectParseError(replaceOnce(two_robots, R"("kind": 1)", R"("kind": 7)"), "couplings[0].kind",
                   "7 is not a coupling kind");
  expectParseError(replaceOnce(two_robots, R"("kind": 1)", R"("kind": -1)"), "couplings[0].kind",
                   "-1 is not a coupling kind");
  expectParseError(replaceOnce(two_robots, R"("frame": 1)", R"("frame": 5)"), "loads[0].frame",
                   "5 is not a load frame");
  expectParseError(replaceOnce(two_robots, R"("formulation": 1)", R"("formulation": 9)"),
                   "solver.formulation", "9 is not a formulation");
  expectParseError(replaceOnce(two_robots, R"("integrator": 2)", R"("integrator": 7)"), "solver.integrator",
                   "7 is not an integrator");
}

TEST(CaseIoParse, OutOfRangeNumbersNameTheField) {
  expectParseError(replaceOnce(kSmallCase, R"("length_mm": 77)", R"("length_mm": 1e999)"),
                   "robots[0].segments[1].length_mm", "1e999");
  expectParseError(replaceOnce(kSmallCase, R"("ei1_nmm2": 620)", R"("ei1_nmm2": -1e999)"),
                   "robots[0].segments[0].ei1_nmm2", "finite");
}

TEST(CaseIoParse, NonFiniteStringsNameTheField) {
  // Protobuf's JSON mapping accepts these strings for doubles.
  expectParseError(replaceOnce(kSmallCase, R"("curvature_per_mm": 0.02)", R"("curvature_per_mm": "NaN")"),
                   "robots[0].actuation.curvature_per_mm", "NaN is not a finite number");
  expectParseError(replaceOnce(kSmallCase, R"("gj_nmm2": 230)", R"("gj_nmm2": "-Infinity")"),
                   "robots[0].segments[1].gj_nmm2", "-Infinity is not a finite number");
}

TEST(CaseIoParse, NonFiniteVectorEntriesNameTheEntry) {
  expectParseError(replaceOnce(kSmallCase, R"("position_mm": [0, 0, 0])", R"("position_mm": [0, NaN, 0])"),
                   "robots[0].base.position_mm[1]", "NaN");
  expectParseError(
      replaceOnce(kSmallCase, R"("position_mm": [0, 0, 0])", R"("position_mm": [0, 0, "Infinity"])"),
      "robots[0].base.position_mm[2]", "Infinity");
}

TEST(CaseIoParse, WrongVectorLengthsNameTheField) {
  expectParseError(replaceOnce(kSmallCase, R"("position_mm": [0, 0, 0])", R"("position_mm": [0, 0])"),
                   "robots[0].base.position_mm", "has 2 entries, expected 3");
  expectParseError(replaceOnce(kSmallCase, R"("position_mm": [0, 0, 0])",
                               R"("position_mm": [0, 0, 0], "orientation_wxyz": [1, 0, 0])"),
                   "robots[0].base.orientation_wxyz", "expected 4");
  expectParseError(
      replaceOnce(kSmallCase, R"("steerable": true)", R"("steerable": true, "precurvature_per_mm": [1])"),
      "robots[0].segments[1].precurvature_per_mm", "expected 3");
  expectParseError(replaceOnce(kSmallCase, R"("actuation":)",
                               R"("actuation_limits": {"rotation_rad": [1, 2, 3]}, "actuation":)"),
                   "robots[0].actuation_limits.rotation_rad", "expected 2");
  expectParseError(
      replaceOnce(kSmallCase, "\n  ]\n}", R"(], "solver": {"initial_wrench": [{"force_n": [1, 2]}]}})"),
      "solver.initial_wrench[0].force_n", "expected 3");
}

TEST(CaseIoParse, UnknownFieldsAreRejectedWithTheirPath) {
  expectParseError(
      replaceOnce(kSmallCase, R"("insertion_mm": 100)", R"("insertion_mm": 100, "insertion": 3)"),
      "robots[0].actuation.insertion", "unknown field");
  expectParseError(replaceOnce(kSmallCase, "\n  ]\n}", "], \"robotz\": []}"), "robotz", "unknown field");
  // Of several, the first in the document is named.
  expectParseError(replaceOnce(replaceOnce(kSmallCase, R"("curvature_per_mm": 0.02)",
                                           R"("curvature_per_mm": 0.02, "late": 1)"),
                               R"("steerable": true)", R"("steerable": true, "early": 1)"),
                   "robots[0].segments[1].early", "unknown field");
}

TEST(CaseIoParse, TypeAndEnumErrorsNameTheField) {
  expectParseError(replaceOnce(kSmallCase, "\n  ]\n}", R"(], "solver": {"max_iterations": 1.5}})"),
                   "solver.max_iterations", "1.5");
  expectParseError(replaceOnce(kSmallCase, "\n  ]\n}", R"(], "solver": {"integrator": "LEAPFROG"}})"),
                   "solver.integrator", "LEAPFROG");
  expectParseError(replaceOnce(kSmallCase, R"("name": "operative")", R"("name": 7)"), "robots[0].name", "");
}

TEST(CaseIoParse, MalformedJsonIsOneLineWithPosition) {
  // Missing comma after "rotation_rad": 0 on line 5 of kSmallCase.
  const std::string text = replaceOnce(kSmallCase, R"("rotation_rad": 0,)", R"("rotation_rad": 0)");
  try {
    parseCaseJson(text);
    FAIL() << "accepted";
  } catch (const InvalidInput& e) {
    const std::string message = e.what();
    EXPECT_EQ(message.find('\n'), std::string::npos) << message;
    EXPECT_NE(message.find("invalid JSON at line 6"), std::string::npos) << message;
    EXPECT_EQ(e.error().path, "robots[0].actuation");  // the object whose ',' or '}' is missing
  }
  expectParseError("", "", "invalid JSON at line 1, column 1");
  expectParseError("{\"robots\": [", "robots[0]", "invalid JSON");
  expectParseError("{\"robots\": []} trailing", "", "unexpected text after the document");
}

TEST(CaseIoParse, MissingFileNamesThePath) {
  const std::string path = dataPath("no-such-case.json");
  try {
    loadCaseFile(path);
    FAIL() << "accepted";
  } catch (const InvalidInput& e) {
    EXPECT_EQ(e.error().path, path);
  }
}

TEST(CaseIoParse, ADuplicateKeyIsRefusedWithItsPath) {
  // Protobuf alone keeps the last of the two silently.
  expectParseError(
      replaceOnce(kSmallCase, R"("insertion_mm": 100)", R"("insertion_mm": 100, "insertion_mm": 90)"),
      "robots[0].actuation.insertion_mm", "duplicate key");
  // At the top level, a whole object twice.
  expectParseError(replaceOnce(kSmallCase, "\n  ]\n}", R"(], "solver": {"tolerance": 1e-9}, "solver": {}})"),
                   "solver", "duplicate key");
  expectParseError(replaceOnce(kSmallCase, "\n  ]\n}", R"(], "robots": []})"), "robots", "duplicate key");
  // Nested in an array of objects: the second segment's own key.
  expectParseError(
      replaceOnce(kSmallCase, R"("steerable": true)", R"("steerable": true, "steerable": false)"),
      "robots[0].segments[1].steerable", "duplicate key");
  // Equal only once the escape is decoded ("\u0061" is "a"; "\u005f" is "_").
  expectParseError(replaceOnce(kSmallCase, R"("name": "distal")", R"("name": "distal", "n\u0061me": "d")"),
                   "robots[0].segments[1].n\\u0061me", "duplicate key");
  // A field's proto name and its JSON name are one field to protobuf.
  expectParseError(
      replaceOnce(kSmallCase, R"("insertion_mm": 100)", R"("insertion_mm": 100, "insertionMm": 90)"),
      "robots[0].actuation.insertionMm", "the same field as \"insertion_mm\"");
  // A duplicate comes before a problem further on in the document.
  expectParseError(
      replaceOnce(kSmallCase, R"("rotation_rad": 0,)", R"("rotation_rad": 0, "rotation_rad": 1)"),
      "robots[0].actuation.rotation_rad", "duplicate key");
}

TEST(CaseIoParse, TheSameKeyInSiblingObjectsIsNoDuplicate) {
  // Every segment has its own "name", "length_mm"...; the escapes still parse.
  const CaseSpec spec =
      parseCaseJson(replaceOnce(kSmallCase, R"("name": "distal")", R"("n\u0061me": "dist\u0061l")"));
  EXPECT_EQ(spec.robots[0].segments[1].name, "distal");
  EXPECT_NO_THROW(parseCaseJson(
      replaceOnce(kSmallCase, "\n  ]\n}", R"(], "solver": {"tolerance": 1e-9, "initial_wrench": [
        {"force_n": [0, 0, 0], "moment_nmm": [0, 0, 0]}, {"force_n": [0, 0, 0], "moment_nmm": [0, 0, 0]}]}})")));
  // The same key one level up is another object's: protobuf's unknown
  // field, not a duplicate.
  expectParseError(replaceOnce(kSmallCase, R"("base": {"position_mm": [0, 0, 0]})",
                               R"("base": {"position_mm": [0, 0, 0]}, "position_mm": [0, 0, 0])"),
                   "robots[0].position_mm", "unknown field");
}

TEST(CaseIoParse, NumbersWrittenAsStringsAreRefused) {
  // Protobuf's JSON mapping reads "90" and even "0x5a" as 90 for a double;
  // the case format writes numbers as numbers.
  for (const char* quoted : {R"("90")", R"("0x5a")", R"("9e1")"}) {
    SCOPED_TRACE(quoted);
    expectParseError(
        replaceOnce(kSmallCase, R"("insertion_mm": 100)", std::string(R"("insertion_mm": )") + quoted),
        "robots[0].actuation.insertion_mm", "is a string; write the number without quotes");
  }
  expectParseError(replaceOnce(kSmallCase, R"("position_mm": [0, 0, 0])", R"("position_mm": [0, "1", 0])"),
                   "robots[0].base.position_mm[1]", "is a string");
  expectParseError(replaceOnce(kSmallCase, "\n  ]\n}", R"(], "shape_points": "5"})"), "shape_points",
                   "is a string");
  expectParseError(replaceOnce(kSmallCase, "\n  ]\n}", R"(], "solver": {"max_iterations": "50"}})"),
                   "solver.max_iterations", "is a string");
  // Strings stay strings where the field is one (names, enums).
  EXPECT_NO_THROW(parseCaseJson(replaceOnce(kSmallCase, R"("name": "operative")", R"("name": "100")")));
  EXPECT_NO_THROW(
      parseCaseJson(replaceOnce(kSmallCase, "\n  ]\n}", R"(], "solver": {"integrator": "RK4"}})")));
}

TEST(CaseIoParse, MalformedJsonStillGetsItsPositionAfterTheDuplicateCheck) {
  expectParseError("{\"robots\": [{\"name\": \"a\", \"name\"", "robots[0]", "invalid JSON at line 1");
  expectParseError("{\"robots\": [], \"robots\" []}", "", "expected ':' after the field name");
  expectParseError("{\"a\\x\": 1}", "", "bad escape in a string");
  // Protobuf's own leniencies (single quotes, bare keys) are not JSON.
  expectParseError(replaceOnce(kSmallCase, R"("insertion_mm": 100)", R"('insertion_mm': 100)"),
                   "robots[0].actuation", "expected a quoted field name");
  expectParseError(replaceOnce(kSmallCase, R"("insertion_mm": 100)", R"(insertion_mm: 100)"),
                   "robots[0].actuation", "expected a quoted field name");
}

// --- semantic errors (validateCase) ----------------------------------------

TEST(Validate, Robots) {
  expectInvalid(
      paperCase(), [](CaseSpec& s) { s.robots.clear(); }, "robots", "at least one robot");
  expectInvalid(
      paperCase(), [](CaseSpec& s) { s.robots[1].name = ""; }, "robots[1].name", "empty");
  expectInvalid(
      paperCase(), [](CaseSpec& s) { s.robots[1].name = "operative"; }, "robots[1].name",
      "duplicate robot name \"operative\"");
  expectInvalid(
      paperCase(), [](CaseSpec& s) { s.robots.resize(kMaxRobots + 1, s.robots[0]); }, "robots",
      "limit of 64");
}

TEST(Validate, CosseratRigidities) {
  // Both or neither: one alone names the missing one.
  expectInvalid(
      paperCase(), [](CaseSpec& s) { s.robots[1].segments[2].ea_n = 500.0; }, "robots[1].segments[2].ga_n",
      "is missing: ea_n was given");
  expectInvalid(
      paperCase(), [](CaseSpec& s) { s.robots[0].segments[0].ga_n = 500.0; }, "robots[0].segments[0].ea_n",
      "is missing: ga_n was given");
  auto both = [](double ea, double ga) {
    return [=](CaseSpec& s) {
      s.robots[0].segments[1].ea_n = ea;
      s.robots[0].segments[1].ga_n = ga;
    };
  };
  expectInvalid(paperCase(), both(0.0, 10.0), "robots[0].segments[1].ea_n", "0 is not positive");
  expectInvalid(paperCase(), both(10.0, -3.0), "robots[0].segments[1].ga_n", "-3 is not positive");
  expectInvalid(paperCase(), both(std::nan(""), 10.0), "robots[0].segments[1].ea_n", "not a finite number");
  expectInvalid(paperCase(), both(10.0, INFINITY), "robots[0].segments[1].ga_n", "not a finite number");
  expectInvalid(paperCase(), both(1e16, 10.0), "robots[0].segments[1].ea_n", "is above");
  CaseSpec fine = paperCase();
  both(1500.0, 300.0)(fine);
  EXPECT_FALSE(validateCase(fine).has_value());
}

TEST(Validate, OuterDiameter) {
  auto diameter = [](double d) {
    return [=](CaseSpec& s) { s.robots[1].segments[0].outer_diameter_mm = d; };
  };
  expectInvalid(paperCase(), diameter(0.0), "robots[1].segments[0].outer_diameter_mm", "0 is not positive");
  expectInvalid(paperCase(), diameter(-1.5), "robots[1].segments[0].outer_diameter_mm",
                "-1.5 is not positive");
  expectInvalid(paperCase(), diameter(std::nan("")), "robots[1].segments[0].outer_diameter_mm",
                "not a finite number");
  expectInvalid(paperCase(), diameter(INFINITY), "robots[1].segments[0].outer_diameter_mm",
                "not a finite number");
  CaseSpec fine = paperCase();
  diameter(2.0)(fine);
  EXPECT_FALSE(validateCase(fine).has_value());
}

TEST(Validate, Segments) {
  expectInvalid(
      paperCase(), [](CaseSpec& s) { s.robots[0].segments.clear(); }, "robots[0].segments", "at least one");
  expectInvalid(
      paperCase(), [](CaseSpec& s) { s.robots[0].segments[2].name = "distal"; }, "robots[0].segments[2].name",
      "duplicate segment name \"distal\"");
  expectInvalid(
      paperCase(), [](CaseSpec& s) { s.robots[0].segments[1].name = ""; }, "robots[0].segments[1].name",
      "empty");
  // "tip" names the last segment's end, so only the last segment may be called so.
  expectInvalid(
      paperCase(), [](CaseSpec& s) { std::swap(s.robots[0].segments[1].name, s.robots[0].segments[2].name); },
      "robots[0].segments[1].name", "reserved for the last segment");
  expectInvalid(
      paperCase(), [](CaseSpec& s) { s.robots[1].segments[1].length_mm = -3; },
      "robots[1].segments[1].length_mm", "-3 is not positive");
  expectInvalid(
      paperCase(), [](CaseSpec& s) { s.robots[1].segments[2].length_mm = 0; },
      "robots[1].segments[2].length_mm", "0 is not positive");
  expectInvalid(
      paperCase(), [](CaseSpec& s) { s.robots[0].segments[0].ei1_nmm2 = 0; },
      "robots[0].segments[0].ei1_nmm2", "not positive");
  expectInvalid(
      paperCase(), [](CaseSpec& s) { s.robots[0].segments[0].ei2_nmm2 = NAN; },
      "robots[0].segments[0].ei2_nmm2", "NaN is not a finite number");
  expectInvalid(
      paperCase(), [](CaseSpec& s) { s.robots[0].segments[1].gj_nmm2 = INFINITY; },
      "robots[0].segments[1].gj_nmm2", "Infinity is not a finite number");
  expectInvalid(
      paperCase(), [](CaseSpec& s) { s.robots[0].segments[1].precurvature_per_mm.z() = NAN; },
      "robots[0].segments[1].precurvature_per_mm[2]", "NaN");
  expectInvalid(
      paperCase(), [](CaseSpec& s) { s.robots[0].segments[2].steerable = true; },
      "robots[0].segments[2].steerable", "already has a steerable segment");
}

TEST(Validate, BasePose) {
  expectInvalid(
      paperCase(), [](CaseSpec& s) { s.robots[1].base.position_mm.x() = -INFINITY; },
      "robots[1].base.position_mm[0]", "-Infinity is not a finite number");
  expectInvalid(
      paperCase(), [](CaseSpec& s) { s.robots[1].base.orientation = Quat(0, 0, 0, 0); },
      "robots[1].base.orientation_wxyz", "non-zero quaternion");
  expectInvalid(
      paperCase(), [](CaseSpec& s) { s.robots[1].base.orientation = Quat(1, NAN, 0, 0); },
      "robots[1].base.orientation_wxyz[1]", "NaN");
  // Not normalised is fine: the model normalises.
  CaseSpec unnormalised = paperCase();
  unnormalised.robots[0].base.orientation = Quat(2, 0, 0, 0);
  EXPECT_FALSE(validateCase(unnormalised).has_value());
}

TEST(Validate, Actuation) {
  expectInvalid(
      paperCase(), [](CaseSpec& s) { s.robots[1].actuation.insertion_mm = -5; },
      "robots[1].actuation.insertion_mm", "-5 is below 0");
  expectInvalid(
      paperCase(), [](CaseSpec& s) { s.robots[1].actuation.insertion_mm = 1200; },
      "robots[1].actuation.insertion_mm", "1200 is above the first segment's length 1000");
  expectInvalid(
      paperCase(), [](CaseSpec& s) { s.robots[0].actuation.rotation_rad = NAN; },
      "robots[0].actuation.rotation_rad", "NaN");
  expectInvalid(
      paperCase(), [](CaseSpec& s) { s.robots[0].actuation.curvature_per_mm = INFINITY; },
      "robots[0].actuation.curvature_per_mm", "Infinity");
  expectInvalid(
      paperCase(), [](CaseSpec& s) { s.robots[0].actuation.insertion_mm = NAN; },
      "robots[0].actuation.insertion_mm", "NaN");
  // Both ends of the range are allowed.
  CaseSpec ends = paperCase();
  ends.robots[0].actuation.insertion_mm = 0;
  ends.robots[1].actuation.insertion_mm = 1000;
  EXPECT_FALSE(validateCase(ends).has_value());
}

TEST(Validate, ActuationLimits) {
  expectInvalid(
      paperCase(),
      [](CaseSpec& s) {
        s.robots[0].limits.rotation_rad = Range{1, -1};
      },
      "robots[0].actuation_limits.rotation_rad", "lo 1 is above hi -1");
  expectInvalid(
      paperCase(),
      [](CaseSpec& s) {
        s.robots[0].limits.curvature_per_mm = Range{NAN, 1};
      },
      "robots[0].actuation_limits.curvature_per_mm[0]", "NaN");
  expectInvalid(
      paperCase(),
      [](CaseSpec& s) {
        s.robots[0].limits.insertion_mm = Range{-1, 10};
      },
      "robots[0].actuation_limits.insertion_mm", "leaves [0, 1000]");
  CaseSpec fine = paperCase();
  fine.robots[0].limits.insertion_mm = Range{10, 10};
  EXPECT_FALSE(validateCase(fine).has_value());
}

TEST(Validate, CouplingEndsResolve) {
  expectInvalid(
      paperCase(), [](CaseSpec& s) { s.couplings[0].b.robot = "x"; }, "couplings[0].b.robot",
      "unknown robot \"x\"");
  expectInvalid(
      paperCase(), [](CaseSpec& s) { s.couplings[0].a.segment_end = "middle"; }, "couplings[0].a.segment_end",
      "robot \"operative\" has no segment \"middle\"");
  expectInvalid(
      paperCase(), [](CaseSpec& s) { s.couplings[0].a.segment_end = ""; }, "couplings[0].a.segment_end",
      "missing");
  expectInvalid(
      paperCase(), [](CaseSpec& s) { s.couplings[0].b.robot = ""; }, "couplings[0].b.robot", "missing");
  expectInvalid(
      paperCase(), [](CaseSpec& s) { s.couplings[0].b = PointSpec{}; }, "couplings[0].b", "names no point");
  expectInvalid(
      comanipCase(), [](CaseSpec& s) { s.couplings[1].a.object = "box"; }, "couplings[1].a.object",
      "unknown object \"box\"");
  expectInvalid(
      comanipCase(), [](CaseSpec& s) { s.couplings[1].a.robot = "left"; }, "couplings[1].a", "names both");
  expectInvalid(
      paperCase(), [](CaseSpec& s) { s.couplings[0].offset_mm.y() = NAN; }, "couplings[0].offset_mm[1]",
      "NaN");
  expectInvalid(
      paperCase(), [](CaseSpec& s) { s.couplings[0].relative_orientation = Quat(0, 0, 0, 0); },
      "couplings[0].relative_orientation_wxyz", "non-zero");
  expectInvalid(
      paperCase(), [](CaseSpec& s) { s.couplings.resize(kMaxCouplings + 1, s.couplings[0]); }, "couplings",
      "limit of 256");
}

TEST(Validate, TipAndALastSegmentNamedTipAreTheSamePoint) {
  const CaseSpec paper = paperCase();
  const RobotSpec& robot = paper.robots[0];
  EXPECT_EQ(resolveSegmentEnd(robot, "tip"), 2);
  EXPECT_EQ(resolveSegmentEnd(robot, "proximal"), 0);
  EXPECT_EQ(resolveSegmentEnd(robot, "nowhere"), -1);
  RobotSpec renamed = robot;
  renamed.segments[2].name = "cap";
  EXPECT_EQ(resolveSegmentEnd(renamed, "tip"), 2);
  EXPECT_EQ(resolveSegmentEnd(renamed, "cap"), 2);
  // So "cap" and "tip" of the same robot make a self-coupling.
  CaseSpec spec = paperCase();
  spec.robots[1].segments[2].name = "cap";
  spec.couplings[0].a = PointSpec{"supportive", "cap", ""};
  const auto error = validateCase(spec);
  ASSERT_TRUE(error.has_value());
  EXPECT_EQ(error->path, "couplings[0]");
  EXPECT_NE(error->reason.find("joins a point to itself"), std::string::npos);
}

TEST(Validate, CouplingsAndObjects) {
  expectInvalid(
      paperCase(), [](CaseSpec& s) { s.couplings[0].a = s.couplings[0].b; }, "couplings[0]",
      "joins a point to itself");
  expectInvalid(
      comanipCase(), [](CaseSpec& s) { std::swap(s.couplings[0].a, s.couplings[0].b); },
      "couplings[0].b.object", "an object must be end a");
  // Any kind may hold an object first, if its joints fix
  // its rotation.
  CaseSpec revolute_first = comanipCase();
  revolute_first.couplings[0].kind = CouplingKind::kAxialRevolute;
  EXPECT_FALSE(validateCase(revolute_first).has_value());
  expectInvalid(
      comanipCase(),
      [](CaseSpec& s) { s.couplings[0].kind = s.couplings[1].kind = CouplingKind::kSpherical; }, "objects[0]",
      "on one line");
  expectInvalid(
      comanipCase(),
      [](CaseSpec& s) {
        s.couplings.resize(1);
        s.couplings[0].kind = CouplingKind::kAxialRevolute;
      },
      "objects[0]", "held by one joint that is not a WELD");
  // Later couplings of an object may be revolute.
  CaseSpec revolute_second = comanipCase();
  revolute_second.couplings[1].kind = CouplingKind::kAxialRevolute;
  EXPECT_FALSE(validateCase(revolute_second).has_value());
  expectInvalid(
      comanipCase(), [](CaseSpec& s) { s.objects.push_back(ObjectSpec{"tray"}); }, "objects[1]",
      "object \"tray\" is held by no coupling");
  expectInvalid(
      comanipCase(), [](CaseSpec& s) { s.objects.push_back(ObjectSpec{"probe"}); }, "objects[1].name",
      "duplicate object name \"probe\"");
  expectInvalid(
      comanipCase(), [](CaseSpec& s) { s.objects[0].name = ""; }, "objects[0].name", "empty");
  expectInvalid(
      comanipCase(),
      [](CaseSpec& s) {
        s.couplings.clear();
        s.loads.clear();
      },
      "objects[0]", "object \"probe\" is held by no coupling");
}

TEST(Validate, Loads) {
  expectInvalid(
      comanipCase(), [](CaseSpec& s) { s.loads[0].at.object = "tray"; }, "loads[0].object",
      "unknown object \"tray\"");
  expectInvalid(
      comanipCase(), [](CaseSpec& s) { s.loads[0].force_n.z() = INFINITY; }, "loads[0].force_n[2]",
      "Infinity");
  expectInvalid(
      comanipCase(), [](CaseSpec& s) { s.loads[0].point_mm.x() = NAN; }, "loads[0].point_mm[0]", "NaN");
  const auto robot_load = [](CaseSpec& s) { s.loads = {LoadSpec{}}; };
  expectInvalid(paperCase(), robot_load, "loads[0]", "names no point");
  expectInvalid(
      paperCase(),
      [&](CaseSpec& s) {
        robot_load(s);
        s.loads[0].at = PointSpec{"operative", "knuckle", ""};
      },
      "loads[0].segment_end", "no segment \"knuckle\"");
  expectInvalid(
      paperCase(),
      [&](CaseSpec& s) {
        robot_load(s);
        s.loads[0].at = PointSpec{"surgeon", "tip", ""};
      },
      "loads[0].robot", "unknown robot \"surgeon\"");
  expectInvalid(
      paperCase(),
      [&](CaseSpec& s) {
        robot_load(s);
        s.loads[0].at = PointSpec{"operative", "tip", ""};
        s.loads[0].moment_nmm.x() = NAN;
      },
      "loads[0].moment_nmm[0]", "NaN");
  expectInvalid(
      paperCase(),
      [&](CaseSpec& s) {
        robot_load(s);
        s.loads[0].at = PointSpec{"operative", "tip", ""};
        s.loads[0].point_mm = Vec3(1, 0, 0);
      },
      "loads[0].point_mm", "only a load on an object");
  expectInvalid(
      paperCase(),
      [&](CaseSpec& s) {
        robot_load(s);
        s.loads[0].at = PointSpec{"operative", "tip", ""};
        s.loads.resize(kMaxLoads + 1, s.loads[0]);
      },
      "loads", "limit of 256");
}

TEST(Validate, SolverOptionsAndShapePoints) {
  expectInvalid(
      paperCase(), [](CaseSpec& s) { s.solver.max_step_mm = 0; }, "solver.max_step_mm", "");
  expectInvalid(
      paperCase(), [](CaseSpec& s) { s.solver.max_iterations = 0; }, "solver.max_iterations", "");
  expectInvalid(
      paperCase(), [](CaseSpec& s) { s.solver.tolerance = NAN; }, "solver.tolerance", "");
  expectInvalid(
      paperCase(), [](CaseSpec& s) { s.solver.length_scale_mm = 1e-300; }, "solver.length_scale_mm",
      "[1e-6, 1e9]");
  expectInvalid(
      paperCase(), [](CaseSpec& s) { s.solver.rigidity_scale_nmm2 = 1e300; }, "solver.rigidity_scale_nmm2",
      "[1e-9, 1e18]");
  expectInvalid(
      paperCase(), [](CaseSpec& s) { s.robots[0].segments[1].length_mm = 1e300; },
      "robots[0].segments[1].length_mm", "is above 100000");
  expectInvalid(
      paperCase(), [](CaseSpec& s) { s.robots[1].segments[0].gj_nmm2 = 1e300; },
      "robots[1].segments[0].gj_nmm2", "is above 1e+15");
  expectInvalid(
      paperCase(), [](CaseSpec& s) { s.solver.max_path_step = 1e-6; }, "solver.max_path_step",
      "[min_path_step, 1]");
  expectInvalid(
      paperCase(), [](CaseSpec& s) { s.solver.path_tolerance = 0.5; }, "solver.path_tolerance", "(0, 1e-2]");
  expectInvalid(
      paperCase(), [](CaseSpec& s) { s.solver.initial_wrench.resize(2); }, "solver.initial_wrench",
      "expected 1 (one per coupling)");
  expectInvalid(
      paperCase(),
      [](CaseSpec& s) {
        s.solver.initial_wrench.resize(1);
        s.solver.initial_wrench[0].moment_nmm.y() = NAN;
      },
      "solver.initial_wrench[0].moment_nmm[1]", "NaN");
  expectInvalid(
      paperCase(), [](CaseSpec& s) { s.shape_points = -1; }, "shape_points", "outside [0, 10000]");
  expectInvalid(
      paperCase(), [](CaseSpec& s) { s.shape_points = 10001; }, "shape_points", "outside [0, 10000]");
}

TEST(Validate, FirstErrorWinsInDocumentOrder) {
  CaseSpec spec = paperCase();
  spec.shape_points = -1;
  spec.couplings[0].b.robot = "x";
  spec.robots[1].actuation.insertion_mm = -5;
  const auto error = validateCase(spec);
  ASSERT_TRUE(error.has_value());
  EXPECT_EQ(error->message(), "robots[1].actuation.insertion_mm: -5 is below 0");
}

// --- the result document ---------------------------------------------------

TEST(SolutionJson, PrintsEveryScalarAndProtoNames) {
  Solution solution;
  solution.summary.converged = false;
  solution.summary.termination = Termination::kMaxIterations;
  solution.summary.iterations = 1;
  RobotResult robot;
  robot.name = "operative";
  robot.tip.position_mm = Vec3(1, 2, 3);
  robot.shape.resize(2);
  robot.shape[1].s_mm = 5;
  solution.robots.push_back(robot);
  solution.couplings.push_back(CouplingResult{Vec3(0.5, 0, 0), Vec3(0, 0, 1)});
  const std::string json = solutionToJson(solution);
  for (const char* key :
       {"\"converged\":false", "\"iterations\":1", "\"sweeps\":0", "\"residual_position_mm\":0",
        "\"residual_orientation_rad\":0", "\"solve_time_us\":0", "\"continuation_steps\":0",
        "\"elastic_energy_nmm\":0", "\"termination\":\"",
        "\"tip\":{\"position_mm\":[1,2,3],\"orientation_wxyz\":[1,0,0,0]}", "\"s_mm\":5",
        "\"force_n\":[0.5,0,0]", "\"moment_nmm\":[0,0,1]"})
    EXPECT_NE(json.find(key), std::string::npos) << key << " in " << json;
  EXPECT_EQ(json.find("branch_ambiguous"), std::string::npos) << json;
  EXPECT_EQ(json.find('\n'), std::string::npos);

  solution.summary.branch_ambiguous = true;
  solution.summary.ambiguous_at_t = 0.625;
  solution.objects.push_back(ObjectResult{"probe", PoseResult{}});
  const std::string ambiguous = solutionToJson(solution, /*pretty=*/true);
  EXPECT_NE(ambiguous.find("\"branch_ambiguous\": true"), std::string::npos) << ambiguous;
  EXPECT_NE(ambiguous.find("\"ambiguous_at_t\": 0.625"), std::string::npos) << ambiguous;
  EXPECT_NE(ambiguous.find("\"name\": \"probe\""), std::string::npos) << ambiguous;
}

}  // namespace
}  // namespace ccr
