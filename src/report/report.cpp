// `ccr report`: the paper's Fig. 3, 4, 5 and Table II from scratch (see
// report.hpp). Everything here is built from the public model API: solve,
// the workspace and dexterity sampling, and ccr's SVG writer.
#include "ccr/report.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <sstream>
#include <stdexcept>

#include "ccr/catheters.hpp"
#include "ccr/ik.hpp"
#include "ccr/reachable_set.hpp"
#include "ccr/solver.hpp"
#include "ccr/svg.hpp"
#include "ccr/system.hpp"

namespace ccr {
namespace {

std::string fmt(const char* format, double v) {
  char text[64];
  std::snprintf(text, sizeof text, format, v);
  return text;
}

void writeFile(const std::string& path, const std::string& text) {
  std::ofstream file(path, std::ios::binary);
  file << text;
  file.close();
  if (!file) throw std::runtime_error("cannot write " + path);
}

double median(std::vector<double> v) {
  if (v.empty()) return NAN;
  std::sort(v.begin(), v.end());
  const size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

/// One initial guess of the coupling wrench (paper Fig. 3, Table II) in SND
/// units (forces in EI/L^2, moments in EI/L) along a direction, in the local
/// frame of the coupling's point b; the same physical guess for both
/// formulations.
struct Guess {
  double magnitude_snd;
  Vec3 force_direction;
  double moment_sign;
};

struct ConvergenceRun {
  std::vector<double> residual;  // dimensionless residual after k iterations, k = 0..
  SolveSummary summary;          // the uncapped solve
  double time_ms = NAN;
  Vec3 tip_mm = Vec3::Constant(NAN);
  bool assembled = false;  // ended on the assembly path's equilibrium
};

ConvergenceRun convergence(const System& system, const std::vector<Actuation>& q, SolveOptions options,
                           const std::vector<InitialWrench>& guess, int max_k, int repeats,
                           const Vec3& assembled_tip) {
  ConvergenceRun run;
  Workspace ws(system);
  options.initial_wrench = guess;
  // The residual after exactly k iterations: the same deterministic LM stopped at k.
  for (int k = 0; k <= max_k; ++k) {
    SolveOptions capped = options;
    capped.max_iterations = k;
    const SolveSummary s = solve(system, q, capped, ws);
    run.residual.push_back(s.residual_dimensionless);
    if (s.converged || (k > 0 && s.iterations < k)) break;  // converged or stopped by itself
  }
  std::vector<double> times;
  for (int r = 0; r < repeats; ++r) {
    const auto t0 = std::chrono::steady_clock::now();
    run.summary = solve(system, q, options, ws);
    times.push_back(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
  }
  run.time_ms = median(times);
  const Solution solution = extractSolution(system, q, options, ws, 0);
  run.tip_mm = solution.robots.front().tip.position_mm;
  run.assembled = run.summary.converged && (run.tip_mm - assembled_tip).norm() < 1e-3;
  return run;
}

svg::Points2 project(const SectionPlane& plane, const std::vector<Vec3>& points, bool across) {
  svg::Points2 xy;
  xy.reserve(points.size());
  const Vec3 n = plane.normal();
  for (const Vec3& p : points) {
    const Vec3 d = p - plane.origin;
    xy.emplace_back(plane.u.dot(d), across ? n.dot(d) : plane.v.dot(d));
  }
  return xy;
}

std::string axisName(const Vec3& axis, const std::string& fallback) {
  static const char* const kNames[3] = {"x", "y", "z"};
  for (int i = 0; i < 3; ++i)
    if (std::abs(std::abs(axis[i]) - 1.0) < 1e-9)
      return std::string(axis[i] < 0 ? "-" : "") + kNames[i] + " (mm)";
  return fallback + " (mm)";
}

std::vector<ActuationRef> refs(const System& system,
                               const std::vector<std::pair<int, ActuationInput>>& list) {
  std::vector<ActuationRef> out;
  for (const auto& [robot, input] : list)
    if (robot < static_cast<int>(system.robots().size())) out.push_back({robot, input});
  return out;
}

std::string rangeText(const Range& r, const char* format) {
  return "[" + fmt(format, r.lo) + ", " + fmt(format, r.hi) + "]";
}

}  // namespace

CaseSpec paperCase() {
  CaseSpec spec;
  spec.robots = {steeroCathT("operative", Vec3(0, 0, 0), {100.0, 0.0, 0.02}),
                 steeroCathT("supportive", Vec3(40, 0, 0), {40.0, 0.0, -0.02})};
  CouplingSpec weld;
  weld.kind = CouplingKind::kWeld;
  weld.a.robot = "operative";
  weld.a.segment_end = "proximal";
  weld.b.robot = "supportive";
  weld.b.segment_end = "tip";
  weld.offset_mm = Vec3(2.4, 0, 0);
  spec.couplings = {weld};
  return spec;
}

CaseSpec withReportLimits(CaseSpec spec) {
  // Around the paper's planar study: the operative 60-140 mm in, the
  // supportive 20-80 mm in (the weld stays reachable), knobs over their
  // default +-pi/L (a half turn of the steerable segment).
  const Range insertion[2] = {{60.0, 140.0}, {20.0, 80.0}};
  for (size_t i = 0; i < spec.robots.size() && i < 2; ++i) {
    ActuationLimitsSpec& limits = spec.robots[i].limits;
    const double first = spec.robots[i].segments.front().length_mm;
    if (!limits.insertion_mm && insertion[i].hi <= first) limits.insertion_mm = insertion[i];
  }
  return spec;
}

namespace {

/// The report's output directory and the files written to it, in order.
class ReportFiles {
 public:
  ReportFiles(const std::string& out_dir, ReportResult& result) : out_dir_(out_dir), result_(result) {}
  void write(const std::string& name, const std::string& text) {
    const std::string path = (out_dir_.empty() ? std::string(".") : out_dir_) + "/" + name;
    writeFile(path, text);
    result_.files.push_back(path);
  }

 private:
  const std::string& out_dir_;
  ReportResult& result_;
};

/// The README's opening: what the report was made from and with which integrator.
std::string readmeHeader(const System& system, const SolveOptions& base_options) {
  std::ostringstream readme;
  readme << "# ccr report\n\nRegenerated by `ccr report` from the case's " << system.robots().size()
         << " robots (" << system.robots()[0].name << " first). Integrator "
         << (base_options.integrator == Integrator::kMagnus ? "Magnus/RK4"
             : base_options.integrator == Integrator::kRk4  ? "RK4"
                                                            : "Euler")
         << ", max step " << fmt("%g", base_options.max_step_mm) << " mm, tolerance "
         << fmt("%g", base_options.tolerance) << ".\n\n";
  return readme.str();
}

/// Fig. 3 and Table II: the cold solve along the assembly path and both
/// formulations' runs from the six guesses.
struct ConvergenceStudy {
  SolveSummary cold;
  Vec3 assembled_tip;
  double force_unit_n = NAN, moment_unit_nmm = NAN;  // one SND unit of force and moment
  std::vector<Guess> guesses;
  std::vector<ConvergenceRun> runs[2];  // [0] unscaled, [1] SND

  std::string guessLabel(size_t g) const {
    const Guess& guess = guesses[g];
    const Vec3 f = guess.magnitude_snd * force_unit_n * guess.force_direction;
    return std::to_string(g + 1) + ": " + fmt("%g", guess.magnitude_snd) + " SND units, N = (" +
           fmt("%.3g", f.x()) + ", " + fmt("%.3g", f.y()) + ", " + fmt("%.3g", f.z()) +
           ") N, M_2 = " + fmt("%.3g", guess.moment_sign * guess.magnitude_snd * moment_unit_nmm) + " N mm";
  }
};

ConvergenceStudy convergenceStudy(const System& system, const std::vector<Actuation>& q,
                                  const SolveOptions& base_options, const ReportOptions& options,
                                  Workspace& ws) {
  ConvergenceStudy study;
  study.cold = solve(system, q, base_options, ws);
  const Solution assembled = extractSolution(system, q, base_options, ws, 0);
  study.assembled_tip = assembled.robots.front().tip.position_mm;
  // Six guesses as in the model tests' convergence study: 0.1 SND units
  // (near, cases 1-3) and 1 SND unit (far, cases 4-6; the solution itself is
  // a few units), in six directions of the bending plane.
  const double L = system.sndLengthScale_mm(q), EI = system.sndRigidityScale_nmm2();
  study.force_unit_n = EI / (L * L), study.moment_unit_nmm = EI / L;
  study.guesses = {
      {0.1, Vec3(0.6, 0, -0.8), 1.0},  {0.1, Vec3(-0.8, 0, -0.6), -1.0}, {0.1, Vec3(0.6, 0, 0.8), 1.0},
      {1.0, Vec3(-0.6, 0, -0.8), 1.0}, {1.0, Vec3(0.8, 0, -0.6), -1.0},  {1.0, Vec3(-0.8, 0, 0.6), 1.0},
  };
  for (int f = 0; f < 2; ++f) {
    SolveOptions o = base_options;
    o.formulation = f == 0 ? Formulation::kUnscaled : Formulation::kSnd;
    for (const Guess& g : study.guesses) {
      // Every coupling gets the same guess.
      std::vector<InitialWrench> w(system.couplings().size());
      for (InitialWrench& c : w) {
        c.force_n = g.magnitude_snd * study.force_unit_n * g.force_direction;
        c.moment_nmm = Vec3(0.0, g.moment_sign * g.magnitude_snd * study.moment_unit_nmm, 0.0);
      }
      study.runs[f].push_back(convergence(system, q, o, w, options.convergence_iterations,
                                          options.timing_repeats, study.assembled_tip));
    }
  }
  return study;
}

/// Fig. 3: the residual against the iteration, one plot per formulation.
std::string convergenceFigure(const ConvergenceStudy& study, const SolveOptions& base_options,
                              const ReportOptions& options) {
  std::vector<svg::Plot> plots;
  for (int f = 0; f < 2; ++f) {
    svg::Plot plot(f == 0 ? "(a) unscaled (the paper's initial algorithm)" : "(b) SND", "LM iteration",
                   "residual (dimensionless, SND units)");
    plot.logY();
    for (size_t g = 0; g < study.guesses.size(); ++g) {
      svg::Points2 xy;
      for (size_t k = 0; k < study.runs[f][g].residual.size(); ++k)
        xy.emplace_back(static_cast<double>(k), std::max(study.runs[f][g].residual[k], 1e-16));
      plot.line(study.guessLabel(g), xy, {svg::paletteColour(static_cast<int>(g)), 1.8, 1.5, false, 1.0});
    }
    svg::Points2 bar = {{0.0, base_options.tolerance},
                        {static_cast<double>(options.convergence_iterations), base_options.tolerance}};
    plot.line("tolerance", bar, {"#000000", 1.0, 1.0, true, 0.7});
    plots.push_back(std::move(plot));
  }
  return svg::figure(plots, 2, 640, 480, "Fig. 3: convergence from six initial guesses");
}

/// How one run ended, as Table II states it.
std::string outcomeText(const ConvergenceRun& r) {
  return !r.summary.converged ? std::string("not converged (") + terminationName(r.summary.termination) + ")"
         : r.assembled        ? "assembled equilibrium"
                              : "another equilibrium, tip (" + fmt("%.1f", r.tip_mm.x()) + ", " +
                             fmt("%.1f", r.tip_mm.y()) + ", " + fmt("%.1f", r.tip_mm.z()) + ") mm";
}

/// Table II (markdown): both formulations' iterations, sweeps, time and
/// outcome per guess, then the cold solve.
std::string convergenceTable(const ConvergenceStudy& study) {
  std::ostringstream t;
  t << "| case | initial guess (coupling wrench, frame of point b) | unscaled: iterations | sweeps | time "
       "(ms) "
       "| result | SND: iterations | sweeps | time (ms) | result |\n"
    << "|---|---|---|---|---|---|---|---|---|---|\n";
  for (size_t g = 0; g < study.guesses.size(); ++g) {
    t << "| " << g + 1 << " | " << study.guessLabel(g).substr(3) << " |";
    for (int f = 0; f < 2; ++f) {
      const ConvergenceRun& r = study.runs[f][g];
      t << " " << r.summary.iterations << " | " << r.summary.sweeps << " | " << fmt("%.3f", r.time_ms)
        << " | " << outcomeText(r) << " |";
    }
    t << "\n";
  }
  const Vec3& tip = study.assembled_tip;
  t << "\nCold solve along the assembly path (no initial guess, docs/model.md): " << study.cold.iterations
    << " iterations, " << study.cold.sweeps << " sweeps, " << study.cold.continuation_steps
    << " continuation steps; operative tip (" << fmt("%.3f", tip.x()) << ", " << fmt("%.3f", tip.y()) << ", "
    << fmt("%.3f", tip.z()) << ") mm.\n";
  return t.str();
}

/// Fig. 4 and 5(a): the workspaces of the first robot alone and of the CCR,
/// and the single catheter's case, which Fig. 5(b) reuses.
struct WorkspaceStudy {
  SectionPlane plane;
  CaseSpec single_spec;
  System single;
  ReachableSetOptions options;  // the single catheter's; its samples are the README's
  ReachableSetResult single_w, ccr_w;
};

WorkspaceStudy workspaceStudy(const CaseSpec& spec, const System& system, const SolveOptions& base_options,
                              const ReportOptions& options, Workspace& ws) {
  const CaseSpec single_spec = singleRobotCase(spec, system.robots()[0].name);
  WorkspaceStudy study{midPlane(system), single_spec, System::build(single_spec), {}, {}, {}};
  const System& single = study.single;
  ReachableSetOptions& wo = study.options;
  wo.samples = options.workspace_samples;
  // One catheter: insertion x rotation x knob; the CCR (paper Sec. IV-B):
  // the operative's insertion and knob and the supportive's insertion.
  wo.vary = refs(
      single,
      {{0, ActuationInput::kInsertion}, {0, ActuationInput::kRotation}, {0, ActuationInput::kCurvature}});
  Workspace single_ws(single);
  study.single_w = sampleReachableSet(single, single_spec.solver, wo, single_ws);
  ReachableSetOptions co = wo;
  co.vary = refs(
      system,
      {{0, ActuationInput::kInsertion}, {0, ActuationInput::kCurvature}, {1, ActuationInput::kInsertion}});
  study.ccr_w = sampleReachableSet(system, base_options, co, ws);
  return study;
}

/// Fig. 4: side and top views of both workspaces, with the entry points.
std::string workspaceFigure(const WorkspaceStudy& study, const System& system) {
  const SectionPlane& plane = study.plane;
  const std::string u = axisName(plane.u, "lateral u"), v = axisName(plane.v, "insertion v"),
                    n = axisName(plane.normal(), "normal n");
  std::vector<svg::Plot> plots;
  const ReachableSetResult* sets[2] = {&study.single_w, &study.ccr_w};
  const char* names[2] = {"(a) single catheter", "(b) CCR"};
  for (int s = 0; s < 2; ++s)
    for (int view = 0; view < 2; ++view) {
      svg::Plot plot(std::string(names[s]) + (view == 0 ? ", side view" : ", top view"), u,
                     view == 0 ? v : n);
      plot.equalAspect().points("operative tip", project(plane, sets[s]->tips_mm, view == 1),
                                {svg::paletteColour(s), 1.5, 1.2, false, 0.5});
      svg::Points2 bases;
      for (const Robot& r : (s == 0 ? study.single : system).robots())
        bases.push_back(project(plane, {r.base.p}, view == 1)[0]);
      plot.points("entry points", bases, {"#000000", 1.5, 4.0, false, 1.0});
      plots.push_back(std::move(plot));
    }
  return svg::figure(plots, 2, 560, 520, "Fig. 4: workspaces of the operative tip");
}

/// Fig. 5(a): both workspaces' mid-plane sections in one plot.
std::string sectionFigure(const WorkspaceStudy& study, const System& system) {
  const SectionPlane& plane = study.plane;
  svg::Plot section("Fig. 5(a): mid-plane section of both workspaces", axisName(plane.u, "lateral u"),
                    axisName(plane.v, "insertion v"));
  section.equalAspect()
      .points("single catheter", sectionPoints(plane, study.single_w.tips_mm),
              {svg::paletteColour(0), 1.5, 1.3, false, 0.55})
      .points("CCR", sectionPoints(plane, study.ccr_w.tips_mm),
              {svg::paletteColour(1), 1.5, 1.3, false, 0.55});
  svg::Points2 bases;
  for (const Robot& r : system.robots()) bases.push_back(plane.project(r.base.p));
  section.points("entry points", bases, {"#000000", 1.5, 4.0, false, 1.0});
  return section.render(720, 640);
}

/// The lateral extent of a workspace's section (the README's table).
std::pair<double, double> lateralExtent(const SectionPlane& plane, const ReachableSetResult& w) {
  double lo = INFINITY, hi = -INFINITY;
  for (const auto& p : sectionPoints(plane, w.tips_mm))
    lo = std::min(lo, p.first), hi = std::max(hi, p.first);
  return std::make_pair(lo, hi);
}

/// Fig. 5(b): the CCR's and the single catheter's ways to reach one point.
struct DexterityStudy {
  Vec3 point;
  DexterityResult dex, single_dex;
};

DexterityStudy dexterityStudy(const WorkspaceStudy& workspaces, const System& system,
                              const std::vector<Actuation>& q, const SolveOptions& base_options,
                              const ReportOptions& options, Workspace& ws) {
  const System& single = workspaces.single;
  const SolveOptions& single_options = workspaces.single_spec.solver;
  DexterityStudy study;
  // The point: the single catheter's tip at the nominal actuation, so both
  // structures can reach it; both stay in the bending plane (no rotation).
  Workspace single_solve(single);
  const std::vector<Actuation> single_q = clampToLimits(single, single.nominalActuation());
  solve(single, single_q, single_options, single_solve);
  study.point = extractSolution(single, single_q, single_options, single_solve, 0).robots[0].tip.position_mm;
  DexterityOptions dopt;
  dopt.samples = options.dexterity_samples;
  dopt.vary = refs(system, {{1, ActuationInput::kInsertion}, {1, ActuationInput::kCurvature}});
  dopt.ik.free = refs(system, {{0, ActuationInput::kInsertion}, {0, ActuationInput::kCurvature}});
  study.dex = sampleDexterity(system, q, study.point, base_options, dopt, ws);
  DexterityOptions sopt;
  sopt.samples = 1;
  sopt.ik.free = refs(single, {{0, ActuationInput::kInsertion}, {0, ActuationInput::kCurvature}});
  Workspace single_dex_ws(single);
  study.single_dex = sampleDexterity(single, single_q, study.point, single_options, sopt, single_dex_ws);
  return study;
}

/// Fig. 5(b): the shapes that reach the point, both structures.
std::string dexterityFigure(const DexterityStudy& study, const SectionPlane& plane) {
  svg::Plot plot("Fig. 5(b): tip orientations at one point", axisName(plane.u, "lateral u"),
                 axisName(plane.v, "insertion v"));
  plot.equalAspect();
  const DexterityResult& dex = study.dex;
  for (size_t s = 0; s < dex.shapes.size(); ++s)
    for (size_t r = 0; r < dex.shapes[s].size(); ++r)
      plot.line(
          r == 0 ? "CCR: operative" : (s == 0 ? "CCR: supportive" : ""),
          project(plane, dex.shapes[s][r], false),
          {r == 0 ? svg::paletteColour(1) : "#888888", r == 0 ? 1.6 : 1.0, 1.5, false, r == 0 ? 0.9 : 0.6});
  for (const auto& shape : study.single_dex.shapes)
    plot.line("single catheter", project(plane, shape[0], false),
              {svg::paletteColour(0), 2.0, 1.5, true, 1.0});
  plot.points("target point", {plane.project(study.point)}, {"#000000", 1.5, 4.5, false, 1.0});
  return plot.render(720, 640);
}

/// The README's sections on the figures and the table, with the numbers
/// the figures do not show.
std::string readmeBody(const System& system, const std::string& table_markdown,
                       const WorkspaceStudy& workspaces, const DexterityStudy& dexterity) {
  const ReachableSetResult &single_w = workspaces.single_w, &ccr_w = workspaces.ccr_w;
  const auto single_extent = lateralExtent(workspaces.plane, single_w),
             ccr_extent = lateralExtent(workspaces.plane, ccr_w);
  const Vec3& point = dexterity.point;
  std::ostringstream readme;
  readme
      << "## Fig. 3 and Table II (`fig3_convergence.svg`, `table2.md`)\n\n"
      << "Plain Levenberg-Marquardt from six initial guesses of the coupling wrench (multiples of the "
         "assembled equilibrium's, in the frame of the coupling's point b), both formulations. The residual "
         "after k iterations is that of the same deterministic solve stopped at k (max_iterations = k), in "
         "SND units for both, so the curves compare directly. The paper's own six guesses are not published; "
         "these span near (1-3) to far (4-6).\n\n"
      << table_markdown << "\n"
      << "## Fig. 4 and 5(a) (`fig4_workspaces.svg`, `fig5a_section.svg`)\n\n"
      << "Operative tip positions on a serpentine grid of " << workspaces.options.samples
      << " samples each, every sample the cold solve at its actuation (what `ccr solve` gives there). Single "
         "catheter: insertion x rotation "
         "x knob. CCR: the operative's insertion and knob and the supportive's insertion (paper Sec. IV-B). "
         "Limits: operative insertion "
      << rangeText(actuationLimit(system, {0, ActuationInput::kInsertion}), "%g") << " mm, knob "
      << rangeText(actuationLimit(system, {0, ActuationInput::kCurvature}), "%.4f") << " 1/mm, rotation "
      << rangeText(actuationLimit(system, {0, ActuationInput::kRotation}), "%.3f")
      << " rad; supportive insertion "
      << rangeText(actuationLimit(system, {1, ActuationInput::kInsertion}), "%g") << " mm.\n\n"
      << "| workspace | samples | converged | convex hull volume (mm^3) | lateral extent in the section (mm) "
         "|\n"
      << "|---|---|---|---|---|\n"
      << "| single catheter | " << single_w.samples << " | " << single_w.converged << " | "
      << fmt("%.4g", single_w.hull_volume_mm3) << " | " << fmt("%.1f", single_extent.first) << " to "
      << fmt("%.1f", single_extent.second) << " |\n"
      << "| CCR | " << ccr_w.samples << " | " << ccr_w.converged << " | "
      << fmt("%.4g", ccr_w.hull_volume_mm3) << " | " << fmt("%.1f", ccr_extent.first) << " to "
      << fmt("%.1f", ccr_extent.second) << " |\n\n"
      << "## Fig. 5(b) (`fig5b_dexterity.svg`)\n\n"
      << "Point (" << fmt("%.2f", point.x()) << ", " << fmt("%.2f", point.y()) << ", "
      << fmt("%.2f", point.z())
      << ") mm (the single catheter's tip at the nominal actuation). The CCR sweeps the supportive insertion "
         "and knob over "
      << dexterity.dex.samples
      << " samples while IK on the operative's insertion and knob holds the tip there: "
      << dexterity.dex.converged << " reached it, tip directions within a cone of half-angle "
      << fmt("%.2f", dexterity.dex.cone_half_angle_deg) << " deg. The single catheter reaches it in "
      << dexterity.single_dex.converged << " way (one orientation).\n";
  return readme.str();
}

}  // namespace

// The three studies run in the paper's order on one workspace of the CCR
// (each starts from the state the previous one left, as the figures were
// made), and every file is written as soon as its study is done.
ReportResult writeReport(const CaseSpec& input, const std::string& out_dir, const ReportOptions& options) {
  if (input.robots.size() < 2 || input.couplings.empty())
    throw InvalidInput(
        {"robots", "the report needs a coupled case (two robots or more, one coupling at least)"});
  auto stage = [&](const std::string& name) {
    if (options.progress) options.progress(name);
  };
  const CaseSpec spec = withReportLimits(input);
  const System system = System::build(spec);
  const std::vector<Actuation> q = clampToLimits(system, system.nominalActuation());
  const SolveOptions base_options = [&] {
    SolveOptions o = spec.solver;
    o.initial_wrench.clear();
    return o;
  }();
  ReportResult result;
  ReportFiles files(out_dir, result);
  const std::string header = readmeHeader(system, base_options);

  stage("Fig. 3 / Table II: convergence from six initial guesses");
  Workspace ws(system);
  const ConvergenceStudy convergence = convergenceStudy(system, q, base_options, options, ws);
  files.write("fig3_convergence.svg", convergenceFigure(convergence, base_options, options));
  result.table_markdown = convergenceTable(convergence);
  files.write("table2.md", "# Table II: the SND and the unscaled formulation\n\n" + result.table_markdown);

  stage("Fig. 4 / 5a: workspaces");
  const WorkspaceStudy workspaces = workspaceStudy(spec, system, base_options, options, ws);
  files.write("fig4_workspaces.svg", workspaceFigure(workspaces, system));
  files.write("fig5a_section.svg", sectionFigure(workspaces, system));

  stage("Fig. 5b: dexterity");
  const DexterityStudy dexterity = dexterityStudy(workspaces, system, q, base_options, options, ws);
  files.write("fig5b_dexterity.svg", dexterityFigure(dexterity, workspaces.plane));

  files.write("README.md", header + readmeBody(system, result.table_markdown, workspaces, dexterity));
  return result;
}

}  // namespace ccr
