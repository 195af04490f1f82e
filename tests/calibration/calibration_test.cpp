// Calibration: the recording format, the fit's derivatives against
// central differences of re-solved equilibria, and fits of recordings the
// model made from a known "true" case.
#include "ccr/calibration.hpp"

#include <gtest/gtest.h>
#include <sys/wait.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <map>
#include <sstream>

#include "calibration/simulated_recording.hpp"
#include "ccr/case_io.hpp"
#include "ccr/recording.hpp"
#include "ccr/tracker.hpp"

namespace ccr {
namespace {

CaseSpec paperPair() {
  CaseSpec spec = loadCaseFile(std::string(CCR_TEST_DATA_DIR) + "/paper-supportive.json");
  return spec;
}

std::string errorOf(const std::function<void()>& f) {
  try {
    f();
  } catch (const InvalidInput& e) {
    return e.what();
  }
  return "";
}

/// The paper pair as the lab's robot "really" is: the supportive's distal
/// segment (which carries the weld's load; the operative's distal one
/// carries none, so no recording can tell its stiffness) 20% stiffer, the
/// operative's knob giving 0.85 of the curvature it reads, a tracker
/// mounted 10 mm and 5 degrees off the world.
CaseSpec truthOf(const CaseSpec& nominal) {
  CaseSpec truth = nominal;
  SegmentSpec& distal = truth.robots[1].segments[1];
  distal.ei1_nmm2 *= 1.2;
  distal.ei2_nmm2 *= 1.2;
  distal.gj_nmm2 *= 1.2;
  truth.robots[0].knob_gain = 0.85;
  PoseSpec registration;
  registration.position_mm = Vec3(10.0, -4.0, 3.0);
  registration.orientation = Quat(so3Exp(Vec3(0.3, -0.5, 0.8).normalized() * (5.0 * M_PI / 180.0)));
  truth.tracker.registration = registration;
  return truth;
}

// --- the recording format ---------------------------------------------------

TEST(Recording, JsonLinesAndCsvReadBackWhatWasWritten) {
  const CaseSpec spec = paperPair();
  const Recording original =
      test::simulateRecording(truthOf(spec), test::sweepActuations(spec, 12, 2), {0.48, 0.3 * M_PI / 180}, 5);
  // One sample with a position-only sensor and one robot untracked.
  Recording edited = original;
  edited.samples[3].tracked[0].orientation_wxyz.reset();
  edited.samples[4].tracked.pop_back();
  std::string jsonl, csv = recordingCsvHeader(spec) + "\n";
  for (const RecordingSample& s : edited.samples) {
    jsonl += recordingLine(s) + "\n";
    csv += recordingCsvLine(s, spec) + "\n";
  }
  for (const Recording& back : {parseRecordingJsonl(jsonl, spec), parseRecordingCsv(csv, spec)}) {
    ASSERT_EQ(back.samples.size(), edited.samples.size());
    for (size_t k = 0; k < back.samples.size(); ++k) {
      const RecordingSample &a = edited.samples[k], &b = back.samples[k];
      EXPECT_EQ(a.time_s, b.time_s);
      ASSERT_EQ(a.actuation.size(), b.actuation.size());
      for (size_t i = 0; i < a.actuation.size(); ++i) {
        EXPECT_EQ(a.actuation[i].insertion_mm, b.actuation[i].insertion_mm);
        EXPECT_EQ(a.actuation[i].rotation_rad, b.actuation[i].rotation_rad);
        EXPECT_EQ(a.actuation[i].curvature_per_mm, b.actuation[i].curvature_per_mm);
      }
      ASSERT_EQ(a.tracked.size(), b.tracked.size()) << "sample " << k;
      for (size_t i = 0; i < a.tracked.size(); ++i) {
        EXPECT_EQ(a.tracked[i].robot, b.tracked[i].robot);
        EXPECT_EQ(a.tracked[i].position_mm, b.tracked[i].position_mm);
        ASSERT_EQ(a.tracked[i].orientation_wxyz.has_value(), b.tracked[i].orientation_wxyz.has_value());
        if (a.tracked[i].orientation_wxyz) {
          EXPECT_EQ(a.tracked[i].orientation_wxyz->coeffs(), b.tracked[i].orientation_wxyz->coeffs());
        }
      }
    }
  }
}

TEST(Recording, BadSamplesNameTheirLineAndField) {
  const CaseSpec spec = paperPair();
  const std::string a0 = R"({"insertion_mm": 100, "rotation_rad": 0, "curvature_per_mm": 0.02})";
  const std::string a1 = R"({"insertion_mm": 40, "rotation_rad": 0, "curvature_per_mm": -0.02})";
  const std::string good = R"({"time_s": 0, "actuation": [)" + a0 + "," + a1 +
                           R"(], "tracked": [{"robot": "operative", "position_mm": [1, 2, 3]}]})";
  auto parse = [&](const std::string& second) {
    return errorOf([&] { parseRecordingJsonl(good + "\n\n" + second + "\n", spec); });
  };
  EXPECT_EQ(errorOf([&] { parseRecordingJsonl(good, spec); }), "");
  EXPECT_EQ(parse(R"({"time_s": 1, "actuation": [)" + a0 + "]}"),
            "line 3: actuation: has 1 entries; the case has 2 robots (one entry per robot, in case order)");
  EXPECT_EQ(parse(R"({"time_s": 1, "actuation": [)" + a0 + "," + a1 +
                  R"(], "tracked": [{"robot": "nobody", "position_mm": [1, 2, 3]}]})"),
            "line 3: tracked[0].robot: unknown robot \"nobody\"");
  EXPECT_EQ(parse(R"({"time_s": -1, "actuation": [)" + a0 + "," + a1 + "]}"),
            "line 3: time_s: -1 is before the previous sample's 0");
  EXPECT_EQ(parse(R"({"time_s": 1, "actuation": [)" + a0 + "," + a1 +
                  R"(], "tracked": [{"robot": "operative", "position_mm": [1, "NaN", 3]}]})"),
            "line 3: tracked[0].position_mm[1]: must be a number");
  EXPECT_EQ(
      parse(
          R"({"time_s": 1, "actuation": [)" + a0 + "," + a1 +
          R"(], "tracked": [{"robot": "operative", "position_mm": [1, 2, 3], "orientation_wxyz": [1, 1, 0, 0]}]})"),
      "line 3: tracked[0].orientation_wxyz: has norm 1.4142135623730951; an orientation needs a unit "
      "quaternion");
  EXPECT_EQ(
      parse(
          R"({"time_s": 1, "actuation": [)" + a0 + "," + a1 +
          R"(], "tracked": [{"robot": "operative", "position_mm": [1, 2, 3]}, {"robot": "operative", "position_mm": [1, 2, 3]}]})"),
      "line 3: tracked[1].robot: robot \"operative\" is tracked twice in one sample");
  EXPECT_EQ(parse(R"({"time_s": 1, "actuation": [)" + a0 + "," + a1 + R"(], "track": []})"),
            "line 3: track: unknown field of a recording sample");
  EXPECT_EQ(parse(R"({"actuation": [)" + a0 + "," + a1 + "]}"), "line 3: time_s: is missing");
  EXPECT_NE(parse("{\"time_s\": 1,").find("line 3"), std::string::npos);
  EXPECT_EQ(errorOf([&] { parseRecordingJsonl("\n", spec); }), "recording: has no samples");

  const std::string header = recordingCsvHeader(spec);
  EXPECT_EQ(
      errorOf([&] { parseRecordingCsv(header + "\n0,100,0,0.02,40,0,-0.02,nan,2,3,,,,,,,,,,,\n", spec); }),
      "line 2: tracked.operative.position_mm[0]: NaN is not a finite number");
  EXPECT_EQ(errorOf([&] { parseRecordingCsv(header + "\n0,100,0,0.02,40,0,-0.02,1,2,,,,,,,,,,,,\n", spec); }),
            "line 2: tracked.operative.position_mm[0]: a position needs all three cells");
  EXPECT_EQ(
      errorOf([&] { parseRecordingCsv("time_s,x\n0,1\n", spec); }).rfind("line 1: header: has 2 columns", 0),
      0u);
}

// --- the case fields ----------------------------------------------------------

TEST(CalibratedCase, FieldsRoundTripAndBadOnesAreNamed) {
  CaseSpec spec = truthOf(paperPair());
  spec.robots[1].knob_offset_per_mm = 0.001;
  spec.robots[1].insertion_offset_mm = -2.5;
  spec.robots[1].rotation_offset_rad = 0.1;
  PoseSpec mount;
  mount.position_mm = Vec3(0.5, 0, 1);
  spec.tracker.sensors.push_back({"supportive", mount});
  const CaseSpec back = parseCaseJson(caseToJson(spec));
  EXPECT_EQ(caseToJson(back), caseToJson(spec));
  EXPECT_EQ(back.robots[0].knob_gain, 0.85);
  EXPECT_EQ(back.robots[1].insertion_offset_mm, -2.5);
  ASSERT_EQ(back.tracker.sensors.size(), 1u);
  EXPECT_EQ(back.tracker.sensors[0].on_tip.position_mm, Vec3(0.5, 0, 1));
  // A case without them writes none of them.
  EXPECT_EQ(caseToJson(paperPair()).find("knob_gain"), std::string::npos);
  EXPECT_EQ(caseToJson(paperPair()).find("tracker"), std::string::npos);

  auto invalid = [](const CaseSpec& s) { return errorOf([&] { System::build(s); }); };
  CaseSpec bad = spec;
  bad.robots[0].knob_gain = 0.0;
  EXPECT_EQ(invalid(bad).rfind("robots[0].knob_gain:", 0), 0u) << invalid(bad);
  bad = spec;
  bad.robots[1].rotation_offset_rad = NAN;
  EXPECT_EQ(invalid(bad).rfind("robots[1].rotation_offset_rad:", 0), 0u) << invalid(bad);
  bad = spec;
  bad.robots[1].insertion_offset_mm = -50.0;  // the commanded 40 mm is then off the shaft
  EXPECT_EQ(invalid(bad).rfind("robots[1].actuation.insertion_mm:", 0), 0u) << invalid(bad);
  bad = spec;
  bad.tracker.sensors[0].robot = "nobody";
  EXPECT_EQ(invalid(bad), "tracker.sensors[0].robot: unknown robot \"nobody\"");
  bad = spec;
  bad.tracker.registration->orientation = Quat(2, 0, 0, 0);
  EXPECT_EQ(invalid(bad).rfind("tracker.registration.orientation_wxyz:", 0), 0u) << invalid(bad);
}

TEST(CalibratedCase, TheModelTakesTheCommandedActuationThroughTheMap) {
  // A knob gain g and offset o at commanded kappa are the nominal case at g
  // kappa + o; an encoder zero likewise.
  CaseSpec mapped = paperPair(), plain = paperPair();
  mapped.robots[0].knob_gain = 0.8;
  mapped.robots[0].knob_offset_per_mm = 0.001;
  mapped.robots[0].insertion_offset_mm = 3.0;
  mapped.robots[0].rotation_offset_rad = 0.2;
  plain.robots[0].actuation.curvature_per_mm = 0.8 * 0.02 + 0.001;
  plain.robots[0].actuation.insertion_mm += 3.0;
  plain.robots[0].actuation.rotation_rad += 0.2;
  const Solution a = solveCase(mapped), b = solveCase(plain);
  ASSERT_TRUE(a.summary.converged && b.summary.converged);
  for (size_t i = 0; i < a.robots.size(); ++i)
    EXPECT_LT((a.robots[i].tip.position_mm - b.robots[i].tip.position_mm).norm(), 1e-9);
}

// --- derivatives --------------------------------------------------------------

/// Every kind of parameter: its analytic (implicit-function or closed-form)
/// column against central differences of the residual, each side a full
/// re-solve of every sample.
TEST(CalibrationDerivatives, MatchCentralDifferencesOfResolvedEquilibria) {
  CaseSpec spec = paperPair();
  spec.solver.tolerance = 1e-13;
  CaseSpec truth = truthOf(spec);
  PoseSpec mount;
  mount.position_mm = Vec3(0.3, -0.2, 2.0);
  mount.orientation = Quat(so3Exp(Vec3(0.05, 0.02, -0.1)));
  truth.tracker.sensors.push_back({"operative", mount});
  const Recording recording =
      test::simulateRecording(truth, test::sweepActuations(spec, 6, 1), {0.5, 0.005}, 3);
  // Start away from the identity so that the rotation Jacobians are tested
  // where they differ from it.
  spec.tracker = truth.tracker;
  spec.robots[0].knob_gain = 0.9;
  CalibrationOptions options;
  options.holdout = 1e-9;
  options.fit = {"tracker",
                 "operative.sensor",
                 "supportive.distal.stiffness",
                 "supportive.proximal.ei",
                 "operative.proximal.gj",
                 "operative.knob_gain",
                 "operative.knob_offset_per_mm",
                 "operative.insertion_offset_mm",
                 "supportive.rotation_offset_rad",
                 "operative.base"};
  const CalibrationLinearisation at = linearizeCalibration(spec, recording, options);
  ASSERT_TRUE(at.ok) << at.failure;
  ASSERT_EQ(at.jacobian.cols(), static_cast<int>(at.names.size()));
  for (int k = 0; k < at.jacobian.cols(); ++k) {
    const std::string& name = at.names[k];
    double h = 1e-4 * std::max(1.0, std::abs(at.values(k)));
    if (name.find("knob_offset") != std::string::npos) h = 1e-6;
    Eigen::VectorXd plus = at.values, minus = at.values;
    plus(k) += h;
    minus(k) -= h;
    const CalibrationLinearisation p = linearizeCalibration(spec, recording, options, &plus, false);
    const CalibrationLinearisation m = linearizeCalibration(spec, recording, options, &minus, false);
    ASSERT_TRUE(p.ok && m.ok) << name;
    const Eigen::VectorXd numeric = (p.residual - m.residual) / (2.0 * h);
    // Relative, with a floor for columns that are (nearly) zero, e.g. a
    // load-free segment's stiffness: residuals are in units of the noise.
    const double scale = std::max(numeric.norm(), 1e-2);
    EXPECT_GT(numeric.norm(), 1.0) << name << ": a parameter the samples hardly move tests nothing";
    EXPECT_LT((at.jacobian.col(k) - numeric).norm() / scale, 1e-6)
        << name << ": analytic " << at.jacobian.col(k).norm() << " numeric " << numeric.norm();
  }
}

// --- fits ---------------------------------------------------------------------

TEST(Calibration, RecoversAKnownTruthWithinItsStandardErrors) {
  const CaseSpec nominal = paperPair();
  CaseSpec truth = truthOf(nominal);
  // An entry point 1.5 mm off (the sheath's play), leaning 1 degree.
  truth.robots[1].base.position_mm.x() += 1.5;
  truth.robots[1].base.orientation = Quat(so3Exp(Vec3(0.0, M_PI / 180.0, 0.0)));
  const double noise_mm = 0.48, noise_rad = 0.30 * M_PI / 180.0;
  const Recording recording =
      test::simulateRecording(truth, test::sweepActuations(nominal, 500, 8), {noise_mm, noise_rad}, 11);
  CalibrationOptions options;
  options.fit = {"tracker", "supportive.distal.stiffness", "operative.knob_gain", "supportive.base"};
  options.position_sigma_mm = noise_mm / std::sqrt(3.0);
  options.orientation_sigma_rad = noise_rad / std::sqrt(3.0);
  int progress_calls = 0;
  const CalibrationReport report =
      calibrate(nominal, recording, options, [&](const CalibrationProgress&) { ++progress_calls; });
  ASSERT_TRUE(report.ok) << report.failure;
  EXPECT_GT(progress_calls, 0);
  EXPECT_EQ(report.tracker_start, "point_fit");
  const Transform true_registration = trackerRegistration(truth.tracker);
  const Vec3 true_w = so3Log(true_registration.R);
  std::map<std::string, double> expected = {{"tracker.x_mm", true_registration.p.x()},
                                            {"tracker.y_mm", true_registration.p.y()},
                                            {"tracker.z_mm", true_registration.p.z()},
                                            {"tracker.rx_rad", true_w.x()},
                                            {"tracker.ry_rad", true_w.y()},
                                            {"tracker.rz_rad", true_w.z()},
                                            {"supportive.distal.stiffness", 1.2},
                                            {"operative.knob_gain", 0.85},
                                            {"supportive.base.x_mm", 41.5},
                                            {"supportive.base.y_mm", 0.0},
                                            {"supportive.base.z_mm", 0.0},
                                            {"supportive.base.tilt1_rad", 0.0},
                                            {"supportive.base.tilt2_rad", M_PI / 180.0}};
  ASSERT_EQ(report.parameters.size(), expected.size());
  for (const ParameterEstimate& p : report.parameters) {
    ASSERT_TRUE(expected.count(p.name)) << p.name;
    EXPECT_TRUE(p.identified) << p.name << ": " << p.note;
    EXPECT_GT(p.std_error, 0.0) << p.name;
    EXPECT_LT(std::abs(p.fitted - expected[p.name]), 3.0 * p.std_error)
        << p.name << " fitted " << p.fitted << " +- " << p.std_error << ", truth " << expected[p.name];
  }
  // The held-out samples' error is the tracker's noise, nothing more.
  EXPECT_GT(report.holdout_samples, 0);
  EXPECT_LT(report.holdout_after.rms_position_mm, 1.2 * noise_mm) << report.holdout_after.rms_position_mm;
  EXPECT_GT(report.holdout_before.rms_position_mm, 5.0 * noise_mm);
  // The calibrated case is a case: it reads back and builds.
  const CaseSpec calibrated = parseCaseJson(caseToJson(report.calibrated));
  System::build(calibrated);
  EXPECT_NEAR(calibrated.robots[0].knob_gain, report.parameters[7].fitted, 1e-12);
}

TEST(Calibration, AFiveDofSensorsMountIsFitFromPositionsAlone) {
  const CaseSpec nominal = paperPair();
  CaseSpec truth = truthOf(nominal);
  PoseSpec mount;
  mount.position_mm = Vec3(1.0, -0.5, 3.0);
  truth.tracker.sensors.push_back({"operative", mount});
  const Recording recording = test::simulateRecording(truth, test::sweepActuations(nominal, 200, 8),
                                                      {0.48, 0.0}, 8, /*positions_only=*/true);
  CalibrationOptions options;
  options.fit = {"tracker", "operative.sensor", "supportive.distal.stiffness", "operative.knob_gain"};
  const CalibrationReport report = calibrate(nominal, recording, options);
  ASSERT_TRUE(report.ok) << report.failure;
  std::map<std::string, double> expected = {
      {"operative.sensor.x_mm", 1.0}, {"operative.sensor.y_mm", -0.5}, {"operative.sensor.z_mm", 3.0}};
  int mount_scalars = 0;
  for (const ParameterEstimate& p : report.parameters) {
    EXPECT_EQ(p.name.find("sensor.r"), std::string::npos) << p.name << ": no orientation was tracked";
    EXPECT_TRUE(p.identified) << p.name << ": " << p.note;
    if (!expected.count(p.name)) continue;
    ++mount_scalars;
    EXPECT_LT(std::abs(p.fitted - expected[p.name]), 3.0 * p.std_error)
        << p.name << " fitted " << p.fitted << " +- " << p.std_error;
  }
  EXPECT_EQ(mount_scalars, 3);
  EXPECT_EQ(report.fit_after.orientation_samples, 0);
  EXPECT_LT(report.holdout_after.rms_position_mm, 1.2 * 0.48);
}

TEST(Calibration, ATrackerMountedAtAnyAngleConvergesFromThePointFit) {
  const CaseSpec nominal = paperPair();
  CaseSpec truth = nominal;
  PoseSpec registration;
  registration.position_mm = Vec3(-250.0, 400.0, 120.0);
  registration.orientation = Quat(so3Exp(Vec3(1.0, -2.0, 0.5).normalized() * 2.6));
  truth.tracker.registration = registration;
  const Recording recording =
      test::simulateRecording(truth, test::sweepActuations(nominal, 80, 4), {0.48, 0.3 * M_PI / 180}, 21);
  CalibrationOptions options;
  options.fit = {"tracker"};
  const CalibrationReport report = calibrate(nominal, recording, options);
  ASSERT_TRUE(report.ok) << report.failure;
  EXPECT_EQ(report.tracker_start, "point_fit");
  const Transform fitted = trackerRegistration(report.calibrated.tracker);
  const Transform true_registration = trackerRegistration(truth.tracker);
  EXPECT_LT((fitted.p - true_registration.p).norm(), 0.5);
  EXPECT_LT(so3Log(fitted.R * true_registration.R.transpose()).norm(), 0.01);
  EXPECT_LT(report.holdout_after.rms_position_mm, 1.2 * 0.48);
}

TEST(Calibration, ReportsWhatTheRecordingCannotTellApart) {
  // The knob never moves: its gain and offset act as one curvature, and the
  // stiffness of the whole operative robot's distal segment as one scale
  // with its "ei" part where GJ hardly matters.
  const CaseSpec nominal = paperPair();
  const CaseSpec truth = truthOf(nominal);
  const Recording recording = test::simulateRecording(
      truth, test::sweepActuations(nominal, 60, 4, /*move_knob=*/false), {0.48, 0.3 * M_PI / 180}, 2);
  CalibrationOptions options;
  options.fit = {"tracker", "operative.knob_gain", "operative.knob_offset_per_mm"};
  const CalibrationReport report = calibrate(nominal, recording, options);
  ASSERT_TRUE(report.ok) << report.failure;
  int not_identified = 0;
  for (const ParameterEstimate& p : report.parameters)
    if (!p.identified) {
      ++not_identified;
      EXPECT_TRUE(p.name == "operative.knob_gain" || p.name == "operative.knob_offset_per_mm") << p.name;
      EXPECT_EQ(p.fitted, p.nominal) << p.name;
      EXPECT_NE(p.note.find("not identified"), std::string::npos) << p.note;
    }
  EXPECT_EQ(not_identified, 1);
  const std::string json = calibrationReportToJson(report);
  EXPECT_NE(json.find("\"identified\": false"), std::string::npos);
}

TEST(Calibration, BadOptionsNameTheirField) {
  const CaseSpec nominal = paperPair();
  const Recording recording =
      test::simulateRecording(nominal, test::sweepActuations(nominal, 4, 1), {0.48, 0.005}, 1);
  auto fails = [&](CalibrationOptions options) {
    return errorOf([&] { calibrate(nominal, recording, options); });
  };
  CalibrationOptions options;
  options.fit = {"operative.nothing"};
  EXPECT_EQ(fails(options).rfind("fit: unknown parameter operative.nothing", 0), 0u) << fails(options);
  options.fit = {"nobody.knob_gain"};
  EXPECT_EQ(fails(options), "fit: unknown parameter nobody.knob_gain (no robot of that name)");
  options.fit = {"operative.knob_gain"};
  options.holdout = 1.0;
  EXPECT_EQ(fails(options), "holdout: 1 is outside (0, 1)");
  options.holdout = 0.25;
  options.priors = {{"operative.knob_offset_per_mm", 0.1}};
  EXPECT_EQ(fails(options), "prior: operative.knob_offset_per_mm is not a fitted parameter");
  options.priors.clear();
  options.fit = {"tracker", "sensor", "operative.base", "supportive.base"};
  options.holdout = 0.9;  // leaves at most a sample or two to fit 28 parameters on
  EXPECT_EQ(fails(options).rfind("recording: its fit samples give", 0), 0u) << fails(options);
}

TEST(Calibration, ACancelledFitSaysSoAndChangesNothing) {
  const CaseSpec nominal = paperPair();
  const Recording recording =
      test::simulateRecording(truthOf(nominal), test::sweepActuations(nominal, 20, 2), {0.48, 0.005}, 1);
  CalibrationOptions options;
  options.fit = {"tracker"};
  std::atomic<bool> cancel{true};
  const CalibrationReport report = calibrate(nominal, recording, options, {}, &cancel);
  EXPECT_FALSE(report.ok);
  EXPECT_TRUE(report.cancelled);
  EXPECT_EQ(caseToJson(report.calibrated), caseToJson(nominal));
}

/// The paper pair with the supportive's entry point 400 mm away: its tip
/// cannot reach the operative's shaft, so no actuation has an equilibrium
/// (a lab's case with a wrong base, fitted to its robot's recording).
CaseSpec unreachablePair() {
  CaseSpec spec = paperPair();
  spec.robots[1].base.position_mm = Vec3(400.0, 0.0, 0.0);
  spec.solver.max_iterations = 30;
  spec.solver.max_continuation_steps = 40;
  return spec;
}

TEST(Calibration, ASampleWithoutAnEquilibriumFailsTheFitNamingItAndChangesNothing) {
  const CaseSpec nominal = paperPair();
  const Recording recording =
      test::simulateRecording(nominal, test::sweepActuations(nominal, 6, 1), {0.48, 0.005}, 1);
  const CaseSpec broken = unreachablePair();
  CalibrationOptions options;
  options.fit = {"tracker"};
  const CalibrationReport report = calibrate(broken, recording, options);
  EXPECT_FALSE(report.ok);
  EXPECT_FALSE(report.cancelled);
  EXPECT_EQ(report.failure.rfind("sample 0", 0), 0u) << report.failure;
  EXPECT_NE(report.failure.find("no equilibrium found (residual "), std::string::npos) << report.failure;
  EXPECT_EQ(caseToJson(report.calibrated), caseToJson(broken));
}

// --- the command line -----------------------------------------------------------

namespace cli {

struct Run {
  int status = -1;
  std::string out, err;
};

std::string slurp(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream text;
  text << in.rdbuf();
  return text.str();
}

Run ccr(const std::string& arguments, const std::string& dir) {
  const std::string out = dir + "/stdout", err = dir + "/stderr";
  const std::string command = std::string(CCR_CLI) + " " + arguments + " >" + out + " 2>" + err;
  const int raw = std::system(command.c_str());
  Run run;
  run.status = WIFEXITED(raw) ? WEXITSTATUS(raw) : -1;
  run.out = slurp(out);
  run.err = slurp(err);
  return run;
}

}  // namespace cli

TEST(CalibrateCli, FitsPrintsTheReportAndWritesACaseThatSolves) {
  const std::string dir = ::testing::TempDir() + "/ccr_calibrate_cli";
  std::system(("rm -rf " + dir + " && mkdir -p " + dir).c_str());
  const CaseSpec nominal = paperPair();
  const Recording recording = test::simulateRecording(truthOf(nominal), test::sweepActuations(nominal, 60, 4),
                                                      {0.48, 0.3 * M_PI / 180}, 4);
  {
    std::ofstream rec(dir + "/rec.jsonl");
    for (const RecordingSample& s : recording.samples) rec << recordingLine(s) << "\n";
    std::ofstream csv(dir + "/rec.csv");
    csv << recordingCsvHeader(nominal) << "\n";
    for (const RecordingSample& s : recording.samples) csv << recordingCsvLine(s, nominal) << "\n";
  }
  const std::string case_path = std::string(CCR_TEST_DATA_DIR) + "/paper-supportive.json";
  const std::string fit = " --fit tracker,supportive.distal.stiffness,operative.knob_gain";
  const cli::Run run = cli::ccr("calibrate " + case_path + " --recording " + dir + "/rec.jsonl" + fit +
                                    " --out " + dir + "/calibrated.json --svg " + dir + "/errors.svg",
                                dir);
  ASSERT_EQ(run.status, 0) << run.err;
  EXPECT_NE(run.out.find("\"ok\": true"), std::string::npos) << run.out;
  EXPECT_NE(run.out.find("\"name\": \"operative.knob_gain\""), std::string::npos);
  EXPECT_NE(run.out.find("\"holdout_after\""), std::string::npos);
  EXPECT_NE(cli::slurp(dir + "/errors.svg").find("<svg"), std::string::npos);
  const CaseSpec calibrated = loadCaseFile(dir + "/calibrated.json");
  EXPECT_NEAR(calibrated.robots[0].knob_gain, 0.85, 0.05);
  ASSERT_TRUE(calibrated.tracker.registration.has_value());
  const cli::Run solved = cli::ccr("solve " + dir + "/calibrated.json", dir);
  EXPECT_EQ(solved.status, 0) << solved.err;
  // The CSV form gives the same fit.
  const cli::Run from_csv =
      cli::ccr("calibrate " + case_path + " --recording " + dir + "/rec.csv" + fit, dir);
  ASSERT_EQ(from_csv.status, 0) << from_csv.err;
  auto withoutTime = [](std::string text) { return text.substr(0, text.find("\"time_s\"")); };
  EXPECT_EQ(withoutTime(from_csv.out), withoutTime(run.out));

  // Bad input: exit 2, one line naming the field, the output file untouched.
  const std::string before = cli::slurp(dir + "/calibrated.json");
  auto bad = [&](const std::string& arguments, const std::string& expected) {
    const cli::Run r =
        cli::ccr("calibrate " + case_path + " " + arguments + " --out " + dir + "/calibrated.json", dir);
    EXPECT_EQ(r.status, 2) << arguments << ": " << r.err;
    EXPECT_EQ(r.out, "") << arguments;
    EXPECT_NE(r.err.find(expected), std::string::npos) << arguments << ": " << r.err;
    EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
    EXPECT_EQ(cli::slurp(dir + "/calibrated.json"), before) << arguments;
  };
  bad("--recording " + dir + "/rec.jsonl --fit operative.nothing",
      "fit: unknown parameter operative.nothing");
  bad("--recording " + dir + "/rec.jsonl --fit tracker --holdout 1.5", "--holdout");
  bad("--recording " + dir + "/rec.jsonl --fit tracker --prior tracker=-1", "--prior");
  bad("--recording " + dir + "/missing.jsonl --fit tracker", "recording: cannot read");
  bad("--fit tracker", "--recording");
  {
    std::ofstream rec(dir + "/bad.jsonl");
    rec << recordingLine(recording.samples[1]) << "\n" << recordingLine(recording.samples[0]) << "\n";
  }
  bad("--recording " + dir + "/bad.jsonl --fit tracker", "line 2: time_s");
}

TEST(CalibrateCli, AFitWithoutAnEquilibriumExitsThreeAndWritesNoFile) {
  const std::string dir = ::testing::TempDir() + "/ccr_calibrate_cli_unreachable";
  std::system(("rm -rf " + dir + " && mkdir -p " + dir).c_str());
  const CaseSpec nominal = paperPair();
  const Recording recording =
      test::simulateRecording(nominal, test::sweepActuations(nominal, 6, 1), {0.48, 0.005}, 1);
  {
    std::ofstream rec(dir + "/rec.jsonl");
    for (const RecordingSample& s : recording.samples) rec << recordingLine(s) << "\n";
    std::ofstream broken(dir + "/unreachable.json");
    broken << caseToJson(unreachablePair(), true) << "\n";
  }
  const cli::Run run =
      cli::ccr("calibrate " + dir + "/unreachable.json --recording " + dir +
                   "/rec.jsonl --fit tracker --out " + dir + "/calibrated.json --svg " + dir + "/errors.svg",
               dir);
  EXPECT_EQ(run.status, 3) << run.err;
  EXPECT_NE(run.out.find("\"ok\": false"), std::string::npos) << run.out;
  EXPECT_NE(run.out.find("no equilibrium found"), std::string::npos) << run.out;
  EXPECT_FALSE(std::ifstream(dir + "/calibrated.json").good()) << "a failed fit wrote --out";
  EXPECT_FALSE(std::ifstream(dir + "/errors.svg").good()) << "a failed fit wrote --svg";
}

}  // namespace
}  // namespace ccr
