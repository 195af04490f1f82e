// Command-line pieces shared by the in-process `ccr` commands and the
// `ccr --server` mode, so that both split their arguments alike and reject
// bad flags with the same words.
#pragma once

#include <optional>
#include <string>
#include <utility>
#include <vector>

namespace ccr::cli {

/// Samples per robot `ccr solve` prints when neither the case (shape_points
/// 0, its default) nor --shape-points asks for a number: enough to draw a
/// catheter's centreline, as many as the DDS bridge publishes.
constexpr int kDefaultShapePoints = 50;

/// Bad usage: reported as one line "ccr: <message>" on stderr, exit status 2.
struct UsageError {
  std::string message;
};

/// The command line split into the command, its positional arguments and
/// its --options (each "--name value", "--name=value" or a bare flag).
struct CommandLine {
  std::string command;
  std::vector<std::string> positional;
  std::vector<std::pair<std::string, std::string>> options;

  /// The value of the last `name` given (the last one wins), if any.
  std::optional<std::string> option(const std::string& name) const;
  bool has(const std::string& name) const { return option(name).has_value(); }
};

/// Splits argv[1..]; the options in `flags` take no value.
CommandLine parseCommandLine(int argc, char** argv, const std::vector<std::string>& flags);

/// Refuses any option of `line` not in `known`.
void rejectUnknownOptions(const CommandLine& line, const std::vector<std::string>& known);

/// The case file of a command: the positional argument at `index`, which
/// must be the last one.
std::string caseFileArgument(const CommandLine& line, size_t index = 0);

/// An integer in [lo, hi] for flag `option`.
int parseCount(const std::string& option, const std::string& text, int lo, int hi);

/// "X,Y,Z": exactly `count` finite numbers for flag `option`; `shape` names
/// them in the message (e.g. "X,Y,Z").
std::vector<double> parseNumbers(const std::string& option, const std::string& text, int count,
                                 const char* shape);

/// "a,b,c" as its names, empty ones kept (whoever resolves them names the
/// bad one).
std::vector<std::string> splitList(const std::string& list);

/// The options of `ik` that need no case to check. The orientation is left
/// as given; each front end builds its rotation from it.
struct IkArguments {
  std::vector<double> target_position_mm;  ///< X, Y, Z
  std::optional<std::vector<double>> target_orientation_wxyz;
  std::optional<double> tolerance_mm;
  std::optional<int> max_iterations;
  std::optional<int> restarts;
};
IkArguments parseIkArguments(const CommandLine& line);

/// --samples of `workspace` and `dexterity`, if given.
std::optional<int> sampleCount(const CommandLine& line);

/// --point-mm X,Y,Z of `dexterity` (required).
std::vector<double> dexterityPoint(const CommandLine& line);

/// Errors go out as exactly one line, whatever a name quoted in them holds.
std::string oneLine(std::string message);

}  // namespace ccr::cli
