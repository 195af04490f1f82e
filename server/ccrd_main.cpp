// ccrd: the ccr model service (ccr.v1.ModelService over gRPC).
//
//   ccrd [--config FILE] [--listen 127.0.0.1:50051] [--http 127.0.0.1:8080] [--option value ...]
//   (ccrd --help)
//
// Start-up: configuration, the warm-start cache file, the built-in default
// system, the DDS bridge (--dds), metrics, the worker pool, the web view
// (--http), the gRPC server (health SERVING). On SIGTERM or SIGINT: health
// NOT_SERVING, new requests refused, in-flight ones finish (up to
// --drain-timeout-s), the cache is saved, exit 0. Exit 2 for a bad
// configuration, 1 when the service cannot start.
#include <grpcpp/ext/proto_server_reflection_plugin.h>
#include <grpcpp/grpcpp.h>
#include <grpcpp/health_check_service_interface.h>
#include <signal.h>
#include <unistd.h>

#include <boost/asio/thread_pool.hpp>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <sstream>
#include <thread>

#include "cache/warm_cache.hpp"
#include "ccr/case_io.hpp"
#include "ccr_dds/dds_entities.hpp"
#include "config/config.hpp"
#include "dds/dds_bridge.hpp"
#include "engine/engine.hpp"
#include "engine/systems.hpp"
#include "rpc/metrics.hpp"
#include "rpc/service.hpp"
#include "web/web_server.hpp"

namespace ccr::server {
extern const char* const kDefaultSystemJson;
}

