// Which equilibrium does a cold solve end on? The study behind docs/model.md: seeded
// random systems (study_draws.hpp: the paper pair, AXIAL_REVOLUTE pairs with
// offsets and rotated joint frames, WELD at an interior point, three robots,
// co-manipulation under a load), each solved cold by ccr (the default
// assembly path and its fallbacks) and by a reference, counted by outcome.
//
//   build/tests/ccr_path_study [--kind K|all] [--draws N] [--seed S]
//                              [--against world|fine-path] [--list] [--draw D]
//
// --against world (default): the independent world-frame solver of
// tests/reference (its own formulation and integrator, 20 equal path steps
// along the swing split). --against fine-path: ccr's own assembly path in
// 512 equal steps on the full grid with a tight corrector (the
// first study of the paper pair). One JSON line per kind. --list prints
// every draw where ccr did not converge or did not end where the reference
// ends, by index, for a test to rebuild with study::drawCase. --draw D:
// that draw alone in detail (ccr's default and 512-step paths, the reference
// with 20 to 640 steps: tips, energies, where det J changed sign).
//
// The counts: both converged on the same equilibrium (operative tip within
// kSameMm; where the 20-step reference disagrees, or fails where ccr's answer
// is unflagged, it is run again with 160 and 640 steps, and agreement of both
// counts as the same equilibrium, "same_refined"), elsewhere flagged / unflagged (the case that
// must not happen),
// ccr failed where the reference converged (must not happen either), the
// reference failed and ccr converged (flagged or not), both failed; and how
// ccr's answers were reached (SolveSummary::path_outcome).
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

#include "ccr/solver.hpp"
#include "ccr/system.hpp"
#include "reference/reference_path.hpp"
#include "reference/world_frame_solver.hpp"
#include "study/study_draws.hpp"

