#include "remote.hpp"

#include <google/protobuf/util/json_util.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <cctype>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include "analysis_json.hpp"
#include "ccr/case_io.hpp"
#include "ccr/math.hpp"
#include "ccr/validate.hpp"
#include "ccr_client.hpp"
#include "cli_args.hpp"
#include "ik_batch.hpp"
#include "workspace_split.hpp"

namespace ccr::cli {

const char* const kRemoteUsage =
    "usage: ccr --server TARGET [connection options] <command> ...\n"
    "\n"
    "TARGET: HOST:PORT, dns:///NAME:PORT (round robin over every address of NAME),\n"
    "ipv4:A:P1,B:P2,... (a fixed list of replicas), unix:PATH\n"
    "\n"
    "commands (the same JSON and exit status as in-process):\n"
    "  solve CASE.json [--shape-points N] [--pretty]\n"
    "  jacobian CASE.json [--tip ROBOT]\n"
    "  ik CASE.json --target-position-mm X,Y,Z [--target-orientation-wxyz W,X,Y,Z] [--free LIST]\n"
    "     [--tip ROBOT] [--tolerance-mm T] [--max-iterations N] [--restarts N]\n"
    "  ik CASE.json --targets FILE [--shards N] [the options above]: one IK per line of FILE\n"
    "     (X,Y,Z or X,Y,Z,W,QX,QY,QZ; # comments), in N blocks at once (default 4) spread over\n"
    "     the target's replicas, each block starting every IK from its previous answer; prints\n"
    "     {\"targets\", \"converged\", \"shards\", \"time_s\", \"results\": [one ik JSON each]}\n"
    "  workspace CASE.json [--samples N] [--robot NAME] [--vary LIST] [--answer cold|follow-path]\n"
    "     [--csv FILE] [--shards N]: with --shards the sampling is cut into N parts at once, spread\n"
    "     over the target's replicas and merged (cold answers only: the same result as one call)\n"
    "  dexterity CASE.json --point-mm X,Y,Z [--samples N] [--vary LIST] [--free LIST] [--tip ROBOT]\n"
    "  (--svg plots are drawn in-process only)\n"
    "only against a server:\n"
    "  health [SERVICE]          grpc.health.v1 status ({\"status\": \"SERVING\"}; exit 3 if not serving)\n"
    "  systems                   the registered systems (ListSystems)\n"
    "  register ID CASE.json     register the case's system under ID; requests may then send\n"
    "                            {\"system_id\": ID, \"actuation\": [...]} instead of the description\n"
    "                            (ID \"\" names it by its description's hash). ccr keeps the\n"
    "                            registration in $CCR_STATE_DIR/registered (default $XDG_STATE_HOME/ccr\n"
    "                            or ~/.local/state/ccr) and sends it again when a by-id request meets\n"
    "                            a replica without it (NOT_FOUND)\n"
    "  calibrate SYSTEM --fit P,P,... [--holdout F] [--prior P=SIGMA ...] [--max-samples N]\n"
    "            [--apply] [--out FILE]\n"
    "                            fit SYSTEM to the samples ccrd's DDS bridge matched live (actuation\n"
    "                            and tracker; the newest --record-max kept); prints {\"system_id\",\n"
    "                            \"samples\", \"applied\", \"version\", \"system_hash\", \"report\"} (the\n"
    "                            report as ccr calibrate prints it); --apply registers the calibrated\n"
    "                            case under SYSTEM with the next version (the bridge goes on with it),\n"
    "                            --out writes it as a case file; a refused or failed fit changes nothing\n"
    "                            (exit 2 for a bad request, 1 otherwise)\n"
    "\n"
    "connection options:\n"
    "  --timeout-ms N            deadline of the call (default none)\n"
    "  --tls                     use TLS with the system's roots\n"
    "  --tls-ca FILE             use TLS, trusting this CA (PEM)\n"
    "  --tls-cert FILE --tls-key FILE   client certificate (mutual TLS)\n"
    "  --tls-server-name NAME    the name the server certificate carries, if not HOST\n"
    "  --service-config JSON|@FILE  gRPC service config of the channel (default: round_robin\n"
    "                            over the target's addresses, UNAVAILABLE retried up to 5 attempts)\n"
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

const std::vector<std::string> kFlagsWithoutValue = {"--pretty", "--tls", "--help", "--apply"};

const std::vector<std::string> kConnectionOptions = {"--server",          "--timeout-ms",    "--tls",
                                                     "--tls-ca",          "--tls-cert",      "--tls-key",
                                                     "--tls-server-name", "--service-config"};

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
  if (auto config = line.option("--service-config")) {
    try {
      options.service_config_json = serviceConfigFromFlag(*config);
    } catch (const std::invalid_argument& e) {
      throw UsageError{e.what()};
    }
  }
  return options;
}

