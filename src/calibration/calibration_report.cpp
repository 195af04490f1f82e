// The calibration report as JSON (calibrationReportToJson): what
// `ccr calibrate` prints and docs/calibration.md describes field by field.
#include <cmath>
#include <string>

#include "ccr/calibration.hpp"
#include "numerics/number_text.hpp"

namespace ccr {
namespace {

class Json {
 public:
  explicit Json(bool pretty) : pretty_(pretty) {}
  std::string text;

  void open(char c) {
    text += c;
    ++depth_;
    first_ = true;
  }
  void close(char c) {
    --depth_;
    if (!first_) newline();
    text += c;
    first_ = false;
  }
  void key(const std::string& k) {
    comma();
    text += quote(k) + (pretty_ ? ": " : ":");
  }
  void item() { comma(); }
  void number(double v) { text += std::isfinite(v) ? numberText(v) : "null"; }
  void string(const std::string& s) { text += quote(s); }
  void boolean(bool b) { text += b ? "true" : "false"; }
  void raw(const std::string& json) { text += json; }

  static std::string quote(const std::string& s) { return jsonStringLiteral(s); }

 private:
  void comma() {
    if (!first_) text += ",";
    newline();
    first_ = false;
  }
  void newline() {
    if (!pretty_) return;
    text += "\n";
    text.append(2 * depth_, ' ');
  }
  bool pretty_;
  int depth_ = 0;
  bool first_ = true;
};

void statistics(Json& j, const std::string& name, const ErrorStatistics& s) {
  j.key(name);
  j.open('{');
  j.key("tracked_poses");
  j.number(s.samples);
  j.key("with_orientation");
  j.number(s.orientation_samples);
  j.key("rms_position_mm");
  j.number(s.rms_position_mm);
  j.key("worst_position_mm");
  j.number(s.worst_position_mm);
  j.key("rms_orientation_deg");
  j.number(s.rms_orientation_rad * 180.0 / M_PI);
  j.key("worst_orientation_deg");
  j.number(s.worst_orientation_rad * 180.0 / M_PI);
  j.close('}');
}

}  // namespace

std::string calibrationReportToJson(const CalibrationReport& report, bool pretty) {
  Json j(pretty);
  j.open('{');
  j.key("ok");
  j.boolean(report.ok);
  if (!report.failure.empty()) {
    j.key("failure");
    j.string(report.failure);
  }
  j.key("termination");
  j.string(report.termination);
  j.key("parameters");
  j.open('[');
  for (const ParameterEstimate& p : report.parameters) {
    j.item();
    j.open('{');
    j.key("name");
    j.string(p.name);
    j.key("unit");
    j.string(p.unit);
    j.key("nominal");
    j.number(p.nominal);
    j.key("fitted");
    j.number(p.fitted);
    j.key("std_error");
    j.number(p.std_error);
    j.key("bounds");
    j.raw("[" + numberText(p.lo) + ", " + numberText(p.hi) + "]");
    j.key("identified");
    j.boolean(p.identified);
    if (!p.note.empty()) {
      j.key("note");
      j.string(p.note);
    }
    j.close('}');
  }
  j.close(']');
  j.key("correlation");
  j.open('[');
  // One row a line: the matrix stays readable as a matrix.
  for (Eigen::Index r = 0; r < report.correlation.rows(); ++r) {
    j.item();
    std::string row = "[";
    for (Eigen::Index c = 0; c < report.correlation.cols(); ++c)
      row += (c ? ", " : "") + numberText(std::round(report.correlation(r, c) * 1e4) / 1e4);
    j.raw(row + "]");
  }
  j.close(']');
  // Pairs the recording hardly tells apart: what a lab should look at
  // first in the matrix above.
  j.key("strongly_correlated");
  j.open('[');
  for (Eigen::Index r = 0; r < report.correlation.rows(); ++r)
    for (Eigen::Index c = r + 1; c < report.correlation.cols(); ++c)
      if (std::abs(report.correlation(r, c)) > 0.95) {
        j.item();
        j.open('{');
        j.key("a");
        j.string(report.parameters[r].name);
        j.key("b");
        j.string(report.parameters[c].name);
        j.key("correlation");
        j.number(std::round(report.correlation(r, c) * 1e4) / 1e4);
        j.close('}');
      }
  j.close(']');
  j.key("fit_samples");
  j.number(report.fit_samples);
  j.key("holdout_samples");
  j.number(report.holdout_samples);
  statistics(j, "fit_before", report.fit_before);
  statistics(j, "fit_after", report.fit_after);
  statistics(j, "holdout_before", report.holdout_before);
  statistics(j, "holdout_after", report.holdout_after);
  j.key("tracker_start");
  j.string(report.tracker_start);
  j.key("iterations");
  j.number(report.iterations);
  j.key("solves");
  j.number(report.solves);
  j.key("time_s");
  j.number(report.time_s);
  j.close('}');
  return j.text;
}

}  // namespace ccr
