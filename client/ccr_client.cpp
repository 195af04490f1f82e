#include "ccr_client.hpp"

#include <algorithm>
#include <fstream>
#include <sstream>
#include <stdexcept>

#include <grpcpp/support/validate_service_config.h>
#include "ccr/case_io.hpp"

#include "grpc/health/v1/health.grpc.pb.h"

namespace ccr {
namespace {

std::string readPem(const std::string& path, const char* what) {
  std::ifstream file(path, std::ios::binary);
  if (!file) throw std::runtime_error(std::string(what) + " " + path + ": cannot open the file");
  std::stringstream text;
  text << file.rdbuf();
  return text.str();
}

}  // namespace

// The one retry policy of both configs below (adjacent string literals are
// joined by the compiler, so both stay plain constants).
#define CCR_RETRY_ON_UNAVAILABLE                                                          \
  R"("retryPolicy": {"maxAttempts": 5, "initialBackoff": "0.02s", "maxBackoff": "0.5s",)" \
  R"( "backoffMultiplier": 2, "retryableStatusCodes": ["UNAVAILABLE"]})"

const char* const kDefaultServiceConfig =
    R"({"loadBalancingConfig": [{"round_robin": {}}],)"
    R"( "healthCheckConfig": {"serviceName": "ccr.v1.ModelService"},)"
    R"( "methodConfig": [{"name": [{"service": "ccr.v1.ModelService"}, {"service": "grpc.health.v1.Health"}], )" CCR_RETRY_ON_UNAVAILABLE
    "}]}";

const char* const kProbeServiceConfig =
    R"({"loadBalancingConfig": [{"round_robin": {}}],)"
    R"( "methodConfig": [{"name": [{"service": "grpc.health.v1.Health"}], )" CCR_RETRY_ON_UNAVAILABLE "}]}";

#undef CCR_RETRY_ON_UNAVAILABLE

std::string serviceConfigFromFlag(const std::string& value) {
  std::string json = value;
  if (!value.empty() && value.front() == '@') {
    std::ifstream file(value.substr(1), std::ios::binary);
    if (!file) throw std::invalid_argument("--service-config " + value.substr(1) + ": cannot open the file");
    std::stringstream text;
    text << file.rdbuf();
    json = text.str();
  }
  if (json.empty()) throw std::invalid_argument("--service-config: empty");
  const std::string problem = grpc::experimental::ValidateServiceConfigJSON(json);
  if (!problem.empty()) throw std::invalid_argument("--service-config: " + problem);
  return json;
}

std::shared_ptr<grpc::Channel> Client::makeChannel(const ClientOptions& options,
                                                   const grpc::ChannelArguments& extra) {
  grpc::ChannelArguments args = extra;
  args.SetMaxReceiveMessageSize(options.max_message_bytes);
  args.SetMaxSendMessageSize(options.max_message_bytes);
  if (options.dedicated_connection) args.SetInt(GRPC_ARG_USE_LOCAL_SUBCHANNEL_POOL, 1);
  args.SetServiceConfigJSON(options.service_config_json.empty() ? kDefaultServiceConfig
                                                                : options.service_config_json);
  args.SetInt(GRPC_ARG_ENABLE_RETRIES, 1);
  // A restarted server is dialled again within a second or two, not after
  // gRPC's default backoff of up to 120 s.
  args.SetInt(GRPC_ARG_INITIAL_RECONNECT_BACKOFF_MS, 250);
  args.SetInt(GRPC_ARG_MAX_RECONNECT_BACKOFF_MS, 2000);
  // The config is ours: no DNS TXT record may replace it.
  args.SetInt(GRPC_ARG_SERVICE_CONFIG_DISABLE_RESOLUTION, 1);
  const bool tls = options.tls || !options.tls_ca_file.empty() || !options.tls_cert_file.empty() ||
                   !options.tls_key_file.empty();
  if (!tls) return grpc::CreateCustomChannel(options.target, grpc::InsecureChannelCredentials(), args);
  grpc::SslCredentialsOptions ssl;
  if (!options.tls_ca_file.empty()) ssl.pem_root_certs = readPem(options.tls_ca_file, "--tls-ca");
  if (!options.tls_cert_file.empty()) ssl.pem_cert_chain = readPem(options.tls_cert_file, "--tls-cert");
  if (!options.tls_key_file.empty()) ssl.pem_private_key = readPem(options.tls_key_file, "--tls-key");
  if (!options.tls_server_name.empty()) args.SetSslTargetNameOverride(options.tls_server_name);
  return grpc::CreateCustomChannel(options.target, grpc::SslCredentials(ssl), args);
}

Client::Client(const ClientOptions& options)
    : options_(options), channel_(makeChannel(options)), stub_(v1::ModelService::NewStub(channel_)) {}

std::vector<std::unique_ptr<Client>> Client::replicaClients() const {
  std::vector<std::unique_ptr<Client>> clients;
  const std::string& target = options_.target;
  const bool v4 = target.rfind("ipv4:", 0) == 0, v6 = target.rfind("ipv6:", 0) == 0;
  if (!v4 && !v6) return clients;
  const std::string scheme = target.substr(0, 5);
  std::vector<std::string> addresses;
  std::stringstream list(target.substr(5));
  for (std::string address; std::getline(list, address, ',');)
    if (!address.empty()) addresses.push_back(address);
  if (addresses.size() < 2) return clients;
  for (const std::string& address : addresses) {
    ClientOptions one = options_;
    one.target = scheme + address;
    clients.push_back(std::make_unique<Client>(one));
    std::lock_guard lock(registrations_mutex_);
    clients.back()->registrations_ = registrations_;
  }
  return clients;
}

void Client::rememberSystem(const std::string& id, const v1::Case& description) {
  auto registration = std::make_shared<v1::RegisterSystemRequest>();
  registration->set_id(id);
  *registration->mutable_system() = description;
  std::lock_guard lock(registrations_mutex_);
  registrations_[id] = std::move(registration);
}

std::shared_ptr<const v1::RegisterSystemRequest> Client::registrationOf(const std::string& system_id) const {
  if (system_id.empty()) return nullptr;
  std::lock_guard lock(registrations_mutex_);
  const auto it = registrations_.find(system_id);
  return it == registrations_.end() ? nullptr : it->second;
}

namespace {

v1::Case& problemOf(v1::Case& request) { return request; }
template <typename Request>
v1::Case& problemOf(Request& request) {
  return *request.mutable_problem();
}
const v1::Case& problemOf(const v1::Case& request) { return request; }
template <typename Request>
const v1::Case& problemOf(const Request& request) {
  return request.problem();
}

}  // namespace

std::shared_ptr<const v1::RegisterSystemRequest> Client::attachNow(const std::string& system_id) {
  if (system_id.empty() || open_windows_.load(std::memory_order_relaxed) == 0) return nullptr;
  std::lock_guard lock(registrations_mutex_);
  const auto window = attach_window_.find(system_id);
  if (window == attach_window_.end()) return nullptr;
  if (--window->second <= 0) {
    attach_window_.erase(window);
    open_windows_.fetch_sub(1, std::memory_order_relaxed);
  }
  const auto it = registrations_.find(system_id);
  return it == registrations_.end() ? nullptr : it->second;
}

void Client::openAttachWindow(const std::string& system_id) {
  std::lock_guard lock(registrations_mutex_);
  const auto [window, added] = attach_window_.emplace(system_id, kAttachWindow);
  if (added)
    open_windows_.fetch_add(1, std::memory_order_relaxed);
  else
    window->second = kAttachWindow;
}

template <typename Request, typename Call>
grpc::Status Client::withRegistration(const Request& request, Call call) {
  const v1::Case& problem = problemOf(request);
  if (problem.has_registration()) return call(request);
  if (const auto registration = attachNow(problem.system_id())) {
    Request with = request;
    *problemOf(with).mutable_registration() = *registration;
    return call(with);
  }
  grpc::Status status = call(request);
  if (status.error_code() != grpc::StatusCode::NOT_FOUND) return status;
  const auto registration = registrationOf(problem.system_id());
  if (!registration) return status;
  openAttachWindow(problem.system_id());
  Request again = request;
  *problemOf(again).mutable_registration() = *registration;
  return call(again);
}

void Client::applyTimeout(grpc::ClientContext* context, Timeout timeout) const {
  const Timeout t = timeout == kDefault ? options_.timeout : timeout;
  if (t.count() > 0) context->set_deadline(std::chrono::system_clock::now() + t);
}

grpc::Status Client::solve(const v1::Case& request, v1::SolveResult* result, Timeout timeout) {
  return withRegistration(request, [&](const v1::Case& r) {
    grpc::ClientContext context;
    applyTimeout(&context, timeout);
    return stub_->Solve(&context, r, result);
  });
}

grpc::Status Client::solve(const CaseSpec& spec, v1::SolveResult* result, Timeout timeout) {
  return solve(caseToProto(spec), result, timeout);
}

grpc::Status Client::solveRegistered(const std::string& system_id, const std::vector<Actuation>& actuation,
                                     v1::SolveResult* result, Timeout timeout) {
  v1::Case request;
  request.set_system_id(system_id);
  for (const Actuation& a : actuation) {
    v1::Actuation* out = request.add_actuation();
    out->set_insertion_mm(a.insertion_mm);
    out->set_rotation_rad(a.rotation_rad);
    out->set_curvature_per_mm(a.curvature_per_mm);
  }
  return solve(request, result, timeout);
}

grpc::Status Client::jacobian(const v1::JacobianRequest& request, v1::JacobianResult* result,
                              Timeout timeout) {
  return withRegistration(request, [&](const v1::JacobianRequest& r) {
    grpc::ClientContext context;
    applyTimeout(&context, timeout);
    return stub_->Jacobian(&context, r, result);
  });
}

grpc::Status Client::inverseKinematics(const v1::IkRequest& request, v1::IkResult* result, Timeout timeout) {
  return withRegistration(request, [&](const v1::IkRequest& r) {
    grpc::ClientContext context;
    applyTimeout(&context, timeout);
    return stub_->InverseKinematics(&context, r, result);
  });
}

grpc::Status Client::calibrate(const v1::CalibrateRequest& request, v1::CalibrateResult* result,
                               const std::function<void(long long, double)>& progress, Timeout timeout) {
  grpc::ClientContext context;
  applyTimeout(&context, timeout);
  auto reader = stub_->Calibrate(&context, request);
  v1::CalibrateProgress message;
  bool have_result = false;
  while (reader->Read(&message)) {
    if (message.has_result()) {
      *result = message.result();
      have_result = true;
    } else if (progress) {
      progress(message.iteration(), message.rms_position_mm());
    }
  }
  const grpc::Status status = reader->Finish();
  if (status.ok() && !have_result)
    return grpc::Status(grpc::StatusCode::INTERNAL, "the Calibrate stream ended without a result");
  return status;
}

grpc::Status Client::workspace(const v1::WorkspaceRequest& request, v1::WorkspaceResult* result,
                               const std::function<void(long long, long long)>& progress, Timeout timeout) {
  return withRegistration(request, [&](const v1::WorkspaceRequest& r) {
    grpc::ClientContext context;
    applyTimeout(&context, timeout);
    auto reader = stub_->Workspace(&context, r);
    v1::WorkspaceProgress message;
    bool have_result = false;
    while (reader->Read(&message)) {
      if (progress) progress(message.done(), message.total());
      if (message.has_result()) {
        *result = message.result();
        have_result = true;
      }
    }
    const grpc::Status status = reader->Finish();
    if (status.ok() && !have_result)
      return grpc::Status(grpc::StatusCode::INTERNAL, "the Workspace stream ended without a result");
    return status;
  });
}

grpc::Status Client::dexterity(const v1::DexterityRequest& request, v1::DexterityResult* result,
                               Timeout timeout) {
  return withRegistration(request, [&](const v1::DexterityRequest& r) {
    grpc::ClientContext context;
    applyTimeout(&context, timeout);
    return stub_->Dexterity(&context, r, result);
  });
}

grpc::Status Client::registerSystem(const std::string& id, const v1::Case& description, v1::SystemInfo* info,
                                    Timeout timeout) {
  grpc::ClientContext context;
  applyTimeout(&context, timeout);
  v1::RegisterSystemRequest request;
  request.set_id(id);
  *request.mutable_system() = description;
  const grpc::Status status = stub_->RegisterSystem(&context, request, info);
  // Under the id ccrd gave (the hash when id is ""): the same registration
  // on every replica.
  if (status.ok()) rememberSystem(info->id(), description);
  return status;
}

grpc::Status Client::listSystems(v1::ListSystemsResponse* systems, Timeout timeout) {
  grpc::ClientContext context;
  applyTimeout(&context, timeout);
  return stub_->ListSystems(&context, v1::ListSystemsRequest(), systems);
}

grpc::Status Client::health(const std::string& service, std::string* status, Timeout timeout) {
  grpc::ClientContext context;
  applyTimeout(&context, timeout);
  std::call_once(probe_once_, [this] {
    ClientOptions probe = options_;
    probe.service_config_json = kProbeServiceConfig;
    probe_channel_ = makeChannel(probe);
  });
  auto health_stub = grpc::health::v1::Health::NewStub(probe_channel_);
  grpc::health::v1::HealthCheckRequest request;
  request.set_service(service);
  grpc::health::v1::HealthCheckResponse response;
  const grpc::Status s = health_stub->Check(&context, request, &response);
  if (s.ok()) *status = grpc::health::v1::HealthCheckResponse::ServingStatus_Name(response.status());
  return s;
}

std::unique_ptr<Client::Stream> Client::openStream(Timeout timeout) {
  std::unique_ptr<Stream> stream(new Stream(*this));
  applyTimeout(&stream->context_, timeout);
  stream->stream_ = stub_->SolveStream(&stream->context_);
  return stream;
}

bool Client::Stream::solve(const v1::Case& request, v1::SolveResult* result) {
  if (finished_) return false;
  // A stream stays on one replica: its first request of a remembered id
  // carries the registration, so that a replica without it answers at once.
  bool written = false;
  if (!request.system_id().empty() && !request.has_registration() &&
      std::find(attached_.begin(), attached_.end(), request.system_id()) == attached_.end()) {
    if (const auto registration = client_.registrationOf(request.system_id())) {
      v1::Case first = request;
      *first.mutable_registration() = *registration;
      attached_.push_back(request.system_id());
      written = stream_->Write(first);
    } else {
      written = stream_->Write(request);
    }
  } else {
    written = stream_->Write(request);
  }
  if (written && stream_->Read(result)) return true;
  finish();
  return false;
}

grpc::Status Client::Stream::finish() {
  if (!finished_) {
    finished_ = true;
    stream_->WritesDone();
    v1::SolveResult ignored;
    while (stream_->Read(&ignored)) {
    }
    status_ = stream_->Finish();
  }
  return status_;
}

Client::Stream::~Stream() {
  if (!finished_) {
    context_.TryCancel();
    finish();
  }
}

}  // namespace ccr