void check(const grpc::Status& status) {
  if (!status.ok()) throw CallFailed{status};
}

// The server's flat repeated numbers as the views of analysis_json.hpp.
using Numbers = google::protobuf::RepeatedField<double>;

std::vector<double> rowOf(const Numbers& values, int first, int count) {
  return std::vector<double>(values.begin() + first, values.begin() + first + count);
}

/// Three values from `first` on; none if the reply is short.
std::optional<Vec3> vec3At(const Numbers& values, int first = 0) {
  if (values.size() < first + 3) return std::nullopt;
  return Vec3(values.Get(first), values.Get(first + 1), values.Get(first + 2));
}

/// [w, x, y, z]; the identity if the reply has none.
Quat quatOf(const Numbers& wxyz) {
  return wxyz.size() == 4 ? Quat(wxyz.Get(0), wxyz.Get(1), wxyz.Get(2), wxyz.Get(3)) : Quat(Quat::Identity());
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
  if (auto n = line.option("--shape-points")) {
    // The case's own value is checked before the flag replaces it, as in-process.
    if (auto error = checkShapePoints(request.shape_points())) throw InvalidInput(*error);
    request.set_shape_points(parseCount("--shape-points", *n, 0, kMaxShapePoints));
  } else if (request.shape_points() == 0 && request.system_id().empty()) {
    // As in-process; a registered system's own shape_points stay its default.
    request.set_shape_points(kDefaultShapePoints);
  }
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
  JacobianView view;
  view.converged = j.converged();
  view.robot = j.robot();
  view.columns.assign(j.columns().begin(), j.columns().end());
  // A reply whose matrices do not have the announced shape prints no rows.
  for (int r = 0; r < 6 && j.jacobian_size() == 6 * columns; ++r)
    view.jacobian.push_back(rowOf(j.jacobian(), r * columns, columns));
  for (int r = 0; r < 6 && j.compliance_size() == 36; ++r)
    view.compliance.push_back(rowOf(j.compliance(), r * 6, 6));
  if (j.tip().position_mm_size() == 3) view.tip_position_mm = vec3At(j.tip().position_mm());
  view.tip_orientation = quatOf(j.tip().orientation_wxyz());
  std::cout << jacobianJson(view) << "\n";
  return j.solve().converged() ? kExitOk : kExitNotConverged;
}

/// "a,b,c" as the request's repeated names.
void addNames(const std::string& list, google::protobuf::RepeatedPtrField<std::string>* out) {
  for (const std::string& name : splitList(list)) out->Add(std::string(name));
}

void rejectSvg(const CommandLine& line) {
  if (line.has("--svg"))
    throw UsageError{line.command +
                     ": --svg is drawn in-process only (run without --server); --csv works remotely"};
}

