#include "analysis_json.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <sstream>

namespace ccr::cli {

namespace {

std::string formatted(const char* format, double value) {
  if (!std::isfinite(value)) return "null";
  char buffer[32];
  std::snprintf(buffer, sizeof buffer, format, value);
  return buffer;
}

/// ", " before every item but the first.
const char* separator(size_t index) { return index ? ", " : ""; }

}  // namespace

std::string jsonExact(double value) { return formatted("%.17g", value); }

std::string jsonNumber(double value) { return formatted("%.6g", value); }

std::string jsonString(const std::string& text) {
  std::string out = "\"";
  for (char c : text) {
    if (c == '"' || c == '\\') {
      out += '\\';
      out += c;
    } else if (static_cast<unsigned char>(c) < 0x20) {
      char escaped[8];
      std::snprintf(escaped, sizeof escaped, "\\u%04x", c);
      out += escaped;
    } else {
      out += c;
    }
  }
  return out + "\"";
}

const char* jsonBool(bool value) { return value ? "true" : "false"; }

std::string jsonArray(const double* values, int n) {
  std::string out = "[";
  for (int i = 0; i < n; ++i) out += separator(i) + jsonExact(values[i]);
  return out + "]";
}

std::string jsonVec3(const std::optional<Vec3>& v) { return v ? jsonArray(v->data(), 3) : "null"; }

std::string jsonQuat(const Quat& q) {
  const Quat u = q.normalized();
  const double wxyz[4] = {u.w(), u.x(), u.y(), u.z()};
  return jsonArray(wxyz, 4);
}

namespace {

std::string jsonRows(const std::vector<std::vector<double>>& rows) {
  std::string out = "[";
  for (size_t r = 0; r < rows.size(); ++r)
    out += separator(r) + jsonArray(rows[r].data(), static_cast<int>(rows[r].size()));
  return out + "]";
}

}  // namespace

std::string jacobianJson(const JacobianView& j) {
  std::ostringstream out;
  out << "{\"converged\": " << jsonBool(j.converged) << ", \"robot\": " << jsonString(j.robot)
      << ", \"rows\": [\"px\", \"py\", \"pz\", \"rx\", \"ry\", \"rz\"], \"columns\": [";
  for (size_t c = 0; c < j.columns.size(); ++c) out << separator(c) << jsonString(j.columns[c]);
  out << "], \"jacobian\": " << jsonRows(j.jacobian) << ", \"compliance\": " << jsonRows(j.compliance)
      << ", \"tip_position_mm\": " << jsonVec3(j.tip_position_mm)
      << ", \"tip_orientation_wxyz\": " << jsonQuat(j.tip_orientation) << "}";
  return out.str();
}

std::string ikJson(const IkView& s) {
  std::ostringstream out;
  out << "{\"converged\": " << jsonBool(s.converged) << ", \"termination\": " << jsonString(s.termination)
      << ", \"actuation\": {";
  for (size_t r = 0; r < s.actuation.size(); ++r) {
    const ActuationView& a = s.actuation[r];
    out << separator(r) << jsonString(a.robot) << ": {\"insertion_mm\": " << jsonExact(a.insertion_mm)
        << ", \"rotation_rad\": " << jsonExact(a.rotation_rad)
        << ", \"curvature_per_mm\": " << jsonExact(a.curvature_per_mm) << "}";
  }
  out << "}, \"position_error_mm\": " << jsonExact(s.position_error_mm)
      << ", \"orientation_error_rad\": " << jsonExact(s.orientation_error_rad)
      << ", \"tip_position_mm\": " << jsonVec3(s.tip_position_mm)
      << ", \"tip_orientation_wxyz\": " << jsonQuat(s.tip_orientation) << ", \"iterations\": " << s.iterations
      << ", \"solves\": " << s.solves << ", \"jacobians\": " << s.jacobians
      << ", \"restarts\": " << s.restarts << ", \"time_us\": " << jsonNumber(s.time_us) << "}";
  return out.str();
}

std::string workspaceJson(const WorkspaceView& w) {
  // Bounds of no converged sample would be NaN: null instead of [null, ...].
  const bool any = w.converged > 0;
  std::ostringstream out;
  out << "{\"samples\": " << w.samples << ", \"converged\": " << w.converged
      << ", \"not_converged\": " << (w.samples - w.converged)
      << ", \"bounds_mm\": {\"min\": " << (any ? jsonVec3(w.min_mm) : "null")
      << ", \"max\": " << (any ? jsonVec3(w.max_mm) : "null")
      << "}, \"volume_mm3\": " << jsonExact(w.volume_mm3)
      << ", \"volume_method\": \"convex_hull\", \"robot\": " << jsonString(w.robot) << ", \"grid\": {";
  for (size_t i = 0; i < w.grid.size(); ++i)
    out << separator(i) << jsonString(w.grid[i].first) << ": " << w.grid[i].second;
  out << "}, \"cold_solves\": " << w.cold_solves << ", \"sweeps_per_sample\": "
      << jsonNumber(static_cast<double>(w.sweeps) / std::max<long long>(1, w.samples))
      << ", \"time_s\": " << jsonNumber(w.time_s)
      << ", \"samples_per_s\": " << jsonNumber(w.samples / std::max(w.time_s, 1e-9));
  if (w.answer) out << ", \"answer\": " << jsonString(*w.answer);
  if (!w.unanswered.empty()) {
    out << ", \"unanswered\": [";
    for (size_t i = 0; i < w.unanswered.size(); ++i) {
      const UnansweredView& u = w.unanswered[i];
      out << separator(i) << "{\"sample\": " << u.sample << ", \"termination\": " << jsonString(u.termination)
          << ", \"residual_position_mm\": " << jsonExact(u.residual_position_mm)
          << ", \"residual_orientation_rad\": " << jsonExact(u.residual_orientation_rad)
          << ", \"actuation\": {";
      for (size_t r = 0; r < u.actuation.size(); ++r) {
        const ActuationView& a = u.actuation[r];
        out << separator(r) << jsonString(a.robot) << ": {\"insertion_mm\": " << jsonExact(a.insertion_mm)
            << ", \"rotation_rad\": " << jsonExact(a.rotation_rad)
            << ", \"curvature_per_mm\": " << jsonExact(a.curvature_per_mm) << "}";
      }
      out << "}}";
    }
    out << "]";
  }
  out << "}";
  return out.str();
}

std::string dexterityJson(const DexterityView& d) {
  std::ostringstream out;
  out << "{\"samples\": " << d.samples << ", \"converged\": " << d.converged
      << ", \"point_mm\": " << jsonVec3(d.point_mm) << ", \"robot\": " << jsonString(d.robot)
      << ", \"directions\": [";
  for (size_t i = 0; i < d.directions.size(); ++i) out << separator(i) << jsonVec3(d.directions[i]);
  out << "], \"cone_axis\": " << jsonVec3(d.cone_axis)
      << ", \"cone_half_angle_deg\": " << jsonExact(d.cone_half_angle_deg);
  if (d.single_robot) {
    const DexterityView::SingleRobot& s = *d.single_robot;
    out << ", \"single_robot\": {\"robot\": " << jsonString(d.robot)
        << ", \"converged\": " << jsonBool(s.converged)
        << ", \"direction\": " << (s.converged ? jsonVec3(s.direction) : "null") << "}";
  }
  out << ", \"time_s\": " << jsonNumber(d.time_s) << "}";
  return out.str();
}

}  // namespace ccr::cli
