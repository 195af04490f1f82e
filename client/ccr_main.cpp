// ccr: the command line of the CCR model (shared/docs/contract.md).
//
//   ccr solve CASE.json [--shape-points N] [--pretty]
//   ccr bench CASE.json [--repeats N]
//
// Exit status: 0 converged, 3 solved but not converged (the JSON is still
// printed), 2 bad input (one line on stderr naming the field, nothing on
// stdout), 1 an internal error.
#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <iostream>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include "ccr/case_io.hpp"
#include "ccr/solver.hpp"
#include "ccr/system.hpp"
#include "ccr/validate.hpp"
#include "remote.hpp"

namespace {

constexpr int kExitConverged = 0;
constexpr int kExitInternalError = 1;
constexpr int kExitBadInput = 2;
constexpr int kExitNotConverged = 3;

constexpr const char* kUsage =
    "usage: ccr <command> CASE.json [options]\n"
    "\n"
    "commands:\n"
    "  solve CASE.json [--shape-points N] [--pretty]\n"
    "      solve the case in-process and print the result JSON; N samples per robot\n"
    "      in each shape (default: the case's shape_points)\n"
    "  bench CASE.json [--repeats N]\n"
    "      time cold solves (the assembly path), warm solves (from the equilibrium with\n"
    "      every insertion 1 mm shorter) and a forward-difference tip Jacobian, on one\n"
    "      thread after a warm-up; N timed runs of each (default 30)\n"
    "\n"
    "exit status: 0 converged, 3 not converged (result still printed), 2 bad input\n"
    "(one line on stderr naming the field), 1 internal error\n";

/// Bad usage: reported as one line "ccr: <message>" on stderr, exit status 2.
struct UsageError {
  std::string message;
};

/// The command line split into the command, its positional arguments and
/// its --options (each "--name value").
struct CommandLine {
  std::string command;
  std::vector<std::string> positional;
  std::vector<std::pair<std::string, std::string>> options;
};

CommandLine parseCommandLine(int argc, char** argv) {
  CommandLine line;
  for (int i = 1; i < argc; ++i) {
    const std::string arg = argv[i];
    if (arg == "--pretty") {
      line.options.emplace_back(arg, "");
    } else if (arg.rfind("--", 0) == 0) {
      const size_t equals = arg.find('=');
      if (equals != std::string::npos) {
        line.options.emplace_back(arg.substr(0, equals), arg.substr(equals + 1));
      } else {
        if (i + 1 >= argc) throw UsageError{arg + ": needs a value"};
        line.options.emplace_back(arg, argv[++i]);
      }
    } else if (line.command.empty()) {
      line.command = arg;
    } else {
      line.positional.push_back(arg);
    }
  }
  return line;
}

int parseCount(const std::string& option, const std::string& text, int lo, int hi) {
  char* end = nullptr;
  errno = 0;
  const long value = std::strtol(text.c_str(), &end, 10);
  if (text.empty() || *end != '\0' || errno == ERANGE)
    throw UsageError{option + ": \"" + text + "\" is not an integer"};
  if (value < lo || value > hi)
    throw UsageError{option + ": " + text + " is outside [" + std::to_string(lo) + ", " + std::to_string(hi) +
                     "]"};
  return static_cast<int>(value);
}

/// The case file of a command: exactly one positional argument.
std::string caseFileArgument(const CommandLine& line) {
  if (line.positional.empty()) throw UsageError{line.command + ": missing CASE.json"};
  if (line.positional.size() > 1)
    throw UsageError{line.command + ": unexpected argument \"" + line.positional[1] + "\""};
  return line.positional.front();
}

void rejectUnknownOptions(const CommandLine& line, const std::vector<std::string>& known) {
  for (const auto& [name, value] : line.options)
    if (std::find(known.begin(), known.end(), name) == known.end())
      throw UsageError{line.command + ": unknown option " + name};
}

struct LoadedCase {
  ccr::CaseSpec spec;
  ccr::System system;
  std::vector<ccr::Actuation> actuation;
};

/// Reads, validates and builds the case; every problem is an InvalidInput.
LoadedCase loadCase(const std::string& path, std::optional<int> shape_points) {
  ccr::CaseSpec spec = ccr::loadCaseFile(path);
  if (shape_points) spec.shape_points = *shape_points;
  ccr::System system = ccr::System::build(spec);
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

std::string jsonNumber(double value) {
  if (!std::isfinite(value)) return "null";
  char buffer[32];
  std::snprintf(buffer, sizeof buffer, "%.6g", value);
  return buffer;
}

std::string jsonTimings(const Timings& t) {
  if (t.samples_us.empty()) return "null";
  return "{\"median\": " + jsonNumber(t.quantile(0.5)) + ", \"p90\": " + jsonNumber(t.quantile(0.9)) +
         ", \"min\": " + jsonNumber(*std::min_element(t.samples_us.begin(), t.samples_us.end())) + "}";
}

const char* jsonBool(bool b) { return b ? "true" : "false"; }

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
  ccr::SolveSummary cold_summary, warm_summary;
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
  const ccr::SolverState shorter_state = workspace.state();
  for (int i = 0; i < warmups + repeats; ++i) {
    const Clock::time_point start = Clock::now();
    figures.warm_summary = ccr::solve(system, q, options, workspace, &shorter_state);
    const double elapsed_us = microsecondsSince(start);
    if (i >= warmups) figures.warm.samples_us.push_back(elapsed_us);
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
      << indent << "\"jacobian_us\": " << jsonTimings(f.jacobian) << ",\n"
      << indent << "\"iterations_cold\": " << f.cold_summary.iterations << ",\n"
      << indent << "\"sweeps_cold\": " << f.cold_summary.sweeps << ",\n"
      << indent << "\"continuation_steps_cold\": " << f.cold_summary.continuation_steps << ",\n"
      << indent << "\"converged_cold\": " << jsonBool(f.cold_summary.converged) << ",\n"
      << indent << "\"iterations_warm\": " << f.warm_summary.iterations << ",\n"
      << indent << "\"sweeps_warm\": " << f.warm_summary.sweeps << ",\n"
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

int run(int argc, char** argv) {
  for (int i = 1; i < argc; ++i) {
    const std::string arg = argv[i];
    if (arg == "--help" || arg == "-h" || (i == 1 && arg == "help")) {
      std::cout << kUsage;
      return kExitConverged;
    }
    if (arg == "--server" || arg.rfind("--server=", 0) == 0) return ccr::cli::runRemote(argc, argv);
  }
  const CommandLine line = parseCommandLine(argc, argv);
  if (line.command.empty()) throw UsageError{"missing command; try ccr --help"};
  if (line.command == "solve") return runSolve(line);
  if (line.command == "bench") return runBench(line);
  if (line.command == "jacobian" || line.command == "ik" || line.command == "workspace")
    throw UsageError{line.command + ": not built yet"};
  throw UsageError{"unknown command \"" + line.command + "\"; try ccr --help"};
}

/// Errors go out as exactly one line, whatever a name quoted in them holds.
std::string oneLine(std::string message) {
  for (char& c : message)
    if (c == '\n' || c == '\r') c = ' ';
  return message;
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
