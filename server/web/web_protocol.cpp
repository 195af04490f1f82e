#include "web/web_protocol.hpp"

#include <google/protobuf/struct.pb.h>
#include <google/protobuf/util/json_util.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <sstream>

namespace ccr::server::web {
namespace {

namespace pb = google::protobuf;

const char* kindName(const pb::Value& v) {
  switch (v.kind_case()) {
    case pb::Value::kNullValue:
      return "null";
    case pb::Value::kNumberValue:
      return "a number";
    case pb::Value::kStringValue:
      return "a string";
    case pb::Value::kBoolValue:
      return "a boolean";
    case pb::Value::kStructValue:
      return "an object";
    case pb::Value::kListValue:
      return "an array";
    default:
      return "nothing";
  }
}

double numberField(const pb::Struct& object, const std::string& key, const std::string& path) {
  const auto it = object.fields().find(key);
  if (it == object.fields().end()) throw BadMessage(path, "is missing (a number is required)");
  if (it->second.kind_case() != pb::Value::kNumberValue)
    throw BadMessage(path, std::string("must be a number, not ") + kindName(it->second));
  return it->second.number_value();
}

int64_t integerField(const pb::Value& v, const std::string& path, double lo, double hi) {
  if (v.kind_case() != pb::Value::kNumberValue)
    throw BadMessage(path, std::string("must be an integer, not ") + kindName(v));
  const double x = v.number_value();
  if (!(x == std::floor(x)) || x < lo || x > hi)
    throw BadMessage(path, jsonNumber(x) + " is not an integer in " + jsonNumber(lo) + ".." + jsonNumber(hi));
  return static_cast<int64_t>(x);
}

void rejectUnknown(const pb::Struct& object, const std::vector<std::string>& known, const std::string& at) {
  // Sorted, so that the error names the same field every time.
  std::vector<std::string> keys;
  for (const auto& [key, value] : object.fields()) keys.push_back(key);
  std::sort(keys.begin(), keys.end());
  for (const std::string& key : keys)
    if (std::find(known.begin(), known.end(), key) == known.end()) {
      std::string list;
      for (const std::string& k : known) list += (list.empty() ? "" : ", ") + k;
      throw BadMessage(at.empty() ? key : at + "." + key, "unknown field (known: " + list + ")");
    }
}

void vec(std::ostringstream& out, const double* v, int n) {
  out << "[";
  for (int i = 0; i < n; ++i) out << (i ? "," : "") << jsonNumber(v[i]);
  out << "]";
}

void range(std::ostringstream& out, const char* name, const Range& r) {
  out << "\"" << name << "\":[" << jsonNumber(r.lo) << "," << jsonNumber(r.hi) << "]";
}

void point(std::ostringstream& out, const PointRef& p) {
  if (p.isObject())
    out << "{\"object\":" << p.object << "}";
  else
    out << "{\"robot\":" << p.robot << ",\"segment\":" << p.segment << "}";
}

}  // namespace

std::string jsonString(const std::string& text) {
  std::string out = "\"";
  for (const char c : text) {
    switch (c) {
      case '"':
        out += "\\\"";
        break;
      case '\\':
        out += "\\\\";
        break;
      case '\n':
        out += "\\n";
        break;
      case '\r':
        out += "\\r";
        break;
      case '\t':
        out += "\\t";
        break;
      default:
        if (static_cast<unsigned char>(c) < 0x20) {
          char buffer[8];
          std::snprintf(buffer, sizeof buffer, "\\u%04x",
                        static_cast<unsigned>(static_cast<unsigned char>(c)));
          out += buffer;
        } else {
          out += c;
        }
    }
  }
  return out + "\"";
}

std::string jsonNumber(double value) {
  if (!std::isfinite(value)) return "null";
  char buffer[32];
  std::snprintf(buffer, sizeof buffer, "%.17g", value);
  return buffer;
}

SolveRequest parseSolveRequest(const std::string& text, std::optional<int64_t>* id_out) {
  pb::Value root;
  pb::util::JsonParseOptions options;
  const auto status = pb::util::JsonStringToMessage(text, &root, options);
  if (!status.ok()) {
    std::string reason(status.message());
    std::replace(reason.begin(), reason.end(), '\n', ' ');
    throw BadMessage("", "not valid JSON (" + reason + ")");
  }
  if (root.kind_case() != pb::Value::kStructValue)
    throw BadMessage("", std::string("must be a JSON object, not ") + kindName(root));
  const pb::Struct& message = root.struct_value();
  const auto& fields = message.fields();

  SolveRequest request;
  if (const auto it = fields.find("id");
      it != fields.end() && it->second.kind_case() != pb::Value::kNullValue) {
    request.id = integerField(it->second, "id", 0, 9007199254740992.0);
    *id_out = request.id;
  }
  const auto type = fields.find("type");
  if (type == fields.end())
    throw BadMessage("type", "is missing (the only message a page sends is \"solve\")");
  if (type->second.kind_case() != pb::Value::kStringValue)
    throw BadMessage("type", std::string("must be a string, not ") + kindName(type->second));
  if (type->second.string_value() != "solve")
    throw BadMessage("type",
                     jsonString(type->second.string_value()) + " is not a message type (only \"solve\")");
  rejectUnknown(message, {"type", "id", "system", "shape_points", "actuation"}, "");

  if (const auto it = fields.find("system"); it != fields.end()) {
    if (it->second.kind_case() != pb::Value::kStringValue || it->second.string_value().empty())
      throw BadMessage("system",
                       std::string("must be a system id (a non-empty string), not ") + kindName(it->second));
    request.system = it->second.string_value();
  }
  if (const auto it = fields.find("shape_points"); it != fields.end())
    request.shape_points = static_cast<int>(integerField(it->second, "shape_points", 2, 2000));

  const auto actuation = fields.find("actuation");
  if (actuation == fields.end())
    throw BadMessage("actuation",
                     "is missing (one {insertion_mm, rotation_rad, curvature_per_mm} per robot)");
  if (actuation->second.kind_case() != pb::Value::kListValue)
    throw BadMessage("actuation", std::string("must be an array, not ") + kindName(actuation->second));
  const pb::ListValue& list = actuation->second.list_value();
  if (list.values_size() == 0 || list.values_size() > 64)
    throw BadMessage("actuation",
                     "has " + std::to_string(list.values_size()) + " entries (1..64, one per robot)");
  for (int i = 0; i < list.values_size(); ++i) {
    const std::string at = "actuation[" + std::to_string(i) + "]";
    const pb::Value& entry = list.values(i);
    if (entry.kind_case() != pb::Value::kStructValue)
      throw BadMessage(at, std::string("must be an object, not ") + kindName(entry));
    const pb::Struct& robot = entry.struct_value();
    rejectUnknown(robot, {"insertion_mm", "rotation_rad", "curvature_per_mm"}, at);
    Actuation q;
    q.insertion_mm = numberField(robot, "insertion_mm", at + ".insertion_mm");
    q.rotation_rad = numberField(robot, "rotation_rad", at + ".rotation_rad");
    q.curvature_per_mm = numberField(robot, "curvature_per_mm", at + ".curvature_per_mm");
    request.actuation.push_back(q);
  }
  return request;
}

std::string errorMessage(const std::optional<int64_t>& id, const std::string& field,
                         const std::string& text) {
  return "{\"type\":\"error\",\"id\":" + (id ? std::to_string(*id) : std::string("null")) +
         ",\"field\":" + jsonString(field) + ",\"message\":" + jsonString(text) + "}";
}

std::string supersededMessage(const std::optional<int64_t>& id) {
  return "{\"type\":\"superseded\",\"id\":" + (id ? std::to_string(*id) : std::string("null")) + "}";
}

std::string helloMessage(const std::vector<std::shared_ptr<const SystemEntry>>& systems, bool live,
                         double live_rate_hz) {
  std::ostringstream out;
  out << "{\"type\":\"hello\",\"protocol\":1,\"live\":" << (live ? "true" : "false")
      << ",\"live_rate_hz\":" << jsonNumber(live_rate_hz) << ",\"systems\":[";
  for (size_t k = 0; k < systems.size(); ++k) {
    const SystemEntry& entry = *systems[k];
    const System& system = *entry.system;
    out << (k ? "," : "") << "{\"id\":" << jsonString(entry.id) << ",\"robots\":[";
    for (size_t r = 0; r < system.robots().size(); ++r) {
      const Robot& robot = system.robots()[r];
      const Actuation& q = robot.nominal_actuation;
      out << (r ? "," : "") << "{\"name\":" << jsonString(robot.name) << ",\"base_mm\":";
      vec(out, robot.base.p.data(), 3);
      const Vec3 direction = robot.base.R.col(2);
      out << ",\"insertion_direction\":";
      vec(out, direction.data(), 3);
      out << ",\"segments\":[";
      for (size_t s = 0; s < robot.segments.size(); ++s)
        out << (s ? "," : "") << "{\"name\":" << jsonString(robot.segments[s].name)
            << ",\"length_mm\":" << jsonNumber(robot.segments[s].length_mm)
            << (robot.segments[s].outer_diameter_mm > 0.0
                    ? ",\"outer_diameter_mm\":" + jsonNumber(robot.segments[s].outer_diameter_mm)
                    : std::string())
            << "}";
      out << "],\"limits\":{";
      range(out, "insertion_mm", robot.limits.insertion_mm);
      out << ",";
      range(out, "rotation_rad", robot.limits.rotation_rad);
      out << ",";
      range(out, "curvature_per_mm", robot.limits.curvature_per_mm);
      out << "},\"actuation\":{\"insertion_mm\":" << jsonNumber(q.insertion_mm)
          << ",\"rotation_rad\":" << jsonNumber(q.rotation_rad)
          << ",\"curvature_per_mm\":" << jsonNumber(q.curvature_per_mm) << "}}";
    }
    out << "],\"objects\":[";
    for (size_t o = 0; o < system.objects().size(); ++o)
      out << (o ? "," : "") << jsonString(system.objects()[o].name);
    out << "],\"couplings\":[";
    for (size_t c = 0; c < system.couplings().size(); ++c) {
      const Coupling& coupling = system.couplings()[c];
      out << (c ? "," : "") << "{\"kind\":\""
          << (coupling.kind == CouplingKind::kWeld ? "WELD" : "AXIAL_REVOLUTE") << "\",\"a\":";
      point(out, coupling.a);
      out << ",\"b\":";
      point(out, coupling.b);
      out << "}";
    }
    out << "]}";
  }
  out << "]}";
  return out.str();
}

std::string solutionMessage(const SolveRequest& request, const std::string& result_json, bool warm_started,
                            double server_time_us) {
  std::ostringstream out;
  out << "{\"type\":\"solution\",\"id\":" << (request.id ? std::to_string(*request.id) : std::string("null"))
      << ",\"system\":" << jsonString(request.system) << ",\"actuation\":[";
  for (size_t r = 0; r < request.actuation.size(); ++r) {
    const Actuation& q = request.actuation[r];
    out << (r ? "," : "") << "{\"insertion_mm\":" << jsonNumber(q.insertion_mm)
        << ",\"rotation_rad\":" << jsonNumber(q.rotation_rad)
        << ",\"curvature_per_mm\":" << jsonNumber(q.curvature_per_mm) << "}";
  }
  out << "],\"warm_started\":" << (warm_started ? "true" : "false")
      << ",\"server_time_us\":" << jsonNumber(server_time_us) << ",\"result\":" << result_json << "}";
  return out.str();
}

}  // namespace ccr::server::web
