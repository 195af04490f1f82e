// ccr: the command line of the CCR model (docs/cli.md).
//
//   ccr solve CASE.json [--shape-points N] [--pretty]
//   ccr bench CASE.json [--repeats N]
//   ccr jacobian | ik | workspace | dexterity CASE.json [...]   (analysis)
//   ccr report [CASE.json] --out DIR                      (the paper's figures)
//   ccr calibrate CASE.json --recording REC.jsonl --fit P,... (docs/calibration.md)
//
// Exit status: 0 converged, 3 solved but not converged (the JSON is still
// printed), 2 bad input (one line on stderr naming the field, nothing on
// stdout), 1 an internal error.
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <functional>
#include <iostream>
#include <memory>
#include <optional>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "analysis_json.hpp"
#include "case_template.hpp"
#include "ccr/calibration.hpp"
#include "ccr/case_io.hpp"
#include "ccr/ik.hpp"
#include "ccr/ik_object.hpp"
#include "ccr/jacobian.hpp"
#include "ccr/reachable_set.hpp"
#include "ccr/recording.hpp"
#include "ccr/report.hpp"
#include "ccr/solver.hpp"
#include "ccr/svg.hpp"
#include "ccr/system.hpp"
#include "ccr/validate.hpp"
#include "ccr_record.hpp"
#include "cli_args.hpp"
#include "dds_echo.hpp"
#include "remote.hpp"

namespace {

constexpr int kExitConverged = 0;
constexpr int kExitInternalError = 1;
constexpr int kExitBadInput = 2;
constexpr int kExitNotConverged = 3;

struct CommandUsage {
  const char* name;
  const char* text;            ///< the synopsis and what it does, two-space indented
  const char* exit = nullptr;  ///< its exit statuses when not those of a solve (kExitStatus)
};

// One entry a command: `ccr COMMAND --help` prints its own, `ccr --help` all.
constexpr CommandUsage kCommands[] = {
    {"dds-echo",
     "  dds-echo --dds-domain N --topic shape|error|status [--count K] [--timeout-s T] [--brief]\n"
     "      print the DDS bridge's solved shapes (the result format plus \"sequence\",\n"
     "      timestamps and inputs), model errors or bridge states, one JSON object per\n"
     "      line; exit 4 if fewer than K came within T s (default 10); --brief: shapes as\n"
     "      their sequence, timestamps and convergence only (latency measurements)\n"
     "  dds-echo --dds-domain N --topic tf|tf_static|markers|tip_pose|path [--system S]\n"
     "           [--robot R] [--count K] [--timeout-s T] [--brief]\n"
     "      print the bridge's ROS 2 topics decoded (m, quaternions x y z w): TF, markers,\n"
     "      the first robot's tip pose, robot R's Path; S default \"default\"; --brief:\n"
     "      TF and markers as their count and first stamp only\n",
     "exit status: 0 K messages received, 4 fewer within T s, 2 bad usage, 1 internal error\n"},
    {"record",
     "  record --out REC.jsonl [--case CASE.json] [--dds-domain N] [--robot-ids a,b]\n"
     "         [--sensors ID=ROBOT,...] [--samples N] [--duration-s S]\n"
     "      record the drivers' actuation and the trackers' poses from DDS (no ccrd needed):\n"
     "      one JSON line per tracker sample, every robot's actuation at its time (linear\n"
     "      between the driver's samples), the pose in the tracker's frame; the recording\n"
     "      format ccr calibrate fits (docs/calibration-live.md); default sensor tip on the\n"
     "      first robot; stops after N samples or S seconds; exit 1 if none came\n"},
    {"solve",
     "  solve CASE.json [--shape-points N] [--pretty]\n"
     "      solve the case in-process and print the result JSON; N samples per robot\n"
     "      in each shape (default: the case's shape_points, or 50 when it leaves them\n"
     "      at 0; --shape-points 0: tips only)\n"},
    {"template",
     "  template [--robots N] [--coupling weld|axial-revolute|spherical] [--object]\n"
     "      print a starting case that solves: N catheters (default 2, at most 8) with\n"
     "      the paper's tubes, the others' tips joined to the first one's shaft by\n"
     "      couplings of that kind (default weld), or with --object every tip holding\n"
     "      one object (its first coupling a weld); notes on the fields to change go to\n"
     "      stderr (JSON has no comments); every field: docs/case-format.md\n",
     "exit status: 0 printed, 2 bad usage, 1 internal error\n"},
    {"bench",
     "  bench CASE.json [--repeats N]\n"
     "      time cold solves (the assembly path), warm solves (from the equilibrium with\n"
     "      every insertion 1 mm shorter) and a forward-difference tip Jacobian, on one\n"
     "      thread after a warm-up; N timed runs of each (default 30)\n"},
    {"jacobian",
     "  jacobian CASE.json [--tip ROBOT]\n"
     "      the exact 6 x N Jacobian of a tip pose (px py pz mm, rx ry rz world rotation\n"
     "      vector rad) with respect to every actuation, and its 6 x 6 compliance to a\n"
     "      world force (N) and moment (N mm) on that tip; default tip: the first robot\n"},
    {"ik",
     "  ik CASE.json --target-position-mm X,Y,Z [--target-orientation-wxyz W,X,Y,Z]\n"
     "         [--free ROBOT.INPUT,...] [--tip ROBOT] [--tolerance-mm T] [--restarts N]\n"
     "         [--time-limit-ms T] [--target-object NAME]\n"
     "      the actuation within the limits that puts the tip on the target, from the\n"
     "      case's actuation; INPUT is insertion_mm, rotation_rad or curvature_per_mm, a\n"
     "      bare ROBOT frees its three (default: all of every robot); tolerance 1e-4 mm;\n"
     "      on a local minimum, N restarts (default 6) from a 729-sample grid over the\n"
     "      free inputs. An answer counts only if a cold solve at it (`ccr solve`)\n"
     "      puts the tip on the target. Unreachable: exit 3 with the closest point and\n"
     "      its error; --time-limit-ms T: stop after T ms with the closest point a\n"
     "      cold solve confirmed by then (CANCELLED, exit 3). --target-object NAME: the\n"
     "      target is that object's pose (default --free: every robot's insertion)\n"},
    {"workspace",
     "  workspace CASE.json [--samples N] [--robot NAME] [--vary ROBOT.INPUT,...]\n"
     "         [--answer cold|follow-path] [--threads T] [--csv FILE] [--svg FILE]\n"
     "      tip positions over a serpentine grid of N actuations (default 1000, at most\n"
     "      1e7) inside the limits; --vary picks the inputs (default: every one whose\n"
     "      limits are not a single value); with --robot that robot alone, uncoupled.\n"
     "      --answer cold (default): each sample is the cold solve at its actuation,\n"
     "      the tip `ccr solve` gives there; follow-path: continuation from the\n"
     "      neighbour along the grid path (the branch a robot moved along it keeps;\n"
     "      faster on fine grids). Cold samples are solved T at once (default: one\n"
     "      per core; the same answers). Samples without an equilibrium are listed under\n"
     "      \"unanswered\" with their residuals. volume_mm3 is the convex hull's volume.\n"
     "      --csv: one x,y,z per converged sample; --svg: the density of the tips\n"
     "      projected onto the mid-plane and its outline, with the first robot alone's\n"
     "      outline\n"},
    {"dexterity",
     "  dexterity CASE.json --point-mm X,Y,Z [--samples N] [--vary ...] [--free ...]\n"
     "         [--tip ROBOT] [--svg FILE]\n"
     "      sweeps the redundant inputs (default: the other robots') over N samples\n"
     "      (default 50) while IK on the tip robot holds the point; prints the tip\n"
     "      directions and the half-angle of the cone holding them, and the tip robot\n"
     "      alone at the same point; --svg draws the shapes\n"},
    {"report",
     "  report [CASE.json] --out DIR [--samples N] [--repeats R]\n"
     "      regenerates the paper's Fig. 3, 4, 5 (SVG), Table II and a README in DIR,\n"
     "      from the paper's case study unless CASE.json is given; N workspace samples\n"
     "      (default 6000), R timed solves per Table II entry (default 15)\n"},
    {"calibrate",
     "  calibrate CASE.json --recording REC.jsonl|REC.csv --fit P,P,... [--holdout F]\n"
     "         [--prior P=SIGMA,...] [--out FILE] [--svg FILE]\n"
     "      fits the named parameters (tracker, sensor, ROBOT.sensor, ROBOT.base,\n"
     "      ROBOT.SEGMENT.stiffness|ei|gj, ROBOT.knob_gain, ROBOT.knob_offset_per_mm,\n"
     "      ROBOT.insertion_offset_mm, ROBOT.rotation_offset_rad) to a tracker recording\n"
     "      and prints the report JSON (docs/calibration.md); F of the samples (default\n"
     "      0.25, in (0, 1)) are held out, chosen reproducibly; --out writes the\n"
     "      calibrated case, --svg the error per sample before and after. A failed fit\n"
     "      writes no file and exits 3\n"},
    {"--server",
     "  --server HOST:PORT <command> ...\n"
     "      run solve, jacobian, ik, workspace or dexterity on a ccrd instead, with the\n"
     "      same output; also health, systems, register (ccr --server HOST:PORT --help)\n"},
};

constexpr const char* kExitStatus =
    "exit status: 0 converged, 3 not converged (result still printed), 2 bad input\n"
    "(one line on stderr naming the field), 1 internal error\n";

using ccr::cli::caseFileArgument;
using ccr::cli::CommandLine;
using ccr::cli::jsonBool;
using ccr::cli::jsonNumber;
using ccr::cli::jsonString;
using ccr::cli::oneLine;
using ccr::cli::parseCount;
using ccr::cli::rejectUnknownOptions;
using ccr::cli::UsageError;

struct LoadedCase {
  ccr::CaseSpec spec;
  ccr::System system;
  std::vector<ccr::Actuation> actuation;
};

/// Reads, validates and builds the case; every problem is an InvalidInput.
/// `shape_points` (--shape-points) replaces the case's value only after the
/// case, its own shape_points included, has been validated: a bad value in
/// the file is a mistake in the file whether or not the flag is given.
LoadedCase loadCase(const std::string& path, std::optional<int> shape_points) {
  ccr::CaseSpec spec = ccr::loadCaseFile(path);
  ccr::System system = ccr::System::build(spec);
  if (shape_points) spec.shape_points = *shape_points;
  std::vector<ccr::Actuation> actuation = system.nominalActuation();
  if (auto error = system.checkActuation(actuation)) throw ccr::InvalidInput(*error);
  return LoadedCase{std::move(spec), std::move(system), std::move(actuation)};
}

int runSolve(const CommandLine& line) {
  rejectUnknownOptions(line, {"--shape-points", "--pretty"});
  std::optional<int> shape_points;
  bool pretty = false;
  for (const auto& [name, value] : line.options) {
    if (name == "--shape-points") shape_points = parseCount(name, value, 0, ccr::kMaxShapePoints);
    if (name == "--pretty") pretty = true;
  }
  LoadedCase loaded = loadCase(caseFileArgument(line), shape_points);
  if (!shape_points && loaded.spec.shape_points == 0)
    loaded.spec.shape_points = ccr::cli::kDefaultShapePoints;
  ccr::Workspace workspace(loaded.system);
  const ccr::SolveSummary summary =
      ccr::solve(loaded.system, loaded.actuation, loaded.spec.solver, workspace);
  const ccr::Solution solution = ccr::extractSolution(loaded.system, loaded.actuation, loaded.spec.solver,
                                                      workspace, loaded.spec.shape_points);
  std::cout << ccr::solutionToJson(solution, pretty) << "\n";
  return summary.converged ? kExitConverged : kExitNotConverged;
}

// ---------------------------------------------------------------------------
// bench
// ---------------------------------------------------------------------------

using Clock = std::chrono::steady_clock;

double microsecondsSince(Clock::time_point start) {
  return std::chrono::duration<double, std::micro>(Clock::now() - start).count();
}

struct Timings {
  std::vector<double> samples_us;

