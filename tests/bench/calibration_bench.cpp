// Google Benchmark figure of a calibration: 12 parameters fitted to 500
// simulated samples of the paper pair (tests/calibration/simulated_recording.hpp),
// on one thread. Run: build/tests/ccr_benchmarks --benchmark_filter=calibration
#include <benchmark/benchmark.h>

#include <cmath>

#include "calibration/simulated_recording.hpp"
#include "ccr/calibration.hpp"
#include "ccr/case_io.hpp"

namespace {

void calibrationOfTwelveParametersOn500Samples(benchmark::State& state) {
  const ccr::CaseSpec nominal = ccr::loadCaseFile(std::string(CCR_TEST_DATA_DIR) + "/paper-supportive.json");
  ccr::CaseSpec truth = nominal;
  for (ccr::SegmentSpec& s : {std::ref(truth.robots[1].segments[1]), std::ref(truth.robots[0].segments[0])}) {
    s.ei1_nmm2 *= 1.2;
    s.ei2_nmm2 *= 1.2;
    s.gj_nmm2 *= 1.2;
  }
  truth.robots[0].knob_gain = 0.85;
  truth.robots[1].knob_gain = 1.1;
  truth.robots[0].insertion_offset_mm = 1.5;
  truth.robots[1].rotation_offset_rad = 0.05;
  ccr::PoseSpec registration;
  registration.position_mm = ccr::Vec3(10.0, 0.0, 0.0);
  registration.orientation = ccr::Quat(ccr::so3Exp(ccr::Vec3(0.0, 0.0, 5.0 * M_PI / 180.0)));
  truth.tracker.registration = registration;
  const ccr::Recording recording = ccr::test::simulateRecording(
      truth, ccr::test::sweepActuations(nominal, 500, 8), {0.48, 0.30 * M_PI / 180.0}, 1);
  ccr::CalibrationOptions options;
  options.fit = {"tracker",
                 "supportive.distal.stiffness",
                 "operative.proximal.stiffness",
                 "operative.knob_gain",
                 "supportive.knob_gain",
                 "operative.insertion_offset_mm",
                 "supportive.rotation_offset_rad"};
  ccr::CalibrationReport report;
  for (auto _ : state) {
    report = ccr::calibrate(nominal, recording, options);
    benchmark::DoNotOptimize(report.ok);
  }
  state.counters["iterations"] = report.iterations;
  state.counters["solves"] = report.solves;
  state.counters["holdout_rms_mm"] = report.holdout_after.rms_position_mm;
  state.counters["ok"] = report.ok;
}
BENCHMARK(calibrationOfTwelveParametersOn500Samples)->Unit(benchmark::kMillisecond)->Iterations(3);

}  // namespace
