// What ccr-sim-driver and ccr-sim-tracker share: the system they simulate
// (a case file, or ccrd's built-in default pair), driver ids, a stop flag
// set by SIGTERM / SIGINT, and exit codes.
#pragma once

#include <csignal>
#include <iostream>
#include <string>
#include <vector>

#include "ccr/case_io.hpp"
#include "cli_args.hpp"

namespace ccr::server {
extern const char* const kDefaultSystemJson;
}

namespace ccr::tool {

inline volatile std::sig_atomic_t g_stop = 0;

/// SIGTERM / SIGINT end the tool's loop; it then deletes its writers
/// properly (readers see the writer go at once, not after a lease).
inline void stopOnSignals() {
  std::signal(SIGTERM, [](int) { g_stop = 1; });
  std::signal(SIGINT, [](int) { g_stop = 1; });
}

inline CaseSpec loadSystemCase(const cli::CommandLine& line) {
  if (auto file = line.option("--case")) return loadCaseFile(*file);
  return parseCaseJson(server::kDefaultSystemJson);
}

/// --robot-ids a,b: the driver id of each robot in order (default: the names).
inline std::vector<std::string> driverIds(const cli::CommandLine& line, const CaseSpec& spec) {
  std::vector<std::string> ids;
  for (const RobotSpec& r : spec.robots) ids.push_back(r.name);
  if (auto list = line.option("--robot-ids")) {
    const std::vector<std::string> given = cli::splitList(*list);
    if (given.size() != ids.size())
      throw cli::UsageError{"--robot-ids: " + std::to_string(given.size()) + " ids for " +
                            std::to_string(ids.size()) + " robots"};
    for (size_t i = 0; i < given.size(); ++i) {
      if (given[i].empty()) throw cli::UsageError{"--robot-ids: id " + std::to_string(i) + " is empty"};
      ids[i] = given[i];
    }
  }
  return ids;
}

inline double positiveNumber(const cli::CommandLine& line, const std::string& option, double fallback,
                             bool allow_zero = false) {
  auto text = line.option(option);
  if (!text) return fallback;
  const double v = cli::parseNumbers(option, *text, 1, "X")[0];
  if (!(v > 0.0 || (allow_zero && v == 0.0)))
    throw cli::UsageError{option + ": " + *text + " must be " + (allow_zero ? ">= 0" : "> 0")};
  return v;
}

/// True (after printing `usage`) when --help or -h is among the arguments:
/// the tool then exits 0 without reading the others.
inline bool printedHelp(int argc, char** argv, const char* usage) {
  for (int i = 1; i < argc; ++i)
    if (std::string(argv[i]) == "--help" || std::string(argv[i]) == "-h") {
      std::cout << usage;
      return true;
    }
  return false;
}

/// Runs body, mapping errors to the contract's exit codes (2 bad input, 1 other).
template <class Body>
int guarded(const char* tool, Body body) {
  try {
    return body();
  } catch (const cli::UsageError& e) {
    std::cerr << tool << ": " << cli::oneLine(e.message) << "\n";
    return 2;
  } catch (const InvalidInput& e) {
    std::cerr << tool << ": " << cli::oneLine(e.what()) << "\n";
    return 2;
  } catch (const std::exception& e) {
    std::cerr << tool << ": " << cli::oneLine(e.what()) << "\n";
    return 1;
  }
}

}  // namespace ccr::tool