  double quantile(double p) const {  // nearest rank; the median of an even count averages the middle two
    std::vector<double> sorted = samples_us;
    std::sort(sorted.begin(), sorted.end());
    if (sorted.empty()) return NAN;
    if (p == 0.5) {
      const size_t n = sorted.size();
      return n % 2 ? sorted[n / 2] : 0.5 * (sorted[n / 2 - 1] + sorted[n / 2]);
    }
    const size_t rank = static_cast<size_t>(std::ceil(p * sorted.size()));
    return sorted[std::max<size_t>(rank, 1) - 1];
  }
};

std::string jsonTimings(const Timings& t) {
  if (t.samples_us.empty()) return "null";
  return "{\"median\": " + jsonNumber(t.quantile(0.5)) + ", \"p90\": " + jsonNumber(t.quantile(0.9)) +
         ", \"min\": " + jsonNumber(*std::min_element(t.samples_us.begin(), t.samples_us.end())) + "}";
}

/// The operative (first robot's) tip pose of the last solve in `workspace`.
ccr::PoseResult operativeTip(const ccr::System& system, const std::vector<ccr::Actuation>& q,
                             const ccr::SolveOptions& options, ccr::Workspace& workspace) {
  return ccr::extractSolution(system, q, options, workspace, 0).robots.front().tip;
}

/// Forward-difference Jacobian of the operative tip pose (position mm,
/// world rotation vector rad) with respect to every actuation, each column
/// from a warm re-solve started at the nominal equilibrium. There is no
/// analytic Jacobian API yet; this times what a caller would do today.
struct JacobianRun {
  bool all_converged = true;
};

JacobianRun forwardDifferenceJacobian(const ccr::System& system, const std::vector<ccr::Actuation>& q,
                                      const ccr::SolveOptions& options, ccr::Workspace& workspace,
                                      const ccr::SolverState& nominal_state,
                                      const ccr::PoseResult& nominal_tip, std::vector<ccr::Vec6>* columns) {
  // Steps near sqrt(machine epsilon) times each input's natural scale.
  constexpr double kInsertionStep_mm = 1e-4, kRotationStep_rad = 1e-6, kCurvatureStep_per_mm = 1e-7;
  JacobianRun run;
  columns->clear();
  const ccr::Mat3 nominal_R = nominal_tip.orientation.normalized().toRotationMatrix();
  for (size_t r = 0; r < q.size(); ++r) {
    for (int input = 0; input < 3; ++input) {
      std::vector<ccr::Actuation> perturbed = q;
      ccr::Actuation& a = perturbed[r];
      double step = input == 0 ? kInsertionStep_mm : input == 1 ? kRotationStep_rad : kCurvatureStep_per_mm;
      // Step backward at the insertion's upper bound (the first segment's end).
      if (input == 0 && a.insertion_mm + step > system.robots()[r].segments.front().length_mm) step = -step;
      (input == 0 ? a.insertion_mm : input == 1 ? a.rotation_rad : a.curvature_per_mm) += step;
      const ccr::SolveSummary summary = ccr::solve(system, perturbed, options, workspace, &nominal_state);
      run.all_converged = run.all_converged && summary.converged;
      const ccr::PoseResult tip = operativeTip(system, perturbed, options, workspace);
      ccr::Vec6 column;
      column.head<3>() = (tip.position_mm - nominal_tip.position_mm) / step;
      column.tail<3>() =
          ccr::so3Log(tip.orientation.normalized().toRotationMatrix() * nominal_R.transpose()) / step;
      columns->push_back(column);
    }
  }
  return run;
}

/// Cold, warm and Jacobian timings of one formulation.
struct BenchFigures {
  Timings cold, warm, jacobian;
  // Warm from the same state without any tangent (saveState), and what
  // Workspace::state() costs with its sweep-free tangent columns.
  Timings warm_bare, state;
  // Warm from the same state as ccrd's cache keeps it (with its actuation
  // tangent), and what making that tangent costs once per cached state.
  Timings warm_cached, tangent;
  ccr::SolveSummary cold_summary, warm_summary, warm_bare_summary, warm_cached_summary;
  bool warm_start_converged = false;
  bool jacobian_converged = false;
};

BenchFigures benchFormulation(const LoadedCase& loaded, ccr::SolveOptions options, int repeats, int warmups) {
  const ccr::System& system = loaded.system;
  const std::vector<ccr::Actuation>& q = loaded.actuation;
  // Cold means the assembly path from the free robots, so a given initial
  // wrench (which would skip it) is dropped.
  options.initial_wrench.clear();
  // One workspace throughout: it is scratch memory, every cold solve still
  // starts from nothing.
  ccr::Workspace workspace(system);
  BenchFigures figures;

  for (int i = 0; i < warmups + repeats; ++i) {
    const Clock::time_point start = Clock::now();
    figures.cold_summary = ccr::solve(system, q, options, workspace);
    const double elapsed_us = microsecondsSince(start);
    if (i >= warmups) figures.cold.samples_us.push_back(elapsed_us);
  }
  const ccr::SolverState nominal_state = workspace.state();
  const ccr::PoseResult nominal_tip = operativeTip(system, q, options, workspace);

  // The warm start: the equilibrium with every insertion 1 mm shorter.
  std::vector<ccr::Actuation> shorter = q;
  for (ccr::Actuation& a : shorter) a.insertion_mm = std::max(0.0, a.insertion_mm - 1.0);
  figures.warm_start_converged = ccr::solve(system, shorter, options, workspace).converged;
  // As Workspace::state() returns it: with the actuation tangent's columns
  // that cost no sweep (timed too), and without any tangent (saveState).
  ccr::SolverState shorter_state;
  for (int i = 0; i < warmups + repeats; ++i) {
    const Clock::time_point start = Clock::now();
    shorter_state = workspace.state();
    const double elapsed_us = microsecondsSince(start);
    if (i >= warmups) figures.state.samples_us.push_back(elapsed_us);
  }
  ccr::SolverState bare_state;
  workspace.saveState(bare_state);
  for (int i = 0; i < warmups + repeats; ++i) {
    const Clock::time_point start = Clock::now();
    figures.warm_summary = ccr::solve(system, q, options, workspace, &shorter_state);
    const double elapsed_us = microsecondsSince(start);
    if (i >= warmups) figures.warm.samples_us.push_back(elapsed_us);
  }
  for (int i = 0; i < warmups + repeats; ++i) {
    const Clock::time_point start = Clock::now();
    figures.warm_bare_summary = ccr::solve(system, q, options, workspace, &bare_state);
    const double elapsed_us = microsecondsSince(start);
    if (i >= warmups) figures.warm_bare.samples_us.push_back(elapsed_us);
  }
  ccr::SolverState cached_state = shorter_state;
  for (int i = 0; i < warmups + repeats; ++i) {
    ccr::solve(system, shorter, options, workspace, &shorter_state);  // ws at the shorter solve again
    cached_state = shorter_state;
    const Clock::time_point start = Clock::now();
    ccr::addActuationTangent(system, options, workspace, cached_state);
    const double elapsed_us = microsecondsSince(start);
    if (i >= warmups) figures.tangent.samples_us.push_back(elapsed_us);
  }
  for (int i = 0; i < warmups + repeats; ++i) {
    const Clock::time_point start = Clock::now();
    figures.warm_cached_summary = ccr::solve(system, q, options, workspace, &cached_state);
    const double elapsed_us = microsecondsSince(start);
    if (i >= warmups) figures.warm_cached.samples_us.push_back(elapsed_us);
  }

  std::vector<ccr::Vec6> columns;
  figures.jacobian_converged = true;
  for (int i = 0; i < warmups + repeats; ++i) {
    const Clock::time_point start = Clock::now();
    const JacobianRun run =
        forwardDifferenceJacobian(system, q, options, workspace, nominal_state, nominal_tip, &columns);
    const double elapsed_us = microsecondsSince(start);
    figures.jacobian_converged = figures.jacobian_converged && run.all_converged;
    if (i >= warmups) figures.jacobian.samples_us.push_back(elapsed_us);
  }
  return figures;
}

std::string figuresJson(const BenchFigures& f, const std::string& indent) {
  std::ostringstream out;
  out << indent << "\"cold_us\": " << jsonTimings(f.cold) << ",\n"
      << indent << "\"warm_us\": " << jsonTimings(f.warm) << ",\n"
      << indent << "\"warm_bare_us\": " << jsonTimings(f.warm_bare) << ",\n"
      << indent << "\"warm_cached_us\": " << jsonTimings(f.warm_cached) << ",\n"
      << indent << "\"state_us\": " << jsonTimings(f.state) << ",\n"
      << indent << "\"tangent_us\": " << jsonTimings(f.tangent) << ",\n"
      << indent << "\"jacobian_us\": " << jsonTimings(f.jacobian) << ",\n"
      << indent << "\"iterations_cold\": " << f.cold_summary.iterations << ",\n"
      << indent << "\"sweeps_cold\": " << f.cold_summary.sweeps << ",\n"
      << indent << "\"continuation_steps_cold\": " << f.cold_summary.continuation_steps << ",\n"
      << indent << "\"converged_cold\": " << jsonBool(f.cold_summary.converged) << ",\n"
      << indent << "\"iterations_warm\": " << f.warm_summary.iterations << ",\n"
      << indent << "\"sweeps_warm\": " << f.warm_summary.sweeps << ",\n"
      << indent << "\"iterations_warm_bare\": " << f.warm_bare_summary.iterations << ",\n"
      << indent << "\"iterations_warm_cached\": " << f.warm_cached_summary.iterations << ",\n"
      << indent << "\"converged_warm_cached\": " << jsonBool(f.warm_cached_summary.converged) << ",\n"
      << indent << "\"converged_warm\": " << jsonBool(f.warm_summary.converged && f.warm_start_converged)
      << ",\n"
      << indent << "\"converged_jacobian\": " << jsonBool(f.jacobian_converged);
  return out.str();
}

int runBench(const CommandLine& line) {
  rejectUnknownOptions(line, {"--repeats"});
  int repeats = 30;
  for (const auto& [name, value] : line.options)
    if (name == "--repeats") repeats = parseCount(name, value, 1, 100000);
  const LoadedCase loaded = loadCase(caseFileArgument(line), std::nullopt);
  const int warmups = std::min(repeats, 3);

  const ccr::SolveOptions& options = loaded.spec.solver;
  const BenchFigures figures = benchFormulation(loaded, options, repeats, warmups);
  // The other formulation on the same case: what SND buys over the paper's
  // unscaled baseline (or the reverse when the case asks for UNSCALED).
  ccr::SolveOptions other = options;
  const bool case_is_snd = options.formulation == ccr::Formulation::kSnd;
  other.formulation = case_is_snd ? ccr::Formulation::kUnscaled : ccr::Formulation::kSnd;
  const BenchFigures other_figures = benchFormulation(loaded, other, repeats, warmups);

  std::cout << "{\n"
            << figuresJson(figures, "  ") << ",\n"
            << "  \"formulation\": \"" << (case_is_snd ? "SND" : "UNSCALED") << "\",\n"
            << "  \"jacobian_method\": \"forward_difference_warm_resolves\",\n"
            << "  \"repeats\": " << repeats << ",\n"
            << "  \"warmups\": " << warmups << ",\n"
            << "  \"" << (case_is_snd ? "unscaled" : "snd") << "\": {\n"
            << figuresJson(other_figures, "    ") << "\n  }\n"
            << "}\n";
  return figures.cold_summary.converged ? kExitConverged : kExitNotConverged;
}

// ---------------------------------------------------------------------------
// analysis: jacobian, ik, workspace, dexterity, report
// ---------------------------------------------------------------------------

int robotArgument(const ccr::System& system, const std::string& option, const std::string& name) {
  const int index = system.robotIndex(name);
  if (index >= 0) return index;
  std::string robots;
  for (const ccr::Robot& r : system.robots()) robots += (robots.empty() ? "" : ", ") + r.name;
  throw UsageError{option + ": no robot named \"" + name + "\" (robots: " + robots + ")"};
}

/// Opens an output file before any long computation, so that a bad path is
/// a usage error at once.
std::FILE* openOutput(const std::string& option, const std::string& path) {
  std::FILE* file = std::fopen(path.c_str(), "wb");
  if (!file) throw UsageError{option + ": cannot write \"" + path + "\": " + std::strerror(errno)};
  return file;
}

void writeAndClose(std::FILE* file, const std::string& option, const std::string& path,
                   const std::string& text) {
  const bool ok = std::fwrite(text.data(), 1, text.size(), file) == text.size();
  if (std::fclose(file) != 0 || !ok) throw UsageError{option + ": cannot write \"" + path + "\""};
}

/// A progress bar on stderr, only when stderr is a terminal.
std::function<void(long long, long long)> progressBar(const std::string& label) {
  if (!isatty(STDERR_FILENO)) return nullptr;
  auto last = std::make_shared<int>(-1);
  return [label, last](long long done, long long total) {
    const int percent = static_cast<int>(100 * done / std::max<long long>(1, total));
    if (percent == *last && done != total) return;
    *last = percent;
    const int filled = percent * 30 / 100;
    std::fprintf(stderr, "\r%s [%s%s] %3d%% %lld/%lld", label.c_str(), std::string(filled, '#').c_str(),
                 std::string(30 - filled, ' ').c_str(), percent, done, total);
    if (done == total) std::fprintf(stderr, "\n");
    std::fflush(stderr);
  };
}

int runJacobian(const CommandLine& line) {
  rejectUnknownOptions(line, {"--tip"});
  const LoadedCase loaded = loadCase(caseFileArgument(line), std::nullopt);
  int tip = 0;
  if (auto name = line.option("--tip")) tip = robotArgument(loaded.system, "--tip", *name);
  ccr::Workspace workspace(loaded.system);
  const ccr::SolveSummary summary =
      ccr::solve(loaded.system, loaded.actuation, loaded.spec.solver, workspace);
  const ccr::TipJacobian j =
      ccr::tipJacobian(loaded.system, loaded.actuation, loaded.spec.solver, workspace, tip);
  ccr::cli::JacobianView view;
  view.converged = summary.converged && j.converged;
  view.robot = loaded.system.robots()[tip].name;
  view.columns = j.columns;
  for (int r = 0; r < 6; ++r) {
    view.jacobian.emplace_back(j.actuation.cols());
    for (int c = 0; c < j.actuation.cols(); ++c) view.jacobian.back()[c] = j.actuation(r, c);
    view.compliance.emplace_back(6);
    for (int c = 0; c < 6; ++c) view.compliance.back()[c] = j.compliance(r, c);
  }
  view.tip_position_mm = j.tip.position_mm;
  view.tip_orientation = j.tip.orientation;
  std::cout << ccr::cli::jacobianJson(view) << "\n";
  return summary.converged ? kExitConverged : kExitNotConverged;
}

/// `ccr ik CASE --target-object NAME ...` (ik_object.hpp): an object's pose
/// as the target, by default with every insertion free.
/// --target-orientation-wxyz: none, or a quaternion of non-zero norm.
std::optional<ccr::Quat> targetOrientation(const CommandLine& line, const ccr::cli::IkArguments& args) {
  const auto& q = args.target_orientation_wxyz;
  if (!q) return std::nullopt;
  const ccr::Quat quat((*q)[0], (*q)[1], (*q)[2], (*q)[3]);
  if (!(quat.norm() > 1e-12))
    throw UsageError{"--target-orientation-wxyz: \"" + *line.option("--target-orientation-wxyz") +
                     "\" has norm 0; a rotation needs a non-zero quaternion"};
  return quat;
}

int runObjectIk(const CommandLine& line, const ccr::cli::IkArguments& args) {
  const LoadedCase loaded = loadCase(caseFileArgument(line), std::nullopt);
  // The object's pose must be an unknown: no WELD fast path.
  ccr::SystemOptions formulation;
  formulation.weld_fast_path = false;
  const ccr::System system = ccr::System::build(loaded.spec, formulation);
  const std::string name = *line.option("--target-object");
  ccr::ObjectIkTarget target;
  target.object = system.objectIndex(name);
  if (target.object < 0) throw UsageError{"--target-object: \"" + name + "\" is not an object of the case"};
  target.position_mm =
      ccr::Vec3(args.target_position_mm[0], args.target_position_mm[1], args.target_position_mm[2]);
  target.orientation = targetOrientation(line, args);
  ccr::ObjectIkOptions ik;
  if (args.tolerance_mm) ik.position_tolerance_mm = *args.tolerance_mm;
  if (args.max_iterations) ik.max_iterations = *args.max_iterations;
  if (auto list = line.option("--free")) ik.free = ccr::parseActuationList(system, *list, "--free");
  ccr::Workspace workspace(system);
  const ccr::ObjectIkSummary s =
      ccr::solveObjectIk(system, loaded.actuation, target, loaded.spec.solver, ik, workspace);
  ccr::cli::IkView view;
  view.converged = s.converged;
  view.termination = s.converged ? "CONVERGED" : "NOT_CONVERGED";
  for (size_t r = 0; r < s.actuation.size(); ++r)
    view.actuation.push_back({system.robots()[r].name, s.actuation[r].insertion_mm,
                              s.actuation[r].rotation_rad, s.actuation[r].curvature_per_mm});
  view.position_error_mm = s.position_error_mm;
  view.orientation_error_rad = s.orientation_error_rad;
  view.tip_position_mm = s.pose.position_mm;  // the object's pose in the tip's fields
  view.tip_orientation = s.pose.orientation;
  view.iterations = s.iterations;
  view.solves = s.solves;
  view.jacobians = s.jacobians;
  view.time_us = s.time_us;
  std::cout << ccr::cli::ikJson(view) << "\n";
  return s.converged ? kExitConverged : kExitNotConverged;
}

int runIk(const CommandLine& line) {
  if (line.has("--target-object")) {
    rejectUnknownOptions(line, {"--target-object", "--target-position-mm", "--target-orientation-wxyz",
                                "--free", "--tolerance-mm", "--max-iterations"});
    return runObjectIk(line, ccr::cli::parseIkArguments(line));
  }
  rejectUnknownOptions(line, {"--target-position-mm", "--target-orientation-wxyz", "--free", "--tip",
                              "--tolerance-mm", "--max-iterations", "--restarts", "--time-limit-ms"});
  const ccr::cli::IkArguments args = ccr::cli::parseIkArguments(line);
  ccr::IkTarget target;
  target.position_mm =
      ccr::Vec3(args.target_position_mm[0], args.target_position_mm[1], args.target_position_mm[2]);
  target.orientation = targetOrientation(line, args);
  ccr::IkOptions ik;
  if (args.tolerance_mm) ik.position_tolerance_mm = *args.tolerance_mm;
  if (args.max_iterations) ik.max_iterations = *args.max_iterations;
  // Restarts from a coarse continuation grid over the free inputs, built
  // only if the run from the case's actuation ends in a local minimum.
  ik.max_restarts = args.restarts.value_or(6);
  ik.seed_samples_on_failure = 729;
  const LoadedCase loaded = loadCase(caseFileArgument(line), std::nullopt);
  if (auto name = line.option("--tip")) ik.tip_robot = robotArgument(loaded.system, "--tip", *name);
  if (auto list = line.option("--free")) ik.free = ccr::parseActuationList(loaded.system, *list, "--free");
  ccr::SolveOptions options = loaded.spec.solver;
  if (auto text = line.option("--time-limit-ms")) {
    // The IK's solves stop at the deadline (SolveOptions::deadline): the
    // answer is then the closest point a cold solve confirmed (CANCELLED,
    // not converged).
    char* end = nullptr;
    const double ms = std::strtod(text->c_str(), &end);
    if (end == text->c_str() || *end != '\0' || !(ms > 0.0) || !std::isfinite(ms))
      throw UsageError{"--time-limit-ms: \"" + *text + "\" is not a positive number of milliseconds"};
    options.deadline =
        std::chrono::steady_clock::now() + std::chrono::duration_cast<std::chrono::steady_clock::duration>(
                                               std::chrono::duration<double, std::milli>(ms));
  }
  ccr::Workspace workspace(loaded.system);
  const ccr::IkSummary s = ccr::solveIk(loaded.system, loaded.actuation, target, options, ik, workspace);
  ccr::cli::IkView view;
  view.converged = s.converged;
  view.termination = ccr::ikTerminationName(s.termination);
  for (size_t r = 0; r < s.actuation.size(); ++r)
    view.actuation.push_back({loaded.system.robots()[r].name, s.actuation[r].insertion_mm,
                              s.actuation[r].rotation_rad, s.actuation[r].curvature_per_mm});
  view.position_error_mm = s.position_error_mm;
  view.orientation_error_rad = s.orientation_error_rad;
  view.tip_position_mm = s.tip.position_mm;
  view.tip_orientation = s.tip.orientation;
  view.iterations = s.iterations;
  view.solves = s.solves;
  view.jacobians = s.jacobians;
  view.restarts = s.restarts;
  view.time_us = s.time_us;
  std::cout << ccr::cli::ikJson(view) << "\n";
  return s.converged ? kExitConverged : kExitNotConverged;
}

/// "x (mm)" when the plane axis is a world axis, else `fallback (mm)`.
std::string axisLabel(const ccr::Vec3& axis, const std::string& fallback) {
  static const char* const kNames[3] = {"x", "y", "z"};
  for (int i = 0; i < 3; ++i)
    if (std::abs(std::abs(axis[i]) - 1.0) < 1e-9)
      return std::string(axis[i] < 0 ? "-" : "") + kNames[i] + " (mm)";
  return fallback + " (mm)";
}

ccr::svg::Plot sectionPlot(const ccr::SectionPlane& plane, const std::string& title) {
  return ccr::svg::Plot(title, axisLabel(plane.u, "lateral u"), axisLabel(plane.v, "along insertion v"));
}

/// The workspace's tips projected onto the section plane: a density map
/// (opacity by the cell's share of the fullest cell, at least a fifth, so
/// that a single sample shows) and the outline of the occupied cells.
void drawRegion(ccr::svg::Plot& plot, const ccr::SectionPlane& plane, const std::vector<ccr::Vec3>& tips,
                const std::string& legend, const std::string& colour, bool density, double cell) {
  ccr::svg::Points2 projected;
  projected.reserve(tips.size());
  for (const ccr::Vec3& p : tips) projected.push_back(plane.project(p));
  if (projected.empty()) return;
  // Cells of the given side: both regions of one plot on the same grid scale.
  double xlo = INFINITY, xhi = -INFINITY, ylo = INFINITY, yhi = -INFINITY;
  for (const auto& [x, y] : projected)
    xlo = std::min(xlo, x), xhi = std::max(xhi, x), ylo = std::min(ylo, y), yhi = std::max(yhi, y);
  const int across = std::max(1, static_cast<int>(std::ceil(std::max(xhi - xlo, yhi - ylo) / cell)));
  const ccr::DensityMap map = ccr::densityMap(projected, across);
  if (density) {
    int fullest = 1;
    for (int c : map.counts) fullest = std::max(fullest, c);
    ccr::svg::Points2 corners;
    std::vector<double> weights;
    for (int iy = 0; iy < map.ny; ++iy)
      for (int ix = 0; ix < map.nx; ++ix)
        if (const int c = map.at(ix, iy); c > 0) {
          corners.emplace_back(map.x0 + map.cell * ix, map.y0 + map.cell * iy);
          weights.push_back(0.2 + 0.8 * static_cast<double>(c) / fullest);
        }
    plot.cells(legend + ", samples per cell", std::move(corners), std::move(weights), map.cell,
               {colour, 1.0, 0.0, false, 0.8});
  }
  for (auto& outline : ccr::occupiedOutline(map))
    plot.line(legend + ", outline", std::move(outline), {colour, 1.4, 0.0, !density, 1.0});
}

int runWorkspace(const CommandLine& line) {
  rejectUnknownOptions(line, {"--samples", "--robot", "--csv", "--svg", "--vary", "--answer", "--threads"});
  ccr::ReachableSetOptions wo;
  if (auto samples = ccr::cli::sampleCount(line)) wo.samples = *samples;
  wo.threads = std::max(1, static_cast<int>(std::thread::hardware_concurrency()));
  if (auto threads = line.option("--threads")) wo.threads = parseCount("--threads", *threads, 1, 256);
  if (auto answer = line.option("--answer")) {
    if (*answer == "cold")
      wo.answer = ccr::ReachableSetAnswer::kCold;
    else if (*answer == "follow-path")
      wo.answer = ccr::ReachableSetAnswer::kFollowPath;
    else
      throw UsageError{"--answer: \"" + *answer + "\" is not cold or follow-path"};
  }
  LoadedCase loaded = loadCase(caseFileArgument(line), std::nullopt);
  const auto robot = line.option("--robot");
  if (robot) robotArgument(loaded.system, "--robot", *robot);
  const auto csv_path = line.option("--csv");
  const auto svg_path = line.option("--svg");
  // The system sampled: the case, or the one robot alone, uncoupled.
  const ccr::CaseSpec spec = robot ? ccr::singleRobotCase(loaded.spec, *robot, "--robot") : loaded.spec;
  const ccr::System system = ccr::System::build(spec);
  if (auto list = line.option("--vary")) wo.vary = ccr::parseActuationList(system, *list, "--vary");
  std::FILE* csv = csv_path ? openOutput("--csv", *csv_path) : nullptr;
  std::FILE* svg = svg_path ? openOutput("--svg", *svg_path) : nullptr;

  wo.progress = progressBar("workspace");
  ccr::Workspace workspace(system);
  const ccr::ReachableSetResult w = ccr::sampleReachableSet(system, spec.solver, wo, workspace);
  if (csv) {
    std::string text;
    char row[96];
    for (const ccr::Vec3& p : w.tips_mm) {
      std::snprintf(row, sizeof row, "%.9g,%.9g,%.9g\n", p.x(), p.y(), p.z());
      text += row;
    }
    writeAndClose(csv, "--csv", *csv_path, text);
  }
  if (svg) {
    // The reachable region seen along the mid-plane's normal (the paper's
    // section plane, Fig. 5a): every tip projected onto it, as a density of
    // samples per cell and the outline of the cells reached; without
    // --robot the first robot alone's outline is drawn over it.
    const ccr::SectionPlane plane = ccr::midPlane(loaded.system);
    ccr::svg::Plot plot = sectionPlot(plane, "Workspace projected onto the mid-plane");
    plot.equalAspect();
    double cell = 1.0;
    {
      ccr::Vec3 lo = ccr::Vec3::Zero(), hi = ccr::Vec3::Zero();
      if (!w.tips_mm.empty()) lo = w.min_mm, hi = w.max_mm;
      cell = std::max(1e-6, (hi - lo).norm() / 60.0);
    }
    const std::string own = robot ? *robot + " alone" : "cooperative (CCR)";
    if (!robot && loaded.system.robots().size() > 1) {
      const ccr::CaseSpec single_spec =
          ccr::singleRobotCase(loaded.spec, loaded.system.robots().front().name);
      const ccr::System single = ccr::System::build(single_spec);
      ccr::ReachableSetOptions so = wo;
      so.vary.clear();
      so.progress = progressBar("single robot");
      ccr::Workspace single_ws(single);
      const ccr::ReachableSetResult sw = ccr::sampleReachableSet(single, single_spec.solver, so, single_ws);
      drawRegion(plot, plane, w.tips_mm, own, ccr::svg::paletteColour(1), true, cell);
      drawRegion(plot, plane, sw.tips_mm, loaded.system.robots().front().name + " alone",
                 ccr::svg::paletteColour(0), false, cell);
    } else {
      drawRegion(plot, plane, w.tips_mm, robot ? own : system.robots().front().name,
                 ccr::svg::paletteColour(robot ? 0 : 1), true, cell);
    }
    ccr::svg::Points2 bases;
    for (const ccr::Robot& r : loaded.system.robots()) bases.push_back(plane.project(r.base.p));
    plot.points("entry points", bases, {"#000000", 1.5, 4.0, false, 1.0});
    writeAndClose(svg, "--svg", *svg_path, plot.render(720, 640));
  }
  ccr::cli::WorkspaceView view;
  view.samples = w.samples;
  view.converged = w.converged;
  view.min_mm = w.min_mm;
  view.max_mm = w.max_mm;
  view.volume_mm3 = w.hull_volume_mm3;
  view.robot = system.robots()[wo.tip_robot].name;
  for (size_t i = 0; i < w.varied.size(); ++i)
    view.grid.emplace_back(ccr::actuationName(system, w.varied[i]), w.grid_counts[i]);
  view.cold_solves = w.cold_solves;
  view.sweeps = w.sweeps;
  view.time_s = w.time_s;
  if (wo.answer != ccr::ReachableSetAnswer::kCold) view.answer = ccr::reachableSetAnswerName(wo.answer);
  if (!w.unanswered.empty()) {
    const ccr::ActuationGrid grid = ccr::makeGrid(system, wo.vary, wo.samples);
    for (const ccr::UnansweredSample& u : w.unanswered) {
      ccr::cli::UnansweredView v;
      v.sample = u.sample;
      v.termination = ccr::terminationName(u.termination);
      v.residual_position_mm = u.residual_position_mm;
      v.residual_orientation_rad = u.residual_orientation_rad;
      const std::vector<ccr::Actuation> q = grid.actuationAt(system, u.path_position);
      for (size_t r = 0; r < q.size(); ++r)
        v.actuation.push_back(
            {system.robots()[r].name, q[r].insertion_mm, q[r].rotation_rad, q[r].curvature_per_mm});
      view.unanswered.push_back(std::move(v));
    }
  }
  std::cout << ccr::cli::workspaceJson(view) << "\n";
  return w.converged > 0 ? kExitConverged : kExitNotConverged;
}

int runDexterity(const CommandLine& line) {
  rejectUnknownOptions(line, {"--point-mm", "--samples", "--svg", "--vary", "--free", "--tip"});
  const std::vector<double> p = ccr::cli::dexterityPoint(line);
  const ccr::Vec3 point(p[0], p[1], p[2]);
  ccr::DexterityOptions dopt;
  if (auto samples = ccr::cli::sampleCount(line)) dopt.samples = *samples;
  const LoadedCase loaded = loadCase(caseFileArgument(line), std::nullopt);
  const ccr::System& system = loaded.system;
  if (auto name = line.option("--tip")) dopt.tip_robot = robotArgument(system, "--tip", *name);
  if (auto list = line.option("--vary")) dopt.vary = ccr::parseActuationList(system, *list, "--vary");
  if (auto list = line.option("--free")) dopt.ik.free = ccr::parseActuationList(system, *list, "--free");
  const auto svg_path = line.option("--svg");
  std::FILE* svg = svg_path ? openOutput("--svg", *svg_path) : nullptr;
  dopt.progress = progressBar("dexterity");

  ccr::Workspace workspace(system);
  const ccr::DexterityResult d =
      ccr::sampleDexterity(system, loaded.actuation, point, loaded.spec.solver, dopt, workspace);
  // The tip robot alone at the same point: no redundancy, one orientation.
  const std::string tip_name = system.robots()[dopt.tip_robot].name;
  std::optional<ccr::DexterityResult> single;
  std::optional<ccr::System> single_system;
  if (system.robots().size() > 1) {
    const ccr::CaseSpec single_spec = ccr::singleRobotCase(loaded.spec, tip_name);
    single_system.emplace(ccr::System::build(single_spec));
    ccr::Workspace single_ws(*single_system);
    ccr::DexterityOptions so;
    so.samples = 1;
    single = ccr::sampleDexterity(*single_system, single_system->nominalActuation(), point,
                                  single_spec.solver, so, single_ws);
  }
  if (svg) {
    const ccr::SectionPlane plane = ccr::midPlane(system);
    ccr::svg::Plot plot = sectionPlot(plane, "Tip orientations at one point");
    plot.equalAspect();
    for (size_t s = 0; s < d.shapes.size(); ++s)
      for (size_t r = 0; r < d.shapes[s].size(); ++r) {
        ccr::svg::Points2 xy;
        for (const ccr::Vec3& q : d.shapes[s][r]) xy.push_back(plane.project(q));
        const bool tip_robot = static_cast<int>(r) == dopt.tip_robot;
        plot.line(tip_robot ? "cooperative: " + tip_name : (s == 0 ? "cooperative: other robots" : ""), xy,
                  {tip_robot ? ccr::svg::paletteColour(1) : "#888888", tip_robot ? 1.6 : 1.0, 1.5, false,
                   tip_robot ? 0.9 : 0.6});
      }
    if (single)
      for (const auto& shape : single->shapes)
        for (const auto& centreline : shape) {
          ccr::svg::Points2 xy;
          for (const ccr::Vec3& q : centreline) xy.push_back(plane.project(q));
          plot.line(tip_name + " alone", xy, {ccr::svg::paletteColour(0), 2.0, 1.5, true, 1.0});
        }
    plot.points("target point", {plane.project(point)}, {"#000000", 1.5, 4.5, false, 1.0});
    writeAndClose(svg, "--svg", *svg_path, plot.render(720, 640));
  }
  ccr::cli::DexterityView view;
  view.samples = d.samples;
  view.converged = d.converged;
  view.point_mm = point;
  view.robot = tip_name;
  for (const ccr::DexteritySample& reached : d.reached) view.directions.push_back(reached.direction);
  view.cone_axis = d.cone_axis;
  view.cone_half_angle_deg = d.cone_half_angle_deg;
  if (single) {
    view.single_robot.emplace();
    view.single_robot->converged = single->converged > 0;
    if (view.single_robot->converged) view.single_robot->direction = single->reached.front().direction;
  }
  view.time_s = d.time_s;
  std::cout << ccr::cli::dexterityJson(view) << "\n";
  return d.converged > 0 ? kExitConverged : kExitNotConverged;
}

int runReport(const CommandLine& line) {
  rejectUnknownOptions(line, {"--out", "--samples", "--repeats"});
  const auto dir = line.option("--out");
  if (!dir) throw UsageError{"report: --out DIR is required"};
  if (line.positional.size() > 1)
    throw UsageError{"report: unexpected argument \"" + line.positional[1] + "\""};
  ccr::ReportOptions options;
  if (auto text = line.option("--samples"))
    options.workspace_samples = parseCount("--samples", *text, 100, 1000000);
  if (auto text = line.option("--repeats")) options.timing_repeats = parseCount("--repeats", *text, 1, 10000);
  const ccr::CaseSpec spec =
      line.positional.empty() ? ccr::paperCase() : ccr::loadCaseFile(line.positional[0]);
  ccr::System::build(spec);  // validate before any work
  std::error_code error;
  std::filesystem::create_directories(*dir, error);
  if (error || !std::filesystem::is_directory(*dir))
    throw UsageError{"--out: cannot create directory \"" + *dir + "\": " + error.message()};
  if (isatty(STDERR_FILENO))
    options.progress = [](const std::string& stage) { std::fprintf(stderr, "report: %s\n", stage.c_str()); };
  const ccr::ReportResult report = ccr::writeReport(spec, *dir, options);
  std::cout << "{\"out\": " << jsonString(*dir) << ", \"files\": [";
  for (size_t i = 0; i < report.files.size(); ++i)
    std::cout << (i ? ", " : "") << jsonString(report.files[i]);
  std::cout << "]}\n";
  return kExitConverged;
}
int runTemplate(const CommandLine& line) {
  rejectUnknownOptions(line, {"--robots", "--coupling", "--object"});
  if (!line.positional.empty())
    throw UsageError{"template: unexpected argument \"" + line.positional[0] + "\""};
  ccr::cli::TemplateOptions options;
  if (auto n = line.option("--robots")) options.robots = parseCount("--robots", *n, 1, 8);
  options.object = line.has("--object");
  if (auto kind = line.option("--coupling")) {
    if (options.robots < 2)
      throw UsageError{"--coupling: one robot has no coupling; give --robots 2 or more"};
    if (*kind == "weld")
      options.kind = ccr::CouplingKind::kWeld;
    else if (*kind == "axial-revolute")
      options.kind = ccr::CouplingKind::kAxialRevolute;
    else if (*kind == "spherical")
      options.kind = ccr::CouplingKind::kSpherical;
    else
      throw UsageError{"--coupling: \"" + *kind + "\" is not weld, axial-revolute or spherical"};
  }
  if (options.object && options.robots < 2)
    throw UsageError{"--object: an object needs at least 2 robots to hold it"};
  const ccr::CaseSpec spec = ccr::cli::templateCase(options);
  ccr::System::build(spec);  // the template must be a valid case; a failure here is a bug
  std::cerr << ccr::cli::templateNotes(options);
  std::cout << ccr::caseToJson(spec, true) << "\n";
  return kExitConverged;
}

const CommandUsage* findCommand(const std::string& name) {
  for (const CommandUsage& c : kCommands)
    if (name == c.name) return &c;
  return nullptr;
}

void printUsage(const CommandUsage* only) {
  if (only) {
    std::cout << "usage:\n" << only->text << "\n" << (only->exit ? only->exit : kExitStatus);
    return;
  }
  std::cout << "usage: ccr <command> CASE.json [options]   (ccr <command> --help: that command alone)\n"
               "\ncommands:\n";
  for (const CommandUsage& c : kCommands) std::cout << c.text;
  std::cout << "\n" << kExitStatus;
}

// ---------------------------------------------------------------------------
// calibrate
// ---------------------------------------------------------------------------

/// The error per tracked pose before and after, fit and held-out samples
/// apart: the position on top, the orientation below when any was tracked.
std::string calibrationSvg(const ccr::CalibrationReport& report) {
  ccr::svg::Points2 fit_before, fit_after, held_before, held_after, o_before, o_after;
  for (const ccr::SampleError& e : report.per_sample) {
    const double x = e.sample;
    (e.held_out ? held_before : fit_before).emplace_back(x, e.position_before_mm);
    (e.held_out ? held_after : fit_after).emplace_back(x, e.position_after_mm);
    if (e.orientation_before_rad >= 0.0) {
      o_before.emplace_back(x, e.orientation_before_rad * 180.0 / M_PI);
      o_after.emplace_back(x, e.orientation_after_rad * 180.0 / M_PI);
    }
  }
  ccr::svg::Plot position("Position error per sample", "sample", "error (mm)");
  position.logY();
  position.points("before, fit samples", fit_before, {"#d62728"});
  position.points("before, held out", held_before, {"#ff9896"});
  position.points("after, fit samples", fit_after, {"#1f77b4"});
  position.points("after, held out", held_after, {"#2ca02c"});
  std::vector<ccr::svg::Plot> plots = {position};
  if (!o_before.empty()) {
    ccr::svg::Plot orientation("Orientation error per sample", "sample", "error (deg)");
    orientation.logY();
    orientation.points("before", o_before, {"#d62728"});
    orientation.points("after", o_after, {"#1f77b4"});
    plots.push_back(orientation);
  }
  return ccr::svg::figure(plots, 1, 900, 360, "Model versus tracker, before and after calibration");
}

int runCalibrate(const CommandLine& line) {
  rejectUnknownOptions(line, {"--recording", "--fit", "--holdout", "--prior", "--out", "--svg"});
  const std::string case_path = caseFileArgument(line);
  const auto recording_path = line.option("--recording");
  if (!recording_path) throw UsageError{"--recording: missing (the tracker recording, JSON lines or CSV)"};
  const auto fit = line.option("--fit");
  if (!fit) throw UsageError{"--fit: missing (parameter names, comma-separated; docs/calibration.md)"};
  ccr::CalibrationOptions options;
  options.fit = ccr::cli::splitList(*fit);
  for (const std::string& name : options.fit)
    if (name.empty()) throw UsageError{"--fit: an empty parameter name in \"" + *fit + "\""};
  if (auto text = line.option("--holdout")) {
    char* end = nullptr;
    options.holdout = std::strtod(text->c_str(), &end);
    if (text->empty() || *end != '\0' || !(options.holdout > 0.0 && options.holdout < 1.0))
      throw UsageError{"--holdout: \"" + *text + "\" is not a number in (0, 1)"};
  }
  if (auto text = line.option("--prior")) {
    for (const std::string& item : ccr::cli::splitList(*text)) {
      const size_t eq = item.find('=');
      char* end = nullptr;
      const double sigma = eq == std::string::npos ? 0.0 : std::strtod(item.c_str() + eq + 1, &end);
      if (eq == std::string::npos || eq == 0 || end == item.c_str() + eq + 1 || *end != '\0' ||
          !(sigma > 0.0) || !std::isfinite(sigma))
        throw UsageError{"--prior: \"" + item + "\" is not PARAMETER=SIGMA with SIGMA > 0"};
      options.priors.emplace_back(item.substr(0, eq), sigma);
    }
  }
  const ccr::CaseSpec spec = ccr::loadCaseFile(case_path);
  ccr::System::build(spec);  // the case's own errors first
  const ccr::Recording recording = ccr::loadRecordingFile(*recording_path, spec);
  // Output files are written only after a fit that succeeded: a failed one
  // leaves what was there.
  ccr::CalibrationProgressFn progress;
  if (isatty(STDERR_FILENO))
    progress = [](const ccr::CalibrationProgress& p) {
      std::fprintf(stderr, "\rcalibrate: iteration %d/%d, RMS %.3f mm   ", p.iteration, p.max_iterations,
                   p.rms_position_mm);
      std::fflush(stderr);
    };
  const ccr::CalibrationReport report = ccr::calibrate(spec, recording, options, progress);
  if (progress) std::fprintf(stderr, "\n");
  if (report.ok) {
    if (auto out = line.option("--out")) {
      std::FILE* file = openOutput("--out", *out);
      writeAndClose(file, "--out", *out, ccr::caseToJson(report.calibrated, true) + "\n");
    }
    if (auto svg = line.option("--svg")) {
      std::FILE* file = openOutput("--svg", *svg);
      writeAndClose(file, "--svg", *svg, calibrationSvg(report));
    }
  }
  std::cout << ccr::calibrationReportToJson(report, true) << "\n";
  return report.ok ? kExitConverged : kExitNotConverged;
}

int run(int argc, char** argv) {
  // "ccr help [COMMAND]", "ccr COMMAND --help": the command's own usage.
  const std::string first = argc > 1 ? argv[1] : "";
  for (int i = 1; i < argc; ++i) {
    const std::string arg = argv[i];
    if (arg == "--server" || arg.rfind("--server=", 0) == 0) return ccr::cli::runRemote(argc, argv);
  }
  for (int i = 1; i < argc; ++i) {
    const std::string arg = argv[i];
    if (arg == "--help" || arg == "-h" || (i == 1 && arg == "help")) {
      const std::string name = first == "help" ? (argc > 2 ? argv[2] : "") : first;
      printUsage(findCommand(name));
      return kExitConverged;
    }
  }
  const CommandLine line = ccr::cli::parseCommandLine(argc, argv, {"--pretty", "--brief", "--object"});
  if (line.command.empty()) throw UsageError{"missing command; try ccr --help"};
  if (line.command == "solve") return runSolve(line);
  if (line.command == "bench") return runBench(line);
  if (line.command == "jacobian") return runJacobian(line);
  if (line.command == "ik") return runIk(line);
  if (line.command == "workspace") return runWorkspace(line);
  if (line.command == "dexterity") return runDexterity(line);
  if (line.command == "report") return runReport(line);
  if (line.command == "dds-echo") return ccr::cli::runDdsEcho(line);
  if (line.command == "template") return runTemplate(line);
  if (line.command == "calibrate") return runCalibrate(line);
  if (line.command == "record") return ccr::cli::runRecord(line);
  throw UsageError{"unknown command \"" + line.command + "\"; try ccr --help"};
}

}  // namespace

int main(int argc, char** argv) {
  try {
    return run(argc, argv);
  } catch (const UsageError& e) {
    std::cerr << "ccr: " << oneLine(e.message) << "\n";
    return kExitBadInput;
  } catch (const ccr::InvalidInput& e) {
    // Already one line naming the field (case_io.hpp, validate.hpp).
    std::cerr << oneLine(e.what()) << "\n";
    return kExitBadInput;
  } catch (const std::exception& e) {
    std::cerr << "ccr: internal error: " << oneLine(e.what()) << "\n";
    return kExitInternalError;
  }
}