IkView ikViewOf(const v1::IkResult& s) {
  IkView view;
  view.converged = s.converged();
  view.termination = s.termination();
  for (int r = 0; r < s.actuation_size(); ++r) {
    const v1::Actuation& a = s.actuation(r);
    view.actuation.push_back({s.robots(r), a.insertion_mm(), a.rotation_rad(), a.curvature_per_mm()});
  }
  view.position_error_mm = s.position_error_mm();
  view.orientation_error_rad = s.orientation_error_rad();
  view.tip_position_mm = vec3At(s.tip().position_mm());
  view.tip_orientation = quatOf(s.tip().orientation_wxyz());
  view.iterations = s.iterations();
  view.solves = s.solves();
  view.jacobians = s.jacobians();
  view.restarts = s.restarts();
  view.time_us = s.time_us();
  return view;
}

/// --targets FILE: one target per line, X,Y,Z (mm) or X,Y,Z,W,QX,QY,QZ;
/// blank lines and # comments skipped.
std::vector<IkBatchTarget> readIkTargets(const std::string& path) {
  std::ifstream file(path);
  if (!file) throw UsageError{"--targets " + path + ": cannot open the file"};
  std::vector<IkBatchTarget> targets;
  int number = 0;
  for (std::string text; std::getline(file, text);) {
    ++number;
    text = text.substr(0, text.find('#'));
    text.erase(std::remove_if(text.begin(), text.end(), [](unsigned char c) { return std::isspace(c); }),
               text.end());
    if (text.empty()) continue;
    const std::string where = "--targets " + path + " line " + std::to_string(number);
    const int fields = static_cast<int>(std::count(text.begin(), text.end(), ',')) + 1;
    if (fields != 3 && fields != 7)
      throw UsageError{where + ": has " + std::to_string(fields) +
                       " numbers, expected X,Y,Z or X,Y,Z,W,QX,QY,QZ"};
    const std::vector<double> v =
        parseNumbers(where, text, fields, fields == 3 ? "X,Y,Z" : "X,Y,Z,W,QX,QY,QZ");
    IkBatchTarget target;
    std::copy_n(v.begin(), 3, target.position_mm.begin());
    if (fields == 7) {
      std::array<double, 4> q{v[3], v[4], v[5], v[6]};
      if (!(std::sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]) > 1e-12))
        throw UsageError{where + ": the orientation has norm 0"};
      target.orientation_wxyz = q;
    }
    targets.push_back(target);
  }
  if (targets.empty()) throw UsageError{"--targets " + path + ": holds no target"};
  return targets;
}

