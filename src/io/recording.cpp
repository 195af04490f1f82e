// Tracker recordings (recording.hpp): JSON lines and CSV, read with every
// problem named by its line and field, written to read back exactly.
#include "ccr/recording.hpp"

#include <google/protobuf/struct.pb.h>
#include <google/protobuf/util/json_util.h>

#include <cmath>
#include <fstream>
#include <map>
#include <sstream>

#include "io/json_scan.hpp"
#include "numerics/number_text.hpp"

namespace ccr {
namespace {

using google::protobuf::ListValue;
using google::protobuf::Struct;
using google::protobuf::Value;

[[noreturn]] void fail(int line, const std::string& field, const std::string& reason) {
  const std::string where = "line " + std::to_string(line);
  throw InvalidInput(FieldError{field.empty() ? where : where + ": " + field, reason});
}

std::string member(const std::string& path, const std::string& name) {
  return path.empty() ? name : path + "." + name;
}
std::string indexed(const std::string& path, size_t i) { return path + "[" + std::to_string(i) + "]"; }

/// A sample's checks against the case that do not depend on the format.
class SampleChecker {
 public:
  explicit SampleChecker(const CaseSpec& spec) : spec_(spec) {
    for (size_t i = 0; i < spec.robots.size(); ++i) robots_[spec.robots[i].name] = i;
  }

  double number(double v, int line, const std::string& field) const {
    if (!std::isfinite(v)) fail(line, field, numberText(v) + " is not a finite number");
    return v;
  }

  void robotCount(size_t count, int line) const {
    if (count != spec_.robots.size())
      fail(line, "actuation",
           "has " + std::to_string(count) + " entries; the case has " + std::to_string(spec_.robots.size()) +
               " robots (one entry per robot, in case order)");
  }

  void trackedRobot(const std::string& name, int line, const std::string& field,
                    const std::vector<TrackedPose>& before) const {
    if (robots_.count(name) == 0) fail(line, field, "unknown robot \"" + name + "\"");
    for (const TrackedPose& t : before)
      if (t.robot == name) fail(line, field, "robot \"" + name + "\" is tracked twice in one sample");
  }

  void unitQuat(const Quat& q, int line, const std::string& field) const {
    if (std::abs(q.norm() - 1.0) > 1e-3)
      fail(line, field, "has norm " + numberText(q.norm()) + "; an orientation needs a unit quaternion");
  }

  void time(double t, int line) {
    if (have_time_ && t < last_time_)
      fail(line, "time_s", numberText(t) + " is before the previous sample's " + numberText(last_time_));
    have_time_ = true;
    last_time_ = t;
  }