namespace {

using ccr::study::DrawKind;

/// Two answers are the same equilibrium when the operative tips agree to
/// this: far above the discretisation error of max_step_mm (~2e-4 mm on the
/// public revolute case) and the reference's tolerance, far below the
/// distance between equilibria of these systems (millimetres and more).
constexpr double kSameMm = 1e-2;

struct Counts {
  int draws = 0;
  int same = 0;
  int same_flagged = 0;
  int same_refined = 0;  ///< of `same`: only once the reference took 160 and 640 steps
  int elsewhere_flagged = 0;
  int elsewhere_unflagged = 0;
  int ccr_failed = 0;  ///< the reference converged, ccr did not
  int only_ccr_flagged = 0;
  int only_ccr_unflagged = 0;
  int both_failed = 0;
  int outcome[4] = {0, 0, 0, 0};  ///< ccr's converged answers by path_outcome
  double ccr_time_us = 0.0;
  double ccr_worst_us = 0.0;
  double reference_time_s = 0.0;
};

void printActuation(const ccr::CaseSpec& spec) {
  for (const ccr::RobotSpec& r : spec.robots)
    std::printf(" {%.17g, %.17g, %.17g}", r.actuation.insertion_mm, r.actuation.rotation_rad,
                r.actuation.curvature_per_mm);
}

/// Where the 20-step reference and ccr disagree: does the reference with
/// 8 and 32 times finer equal steps (160, 640) end where ccr does? Both
/// must, so that a path that changes its mind with the step does not count.
bool refinedReferenceAgrees(const ccr::CaseSpec& spec, const ccr::Vec3& ccr_tip_mm) {
  for (int steps : {160, 640}) {
    ccr::reference::ReferenceOptions ro;
    ro.path_steps = steps;
    const ccr::reference::ReferenceResult r = ccr::reference::solveReference(spec, ro);
    if (!r.converged || (r.tip_position_mm[0] - ccr_tip_mm).norm() >= kSameMm) return false;
  }
  return true;
}

Counts runKind(DrawKind kind, unsigned seed, int draws, bool against_world, bool list) {
  Counts n;
  for (int k = 0; k < draws; ++k) {
    const ccr::CaseSpec spec = ccr::study::drawCase(kind, seed, k);
    const ccr::System system = ccr::System::build(spec);
    ccr::Workspace ws(system);
    const std::vector<ccr::Actuation> q = system.nominalActuation();
    ++n.draws;
    bool reference_converged = false;
    ccr::Vec3 expected = ccr::Vec3::Zero();
    const auto reference_start = std::chrono::steady_clock::now();
    if (against_world) {
      const ccr::reference::ReferenceResult ref = ccr::reference::solveReference(spec);
      reference_converged = ref.converged;
      if (ref.converged) expected = ref.tip_position_mm[0];
    } else {
      const ccr::SolveSummary ref = ccr::solve(system, q, ccr::referencePathOptions(spec.solver), ws);
      reference_converged = ref.converged;
      expected = ccr::tipPose(system, ws, 0).position_mm;
    }
    n.reference_time_s +=
        std::chrono::duration<double>(std::chrono::steady_clock::now() - reference_start).count();
    const ccr::SolveSummary s = ccr::solve(system, q, spec.solver, ws);
    const ccr::Vec3 got = ccr::tipPose(system, ws, 0).position_mm;
    n.ccr_time_us += s.solve_time_us;
    n.ccr_worst_us = std::max(n.ccr_worst_us, s.solve_time_us);
    if (s.converged) ++n.outcome[static_cast<int>(s.path_outcome)];
    const char* note = nullptr;
    if (!reference_converged && s.converged && !s.branch_ambiguous && against_world &&
        refinedReferenceAgrees(spec, got)) {
      // The 20-step reference failed at a fold finer steps pass, to ccr's
      // unflagged answer (flagged answers are not re-checked: too many to
      // afford 40 reference paths each, and flagged already).
      ++n.same;
      ++n.same_refined;
      if (s.branch_ambiguous) ++n.same_flagged;
      note = "same after refining the reference";
    } else if (!reference_converged) {
      if (!s.converged)
        ++n.both_failed;
      else if (s.branch_ambiguous)
        ++n.only_ccr_flagged;
      else
        ++n.only_ccr_unflagged;
      note = !s.converged
                 ? "both failed"
                 : (s.branch_ambiguous ? "reference failed, ccr flagged" : "reference failed, ccr ok");
    } else if (!s.converged) {
      ++n.ccr_failed;
      note = "CCR FAILED";
    } else if ((got - expected).norm() < kSameMm) {
      ++n.same;
      if (s.branch_ambiguous) ++n.same_flagged;
    } else if (against_world && refinedReferenceAgrees(spec, got)) {
      // The 20-step reference stepped over a fold that finer equal steps
      // resolve; they end where ccr does (README: which side is right).
      ++n.same;
      ++n.same_refined;
      if (s.branch_ambiguous) ++n.same_flagged;
      note = "same after refining the reference";
    } else if (s.branch_ambiguous) {
      ++n.elsewhere_flagged;
      note = "elsewhere, flagged";
    } else {
      ++n.elsewhere_unflagged;
      note = "ELSEWHERE, UNFLAGGED";
    }
    if (list && note) {
      std::printf("%s draw %d: %s (%.4g mm):", ccr::study::drawKindName(kind), k, note,
                  reference_converged ? (got - expected).norm() : -1.0);
      printActuation(spec);
      std::printf("\n  ccr: %s\n", s.briefReport().c_str());
    }
  }
  return n;
}

/// One draw in detail, to decide which side of a disagreement is right: ccr
/// (the default path, and its own 512-step path), and the reference with
/// 20 to 640 equal steps, each with its tip, energy and residual, and where
/// the reference saw det J change sign.
void diagnose(DrawKind kind, unsigned seed, int k) {
  const ccr::CaseSpec spec = ccr::study::drawCase(kind, seed, k);
  const ccr::System system = ccr::System::build(spec);
  ccr::Workspace ws(system);
  const std::vector<ccr::Actuation> q = system.nominalActuation();
  std::printf("%s draw %d:", ccr::study::drawKindName(kind), k);
  printActuation(spec);
  std::printf("\n");
  for (int fine = 0; fine < 2; ++fine) {
    const ccr::SolveOptions o = fine ? ccr::referencePathOptions(spec.solver) : spec.solver;
    const ccr::SolveSummary s = ccr::solve(system, q, o, ws);
    const ccr::Vec3 tip = ccr::tipPose(system, ws, 0).position_mm;
    const ccr::Solution full = ccr::extractSolution(system, q, o, ws, 0);
    std::printf("  ccr %-14s tip (%.4f, %.4f, %.4f) mm, energy %.6g N mm, %s, %s, %d path steps%s%s\n",
                fine ? "512 steps" : "default", tip.x(), tip.y(), tip.z(), full.summary.elastic_energy_nmm,
                s.converged ? "converged" : "NOT converged", ccr::pathOutcomeName(s.path_outcome),
                s.continuation_steps, s.branch_ambiguous ? ", branch ambiguous" : "",
                s.branch_ambiguous ? (" at t = " + std::to_string(s.ambiguous_at_t)).c_str() : "");
  }
  for (int steps : {20, 40, 80, 160, 320, 640}) {
    ccr::reference::ReferenceOptions ro;
    ro.path_steps = steps;
    const ccr::reference::ReferenceResult r = ccr::reference::solveReference(spec, ro);
    std::printf("  reference %3d steps: ", steps);
    if (!r.converged) {
      std::printf("NOT converged (residual %.3g)\n", r.max_residual);
      continue;
    }
    const ccr::Vec3& tip = r.tip_position_mm[0];
    std::printf("tip (%.4f, %.4f, %.4f) mm, energy %.6g N mm, residual %.2g, det J sign changes at t =",
                tip.x(), tip.y(), tip.z(), r.elastic_energy_nmm, r.max_residual);
    for (double t : r.jacobian_sign_change_t) std::printf(" %.4f", t);
    std::printf("\n");
  }
}

}  // namespace

