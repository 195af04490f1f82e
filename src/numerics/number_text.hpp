// Text in user-facing messages and JSON: the shortest text of a number that
// reads back to the same double ("1000", "-5", "0.1"), with the JSON-mapping
// names of the non-finite values, so an error quotes the value the way the
// user wrote it; and a JSON string literal of free text (names).
#pragma once

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <string>

namespace ccr {

inline std::string numberText(double value) {
  if (std::isnan(value)) return "NaN";
  if (std::isinf(value)) return value > 0 ? "Infinity" : "-Infinity";
  char buffer[32];
  for (int digits = 15; digits <= 17; ++digits) {
    std::snprintf(buffer, sizeof buffer, "%.*g", digits, value);
    if (std::strtod(buffer, nullptr) == value) break;
  }
  return buffer;
}

/// `text` as a JSON string literal: quotes and backslashes escaped, control
/// characters as \u00XX.
inline std::string jsonStringLiteral(const std::string& text) {
  std::string out = "\"";
  for (const char c : text) {
    if (c == '"' || c == '\\') {
      out += '\\';
      out += c;
    } else if (static_cast<unsigned char>(c) < 0x20) {
      char escape[8];
      std::snprintf(escape, sizeof escape, "\\u%04x", c);
      out += escape;
    } else {
      out += c;
    }
  }
  return out + "\"";
}

}  // namespace ccr
