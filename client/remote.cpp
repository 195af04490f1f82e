#include "remote.hpp"
#include "cli_args.hpp"

#include <google/protobuf/util/json_util.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <iostream>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include "ccr/case_io.hpp"
#include "ccr/math.hpp"
#include "ccr/validate.hpp"
#include "ccr_client.hpp"

namespace ccr::cli {

const char* const kRemoteUsage =
    "usage: ccr --server HOST:PORT [connection options] <command> ...\n"
    "\n"
    "commands (the same JSON and exit status as in-process):\n"
    "  solve CASE.json [--shape-points N] [--pretty]\n"
    "  jacobian CASE.json [--tip ROBOT]\n"
    "  ik CASE.json --target-position-mm X,Y,Z [--target-orientation-wxyz W,X,Y,Z] [--free LIST]\n"
    "     [--tip ROBOT] [--tolerance-mm T] [--max-iterations N] [--restarts N]\n"
    "  workspace CASE.json [--samples N] [--robot NAME] [--vary LIST] [--csv FILE]\n"
    "  dexterity CASE.json --point-mm X,Y,Z [--samples N] [--vary LIST] [--free LIST] [--tip ROBOT]\n"
    "  (--svg plots are drawn in-process only)\n"
    "only against a server:\n"
    "  health [SERVICE]          grpc.health.v1 status ({\"status\": \"SERVING\"}; exit 3 if not serving)\n"
    "  systems                   the registered systems (ListSystems)\n"
    "  register ID CASE.json     register the case's system under ID; requests may then send\n"
    "                            {\"system_id\": ID, \"actuation\": [...]} instead of the description\n"
    "\n"
    "connection options:\n"
    "  --timeout-ms N            deadline of the call (default none)\n"
    "  --tls                     use TLS with the system's roots\n"
    "  --tls-ca FILE             use TLS, trusting this CA (PEM)\n"
    "  --tls-cert FILE --tls-key FILE   client certificate (mutual TLS)\n"
    "  --tls-server-name NAME    the name the server certificate carries, if not HOST\n"
    "\n"
    "exit status: 0 converged / serving, 3 not converged / not serving, 2 bad input (one line on\n"
    "stderr naming the field), 1 the server could not be reached or failed\n";

namespace {

constexpr int kExitOk = 0;
constexpr int kExitFailed = 1;
constexpr int kExitBadInput = 2;
constexpr int kExitNotConverged = 3;

/// A failed call: its status decides the exit code.
struct CallFailed {
  grpc::Status status;
};

const std::vector<std::string> kFlagsWithoutValue = {"--pretty", "--tls", "--help"};

const std::vector<std::string> kConnectionOptions = {
    "--server", "--timeout-ms", "--tls", "--tls-ca", "--tls-cert", "--tls-key", "--tls-server-name"};

/// Refuses options of `line` other than `known` and the connection's.
void allowOnly(const CommandLine& line, std::vector<std::string> known) {
  known.insert(known.end(), kConnectionOptions.begin(), kConnectionOptions.end());
  rejectUnknownOptions(line, known);
}

/// The case file as the message the server reads; a malformed document is
/// refused here with the same message as in-process.
v1::Case readCaseMessage(const std::string& path) {
  std::ifstream file(path, std::ios::binary);
  if (!file) throw InvalidInput(FieldError{path, "cannot open the case file"});
  std::stringstream text;
  text << file.rdbuf();
  return caseMessageFromJson(text.str());
}

ClientOptions connection(const CommandLine& line) {
  ClientOptions options;
  options.target = *line.option("--server");
  if (options.target.empty()) throw UsageError{"--server: needs HOST:PORT"};
  if (auto t = line.option("--timeout-ms"))
    options.timeout = std::chrono::milliseconds(parseCount("--timeout-ms", *t, 1, 1 << 30));
  options.tls = line.has("--tls");
  options.tls_ca_file = line.option("--tls-ca").value_or("");
  options.tls_cert_file = line.option("--tls-cert").value_or("");
  options.tls_key_file = line.option("--tls-key").value_or("");
  options.tls_server_name = line.option("--tls-server-name").value_or("");
  if (options.tls_cert_file.empty() != options.tls_key_file.empty())
    throw UsageError{"--tls-cert and --tls-key: give both or neither"};
  return options;
}

void check(const grpc::Status& status) {
  if (!status.ok()) throw CallFailed{status};
}

// JSON printing as the in-process commands print it (17 significant digits).
std::string jsonExact(double value) {
  if (!std::isfinite(value)) return "null";
  char buffer[32];
  std::snprintf(buffer, sizeof buffer, "%.17g", value);
  return buffer;
}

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

std::string jsonRow(const google::protobuf::RepeatedField<double>& values, int first, int count) {
  std::string out = "[";
  for (int i = 0; i < count; ++i) out += (i ? ", " : "") + jsonExact(values.Get(first + i));
  return out + "]";
}

std::string messageJson(const google::protobuf::Message& message, bool pretty) {
  google::protobuf::util::JsonPrintOptions options;
  options.preserve_proto_field_names = true;
  options.always_print_primitive_fields = true;
  options.add_whitespace = pretty;
  std::string out;
  (void)google::protobuf::util::MessageToJsonString(message, &out, options);
  return out;
}

// ---------------------------------------------------------------------------
// commands
// ---------------------------------------------------------------------------

int remoteSolve(Client& client, const CommandLine& line) {
  allowOnly(line, {"--shape-points", "--pretty"});
  v1::Case request = readCaseMessage(caseFileArgument(line));
  if (auto n = line.option("--shape-points"))
    request.set_shape_points(parseCount("--shape-points", *n, 0, kMaxShapePoints));
  v1::SolveResult result;
  check(client.solve(request, &result));
  // The document an in-process solve prints: the server's seeding report
  // is not part of it.
  result.clear_warm_start();
  std::cout << solveResultToJson(result, line.has("--pretty")) << "\n";
  return result.converged() ? kExitOk : kExitNotConverged;
}

int remoteJacobian(Client& client, const CommandLine& line) {
  allowOnly(line, {"--tip"});
  v1::JacobianRequest request;
  *request.mutable_problem() = readCaseMessage(caseFileArgument(line));
  request.set_tip_robot(line.option("--tip").value_or(""));
  v1::JacobianResult j;
  check(client.jacobian(request, &j));
  const int columns = j.columns_size();
  std::ostringstream out;
  out << "{\"converged\": " << (j.converged() ? "true" : "false") << ", \"robot\": " << jsonString(j.robot())
      << ", \"rows\": [\"px\", \"py\", \"pz\", \"rx\", \"ry\", \"rz\"], \"columns\": [";
  for (int c = 0; c < columns; ++c) out << (c ? ", " : "") << jsonString(j.columns(c));
  out << "], \"jacobian\": [";
  for (int r = 0; r < 6 && j.jacobian_size() == 6 * columns; ++r)
    out << (r ? ", " : "") << jsonRow(j.jacobian(), r * columns, columns);
  out << "], \"compliance\": [";
  for (int r = 0; r < 6 && j.compliance_size() == 36; ++r)
    out << (r ? ", " : "") << jsonRow(j.compliance(), r * 6, 6);
  const auto& o = j.tip().orientation_wxyz();
  Quat q = o.size() == 4 ? Quat(o.Get(0), o.Get(1), o.Get(2), o.Get(3)) : Quat::Identity();
  q.normalize();
  const double wxyz[4] = {q.w(), q.x(), q.y(), q.z()};
  out << "], \"tip_position_mm\": "
      << (j.tip().position_mm_size() == 3 ? jsonRow(j.tip().position_mm(), 0, 3) : "null")
      << ", \"tip_orientation_wxyz\": [" << jsonExact(wxyz[0]) << ", " << jsonExact(wxyz[1]) << ", "
      << jsonExact(wxyz[2]) << ", " << jsonExact(wxyz[3]) << "]}\n";
  std::cout << out.str();
  return j.solve().converged() ? kExitOk : kExitNotConverged;
}

/// "a,b,c" as the request's repeated names.
void addNames(const std::string& list, google::protobuf::RepeatedPtrField<std::string>* out) {
  for (const std::string& name : splitList(list)) out->Add(std::string(name));
}

std::string jsonNumber(double value) {  // timings: 6 significant digits, as in-process
  if (!std::isfinite(value)) return "null";
  char buffer[32];
  std::snprintf(buffer, sizeof buffer, "%.6g", value);
  return buffer;
}

std::string jsonQuat(const google::protobuf::RepeatedField<double>& o) {
  Quat q = o.size() == 4 ? Quat(o.Get(0), o.Get(1), o.Get(2), o.Get(3)) : Quat::Identity();
  q.normalize();
  return "[" + jsonExact(q.w()) + ", " + jsonExact(q.x()) + ", " + jsonExact(q.y()) + ", " +
         jsonExact(q.z()) + "]";
}

std::string jsonVec3(const google::protobuf::RepeatedField<double>& v, int first = 0) {
  return v.size() >= first + 3 ? jsonRow(v, first, 3) : "null";
}

void rejectSvg(const CommandLine& line) {
  if (line.has("--svg"))
    throw UsageError{line.command +
                     ": --svg is drawn in-process only (run without --server); --csv works remotely"};
}

int remoteIk(Client& client, const CommandLine& line) {
  allowOnly(line, {"--target-position-mm", "--target-orientation-wxyz", "--free", "--tip", "--tolerance-mm",
                   "--max-iterations", "--restarts"});
  v1::IkRequest request;
  const IkArguments args = parseIkArguments(line);
  for (double v : args.target_position_mm) request.add_target_position_mm(v);
  if (args.target_orientation_wxyz)
    for (double v : *args.target_orientation_wxyz) request.add_target_orientation_wxyz(v);
  if (args.tolerance_mm) request.set_position_tolerance_mm(*args.tolerance_mm);
  if (args.max_iterations) request.set_max_iterations(*args.max_iterations);
  if (args.restarts) request.set_max_restarts(*args.restarts);
  *request.mutable_problem() = readCaseMessage(caseFileArgument(line));
  request.set_tip_robot(line.option("--tip").value_or(""));
  if (auto list = line.option("--free")) addNames(*list, request.mutable_free());
  v1::IkResult s;
  check(client.inverseKinematics(request, &s));
  std::ostringstream out;
  out << "{\"converged\": " << (s.converged() ? "true" : "false")
      << ", \"termination\": " << jsonString(s.termination()) << ", \"actuation\": {";
  for (int r = 0; r < s.actuation_size(); ++r) {
    const v1::Actuation& a = s.actuation(r);
    out << (r ? ", " : "") << jsonString(s.robots(r))
        << ": {\"insertion_mm\": " << jsonExact(a.insertion_mm())
        << ", \"rotation_rad\": " << jsonExact(a.rotation_rad())
        << ", \"curvature_per_mm\": " << jsonExact(a.curvature_per_mm()) << "}";
  }
  out << "}, \"position_error_mm\": " << jsonExact(s.position_error_mm())
      << ", \"orientation_error_rad\": " << jsonExact(s.orientation_error_rad())
      << ", \"tip_position_mm\": " << jsonVec3(s.tip().position_mm())
      << ", \"tip_orientation_wxyz\": " << jsonQuat(s.tip().orientation_wxyz())
      << ", \"iterations\": " << s.iterations() << ", \"solves\": " << s.solves()
      << ", \"jacobians\": " << s.jacobians() << ", \"restarts\": " << s.restarts()
      << ", \"time_us\": " << jsonNumber(s.time_us()) << "}\n";
  std::cout << out.str();
  return s.converged() ? kExitOk : kExitNotConverged;
}

int remoteWorkspace(Client& client, const CommandLine& line) {
  allowOnly(line, {"--samples", "--robot", "--csv", "--svg", "--vary"});
  rejectSvg(line);
  v1::WorkspaceRequest request;
  if (auto samples = sampleCount(line)) request.set_samples(*samples);
  *request.mutable_problem() = readCaseMessage(caseFileArgument(line));
  request.set_robot(line.option("--robot").value_or(""));
  if (auto list = line.option("--vary")) addNames(*list, request.mutable_vary());
  const auto csv_path = line.option("--csv");
  std::FILE* csv = nullptr;
  if (csv_path) {
    csv = std::fopen(csv_path->c_str(), "wb");  // opened first: a bad path fails before the sampling
    if (!csv) throw UsageError{"--csv: cannot write \"" + *csv_path + "\": " + std::strerror(errno)};
    request.set_include_tips(true);
  }
  const bool bar = isatty(STDERR_FILENO);
  v1::WorkspaceResult w;
  const grpc::Status status = client.workspace(request, &w, [bar](long long done, long long total) {
    if (!bar) return;
    const int percent = static_cast<int>(100 * done / std::max<long long>(1, total));
    std::fprintf(stderr, "\rworkspace (ccrd) %3d%% %lld/%lld", percent, done, total);
    std::fflush(stderr);
  });
  if (bar) std::fprintf(stderr, "\n");
  if (!status.ok()) {
    if (csv) std::fclose(csv);
    check(status);
  }
  if (csv) {
    std::string text;
    char row[96];
    for (int i = 0; i + 2 < w.tips_mm_size(); i += 3) {
      std::snprintf(row, sizeof row, "%.9g,%.9g,%.9g\n", w.tips_mm(i), w.tips_mm(i + 1), w.tips_mm(i + 2));
      text += row;
    }
    const bool ok = std::fwrite(text.data(), 1, text.size(), csv) == text.size();
    if (std::fclose(csv) != 0 || !ok) throw UsageError{"--csv: cannot write \"" + *csv_path + "\""};
  }
  std::ostringstream out;
  out << "{\"samples\": " << w.samples() << ", \"converged\": " << w.converged()
      << ", \"not_converged\": " << (w.samples() - w.converged())
      << ", \"bounds_mm\": {\"min\": " << (w.converged() ? jsonVec3(w.min_mm()) : "null")
      << ", \"max\": " << (w.converged() ? jsonVec3(w.max_mm()) : "null")
      << "}, \"volume_mm3\": " << jsonExact(w.volume_mm3()) << ", \"volume_method\": \"convex_hull\""
      << ", \"robot\": " << jsonString(w.robot()) << ", \"grid\": {";
  for (int i = 0; i < w.varied_size() && i < w.grid_counts_size(); ++i)
    out << (i ? ", " : "") << jsonString(w.varied(i)) << ": " << w.grid_counts(i);
  out << "}, \"cold_solves\": " << w.cold_solves() << ", \"sweeps_per_sample\": "
      << jsonNumber(static_cast<double>(w.sweeps()) / std::max<long long>(1, w.samples()))
      << ", \"time_s\": " << jsonNumber(w.time_s())
      << ", \"samples_per_s\": " << jsonNumber(w.samples() / std::max(w.time_s(), 1e-9)) << "}\n";
  std::cout << out.str();
  return w.converged() > 0 ? kExitOk : kExitNotConverged;
}

int remoteDexterity(Client& client, const CommandLine& line) {
  allowOnly(line, {"--point-mm", "--samples", "--svg", "--vary", "--free", "--tip"});
  rejectSvg(line);
  v1::DexterityRequest request;
  for (double v : dexterityPoint(line)) request.add_point_mm(v);
  if (auto samples = sampleCount(line)) request.set_samples(*samples);
  *request.mutable_problem() = readCaseMessage(caseFileArgument(line));
  request.set_tip_robot(line.option("--tip").value_or(""));
  if (auto list = line.option("--vary")) addNames(*list, request.mutable_vary());
  if (auto list = line.option("--free")) addNames(*list, request.mutable_free());
  v1::DexterityResult d;
  check(client.dexterity(request, &d));
  std::ostringstream out;
  out << "{\"samples\": " << d.samples() << ", \"converged\": " << d.converged()
      << ", \"point_mm\": " << jsonVec3(d.point_mm()) << ", \"robot\": " << jsonString(d.robot())
      << ", \"directions\": [";
  for (int i = 0; i + 2 < d.directions_size(); i += 3) out << (i ? ", " : "") << jsonVec3(d.directions(), i);
  out << "], \"cone_axis\": " << jsonVec3(d.cone_axis())
      << ", \"cone_half_angle_deg\": " << jsonExact(d.cone_half_angle_deg());
  if (d.has_single_robot_converged()) {
    out << ", \"single_robot\": {\"robot\": " << jsonString(d.robot())
        << ", \"converged\": " << (d.single_robot_converged() ? "true" : "false")
        << ", \"direction\": " << (d.single_robot_converged() ? jsonVec3(d.single_robot_direction()) : "null")
        << "}";
  }
  out << ", \"time_s\": " << jsonNumber(d.time_s()) << "}\n";
  std::cout << out.str();
  return d.converged() > 0 ? kExitOk : kExitNotConverged;
}

int remoteHealth(Client& client, const CommandLine& line) {
  allowOnly(line, {});
  if (line.positional.size() > 1)
    throw UsageError{"health: unexpected argument \"" + line.positional[1] + "\""};
  const std::string service = line.positional.empty() ? "" : line.positional[0];
  std::string status;
  check(client.health(service, &status));
  std::cout << "{\"service\": " << jsonString(service) << ", \"status\": " << jsonString(status) << "}\n";
  return status == "SERVING" ? kExitOk : kExitNotConverged;
}

int remoteSystems(Client& client, const CommandLine& line) {
  allowOnly(line, {"--pretty"});
  if (!line.positional.empty())
    throw UsageError{"systems: unexpected argument \"" + line.positional[0] + "\""};
  v1::ListSystemsResponse systems;
  check(client.listSystems(&systems));
  std::cout << messageJson(systems, line.has("--pretty")) << "\n";
  return kExitOk;
}

int remoteRegister(Client& client, const CommandLine& line) {
  allowOnly(line, {"--pretty"});
  if (line.positional.empty()) throw UsageError{"register: missing ID"};
  const v1::Case description = readCaseMessage(caseFileArgument(line, 1));
  v1::SystemInfo info;
  check(client.registerSystem(line.positional[0], description, &info));
  std::cout << messageJson(info, line.has("--pretty")) << "\n";
  return kExitOk;
}

}  // namespace

int runRemote(int argc, char** argv) {
  try {
    const CommandLine line = parseCommandLine(argc, argv, kFlagsWithoutValue);
    if (line.has("--help")) {
      std::cout << kRemoteUsage;
      return kExitOk;
    }
    if (line.command.empty())
      throw UsageError{"--server: missing command; try ccr --server HOST:PORT --help"};
    Client client(connection(line));
    try {
      if (line.command == "solve") return remoteSolve(client, line);
      if (line.command == "jacobian") return remoteJacobian(client, line);
      if (line.command == "ik") return remoteIk(client, line);
      if (line.command == "workspace") return remoteWorkspace(client, line);
      if (line.command == "dexterity") return remoteDexterity(client, line);
      if (line.command == "health") return remoteHealth(client, line);
      if (line.command == "systems") return remoteSystems(client, line);
      if (line.command == "register") return remoteRegister(client, line);
    } catch (const CallFailed& failed) {
      const grpc::Status& s = failed.status;
      if (s.error_code() == grpc::StatusCode::INVALID_ARGUMENT ||
          s.error_code() == grpc::StatusCode::NOT_FOUND) {
        // The server names the field as an in-process run would.
        std::cerr << oneLine(s.error_message()) << "\n";
        return kExitBadInput;
      }
      static const char* const kNames[] = {
          "OK",        "CANCELLED",      "UNKNOWN",           "INVALID_ARGUMENT",   "DEADLINE_EXCEEDED",
          "NOT_FOUND", "ALREADY_EXISTS", "PERMISSION_DENIED", "RESOURCE_EXHAUSTED", "FAILED_PRECONDITION",
          "ABORTED",   "OUT_OF_RANGE",   "UNIMPLEMENTED",     "INTERNAL",           "UNAVAILABLE",
          "DATA_LOSS", "UNAUTHENTICATED"};
      const int code = static_cast<int>(s.error_code());
      std::cerr << "ccr: server " << *line.option("--server") << ": "
                << (code >= 0 && code <= 16 ? kNames[code] : "UNKNOWN") << ": " << oneLine(s.error_message())
                << "\n";
      return s.error_code() == grpc::StatusCode::ALREADY_EXISTS ? kExitBadInput : kExitFailed;
    }
    throw UsageError{"unknown command \"" + line.command +
                     "\" for --server; try ccr --server HOST:PORT --help"};
  } catch (const UsageError& e) {
    std::cerr << "ccr: " << oneLine(e.message) << "\n";
    return kExitBadInput;
  } catch (const InvalidInput& e) {
    std::cerr << oneLine(e.what()) << "\n";
    return kExitBadInput;
  } catch (const std::exception& e) {
    std::cerr << "ccr: " << oneLine(e.what()) << "\n";
    return kExitFailed;
  }
}

}  // namespace ccr::cli
