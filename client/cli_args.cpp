#include "cli_args.hpp"

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdlib>

#include "ccr/reachable_set.hpp"

namespace ccr::cli {

std::optional<std::string> CommandLine::option(const std::string& name) const {
  std::optional<std::string> value;
  for (const auto& [n, v] : options)
    if (n == name) value = v;
  return value;
}

CommandLine parseCommandLine(int argc, char** argv, const std::vector<std::string>& flags) {
  CommandLine line;
  for (int i = 1; i < argc; ++i) {
    const std::string arg = argv[i];
    if (arg.rfind("--", 0) == 0) {
      const size_t equals = arg.find('=');
      if (equals != std::string::npos) {
        line.options.emplace_back(arg.substr(0, equals), arg.substr(equals + 1));
      } else if (std::find(flags.begin(), flags.end(), arg) != flags.end()) {
        line.options.emplace_back(arg, "");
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

void rejectUnknownOptions(const CommandLine& line, const std::vector<std::string>& known) {
  for (const auto& [name, value] : line.options)
    if (std::find(known.begin(), known.end(), name) == known.end())
      throw UsageError{line.command + ": unknown option " + name};
}

std::string caseFileArgument(const CommandLine& line, size_t index) {
  if (line.positional.size() <= index) throw UsageError{line.command + ": missing CASE.json"};
  if (line.positional.size() > index + 1)
    throw UsageError{line.command + ": unexpected argument \"" + line.positional[index + 1] + "\""};
  return line.positional[index];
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

std::vector<double> parseNumbers(const std::string& option, const std::string& text, int count,
                                 const char* shape) {
  std::vector<double> values;
  for (const std::string& part : splitList(text)) {
    char* end = nullptr;
    errno = 0;
    const double v = std::strtod(part.c_str(), &end);
    if (part.empty() || *end != '\0')
      throw UsageError{option + ": \"" + text + "\" is not " + std::to_string(count) +
                       " comma-separated numbers " + shape};
    if (!std::isfinite(v) || errno == ERANGE)
      throw UsageError{option + ": component " + std::to_string(values.size()) + " (\"" + part +
                       "\") is not a finite number"};
    values.push_back(v);
  }
  if (static_cast<int>(values.size()) != count)
    throw UsageError{option + ": expected " + std::to_string(count) + " comma-separated numbers " + shape +
                     ", got " + std::to_string(values.size())};
  return values;
}

std::vector<std::string> splitList(const std::string& list) {
  std::vector<std::string> names;
  size_t start = 0;
  for (;;) {
    const size_t comma = list.find(',', start);
    names.push_back(list.substr(start, comma == std::string::npos ? std::string::npos : comma - start));
    if (comma == std::string::npos) break;
    start = comma + 1;
  }
  return names;
}

IkArguments parseIkArguments(const CommandLine& line) {
  IkArguments args;
  const auto position = line.option("--target-position-mm");
  if (!position) throw UsageError{"ik: --target-position-mm X,Y,Z is required"};
  args.target_position_mm = parseNumbers("--target-position-mm", *position, 3, "X,Y,Z");
  if (auto text = line.option("--target-orientation-wxyz"))
    args.target_orientation_wxyz = parseNumbers("--target-orientation-wxyz", *text, 4, "W,X,Y,Z");
  if (auto text = line.option("--tolerance-mm")) {
    const double tol = parseNumbers("--tolerance-mm", *text, 1, "T")[0];
    if (!(tol > 0.0)) throw UsageError{"--tolerance-mm: " + *text + " is not positive"};
    args.tolerance_mm = tol;
  }
  if (auto text = line.option("--max-iterations"))
    args.max_iterations = parseCount("--max-iterations", *text, 1, 100000);
  if (auto text = line.option("--restarts")) args.restarts = parseCount("--restarts", *text, 0, 1000);
  return args;
}

std::optional<int> sampleCount(const CommandLine& line) {
  if (auto text = line.option("--samples"))
    return parseCount("--samples", *text, 1, static_cast<int>(kMaxWorkspaceSamples));
  return std::nullopt;
}

std::vector<double> dexterityPoint(const CommandLine& line) {
  const auto text = line.option("--point-mm");
  if (!text) throw UsageError{"dexterity: --point-mm X,Y,Z is required"};
  return parseNumbers("--point-mm", *text, 3, "X,Y,Z");
}

std::string oneLine(std::string message) {
  for (char& c : message)
    if (c == '\n' || c == '\r') c = ' ';
  return message;
}

}  // namespace ccr::cli
