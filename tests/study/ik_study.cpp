// IK time and reproducibility over the path study's draws:
// a far start, the target the operative tip of the cold solve at
// the draw's actuation, the start with every insertion 15% short and every
// knob 30% low (a far start), default IkOptions (as `ccr ik`).
//
//   build/tests/ccr_ik_study [--kind K] [--draws N] [--seed S] [--draw D]
//
// One JSON line per kind: converged, of those reproduced by a cold solve in
// a fresh workspace (tip on the target), not converged by termination, and
// the IK time (mean, worst, the worst draw).
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

#include "ccr/ik.hpp"
#include "ccr/solver.hpp"
#include "ccr/system.hpp"
#include "study/study_draws.hpp"

int main(int argc, char** argv) {
  using ccr::study::DrawKind;
  int draws = 40, only_draw = -1;
  long long seed_samples = 0;
  unsigned seed = 7;
  std::vector<DrawKind> kinds;
  const DrawKind all[] = {DrawKind::kPaperWeld, DrawKind::kRevolute, DrawKind::kWeldInterior,
                          DrawKind::kThreeRobots, DrawKind::kComanipulation};
  for (int i = 1; i < argc; ++i) {
    if (!std::strcmp(argv[i], "--draws") && i + 1 < argc) {
      draws = std::atoi(argv[++i]);
    } else if (!std::strcmp(argv[i], "--draw") && i + 1 < argc) {
      only_draw = std::atoi(argv[++i]);
    } else if (!std::strcmp(argv[i], "--seeds") && i + 1 < argc) {
      seed_samples = std::atoll(argv[++i]);
    } else if (!std::strcmp(argv[i], "--seed") && i + 1 < argc) {
      seed = static_cast<unsigned>(std::strtoul(argv[++i], nullptr, 10));
    } else if (!std::strcmp(argv[i], "--kind") && i + 1 < argc) {
      const std::string v = argv[++i];
      for (DrawKind k : all)
        if (v == "all" || v == ccr::study::drawKindName(k)) kinds.push_back(k);
      if (kinds.empty()) return 2;
    } else {
      std::fprintf(stderr, "usage: %s [--kind K|all] [--draws N] [--seed S] [--draw D] [--seeds N]\n",
                   argv[0]);
      return 2;
    }
  }
  if (kinds.empty()) kinds = {DrawKind::kPaperWeld, DrawKind::kRevolute};
  int bad = 0;
  for (DrawKind kind : kinds) {
    int converged = 0, reproduced = 0, skipped = 0, ran = 0, worst_draw = -1;
    int by_termination[6] = {0, 0, 0, 0, 0, 0};
    double total_ms = 0.0, worst_ms = 0.0;
    for (int k = only_draw >= 0 ? only_draw : 0; k < (only_draw >= 0 ? only_draw + 1 : draws); ++k) {
      const ccr::CaseSpec spec = ccr::study::drawCase(kind, seed, k);
      const ccr::System system = ccr::System::build(spec);
      ccr::Workspace ws(system);
      const std::vector<ccr::Actuation> q = system.nominalActuation();
      if (!ccr::solve(system, q, spec.solver, ws).converged) {
        ++skipped;  // no target: the cold solve at the draw has no answer
        continue;
      }
      ccr::IkTarget target;
      target.position_mm = ccr::tipPose(system, ws, 0).position_mm;
      const std::vector<ccr::Actuation> start = ccr::study::farIkStart(q);
      ccr::IkOptions ik;
      ik.seed_samples_on_failure = seed_samples;
      ccr::Workspace ik_ws(system);
      const auto t0 = std::chrono::steady_clock::now();
      const ccr::IkSummary s = ccr::solveIk(system, start, target, spec.solver, ik, ik_ws);
      const double ms =
          std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
      total_ms += ms;
      ++ran;
      if (ms > worst_ms) worst_ms = ms, worst_draw = k;
      ++by_termination[static_cast<int>(s.termination)];
      if (only_draw >= 0) std::printf("draw %d: %.1f ms, %s\n", k, ms, s.briefReport().c_str());
      if (!s.converged) continue;
      ++converged;
      ccr::Workspace fresh(system);
      if (ccr::solve(system, s.actuation, spec.solver, fresh).converged &&
          (ccr::tipPose(system, fresh, 0).position_mm - target.position_mm).norm() <=
              ik.position_tolerance_mm * (1.0 + 1e-9))
        ++reproduced;
    }
    bad += converged - reproduced;
    std::printf(
        "{\"kind\": \"%s\", \"seed\": %u, \"draws\": %d, \"no_target\": %d, \"converged\": %d, "
        "\"reproduced\": %d, \"unreachable\": %d, \"max_iterations\": %d, \"start_not_converged\": %d, "
        "\"cancelled\": %d, \"not_reproducible\": %d, \"mean_ms\": %.1f, \"worst_ms\": %.1f, "
        "\"worst_draw\": %d}\n",
        ccr::study::drawKindName(kind), seed, ran + skipped, skipped, converged, reproduced,
        by_termination[1], by_termination[2], by_termination[3], by_termination[4], by_termination[5],
        total_ms / std::max(1, ran), worst_ms, worst_draw);
    std::fflush(stdout);
  }
  return bad == 0 ? 0 : 1;
}
