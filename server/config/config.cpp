#include "config/config.hpp"

#include <google/protobuf/descriptor.h>
#include <google/protobuf/util/json_util.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <sstream>
#include <thread>

#include "io/json_scan.hpp"

namespace ccr::server {
namespace {

namespace pb = google::protobuf;

std::string flagName(const std::string& field) {
  std::string flag = "--" + field;
  std::replace(flag.begin(), flag.end(), '_', '-');
  return flag;
}

std::string fieldName(const std::string& flag) {
  std::string field = flag.substr(2);
  std::replace(field.begin(), field.end(), '-', '_');
  return field;
}

/// Sets one field from its text, by the field's type.
void setField(pb::Message* config, const pb::FieldDescriptor* field, const std::string& text,
              const std::string& flag) {
  const pb::Reflection* reflection = config->GetReflection();
  auto bad = [&](const char* what) { throw ConfigError(flag + ": \"" + text + "\" is not " + what); };
  if (field->is_repeated()) {  // a repeated flag adds one value each time
    if (field->cpp_type() != pb::FieldDescriptor::CPPTYPE_STRING)
      throw ConfigError(flag + ": unsupported option type");
    if (text.empty()) bad("a name");
    reflection->AddString(config, field, text);
    return;
  }
  switch (field->cpp_type()) {
    case pb::FieldDescriptor::CPPTYPE_STRING:
      reflection->SetString(config, field, text);
      return;
    case pb::FieldDescriptor::CPPTYPE_BOOL:
      if (text == "true" || text == "1" || text.empty()) {
        reflection->SetBool(config, field, true);
      } else if (text == "false" || text == "0") {
        reflection->SetBool(config, field, false);
      } else {
        bad("true or false");
      }
      return;
    case pb::FieldDescriptor::CPPTYPE_INT32:
    case pb::FieldDescriptor::CPPTYPE_INT64: {
      char* end = nullptr;
      errno = 0;
      const long long value = std::strtoll(text.c_str(), &end, 10);
      if (text.empty() || *end != '\0' || errno == ERANGE) bad("an integer");
      if (field->cpp_type() == pb::FieldDescriptor::CPPTYPE_INT32) {
        if (value < INT32_MIN || value > INT32_MAX) bad("a 32-bit integer");
        reflection->SetInt32(config, field, static_cast<int32_t>(value));
      } else {
        reflection->SetInt64(config, field, value);
      }
      return;
    }
    case pb::FieldDescriptor::CPPTYPE_DOUBLE: {
      char* end = nullptr;
      errno = 0;
      const double value = std::strtod(text.c_str(), &end);
      if (text.empty() || *end != '\0' || errno == ERANGE || !std::isfinite(value)) bad("a finite number");
      reflection->SetDouble(config, field, value);
      return;
    }
    default:
      throw ConfigError(flag + ": unsupported option type");
  }
}

ccrd::Config readConfigFile(const std::string& path) {
  std::ifstream file(path, std::ios::binary);
  if (!file) throw ConfigError("--config " + path + ": cannot open the file");
  std::stringstream text;
  text << file.rdbuf();
  // The case files' first look: duplicate keys (protobuf keeps the last
  // silently), numbers as strings, the first unknown key, syntax errors
  // with line and column.
  if (const auto problem = ccr::scanJson(text.str(), ccrd::Config::descriptor(), "ccrd config"))
    throw ConfigError("--config " + path + ": " + problem->message());
  ccrd::Config config;
  pb::util::JsonParseOptions options;
  options.ignore_unknown_fields = false;
  const auto status = pb::util::JsonStringToMessage(text.str(), &config, options);
  if (!status.ok()) {
    std::string message(status.message());
    std::replace(message.begin(), message.end(), '\n', ' ');
    throw ConfigError("--config " + path + ": " + message);
  }
  return config;
}

}  // namespace

ccrd::Config defaultConfig() {
  ccrd::Config c;
  c.set_listen("127.0.0.1:50051");
  c.set_metrics_listen("127.0.0.1:9464");
  c.set_ready_file("");
  c.set_workers(0);
  c.set_max_in_flight(256);
  c.set_max_message_bytes(16 << 20);
  c.set_max_shape_points(2000);
  c.set_max_workspace_samples(200000);
  c.set_max_systems(64);
  c.set_max_adhoc_systems(256);
  c.set_cache_file("");
  c.set_cache_max_entries(20000);
  c.set_cache_max_bytes(int64_t{256} << 20);
  c.set_cache_shards(16);
  c.set_warm_max_distance(0.02);
  c.set_warm_min_store_distance(5e-5);
  c.set_default_system("");
  c.set_tls_cert("");
  c.set_tls_key("");
  c.set_tls_client_ca("");
  c.set_shutdown_grace_ms(0);
  c.set_drain_timeout_s(10.0);
  c.set_reflection(true);
  c.set_max_system_bytes(int64_t{1} << 20);
  c.set_max_registered_bytes(int64_t{64} << 20);
  c.set_max_systems_per_client(16);
  c.set_max_connection_age_ms(0);
  c.set_max_connection_age_grace_ms(60000);
  c.set_record("");
  c.set_record_max(2000);
  c.set_record_system("");
  c.set_systems_dir("");
  c.set_registrations_dir("");
  ccrd::DdsConfig* dds = c.mutable_dds();
  dds->set_enabled(false);
  dds->set_domain(0);
  dds->set_cyclone_config("");
  dds->set_stale_after_ms(500);
  dds->set_status_period_ms(250);
  dds->set_shape_points(50);
  dds->set_coalesce_us(300);
  dds->set_ros2(true);
  dds->set_frame_id("world");
  dds->set_igtl("");
  dds->set_tf(true);
  dds->set_markers(true);
  dds->set_tf_stations(0);
  dds->set_igtl_out_rate_hz(30.0);
  return c;
}

ccrd::Config parseCommandLine(int argc, const char* const* argv, bool* help) {
  *help = false;
  // name, value pairs: "--name value" or "--name=value"; a bool may stand alone.
  std::vector<std::pair<std::string, std::string>> flags;
  const pb::Descriptor* descriptor = ccrd::Config::descriptor();
  for (int i = 1; i < argc; ++i) {
    const std::string arg = argv[i];
    if (arg == "--help" || arg == "-h") {
      *help = true;
      return defaultConfig();
    }
    if (arg.rfind("--", 0) != 0) throw ConfigError("unexpected argument \"" + arg + "\"; try ccrd --help");
    // The bridge's two flags set fields of the config's "dds" section.
    if (arg == "--dds" && (i + 1 >= argc || std::string(argv[i + 1]).rfind("--", 0) == 0)) {
      flags.emplace_back(arg, "true");
      continue;
    }
    const size_t equals = arg.find('=');
    std::string name = arg.substr(0, equals);
    if (equals != std::string::npos) {
      flags.emplace_back(name, arg.substr(equals + 1));
      continue;
    }
    const pb::FieldDescriptor* field = descriptor->FindFieldByName(fieldName(name));
    const bool is_bool = field && field->cpp_type() == pb::FieldDescriptor::CPPTYPE_BOOL;
    if (is_bool && (i + 1 >= argc || std::string(argv[i + 1]).rfind("--", 0) == 0)) {
      flags.emplace_back(name, "true");
      continue;
    }
    if (i + 1 >= argc) throw ConfigError(name + ": needs a value");
    flags.emplace_back(name, argv[++i]);
  }

  ccrd::Config config = defaultConfig();
  for (const auto& [name, value] : flags)
    if (name == "--config") config.MergeFrom(readConfigFile(value));
  for (const auto& [name, value] : flags) {
    if (name == "--config") continue;
    if (name == "--dds" || name == "--dds-domain" || name == "--igtl" || name == "--igtl-out" ||
        name == "--igtl-out-rate-hz") {
      ccrd::DdsConfig* dds = config.mutable_dds();
      const pb::Descriptor* d = ccrd::DdsConfig::descriptor();
      setField(dds,
               d->FindFieldByName(name == "--dds"                ? "enabled"
                                  : name == "--igtl"             ? "igtl"
                                  : name == "--igtl-out"         ? "igtl_out"
                                  : name == "--igtl-out-rate-hz" ? "igtl_out_rate_hz"
                                                                 : "domain"),
               value, name);
      continue;
    }
    // A list's flag names one entry: --register-client NAME, again for more.
    const pb::FieldDescriptor* field = descriptor->FindFieldByName(
        name == "--register-client" ? std::string("register_clients") : fieldName(name));
    if (!field || field->is_repeated() != (name == "--register-client") ||
        name.find('_') != std::string::npos)
      throw ConfigError("unknown option " + name + "; try ccrd --help");
    setField(&config, field, value, name);
  }
  return config;
}

void checkConfig(const ccrd::Config& c) {
  auto atLeast = [](long long value, long long lo, const char* field) {
    if (value < lo)
      throw ConfigError(flagName(field) + ": " + std::to_string(value) + " is below " + std::to_string(lo));
  };
  if (c.listen().empty()) throw ConfigError("--listen: must not be empty");
  atLeast(c.workers(), 0, "workers");
  atLeast(c.max_in_flight(), 1, "max_in_flight");
  atLeast(c.max_message_bytes(), 1024, "max_message_bytes");
  atLeast(c.max_shape_points(), 0, "max_shape_points");
  atLeast(c.max_workspace_samples(), 1, "max_workspace_samples");
  atLeast(c.max_systems(), 1, "max_systems");
  atLeast(c.max_adhoc_systems(), 1, "max_adhoc_systems");
  atLeast(c.cache_max_entries(), 0, "cache_max_entries");
  atLeast(c.cache_max_bytes(), 0, "cache_max_bytes");
  atLeast(c.cache_shards(), 1, "cache_shards");
  atLeast(c.shutdown_grace_ms(), 0, "shutdown_grace_ms");
  if (!(c.warm_max_distance() >= 0.0)) throw ConfigError("--warm-max-distance: must be >= 0");
  if (!(c.warm_min_store_distance() >= 0.0)) throw ConfigError("--warm-min-store-distance: must be >= 0");
  if (!(c.drain_timeout_s() >= 0.0)) throw ConfigError("--drain-timeout-s: must be >= 0");
  if (c.tls_cert().empty() != c.tls_key().empty())
    throw ConfigError("--tls-cert and --tls-key: give both (TLS) or neither");
  if (!c.tls_client_ca().empty() && c.tls_cert().empty())
    throw ConfigError("--tls-client-ca: needs --tls-cert and --tls-key (mutual TLS is TLS first)");
  atLeast(c.max_system_bytes(), 64, "max_system_bytes");
  atLeast(c.max_registered_bytes(), c.max_system_bytes(), "max_registered_bytes");
  atLeast(c.max_systems_per_client(), 1, "max_systems_per_client");
  atLeast(c.max_connection_age_ms(), 0, "max_connection_age_ms");
  atLeast(c.max_connection_age_grace_ms(), 0, "max_connection_age_grace_ms");
  if (c.register_clients_size() > 0 && c.tls_client_ca().empty())
    throw ConfigError(
        "--register-client: an allow-list of client certificates needs mutual TLS (--tls-client-ca); "
        "without it no client has a name to check");
  for (int i = 0; i < c.register_clients_size(); ++i)
    if (c.register_clients(i).empty())
      throw ConfigError("register_clients[" + std::to_string(i) + "]: must not be empty");
  const ccrd::DdsConfig& d = c.dds();
  // Cyclone's default port mapping covers domain ids 0..232.
  if (d.domain() < 0 || d.domain() > 232)
    throw ConfigError("--dds-domain: " + std::to_string(d.domain()) + " is not in 0..232");
  if (d.stale_after_ms() < 1) throw ConfigError("dds.stale_after_ms: must be >= 1");
  if (d.status_period_ms() < 10) throw ConfigError("dds.status_period_ms: must be >= 10");
  if (d.shape_points() < 2 || d.shape_points() > c.max_shape_points())
    throw ConfigError("dds.shape_points: " + std::to_string(d.shape_points()) +
                      " is not in 2..max_shape_points");
  if (d.coalesce_us() < 0) throw ConfigError("dds.coalesce_us: must be >= 0");
  if (c.record_max() < 1) throw ConfigError("--record-max: must be >= 1");
  if (!c.record().empty() && !d.enabled())
    throw ConfigError("--record: needs --dds (it records the bridge's samples)");
  if (!d.igtl().empty()) {
    const size_t colon = d.igtl().rfind(':');
    if (colon == std::string::npos || colon == 0 || colon + 1 >= d.igtl().size())
      throw ConfigError("--igtl: \"" + d.igtl() + "\" is not HOST:PORT");
    if (!d.enabled()) throw ConfigError("--igtl: needs --dds (its trackers feed the DDS bridge)");
  }
  if (d.tf_stations() < 0 || d.tf_stations() > 256)
    throw ConfigError("dds.tf_stations: " + std::to_string(d.tf_stations()) +
                      " is not in 0..256 (0: one frame at each segment end)");
  for (const std::string& address : d.igtl_out()) {
    std::string host;
    int port = 0;
    if (!splitHostPort(address, &host, &port))
      throw ConfigError("--igtl-out: \"" + address + "\" is not HOST:PORT with a port in 1..65535");
    if (!d.enabled()) throw ConfigError("--igtl-out: needs --dds (it sends the bridge's live shapes)");
  }
  if (!(d.igtl_out_rate_hz() > 0.0 && d.igtl_out_rate_hz() <= 1000.0))
    throw ConfigError("dds.igtl_out_rate_hz: " + std::to_string(d.igtl_out_rate_hz()) +
                      " is not in (0, 1000]");
  for (int i = 0; i < d.systems_size(); ++i) {
    const std::string at = "dds.systems[" + std::to_string(i) + "]";
    if (d.systems(i).system().empty()) throw ConfigError(at + ".system: must not be empty");
    for (int j = 0; j < d.systems(i).sensors_size(); ++j) {
      const ccrd::DdsSensor& s = d.systems(i).sensors(j);
      const std::string sat = at + ".sensors[" + std::to_string(j) + "]";
      if (s.position_mm_size() != 0 && s.position_mm_size() != 3)
        throw ConfigError(sat + ".position_mm: needs 3 numbers");
      if (s.orientation_wxyz_size() != 0 && s.orientation_wxyz_size() != 4)
        throw ConfigError(sat + ".orientation_wxyz: needs 4 numbers");
    }
  }
}

bool splitHostPort(const std::string& address, std::string* host, int* port) {
  const size_t colon = address.rfind(':');
  if (colon == std::string::npos || colon == 0 || colon + 1 >= address.size()) return false;
  std::string h = address.substr(0, colon);
  if (h.front() == '[' && h.back() == ']') h = h.substr(1, h.size() - 2);
  if (h.empty() || h.find_first_of(" \t[]") != std::string::npos) return false;
  const std::string digits = address.substr(colon + 1);
  if (digits.size() > 5 || digits.find_first_not_of("0123456789") != std::string::npos) return false;
  const int p = std::stoi(digits);
  if (p < 1 || p > 65535) return false;
  *host = h;
  *port = p;
  return true;
}

int workerCount(const ccrd::Config& config) {
  if (config.workers() > 0) return config.workers();
  return static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
}

std::string helpText() {
  const ccrd::Config d = defaultConfig();
  std::ostringstream out;
  out << "usage: ccrd [--config FILE] [--option value ...]\n"
         "\n"
         "ccrd serves the ccr model over gRPC (ccr.v1.ModelService, proto/ccr/v1/ccr.proto) with the\n"
         "standard grpc.health.v1 health service and server reflection. It binds loopback unless told\n"
         "otherwise. Options come from the defaults below, then the JSON config file, then the flags;\n"
         "the config file holds the same names in snake_case, e.g. {\"max_in_flight\": 64}.\n"
         "\n"
         "  --config FILE                 JSON config file (fields as the flags, snake_case)\n"
         "\n"
         "network\n"
         "  --listen HOST:PORT            gRPC address (default "
      << d.listen()
      << "); port 0 picks a free one\n"
         "  --metrics-listen HOST:PORT    Prometheus metrics at http://HOST:PORT/metrics (default "
      << d.metrics_listen()
      << ");\n"
         "                                \"\" turns them off\n"
         "  --ready-file FILE             once serving, write \"<grpc port> <metrics port>\" there\n"
         "  --tls-cert FILE --tls-key FILE  serve TLS with this PEM certificate chain and key\n"
         "  --tls-client-ca FILE          also require client certificates signed by this CA (mTLS)\n"
         "  --max-connection-age-ms N     close connections this old (GOAWAY: clients reconnect and\n"
         "                                re-resolve, spreading onto new replicas; default 0, never)\n"
         "  --max-connection-age-grace-ms N  calls on a closing connection get this long (default "
      << d.max_connection_age_grace_ms()
      << ")\n"
         "\n"
         "work\n"
         "  --workers N                   solver threads, one workspace each (default 0: one per core)\n"
         "  --max-in-flight N             requests admitted at once; more fail at once with\n"
         "                                RESOURCE_EXHAUSTED (default "
      << d.max_in_flight()
      << ")\n"
         "  --max-message-bytes N         largest request/response message (default "
      << d.max_message_bytes()
      << ")\n"
         "  --max-shape-points N          largest shape_points of a request (default "
      << d.max_shape_points()
      << ")\n"
         "  --max-workspace-samples N     largest Workspace sample count (default "
      << d.max_workspace_samples()
      << ")\n"
         "  --max-systems N               registered systems at most (default "
      << d.max_systems()
      << ")\n"
         "  --max-adhoc-systems N         systems of full-case requests kept built (default "
      << d.max_adhoc_systems()
      << ")\n"
         "  --default-system CASE.json    the system served as \"default\" (default: the paper's\n"
         "                                supportive catheter pair, compiled in)\n"
         "  --systems-dir DIR             register every NAME.json case file there under the id NAME at\n"
         "                                start (a lab's own systems, e.g. a mounted ConfigMap; default "
         "none)\n"
         "  --registrations-dir DIR       keep what clients register there, one file a system, and\n"
         "                                register it again at start (default none: a restart forgets)\n"
         "\n"
         "who may register systems (RegisterSystem; a client is its certificate's common name under\n"
         "mTLS, else its address; systems of ccrd's own config are not counted per client)\n"
         "  --max-system-bytes N          largest description of one system, protobuf bytes (default "
      << d.max_system_bytes()
      << ")\n"
         "  --max-registered-bytes N      all descriptions clients registered, bytes (default "
      << d.max_registered_bytes()
      << ")\n"
         "  --max-systems-per-client N    systems one client may register (default "
      << d.max_systems_per_client()
      << ")\n"
         "  --register-client NAME        with mTLS: only certificates with this common name or subject\n"
         "                                alternative name may register (repeat for more; default: any\n"
         "                                authenticated client); the rest of the API is open to all\n"
         "\n"
         "warm-start cache (converged solutions seeding nearby solves)\n"
         "  --cache-file FILE             loaded at start, saved atomically at shutdown (default none);\n"
         "                                a corrupt or foreign file is reported and ignored\n"
         "  --cache-max-entries N         entries over all systems (default "
      << d.cache_max_entries()
      << "; 0 turns the cache off)\n"
         "  --cache-max-bytes N           bytes of entries (default "
      << d.cache_max_bytes()
      << ")\n"
         "  --cache-shards N              independent locks (default "
      << d.cache_shards()
      << ")\n"
         "  --warm-max-distance X         farthest seed, in actuation normalised by the limits (default "
      << d.warm_max_distance()
      << ",\n"
         "                                i.e. 20 mm on a 1000 mm insertion range)\n"
         "  --warm-min-store-distance X   a solution nearer than this to a cached one is not stored\n"
         "                                (default "
      << d.warm_min_store_distance()
      << ")\n"
         "\n"
         "shutdown (SIGTERM or SIGINT): health goes NOT_SERVING, in-flight requests finish, the cache\n"
         "is saved, exit 0\n"
         "  --shutdown-grace-ms N         keep accepting this long after NOT_SERVING (default "
      << d.shutdown_grace_ms()
      << ")\n"
         "  --drain-timeout-s X           in-flight requests get this long, then are cancelled (default "
      << d.drain_timeout_s()
      << ")\n"
         "  --reflection true|false       gRPC server reflection (default true)\n"
         "\n"
         "DDS bridge (Cyclone DDS; topics ccr/actuator_state, ccr/tracker_pose in; ccr/solved_shape,\n"
         "ccr/model_error, ccr/bridge_status out; ROS 2 Path/PoseStamped/JointState; server/README.md)\n"
         "  --dds                         run the bridge beside the gRPC service (default off)\n"
         "  --dds-domain N                DDS domain id (default 0)\n"
         "                                the rest in the config file's \"dds\" section: cyclone_config,\n"
         "                                systems (driver and sensor id maps), stale_after_ms ("
      << d.dds().stale_after_ms()
      << "),\n"
         "                                status_period_ms ("
      << d.dds().status_period_ms() << "), shape_points (" << d.dds().shape_points() << "), coalesce_us ("
      << d.dds().coalesce_us()
      << "),\n"
         "                                ros2 (true), frame_id (world)\n"
         "                                tf (true), markers (true), tf_stations (0: one a segment end)\n"
         "  --igtl HOST:PORT              also take tracker TRANSFORMs from this OpenIGTLink server\n"
         "                                (PlusServer; device names = configured sensor ids)\n"
         "  --record FILE                 append every matched actuation + tracker sample to FILE, one\n"
         "                                JSON line each (docs/calibration-live.md)\n"
         "  --record-system ID            the system --record writes (default: the bridge's first)\n"
         "  --record-max N                matched samples kept per system for the Calibrate RPC (default "
      << d.record_max()
      << ")\n"
         "  --igtl-out HOST:PORT          send live shapes to this OpenIGTLink server (3D Slicer):\n"
         "                                POLYDATA per robot, TRANSFORM per tip and object; repeatable\n"
         "  --igtl-out-rate-hz X          at most X shapes a second per system and receiver (default "
      << d.dds().igtl_out_rate_hz() << ")\n";
  return out.str();
}

}  // namespace ccr::server
