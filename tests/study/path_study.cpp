// Which equilibrium does a cold solve end on? The README's study: random
// actuations of the paper pair, each solved along the default (adaptive,
// coarse-grid) assembly path and along a reference path of 512 equal steps
// on the full grid with a tight corrector. Draws are counted by outcome: the
// same equilibrium, another one flagged branch_ambiguous, another one
// unflagged (the case that matters), and failures of either path.
//
//   build/tests/ccr_path_study [--draws N] [--seed S] [--list]
//
// Not a test: it takes minutes (the reference path is 512 full-grid
// corrector solves). --list prints every draw that did not end where the
// reference ends, with its actuation, for a test to pin.
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <random>
#include <string>
#include <vector>

#include "ccr/case_io.hpp"
#include "ccr/solver.hpp"
#include "ccr/system.hpp"
#include "reference/reference_path.hpp"

namespace {

struct Counts {
  int draws = 0;
  int reference_failed = 0;
  int same = 0;
  int other_flagged = 0;
  int other_unflagged = 0;
  int default_failed = 0;          ///< the reference converged, the default did not
  int both_failed = 0;             ///< counted in reference_failed too
  int only_default_flagged = 0;    ///< the reference failed, the default converged, flagged
  int only_default_unflagged = 0;  ///< the reference failed, the default converged, unflagged
  int flagged_but_same = 0;        ///< branch_ambiguous, yet the reference's equilibrium
  double default_time_us = 0.0;    ///< summed over draws where the reference converged
};

void printActuation(const std::vector<ccr::Actuation>& q) {
  for (const ccr::Actuation& a : q)
    std::printf(" {%.17g, %.17g, %.17g}", a.insertion_mm, a.rotation_rad, a.curvature_per_mm);
}

}  // namespace

int main(int argc, char** argv) {
  int draws = 3000;
  unsigned seed = 7;
  bool list = false;
  for (int i = 1; i < argc; ++i) {
    if (!std::strcmp(argv[i], "--draws") && i + 1 < argc) {
      draws = std::atoi(argv[++i]);
    } else if (!std::strcmp(argv[i], "--seed") && i + 1 < argc) {
      seed = static_cast<unsigned>(std::strtoul(argv[++i], nullptr, 10));
    } else if (!std::strcmp(argv[i], "--list")) {
      list = true;
    } else {
      std::fprintf(stderr, "usage: %s [--draws N] [--seed S] [--list]\n", argv[0]);
      return 2;
    }
  }
  if (draws <= 0) {
    std::fprintf(stderr, "--draws: must be positive\n");
    return 2;
  }

  const ccr::CaseSpec spec = ccr::loadCaseFile(std::string(CCR_TEST_DATA_DIR) + "/paper-supportive.json");
  const ccr::System system = ccr::System::build(spec);
  const ccr::SolveOptions reference_options = ccr::referencePathOptions(spec.solver);
  ccr::Workspace ws(system);

  // The ranges of the README's study: insertions 60-140 mm (operative) and
  // 20-80 mm (supportive), rotations within 0.5 rad, knob curvatures within
  // 0.035 /mm. The operative robot is the first in the paper case.
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> operative_insertion(60.0, 140.0), support_insertion(20.0, 80.0),
      rotation(-0.5, 0.5), curvature(-0.035, 0.035);
  Counts n;
  for (int k = 0; k < draws; ++k) {
    std::vector<ccr::Actuation> q(2);
    q[0] = {operative_insertion(rng), rotation(rng), curvature(rng)};
    q[1] = {support_insertion(rng), rotation(rng), curvature(rng)};
    ++n.draws;
    const ccr::SolveSummary reference = ccr::solve(system, q, reference_options, ws);
    const ccr::Vec3 expected = ccr::tipPose(system, ws, 0).position_mm;
    const ccr::SolveSummary s = ccr::solve(system, q, spec.solver, ws);
    const ccr::Vec3 got = ccr::tipPose(system, ws, 0).position_mm;
    if (!reference.converged) {
      ++n.reference_failed;
      if (!s.converged)
        ++n.both_failed;
      else if (s.branch_ambiguous)
        ++n.only_default_flagged;
      else
        ++n.only_default_unflagged;
      if (list && s.converged) {
        std::printf("draw %d: the reference failed (%s), the default converged%s:", k,
                    ccr::terminationName(reference.termination), s.branch_ambiguous ? ", flagged" : "");
        printActuation(q);
        std::printf("\n");
      }
      continue;
    }
    n.default_time_us += s.solve_time_us;
    const char* outcome = nullptr;
    if (!s.converged) {
      ++n.default_failed;
      outcome = "default failed";
    } else if ((got - expected).norm() < 1e-4) {
      ++n.same;
      if (s.branch_ambiguous) ++n.flagged_but_same;
    } else if (s.branch_ambiguous) {
      ++n.other_flagged;
      outcome = "elsewhere, flagged";
    } else {
      ++n.other_unflagged;
      outcome = "elsewhere, UNFLAGGED";
    }
    if (list && outcome) {
      std::printf("draw %d: %s (%.4g mm):", k, outcome, (got - expected).norm());
      printActuation(q);
      std::printf("\n  default: %s\n", s.briefReport().c_str());
    }
  }
  const int compared = n.draws - n.reference_failed;
  std::printf(
      "{\"seed\": %u, \"draws\": %d, \"reference_failed\": %d, \"both_failed\": %d, \"compared\": %d, "
      "\"same\": %d, \"same_but_flagged\": %d, \"elsewhere_flagged\": %d, \"elsewhere_unflagged\": %d, "
      "\"default_failed\": %d, \"only_default_converged_flagged\": %d, "
      "\"only_default_converged_unflagged\": %d, \"default_mean_us\": %.1f}\n",
      seed, n.draws, n.reference_failed, n.both_failed, compared, n.same, n.flagged_but_same, n.other_flagged,
      n.other_unflagged, n.default_failed, n.only_default_flagged, n.only_default_unflagged,
      compared > 0 ? n.default_time_us / compared : 0.0);
  return 0;
}