int main(int argc, char** argv) {
  int draws = 3000;
  int only_draw = -1;
  unsigned seed = 7;
  bool list = false, against_world = true;
  std::vector<DrawKind> kinds;
  const DrawKind all[] = {DrawKind::kPaperWeld, DrawKind::kRevolute, DrawKind::kWeldInterior,
                          DrawKind::kThreeRobots, DrawKind::kComanipulation};
  auto usage = [&]() {
    std::fprintf(stderr,
                 "usage: %s [--kind paper-weld|revolute|weld-interior|three-robots|comanipulation|all] "
                 "[--draws N] [--seed S] [--against world|fine-path] [--list] [--draw D]\n",
                 argv[0]);
    return 2;
  };
  for (int i = 1; i < argc; ++i) {
    if (!std::strcmp(argv[i], "--draws") && i + 1 < argc) {
      draws = std::atoi(argv[++i]);
    } else if (!std::strcmp(argv[i], "--seed") && i + 1 < argc) {
      seed = static_cast<unsigned>(std::strtoul(argv[++i], nullptr, 10));
    } else if (!std::strcmp(argv[i], "--draw") && i + 1 < argc) {
      only_draw = std::atoi(argv[++i]);
    } else if (!std::strcmp(argv[i], "--list")) {
      list = true;
    } else if (!std::strcmp(argv[i], "--against") && i + 1 < argc) {
      const std::string v = argv[++i];
      if (v != "world" && v != "fine-path") return usage();
      against_world = v == "world";
    } else if (!std::strcmp(argv[i], "--kind") && i + 1 < argc) {
      const std::string v = argv[++i];
      bool found = false;
      for (DrawKind k : all)
        if (v == "all" || v == ccr::study::drawKindName(k)) {
          kinds.push_back(k);
          found = true;
        }
      if (!found) return usage();
    } else {
      return usage();
    }
  }
  if (draws <= 0) {
    std::fprintf(stderr, "--draws: must be positive\n");
    return 2;
  }
  if (kinds.empty()) kinds.assign(std::begin(all), std::end(all));
  if (only_draw >= 0) {
    for (DrawKind kind : kinds) diagnose(kind, seed, only_draw);
    return 0;
  }

  int bad = 0;
  for (DrawKind kind : kinds) {
    const Counts n = runKind(kind, seed, draws, against_world, list);
    bad += n.ccr_failed + n.elsewhere_unflagged;
    std::printf(
        "{\"kind\": \"%s\", \"against\": \"%s\", \"seed\": %u, \"draws\": %d, \"same\": %d, "
        "\"same_flagged\": %d, \"same_refined\": %d, "
        "\"elsewhere_flagged\": %d, \"elsewhere_unflagged\": %d, \"ccr_failed\": %d, \"reference_failed\": "
        "%d, "
        "\"only_ccr_flagged\": %d, \"only_ccr_unflagged\": %d, \"both_failed\": %d, "
        "\"regular\": %d, \"fold_followed\": %d, \"alternate_path\": %d, \"restart\": %d, "
        "\"ccr_mean_us\": %.1f, \"ccr_worst_us\": %.1f, \"reference_s\": %.1f}\n",
        ccr::study::drawKindName(kind), against_world ? "world" : "fine-path", seed, n.draws, n.same,
        n.same_flagged, n.same_refined, n.elsewhere_flagged, n.elsewhere_unflagged, n.ccr_failed,
        n.only_ccr_flagged + n.only_ccr_unflagged + n.both_failed, n.only_ccr_flagged, n.only_ccr_unflagged,
        n.both_failed, n.outcome[0], n.outcome[1], n.outcome[2], n.outcome[3], n.ccr_time_us / n.draws,
        n.ccr_worst_us, n.reference_time_s);
    std::fflush(stdout);
  }
  // Nonzero when ccr failed where the reference converged, or ended
  // elsewhere unflagged: what the short ctest run checks.
  return bad == 0 ? 0 : 1;
}