 private:
  const CaseSpec& spec_;
  std::map<std::string, size_t> robots_;
  bool have_time_ = false;
  double last_time_ = 0.0;
};

const Value& field(const Struct& s, const std::string& name, int line, const std::string& path) {
  auto it = s.fields().find(name);
  if (it == s.fields().end()) fail(line, member(path, name), "is missing");
  return it->second;
}

double numberValue(const Value& v, int line, const std::string& path, const SampleChecker& check) {
  if (v.kind_case() != Value::kNumberValue) fail(line, path, "must be a number");
  return check.number(v.number_value(), line, path);
}

const ListValue& listValue(const Value& v, int line, const std::string& path) {
  if (v.kind_case() != Value::kListValue) fail(line, path, "must be an array");
  return v.list_value();
}

const Struct& structValue(const Value& v, int line, const std::string& path) {
  if (v.kind_case() != Value::kStructValue) fail(line, path, "must be an object");
  return v.struct_value();
}

void onlyKnownKeys(const Struct& s, std::initializer_list<const char*> keys, int line,
                   const std::string& path) {
  for (const auto& [key, value] : s.fields()) {
    bool known = false;
    for (const char* k : keys) known = known || key == k;
    if (!known) fail(line, member(path, key), "unknown field of a recording sample");
  }
}

template <int N>
Eigen::Matrix<double, N, 1> fixedArray(const Value& v, int line, const std::string& path,
                                       const SampleChecker& check) {
  const ListValue& list = listValue(v, line, path);
  if (list.values_size() != N)
    fail(line, path, "has " + std::to_string(list.values_size()) + " numbers; it needs " + std::to_string(N));
  Eigen::Matrix<double, N, 1> out;
  for (int i = 0; i < N; ++i) out(i) = numberValue(list.values(i), line, indexed(path, i), check);
  return out;
}

RecordingSample parseJsonSample(const std::string& text, int line, SampleChecker& check) {
  if (auto error = scanJson(text, nullptr, "recording format")) fail(line, error->path, error->reason);
  Value root;
  google::protobuf::util::JsonParseOptions options;
  if (!google::protobuf::util::JsonStringToMessage(text, &root, options).ok())
    fail(line, "", "is not a JSON value");
  const Struct& sample = structValue(root, line, "");
  onlyKnownKeys(sample, {"time_s", "actuation", "tracked"}, line, "");
  RecordingSample out;
  out.time_s = numberValue(field(sample, "time_s", line, ""), line, "time_s", check);
  const ListValue& actuation = listValue(field(sample, "actuation", line, ""), line, "actuation");
  check.robotCount(static_cast<size_t>(actuation.values_size()), line);
  for (int i = 0; i < actuation.values_size(); ++i) {
    const std::string path = indexed("actuation", i);
    const Struct& a = structValue(actuation.values(i), line, path);
    onlyKnownKeys(a, {"insertion_mm", "rotation_rad", "curvature_per_mm"}, line, path);
    Actuation q;
    // Left out: 0, as the case format reads a left-out actuation value.
    auto read = [&](const char* name, double& to) {
      auto it = a.fields().find(name);
      if (it != a.fields().end()) to = numberValue(it->second, line, member(path, name), check);
    };
    read("insertion_mm", q.insertion_mm);
    read("rotation_rad", q.rotation_rad);
    read("curvature_per_mm", q.curvature_per_mm);
    out.actuation.push_back(q);
  }
  if (auto it = sample.fields().find("tracked"); it != sample.fields().end()) {
    const ListValue& tracked = listValue(it->second, line, "tracked");
    for (int i = 0; i < tracked.values_size(); ++i) {
      const std::string path = indexed("tracked", i);
      const Struct& t = structValue(tracked.values(i), line, path);
      onlyKnownKeys(t, {"robot", "position_mm", "orientation_wxyz"}, line, path);
      const Value& robot = field(t, "robot", line, path);
      if (robot.kind_case() != Value::kStringValue) fail(line, member(path, "robot"), "must be a string");
      check.trackedRobot(robot.string_value(), line, member(path, "robot"), out.tracked);
      TrackedPose pose;
      pose.robot = robot.string_value();
      pose.position_mm =
          fixedArray<3>(field(t, "position_mm", line, path), line, member(path, "position_mm"), check);
      if (auto o = t.fields().find("orientation_wxyz"); o != t.fields().end()) {
        const Eigen::Vector4d wxyz = fixedArray<4>(o->second, line, member(path, "orientation_wxyz"), check);
        const Quat q(wxyz(0), wxyz(1), wxyz(2), wxyz(3));
        check.unitQuat(q, line, member(path, "orientation_wxyz"));
        pose.orientation_wxyz = q;
      }
      out.tracked.push_back(pose);
    }
  }
  check.time(out.time_s, line);
  return out;
}

std::vector<std::string> splitCsv(const std::string& line) {
  std::vector<std::string> cells;
  std::string cell;
  std::istringstream in(line);
  while (std::getline(in, cell, ',')) {
    const size_t a = cell.find_first_not_of(" \t\r");
    const size_t b = cell.find_last_not_of(" \t\r");
    cells.push_back(a == std::string::npos ? "" : cell.substr(a, b - a + 1));
  }
  if (!line.empty() && line.back() == ',') cells.emplace_back();
  return cells;
}

bool blank(const std::string& line) { return line.find_first_not_of(" \t\r") == std::string::npos; }

void requireSamples(const Recording& recording) {
  if (recording.samples.empty()) throw InvalidInput(FieldError{"recording", "has no samples"});
}

std::string number(double v) { return numberText(v); }

}  // namespace

Recording parseRecordingJsonl(const std::string& text, const CaseSpec& spec) {
  SampleChecker check(spec);
  Recording recording;
  std::istringstream in(text);
  std::string line;
  for (int n = 1; std::getline(in, line); ++n) {
    if (blank(line)) continue;
    recording.samples.push_back(parseJsonSample(line, n, check));
    recording.samples.back().line = n;
  }
  requireSamples(recording);
  return recording;
}

std::string recordingCsvHeader(const CaseSpec& spec) {
  std::string out = "time_s";
  for (size_t i = 0; i < spec.robots.size(); ++i)
    for (const char* a : {"insertion_mm", "rotation_rad", "curvature_per_mm"})
      out += ",actuation[" + std::to_string(i) + "]." + a;
  for (const RobotSpec& robot : spec.robots) {
    for (int k = 0; k < 3; ++k) out += ",tracked." + robot.name + ".position_mm[" + std::to_string(k) + "]";
    for (int k = 0; k < 4; ++k)
      out += ",tracked." + robot.name + ".orientation_wxyz[" + std::to_string(k) + "]";
  }
  return out;
}

Recording parseRecordingCsv(const std::string& text, const CaseSpec& spec) {
  SampleChecker check(spec);
  std::istringstream in(text);
  std::string line;
  int n = 0;
  std::vector<std::string> header;
  while (header.empty() && std::getline(in, line)) {
    ++n;
    if (!blank(line)) header = splitCsv(line);
  }
  if (header.empty()) throw InvalidInput(FieldError{"recording", "has no CSV header line"});
  const std::vector<std::string> expected = splitCsv(recordingCsvHeader(spec));
  if (header.size() != expected.size())
    fail(n, "header",
         "has " + std::to_string(header.size()) + " columns; the case's robots need " +
             std::to_string(expected.size()) + " (" + recordingCsvHeader(spec) + ")");
  for (size_t c = 0; c < header.size(); ++c)
    if (header[c] != expected[c])
      fail(n, "header",
           "column " + std::to_string(c + 1) + " is \"" + header[c] + "\", expected \"" + expected[c] + "\"");
  const size_t robots = spec.robots.size();
  Recording recording;
  while (std::getline(in, line)) {
    ++n;
    if (blank(line)) continue;
    const std::vector<std::string> cells = splitCsv(line);
    if (cells.size() != header.size())
      fail(n, "",
           "has " + std::to_string(cells.size()) + " cells; the header has " + std::to_string(header.size()));
    auto cell = [&](size_t c, bool& present) {
      present = !cells[c].empty();
      if (!present) return 0.0;
      char* end = nullptr;
      const double v = std::strtod(cells[c].c_str(), &end);
      if (end == cells[c].c_str() || *end != '\0') fail(n, header[c], "\"" + cells[c] + "\" is not a number");
      return check.number(v, n, header[c]);
    };
    bool present = false;
    RecordingSample sample;
    sample.line = n;
    sample.time_s = cell(0, present);
    if (!present) fail(n, "time_s", "is missing");
    for (size_t i = 0; i < robots; ++i) {
      Actuation q;
      q.insertion_mm = cell(1 + 3 * i, present);
      q.rotation_rad = cell(2 + 3 * i, present);
      q.curvature_per_mm = cell(3 + 3 * i, present);
      sample.actuation.push_back(q);
    }
    for (size_t i = 0; i < robots; ++i) {
      const size_t first = 1 + 3 * robots + 7 * i;
      int given = 0;
      TrackedPose pose;
      pose.robot = spec.robots[i].name;
      for (int k = 0; k < 3; ++k) {
        pose.position_mm(k) = cell(first + k, present);
        given += present;
      }
      if (given == 0) {
        for (int k = 0; k < 4; ++k)
          if (!cells[first + 3 + k].empty()) fail(n, header[first + 3 + k], "is given without a position");
        continue;
      }
      if (given != 3) fail(n, header[first], "a position needs all three cells");
      Eigen::Vector4d wxyz;
      int orientation = 0;
      for (int k = 0; k < 4; ++k) {
        wxyz(k) = cell(first + 3 + k, present);
        orientation += present;
      }
      if (orientation != 0 && orientation != 4)
        fail(n, header[first + 3], "an orientation needs all four cells or none");
      if (orientation == 4) {
        const Quat q(wxyz(0), wxyz(1), wxyz(2), wxyz(3));
        check.unitQuat(q, n, header[first + 3]);
        pose.orientation_wxyz = q;
      }
      sample.tracked.push_back(pose);
    }
    check.time(sample.time_s, n);
    recording.samples.push_back(std::move(sample));
  }
  requireSamples(recording);
  return recording;
}

Recording loadRecordingFile(const std::string& path, const CaseSpec& spec) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InvalidInput(FieldError{"recording", "cannot read " + path});
  std::ostringstream text;
  text << in.rdbuf();
  const bool csv = path.size() >= 4 && path.compare(path.size() - 4, 4, ".csv") == 0;
  return csv ? parseRecordingCsv(text.str(), spec) : parseRecordingJsonl(text.str(), spec);
}

