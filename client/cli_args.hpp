// Command-line pieces shared by the in-process `ccr` commands and the
// `ccr --server` mode, so that both reject bad flags with the same words.
#pragma once

#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <string>
#include <vector>

namespace ccr::cli {

/// Bad usage: reported as one line "ccr: <message>" on stderr, exit status 2.
struct UsageError {
  std::string message;
};

/// "X,Y,Z": exactly `count` finite numbers for flag `option`; `shape` names
/// them in the message (e.g. "X,Y,Z").
inline std::vector<double> parseNumbers(const std::string& option, const std::string& text, int count,
                                        const char* shape) {
  std::vector<double> values;
  size_t start = 0;
  for (;;) {
    const size_t comma = text.find(',', start);
    const std::string part =
        text.substr(start, comma == std::string::npos ? std::string::npos : comma - start);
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
    if (comma == std::string::npos) break;
    start = comma + 1;
  }
  if (static_cast<int>(values.size()) != count)
    throw UsageError{option + ": expected " + std::to_string(count) + " comma-separated numbers " + shape +
                     ", got " + std::to_string(values.size())};
  return values;
}

}  // namespace ccr::cli