int remoteIk(Client& client, const CommandLine& line) {
  if (line.has("--target-object")) {
    // An object's pose as the target (parallel robots): the options
    // in-process `ccr ik --target-object` takes.
    allowOnly(line, {"--target-object", "--target-position-mm", "--target-orientation-wxyz", "--free",
                     "--tolerance-mm", "--max-iterations"});
  } else {
    allowOnly(line, {"--target-position-mm", "--target-orientation-wxyz", "--free", "--tip", "--tolerance-mm",
                     "--max-iterations", "--restarts", "--targets", "--shards"});
  }
  const auto targets_file = line.option("--targets");
  if (!targets_file && line.has("--shards")) throw UsageError{"--shards: needs --targets FILE"};
  if (targets_file && (line.has("--target-position-mm") || line.has("--target-orientation-wxyz")))
    throw UsageError{
        "--targets: give the targets in the file, not --target-position-mm / --target-orientation-wxyz"};
  v1::IkRequest request;
  // The single target's arguments, or the batch's (a placeholder target).
  CommandLine single = line;
  if (targets_file) single.options.emplace_back("--target-position-mm", "0,0,0");
  const IkArguments args = parseIkArguments(single);
  for (double v : args.target_position_mm) request.add_target_position_mm(v);
  if (args.target_orientation_wxyz)
    for (double v : *args.target_orientation_wxyz) request.add_target_orientation_wxyz(v);
  if (args.tolerance_mm) request.set_position_tolerance_mm(*args.tolerance_mm);
  if (args.max_iterations) request.set_max_iterations(*args.max_iterations);
  if (args.restarts) request.set_max_restarts(*args.restarts);
  *request.mutable_problem() = readCaseMessage(caseFileArgument(line));
  request.set_tip_robot(line.option("--tip").value_or(""));
  if (auto list = line.option("--free")) addNames(*list, request.mutable_free());
  if (auto name = line.option("--target-object")) {
    request.set_target_object(*name);
    // As in-process (a registered system's objects only the server knows).
    if (request.problem().system_id().empty() &&
        std::none_of(request.problem().objects().begin(), request.problem().objects().end(),
                     [&](const v1::Object& o) { return o.name() == *name; }))
      throw UsageError{"--target-object: \"" + *name + "\" is not an object of the case"};
  }
  if (!targets_file) {
    v1::IkResult s;
    check(client.inverseKinematics(request, &s));
    std::cout << ikJson(ikViewOf(s)) << "\n";
    return s.converged() ? kExitOk : kExitNotConverged;
  }
  const std::vector<IkBatchTarget> targets = readIkTargets(*targets_file);
  IkBatchOptions options;
  if (auto text = line.option("--shards")) options.shards = parseCount("--shards", *text, 1, 1024);
  const IkBatch batch = solveIkBatch(client, request, targets, options);
  check(batch.firstError());
  std::ostringstream out;
  out << "{\"targets\": " << targets.size() << ", \"converged\": " << batch.converged
      << ", \"shards\": " << batch.shards << ", \"time_s\": " << batch.time_s << ", \"results\": [";
  for (size_t i = 0; i < batch.results.size(); ++i)
    out << (i ? ",\n  " : "\n  ") << ikJson(ikViewOf(batch.results[i]));
  out << "]}\n";
  std::cout << out.str();
  return batch.converged == static_cast<int>(targets.size()) ? kExitOk : kExitNotConverged;
}