std::string recordingLine(const RecordingSample& sample) {
  std::string out = "{\"time_s\":" + number(sample.time_s) + ",\"actuation\":[";
  for (size_t i = 0; i < sample.actuation.size(); ++i) {
    const Actuation& q = sample.actuation[i];
    if (i > 0) out += ",";
    out += "{\"insertion_mm\":" + number(q.insertion_mm) + ",\"rotation_rad\":" + number(q.rotation_rad) +
           ",\"curvature_per_mm\":" + number(q.curvature_per_mm) + "}";
  }
  out += "],\"tracked\":[";
  for (size_t i = 0; i < sample.tracked.size(); ++i) {
    const TrackedPose& t = sample.tracked[i];
    if (i > 0) out += ",";
    out += "{\"robot\":" + jsonStringLiteral(t.robot) + ",\"position_mm\":[" + number(t.position_mm.x()) +
           "," + number(t.position_mm.y()) + "," + number(t.position_mm.z()) + "]";
    if (t.orientation_wxyz) {
      const Quat& q = *t.orientation_wxyz;
      out += ",\"orientation_wxyz\":[" + number(q.w()) + "," + number(q.x()) + "," + number(q.y()) + "," +
             number(q.z()) + "]";
    }
    out += "}";
  }
  return out + "]}";
}

std::string recordingCsvLine(const RecordingSample& sample, const CaseSpec& spec) {
  std::string out = number(sample.time_s);
  for (const Actuation& q : sample.actuation)
    out += "," + number(q.insertion_mm) + "," + number(q.rotation_rad) + "," + number(q.curvature_per_mm);
  for (const RobotSpec& robot : spec.robots) {
    const TrackedPose* pose = nullptr;
    for (const TrackedPose& t : sample.tracked)
      if (t.robot == robot.name) pose = &t;
    if (!pose) {
      out += ",,,,,,,";
      continue;
    }
    for (int k = 0; k < 3; ++k) out += "," + number(pose->position_mm(k));
    if (pose->orientation_wxyz) {
      const Quat& q = *pose->orientation_wxyz;
      out += "," + number(q.w()) + "," + number(q.x()) + "," + number(q.y()) + "," + number(q.z());
    } else {
      out += ",,,,";
    }
  }
  return out;
}

}  // namespace ccr