namespace {

using namespace ccr::server;

constexpr const char* kServiceName = "ccr.v1.ModelService";

void log(const std::string& line) { std::cerr << "ccrd: " << line << std::endl; }

std::string readTextFile(const std::string& path, const std::string& flag) {
  std::ifstream file(path, std::ios::binary);
  if (!file) throw ConfigError(flag + " " + path + ": cannot open the file");
  std::stringstream text;
  text << file.rdbuf();
  return text.str();
}

std::shared_ptr<grpc::ServerCredentials> serverCredentials(const ccr::ccrd::Config& config) {
  if (config.tls_cert().empty()) return grpc::InsecureServerCredentials();
  grpc::SslServerCredentialsOptions options(config.tls_client_ca().empty()
                                                ? GRPC_SSL_DONT_REQUEST_CLIENT_CERTIFICATE
                                                : GRPC_SSL_REQUEST_AND_REQUIRE_CLIENT_CERTIFICATE_AND_VERIFY);
  if (!config.tls_client_ca().empty())
    options.pem_root_certs = readTextFile(config.tls_client_ca(), "--tls-client-ca");
  options.pem_key_cert_pairs.push_back(
      {readTextFile(config.tls_key(), "--tls-key"), readTextFile(config.tls_cert(), "--tls-cert")});
  return grpc::SslServerCredentials(options);
}

/// "<grpc port> <metrics port>\n" (and " <http port>" with --http), written
/// atomically so a reader never sees half of it.
void writeReadyFile(const std::string& path, int grpc_port, int metrics_port, int http_port) {
  const std::string temp = path + ".tmp";
  {
    std::ofstream file(temp, std::ios::trunc);
    file << grpc_port << " " << metrics_port;
    if (http_port > 0) file << " " << http_port;
    file << "\n";
  }
  if (std::rename(temp.c_str(), path.c_str()) != 0) log("cannot write the ready file " + path);
}

WarmCacheOptions cacheOptions(const ccr::ccrd::Config& config) {
  WarmCacheOptions o;
  o.max_entries = static_cast<size_t>(config.cache_max_entries());
  o.max_bytes = static_cast<size_t>(config.cache_max_bytes());
  o.shards = config.cache_shards();
  o.max_distance = config.warm_max_distance();
  o.min_store_distance = config.warm_min_store_distance();
  return o;
}

/// What the last run left in --cache-file (a missing or unreadable file
/// leaves the cache empty: it is an optimisation, never a reason to refuse).
void loadCacheFile(WarmCache& cache, const std::string& path) {
  const WarmCacheLoadReport report = cache.load(path);
  if (report.loaded)
    log("warm-start cache: " + std::to_string(report.entries) + " entries from " + path);
  else if (report.missing)
    log("warm-start cache: " + path + " does not exist yet; starting empty");
  else
    log("warm-start cache: " + path + " ignored (" + report.problem + "); starting empty");
}

void saveCacheFile(const WarmCache& cache, const std::string& path) {
  std::string error;
  if (cache.save(path, &error))
    log("warm-start cache: " + std::to_string(cache.stats().entries) + " entries saved to " + path);
  else
    log("warm-start cache not saved: " + error);
}

RegistryLimits registryLimits(const ccr::ccrd::Config& config) {
  RegistryLimits limits;
  limits.max_registered = static_cast<size_t>(config.max_systems());
  limits.max_adhoc = static_cast<size_t>(config.max_adhoc_systems());
  limits.max_system_bytes = static_cast<size_t>(config.max_system_bytes());
  limits.max_registered_bytes = static_cast<size_t>(config.max_registered_bytes());
  limits.max_per_client = static_cast<size_t>(config.max_systems_per_client());
  return limits;
}

/// The built-in (or --default-system) "default", then the lab's own systems
/// (every replica the same: a ConfigMap, a config directory), then what
/// clients registered before a restart.
void registerStartupSystems(SystemRegistry& registry, const ccr::ccrd::Config& config) {
  try {
    const ccr::CaseSpec spec = config.default_system().empty() ? ccr::parseCaseJson(kDefaultSystemJson)
                                                               : ccr::loadCaseFile(config.default_system());
    SystemRegistry::Outcome outcome;
    registry.registerSystem("default", spec, true, &outcome);
  } catch (const ccr::InvalidInput& e) {
    throw ConfigError("--default-system " + config.default_system() + ": " + e.what());
  }
  try {
    if (!config.systems_dir().empty()) {
      const RestoreReport report = registerCaseFiles(registry, config.systems_dir());
      if (!report.problems.empty()) throw ConfigError("--systems-dir " + report.problems.front());
      log("systems: " + std::to_string(report.registered) + " registered from " + config.systems_dir());
    }
    if (!config.registrations_dir().empty()) {
      const RestoreReport report = restoreRegistrations(registry, config.registrations_dir());
      for (const std::string& problem : report.problems) log("registrations: left out " + problem);
      log("registrations: " + std::to_string(report.registered) + " restored from " +
          config.registrations_dir());
      registry.persistTo(config.registrations_dir());
    }
  } catch (const std::filesystem::filesystem_error& e) {
    throw ConfigError(std::string(e.path1().string()) + ": " + e.code().message());
  }
}

/// The DDS bridge (its own worker and workspaces, the same registered
/// systems) and the matched samples it keeps for Calibrate and --record.
struct LiveSide {
  std::unique_ptr<LiveRecordings> recordings;  // before the bridge: it adds to them to its end
  std::unique_ptr<DdsBridge> bridge;
};

/// The bridge of --dds; false when Cyclone cannot start it (logged).
bool startLiveSide(const ccr::ccrd::Config& config, SystemRegistry& registry, LiveSide& live) {
  std::string record_system = config.record_system();
  if (record_system.empty())
    record_system = config.dds().systems_size() > 0 ? config.dds().systems(0).system() : "default";
  bool bridged = config.dds().systems_size() == 0 && record_system == "default";
  for (const auto& s : config.dds().systems()) bridged = bridged || s.system() == record_system;
  if (!config.record().empty() && !bridged)
    throw ConfigError("--record-system: \"" + record_system + "\" is not a system of the dds section");
  try {
    live.recordings = std::make_unique<LiveRecordings>(static_cast<size_t>(config.record_max()),
                                                       config.record(), record_system);
  } catch (const std::runtime_error& e) {
    throw ConfigError(e.what());
  }
  try {
    live.bridge = std::make_unique<DdsBridge>(config, registry, live.recordings.get());
  } catch (const ccr::dds::DdsError& e) {
    log(std::string("cannot start the DDS bridge: ") + e.what());
    return false;
  }
  log(live.bridge->describe());
  if (!config.record().empty())
    log("recording " + record_system + "'s matched samples to " + config.record());
  return true;
}

/// The gRPC server on --listen, started; null when it cannot listen.
std::unique_ptr<grpc::Server> startGrpcServer(const ccr::ccrd::Config& config, ModelServiceImpl& service,
                                              int* port) {
  grpc::EnableDefaultHealthCheckService(true);
  if (config.reflection()) grpc::reflection::InitProtoReflectionServerBuilderPlugin();
  grpc::ServerBuilder builder;
  builder.AddListeningPort(config.listen(), serverCredentials(config), port);
  builder.RegisterService(&service);
  builder.SetMaxReceiveMessageSize(config.max_message_bytes());
  builder.SetMaxSendMessageSize(config.max_message_bytes());
  // Planning clients may keep a connection warm with pings every 10 s.
  builder.AddChannelArgument(GRPC_ARG_HTTP2_MIN_RECV_PING_INTERVAL_WITHOUT_DATA_MS, 10000);
  builder.AddChannelArgument(GRPC_ARG_KEEPALIVE_PERMIT_WITHOUT_CALLS, 1);
  if (config.max_connection_age_ms() > 0) {
    builder.AddChannelArgument(GRPC_ARG_MAX_CONNECTION_AGE_MS, config.max_connection_age_ms());
    builder.AddChannelArgument(GRPC_ARG_MAX_CONNECTION_AGE_GRACE_MS, config.max_connection_age_grace_ms());
  }
  std::unique_ptr<grpc::Server> server = builder.BuildAndStart();
  if (!server || *port == 0) return nullptr;
  return server;
}

std::string servingBanner(const ccr::ccrd::Config& config, int port, int workers, const Metrics& metrics) {
  const std::string host = config.listen().substr(0, config.listen().rfind(':'));
  std::ostringstream banner;
  banner << "serving " << kServiceName << " on " << host << ":" << port
         << (config.tls_cert().empty() ? "" : " (TLS")
         << (config.tls_client_ca().empty() ? "" : ", client certificates required")
         << (config.tls_cert().empty() ? "" : ")") << ", " << workers << " workers, in-flight limit "
         << config.max_in_flight();
  if (metrics.port() > 0)
    banner << ", metrics http://" << config.metrics_listen().substr(0, config.metrics_listen().rfind(':'))
           << ":" << metrics.port() << "/metrics";
  return banner.str();
}

/// After SIGTERM/SIGINT: health NOT_SERVING, new requests refused, every
/// admitted one finishes (up to the drain timeout); then the server is shut
/// down, which cancels what is left shortly.
void drainAndShutDown(const ccr::ccrd::Config& config, ModelServiceImpl& service, grpc::Server& server,
                      int signal_number) {
  log(std::string(signal_number == SIGINT ? "SIGINT" : "SIGTERM") + ": draining (" +
      std::to_string(service.inFlight()) + " in flight)");
  grpc::HealthCheckServiceInterface* health = server.GetHealthCheckService();
  health->SetServingStatus("", false);
  health->SetServingStatus(kServiceName, false);
  if (config.shutdown_grace_ms() > 0)
    std::this_thread::sleep_for(std::chrono::milliseconds(config.shutdown_grace_ms()));
  service.stopAdmitting();
  // grpc::Server::Shutdown(deadline) alone would wait out the whole deadline
  // while any client keeps an idle connection open, so the drain is ours.
  const auto drain_until =
      std::chrono::steady_clock::now() + std::chrono::duration_cast<std::chrono::steady_clock::duration>(
                                             std::chrono::duration<double>(config.drain_timeout_s()));
  while ((service.inFlight() > 0 || service.callsOpen() > 0) &&
         std::chrono::steady_clock::now() < drain_until)
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  // Then a quiet spell: Shutdown cancels a call that reaches ccrd as it
  // begins (CANCELLED, which clients do not retry), so it waits until no
  // call has come for 100 ms (health-checking clients have moved away by
  // then; a call refused UNAVAILABLE before is retried elsewhere), at most
  // one second more, never past the drain timeout.
  const auto quiet_until = std::min(drain_until, std::chrono::steady_clock::now() + std::chrono::seconds(1));
  while (std::chrono::steady_clock::now() < quiet_until &&
         (service.callsOpen() > 0 ||
          std::chrono::steady_clock::now() - service.lastCallOpened() < std::chrono::milliseconds(100)))
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  if (service.inFlight() > 0)
    log("drain timeout: cancelling " + std::to_string(service.inFlight()) + " requests still in flight");
  // What is left (idle connections and streams, or requests past the drain
  // timeout) is cancelled shortly.
  server.Shutdown(std::chrono::system_clock::now() + std::chrono::milliseconds(200));
}

int serve(const ccr::ccrd::Config& config, const sigset_t& stop_signals, const std::string& http_address) {
  const std::optional<boost::asio::ip::tcp::endpoint> http_endpoint =
      http_address.empty() ? std::nullopt : std::optional(parseHttpAddress(http_address));
  WarmCache cache(cacheOptions(config));
  const bool cache_on = config.cache_max_entries() > 0;
  if (cache_on && !config.cache_file().empty()) loadCacheFile(cache, config.cache_file());
  SystemRegistry registry(registryLimits(config));
  registerStartupSystems(registry, config);
  LiveSide live;
  if (config.dds().enabled() && !startLiveSide(config, registry, live)) return 1;

  Metrics metrics(config.metrics_listen(), cache_on ? &cache : nullptr);
  const int workers = workerCount(config);
  boost::asio::thread_pool pool(static_cast<size_t>(workers));
  const Engine engine(cache_on ? &cache : nullptr);
  ModelServiceImpl service(config, registry, engine, metrics, pool);
  service.setRecordings(live.recordings.get());

  // The web view: slider solves on this pool through this engine, the live
  // stream from the bridge's listener.
  std::unique_ptr<WebServer> web;
  if (http_endpoint) {
    WebOptions web_options;
    web_options.max_shape_points = config.max_shape_points();
    web = std::make_unique<WebServer>(*http_endpoint, web_options, registry, engine, pool,
                                      live.bridge != nullptr);
    if (live.bridge) live.bridge->setListener(web->listener());
    log("web view on http://" + http_endpoint->address().to_string() + ":" + std::to_string(web->port()) +
        "/" + (live.bridge ? " (live from the DDS bridge, sliders)" : " (sliders; live needs --dds)"));
  }

  int port = 0;
  std::unique_ptr<grpc::Server> server = startGrpcServer(config, service, &port);
  if (!server) {
    log("cannot listen on " + config.listen() + " (address in use, or not an address of this host?)");
    return 1;
  }
  grpc::HealthCheckServiceInterface* health = server->GetHealthCheckService();
  health->SetServingStatus("", true);
  health->SetServingStatus(kServiceName, true);
  log(servingBanner(config, port, workers, metrics));
  if (!config.ready_file().empty())
    writeReadyFile(config.ready_file(), port, metrics.port(), web ? web->port() : 0);

  int signal_number = 0;
  sigwait(&stop_signals, &signal_number);
  drainAndShutDown(config, service, *server, signal_number);
  if (web) web->stop();
  pool.join();
  live.bridge.reset();
  web.reset();  // after the bridge: its worker may call the listener to the end

  if (cache_on && !config.cache_file().empty()) saveCacheFile(cache, config.cache_file());
  log("stopped");
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  // Every thread inherits this mask, so SIGTERM / SIGINT reach only sigwait.
  sigset_t stop_signals;
  sigemptyset(&stop_signals);
  sigaddset(&stop_signals, SIGTERM);
  sigaddset(&stop_signals, SIGINT);
  pthread_sigmask(SIG_BLOCK, &stop_signals, nullptr);
  signal(SIGPIPE, SIG_IGN);
  try {
    bool help = false;
    const std::string http_address = takeHttpFlag(&argc, argv);  // the one flag outside config.proto
    const ccr::ccrd::Config config = parseCommandLine(argc, argv, &help);
    if (help) {
      std::cout << helpText() << httpHelpText();
      return 0;
    }
    checkConfig(config);
    return serve(config, stop_signals, http_address);
  } catch (const ConfigError& e) {
    log(e.what());
    return 2;
  } catch (const std::exception& e) {
    log(std::string("cannot start: ") + e.what());
    return 1;
  }
}
