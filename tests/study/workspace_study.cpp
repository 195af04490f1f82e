// What `ccr workspace` costs and which equilibria it gives:
// the samples of sampleReachableSet (the default call: every input free)
// in both answer modes, timed, and each sample's tip compared with a cold
// solve at its actuation in a fresh workspace.
//
//   build/tests/ccr_workspace_study [CASE.json] [--samples N] [--vary LIST]
//                                   [--check-every K]
//
// Prints one JSON line per mode: samples/s, unanswered samples (with the
// largest residual), flagged answers, and of every K-th converged sample
// (default 1: all) how many lie more than 1e-6 mm (and more than 1 mm) from
// the cold solve's tip, and at how many the cold solve has no answer;
// then the cold solves' time distribution (median, p90, p99, worst, and the
// share of the total spent in the slowest 1%).
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

#include "ccr/case_io.hpp"
#include "ccr/reachable_set.hpp"
#include "ccr/solver.hpp"
#include "ccr/system.hpp"

namespace {

constexpr double kSameMm = 1e-6;

double percentile(std::vector<double> v, double p) {
  if (v.empty()) return 0.0;
  std::sort(v.begin(), v.end());
  return v[std::min(v.size() - 1, static_cast<size_t>(p * (v.size() - 1) + 0.5))];
}

}  // namespace

int main(int argc, char** argv) {
  std::string case_path = CCR_TEST_DATA_DIR "/paper-supportive.json";
  long long samples = 5000;
  long long check_every = 1;
  std::string vary;
  for (int i = 1; i < argc; ++i) {
    const std::string arg = argv[i];
    auto value = [&]() -> std::string {
      if (i + 1 >= argc) {
        std::fprintf(stderr, "%s needs a value\n", arg.c_str());
        std::exit(2);
      }
      return argv[++i];
    };
    if (arg == "--samples")
      samples = std::atoll(value().c_str());
    else if (arg == "--check-every")
      check_every = std::max(1LL, std::atoll(value().c_str()));
    else if (arg == "--vary")
      vary = value();
    else if (!arg.empty() && arg[0] != '-')
      case_path = arg;
    else {
      std::fprintf(stderr, "usage: %s [CASE.json] [--samples N] [--vary LIST] [--check-every K]\n", argv[0]);
      return 2;
    }
  }
  const ccr::CaseSpec spec = ccr::loadCaseFile(case_path);
  const ccr::System system = ccr::System::build(spec);
  ccr::ReachableSetOptions wo;
  wo.samples = samples;
  if (!vary.empty()) wo.vary = ccr::parseActuationList(system, vary, "--vary");
  const ccr::ActuationGrid grid = ccr::makeGrid(system, wo.vary, wo.samples);
  int status = 0;
  for (ccr::ReachableSetAnswer mode :
       {ccr::ReachableSetAnswer::kCold, ccr::ReachableSetAnswer::kFollowPath}) {
    wo.answer = mode;
    ccr::Workspace ws(system);
    const ccr::ReachableSetResult w = ccr::sampleReachableSet(system, spec.solver, wo, ws);
    double worst_residual = 0.0;
    for (const ccr::UnansweredSample& u : w.unanswered)
      worst_residual = std::max(worst_residual, u.residual_position_mm);
    // Each checked tip against a cold solve in a workspace of its own.
    long long checked = 0, elsewhere = 0, far = 0, cold_failed = 0;
    double worst_mm = 0.0;
    for (size_t i = 0; i < w.tips_mm.size(); i += static_cast<size_t>(check_every)) {
      ccr::Workspace own(system);
      const std::vector<ccr::Actuation> q = grid.actuationAt(system, w.tip_path_positions[i]);
      ++checked;
      if (!ccr::solve(system, q, spec.solver, own).converged) {
        ++cold_failed;
        continue;
      }
      const double d = (ccr::tipPose(system, own, wo.tip_robot).position_mm - w.tips_mm[i]).norm();
      worst_mm = std::max(worst_mm, d);
      elsewhere += d > kSameMm;
      far += d > 1.0;  // another equilibrium, not the solver's tolerance
    }
    std::printf(
        "{\"answer\": \"%s\", \"samples\": %lld, \"converged\": %lld, \"unanswered\": %zu, "
        "\"worst_unanswered_residual_mm\": %.4g, \"flagged\": %lld, \"cold_solves\": %lld, "
        "\"time_s\": %.3f, \"samples_per_s\": %.1f, \"checked_against_cold\": %lld, "
        "\"elsewhere_than_cold\": %lld, \"more_than_1mm\": %lld, \"cold_check_failed\": %lld, "
        "\"worst_mm\": %.3g}\n",
        ccr::reachableSetAnswerName(mode), w.samples, w.converged, w.unanswered.size(), worst_residual,
        w.flagged, w.cold_solves, w.time_s, w.samples / std::max(w.time_s, 1e-9), checked, elsewhere, far,
        cold_failed, worst_mm);
    std::fflush(stdout);
    if (mode == ccr::ReachableSetAnswer::kCold && elsewhere > 0) status = 1;  // the promise broken
  }
  // Where the cold mode's time goes: each sample's cold solve timed alone.
  ccr::Workspace ws(system);
  std::vector<double> us, unanswered_us;
  std::vector<ccr::Actuation> q;
  const std::vector<long long> positions = ccr::pathPositions(grid, samples);
  for (long long k = 0; k < samples; ++k) {
    grid.actuationAt(system, positions[k], q);
    const auto t0 = std::chrono::steady_clock::now();
    const ccr::SolveSummary s = ccr::solve(system, q, spec.solver, ws);
    const double t = std::chrono::duration<double, std::micro>(std::chrono::steady_clock::now() - t0).count();
    (s.converged ? us : unanswered_us).push_back(t);
  }
  std::vector<double> all = us;
  all.insert(all.end(), unanswered_us.begin(), unanswered_us.end());
  std::sort(all.begin(), all.end());
  double total = 0.0, slowest = 0.0;
  for (size_t i = 0; i < all.size(); ++i) {
    total += all[i];
    if (i >= all.size() - std::max<size_t>(1, all.size() / 100)) slowest += all[i];
  }
  double unanswered_total = 0.0;
  for (double t : unanswered_us) unanswered_total += t;
  std::printf(
      "{\"cold_solve_us\": {\"median\": %.1f, \"p90\": %.1f, \"p99\": %.1f, \"worst\": %.1f, \"mean\": "
      "%.1f}, "
      "\"slowest_1pct_share\": %.3f, \"unanswered_share\": %.3f}\n",
      percentile(all, 0.5), percentile(all, 0.9), percentile(all, 0.99), all.empty() ? 0.0 : all.back(),
      total / std::max<size_t>(1, all.size()), slowest / std::max(total, 1e-9),
      unanswered_total / std::max(total, 1e-9));
  return status;
}
