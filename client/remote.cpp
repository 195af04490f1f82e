#include "remote.hpp"

#include <google/protobuf/util/json_util.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstdlib>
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

struct UsageError {
  std::string message;
};

/// A failed call: its status decides the exit code.
struct CallFailed {
  grpc::Status status;
};

struct RemoteLine {
  std::string command;
  std::vector<std::string> positional;
  std::vector<std::pair<std::string, std::string>> options;

  std::optional<std::string> option(const std::string& name) const {
    std::optional<std::string> value;
    for (const auto& [n, v] : options)
      if (n == name) value = v;
    return value;
  }
  bool has(const std::string& name) const { return option(name).has_value(); }
};

const std::vector<std::string> kFlagsWithoutValue = {"--pretty", "--tls"};

RemoteLine parse(int argc, char** argv) {
  RemoteLine line;
  for (int i = 1; i < argc; ++i) {
    const std::string arg = argv[i];
    if (arg.rfind("--", 0) == 0) {
      const size_t equals = arg.find('=');
      if (equals != std::string::npos) {
        line.options.emplace_back(arg.substr(0, equals), arg.substr(equals + 1));
      } else if (std::find(kFlagsWithoutValue.begin(), kFlagsWithoutValue.end(), arg) !=
                 kFlagsWithoutValue.end()) {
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

const std::vector<std::string> kConnectionOptions = {
    "--server", "--timeout-ms", "--tls", "--tls-ca", "--tls-cert", "--tls-key", "--tls-server-name"};

void allowOnly(const RemoteLine& line, std::vector<std::string> known) {
  known.insert(known.end(), kConnectionOptions.begin(), kConnectionOptions.end());
  for (const auto& [name, value] : line.options)
    if (std::find(known.begin(), known.end(), name) == known.end())
      throw UsageError{line.command + ": unknown option " + name};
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

std::string positionalCase(const RemoteLine& line, size_t index = 0) {
  if (line.positional.size() <= index) throw UsageError{line.command + ": missing CASE.json"};
  if (line.positional.size() > index + 1)
    throw UsageError{line.command + ": unexpected argument \"" + line.positional[index + 1] + "\""};
  return line.positional[index];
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

ClientOptions connection(const RemoteLine& line) {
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

int remoteSolve(Client& client, const RemoteLine& line) {
  allowOnly(line, {"--shape-points", "--pretty"});
  v1::Case request = readCaseMessage(positionalCase(line));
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

int remoteJacobian(Client& client, const RemoteLine& line) {
  allowOnly(line, {"--tip"});
  v1::JacobianRequest request;
  *request.mutable_problem() = readCaseMessage(positionalCase(line));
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

int remoteHealth(Client& client, const RemoteLine& line) {
  allowOnly(line, {});
  if (line.positional.size() > 1)
    throw UsageError{"health: unexpected argument \"" + line.positional[1] + "\""};
  const std::string service = line.positional.empty() ? "" : line.positional[0];
  std::string status;
  check(client.health(service, &status));
  std::cout << "{\"service\": " << jsonString(service) << ", \"status\": " << jsonString(status) << "}\n";
  return status == "SERVING" ? kExitOk : kExitNotConverged;
}

int remoteSystems(Client& client, const RemoteLine& line) {
  allowOnly(line, {"--pretty"});
  if (!line.positional.empty())
    throw UsageError{"systems: unexpected argument \"" + line.positional[0] + "\""};
  v1::ListSystemsResponse systems;
  check(client.listSystems(&systems));
  std::cout << messageJson(systems, line.has("--pretty")) << "\n";
  return kExitOk;
}

int remoteRegister(Client& client, const RemoteLine& line) {
  allowOnly(line, {"--pretty"});
  if (line.positional.empty()) throw UsageError{"register: missing ID"};
  const v1::Case description = readCaseMessage(positionalCase(line, 1));
  v1::SystemInfo info;
  check(client.registerSystem(line.positional[0], description, &info));
  std::cout << messageJson(info, line.has("--pretty")) << "\n";
  return kExitOk;
}

std::string oneLine(std::string message) {
  for (char& c : message)
    if (c == '\n' || c == '\r') c = ' ';
  return message;
}

}  // namespace

int runRemote(int argc, char** argv) {
  try {
    const RemoteLine line = parse(argc, argv);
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