int remoteWorkspace(Client& client, const CommandLine& line) {
  allowOnly(line, {"--samples", "--robot", "--csv", "--svg", "--vary", "--answer", "--shards"});
  rejectSvg(line);
  int shards = 0;  // 0: one call
  if (auto text = line.option("--shards")) {
    shards = parseCount("--shards", *text, 1, 1024);
    if (line.option("--answer").value_or("cold") != "cold")
      throw UsageError{"--shards: needs --answer cold (follow-path samples depend on the ones before)"};
  }
  v1::WorkspaceRequest request;
  if (auto answer = line.option("--answer")) {
    if (*answer != "cold" && *answer != "follow-path")
      throw UsageError{"--answer: \"" + *answer + "\" is not cold or follow-path"};
    request.set_answer(*answer);
  }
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
  const bool bar = isatty(STDERR_FILENO) && shards == 0;
  v1::WorkspaceResult w;
  const grpc::Status status =
      shards > 0 ? workspaceSplit(client, request, shards, &w)
                 : client.workspace(request, &w, [bar](long long done, long long total) {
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
  WorkspaceView view;
  view.samples = w.samples();
  view.converged = w.converged();
  view.min_mm = vec3At(w.min_mm());
  view.max_mm = vec3At(w.max_mm());
  view.volume_mm3 = w.volume_mm3();
  view.robot = w.robot();
  for (int i = 0; i < w.varied_size() && i < w.grid_counts_size(); ++i)
    view.grid.emplace_back(w.varied(i), w.grid_counts(i));
  view.cold_solves = w.cold_solves();
  view.sweeps = w.sweeps();
  view.time_s = w.time_s();
  if (w.answer() == "FOLLOW_PATH") view.answer = w.answer();  // printed as in-process: only when not cold
  for (const v1::UnansweredSample& u : w.unanswered()) {
    UnansweredView v;
    v.sample = u.sample();
    v.termination = u.termination();
    v.residual_position_mm = u.residual_position_mm();
    v.residual_orientation_rad = u.residual_orientation_rad();
    for (int r = 0; r < u.actuation_size() && r < u.robots_size(); ++r)
      v.actuation.push_back({u.robots(r), u.actuation(r).insertion_mm(), u.actuation(r).rotation_rad(),
                             u.actuation(r).curvature_per_mm()});
    view.unanswered.push_back(std::move(v));
  }
  std::cout << workspaceJson(view) << "\n";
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
  DexterityView view;
  view.samples = d.samples();
  view.converged = d.converged();
  view.point_mm = vec3At(d.point_mm());
  view.robot = d.robot();
  for (int i = 0; i + 2 < d.directions_size(); i += 3) view.directions.push_back(*vec3At(d.directions(), i));
  view.cone_axis = vec3At(d.cone_axis());
  view.cone_half_angle_deg = d.cone_half_angle_deg();
  // Set only when the case has other robots to take away.
  if (d.has_single_robot_converged())
    view.single_robot =
        DexterityView::SingleRobot{d.single_robot_converged(), vec3At(d.single_robot_direction())};
  view.time_s = d.time_s();
  std::cout << dexterityJson(view) << "\n";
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

/// Where `register` keeps what it registered, for later runs: one file an
/// id, the RegisterSystemRequest ccrd answered (its id the one ccrd gave).
std::filesystem::path registeredDir() {
  namespace fs = std::filesystem;
  if (const char* dir = std::getenv("CCR_STATE_DIR"); dir && *dir) return fs::path(dir) / "registered";
  if (const char* dir = std::getenv("XDG_STATE_HOME"); dir && *dir)
    return fs::path(dir) / "ccr" / "registered";
  if (const char* home = std::getenv("HOME"); home && *home)
    return fs::path(home) / ".local" / "state" / "ccr" / "registered";
  return {};
}

/// The registrations kept by earlier runs, made known to the client (files
/// that do not parse are left out: they only cost a NOT_FOUND).
void rememberRegistered(Client& client) {
  namespace fs = std::filesystem;
  const fs::path dir = registeredDir();
  std::error_code error;
  if (dir.empty() || !fs::is_directory(dir, error)) return;
  for (const fs::directory_entry& entry : fs::directory_iterator(dir, error)) {
    if (entry.path().extension() != ".registration") continue;
    std::ifstream file(entry.path(), std::ios::binary);
    v1::RegisterSystemRequest registration;
    if (file && registration.ParseFromIstream(&file) && !registration.id().empty())
      client.rememberSystem(registration.id(), registration.system());
  }
}

/// Kept for later runs; a state directory that cannot be written is only a
/// warning (the registration itself succeeded).
void keepRegistered(const std::string& id, const v1::Case& description) {
  namespace fs = std::filesystem;
  const fs::path dir = registeredDir();
  if (dir.empty()) return;
  std::error_code error;
  fs::create_directories(dir, error);
  v1::RegisterSystemRequest registration;
  registration.set_id(id);
  *registration.mutable_system() = description;
  const fs::path path = dir / (id + ".registration"), temp = dir / (id + ".registration.tmp");
  {
    std::ofstream file(temp, std::ios::binary | std::ios::trunc);
    if (file) registration.SerializeToOstream(&file);
    if (!file) {
      std::cerr << "ccr: warning: cannot keep the registration in " << dir.string()
                << " (later runs will not send it again to a replica without it)\n";
      return;
    }
  }
  fs::rename(temp, path, error);
}

int remoteRegister(Client& client, const CommandLine& line) {
  allowOnly(line, {"--pretty"});
  if (line.positional.empty()) throw UsageError{"register: missing ID"};
  const v1::Case description = readCaseMessage(caseFileArgument(line, 1));
  v1::SystemInfo info;
  check(client.registerSystem(line.positional[0], description, &info));
  keepRegistered(info.id(), description);
  std::cout << messageJson(info, line.has("--pretty")) << "\n";
  return kExitOk;
}

int remoteCalibrate(Client& client, const CommandLine& line) {
  allowOnly(line, {"--fit", "--holdout", "--prior", "--max-samples", "--apply", "--out"});
  if (line.positional.empty()) throw UsageError{"calibrate: missing SYSTEM"};
  if (line.positional.size() > 1)
    throw UsageError{"calibrate: unexpected argument \"" + line.positional[1] + "\""};
  v1::CalibrateRequest request;
  request.set_system_id(line.positional[0]);
  const auto fit = line.option("--fit");
  if (!fit || fit->empty()) throw UsageError{"--fit: give the parameters to fit, P,P,..."};
  for (const std::string& name : splitList(*fit)) request.add_fit(name);
  if (auto holdout = line.option("--holdout")) {
    const double h = parseNumbers("--holdout", *holdout, 1, "F")[0];
    if (!(h > 0.0 && h < 1.0)) throw UsageError{"--holdout: " + *holdout + " is not in (0, 1)"};
    request.set_holdout(h);
  }
  for (const auto& [name, value] : line.options) {
    if (name != "--prior") continue;
    const size_t eq = value.find('=');
    if (eq == std::string::npos || eq == 0) throw UsageError{"--prior: \"" + value + "\" is not P=SIGMA"};
    const double sigma = parseNumbers("--prior", value.substr(eq + 1), 1, "SIGMA")[0];
    if (!(sigma > 0.0)) throw UsageError{"--prior: " + value + ": SIGMA must be > 0"};
    v1::CalibrationPrior* prior = request.add_priors();
    prior->set_parameter(value.substr(0, eq));
    prior->set_sigma(sigma);
  }
  if (auto max = line.option("--max-samples"))
    request.set_max_samples(parseCount("--max-samples", *max, 0, 1 << 30));
  request.set_apply(line.has("--apply"));
  const bool bar = ::isatty(STDERR_FILENO);
  v1::CalibrateResult result;
  check(client.calibrate(request, &result, [bar](long long iteration, double rms_mm) {
    if (bar) std::fprintf(stderr, "\rcalibrate (ccrd) iteration %lld, RMS %.3f mm   ", iteration, rms_mm);
  }));
  if (bar) std::fprintf(stderr, "\n");
  if (auto out = line.option("--out")) {
    std::string json;
    google::protobuf::util::JsonPrintOptions options;
    options.add_whitespace = true;
    options.preserve_proto_field_names = true;
    if (!google::protobuf::util::MessageToJsonString(result.calibrated(), &json, options).ok())
      throw std::runtime_error("--out: the calibrated case does not print as JSON");
    const std::string temp = *out + ".tmp";
    std::ofstream file(temp);
    if (!(file << json) || !file.flush()) throw UsageError{"--out " + *out + ": cannot write the file"};
    file.close();
    if (std::rename(temp.c_str(), out->c_str()) != 0)
      throw UsageError{"--out " + *out + ": cannot write the file"};
  }
  std::cout << "{\"system_id\": " << jsonString(request.system_id()) << ", \"samples\": " << result.samples()
            << ", \"applied\": " << (result.applied() ? "true" : "false")
            << ", \"version\": " << result.version()
            << ", \"system_hash\": " << jsonString(result.system_hash())
            << ", \"report\": " << (result.report_json().empty() ? "null" : result.report_json()) << "}\n";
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
    rememberRegistered(client);
    try {
      if (line.command == "solve") return remoteSolve(client, line);
      if (line.command == "jacobian") return remoteJacobian(client, line);
      if (line.command == "ik") return remoteIk(client, line);
      if (line.command == "workspace") return remoteWorkspace(client, line);
      if (line.command == "dexterity") return remoteDexterity(client, line);
      if (line.command == "health") return remoteHealth(client, line);
      if (line.command == "systems") return remoteSystems(client, line);
      if (line.command == "register") return remoteRegister(client, line);
      if (line.command == "calibrate") return remoteCalibrate(client, line);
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
