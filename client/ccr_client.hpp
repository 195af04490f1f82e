// ccr::Client: the C++ client of ccrd (ccr.v1.ModelService, proto/ccr/v1/ccr.proto).
//
//   ccr::ClientOptions options;
//   options.target = "127.0.0.1:50051";
//   ccr::Client client(options);
//   ccr::v1::SolveResult result;
//   grpc::Status status = client.solve(ccr::caseMessageFromJson(text), &result);
//   if (status.error_code() == grpc::StatusCode::INVALID_ARGUMENT)
//     std::cerr << status.error_message();   // "robots[1].actuation.insertion_mm: -5 is below 0"
//
// Planning loops: register the system once, then send its id and the
// actuation (Client::solveRegistered), or keep one SolveStream open.
// Every call is blocking and thread-safe; the channel is shared.
//
// Replicas: a system registered through this client (or given to
// rememberSystem) is known to it. A by-id request that comes back NOT_FOUND
// (it landed on a replica that never took the registration, or restarted
// without its registrations) is sent once more with the description attached
// (Case.registration): that replica registers it and answers. That resend
// may land on another replica than the one that lacked it, so the next
// kAttachWindow calls of that id carry the registration too: round_robin
// takes them to every replica in turn. A stream's first request of each
// remembered id carries it from the start.
#pragma once

#include <grpcpp/grpcpp.h>

#include <atomic>
#include <chrono>
#include <functional>
#include <memory>
#include <mutex>
#include <string>
#include <unordered_map>
#include <vector>

#include "ccr/case.hpp"
#include "ccr/v1/ccr.grpc.pb.h"
#include "ccr/v1/ccr.pb.h"

namespace ccr {

struct ClientOptions {
  /// Any gRPC target: host:port, dns:///name:port (every address the name
  /// resolves to), ipv4:a:p1,b:p2 (a fixed list), unix:path.
  std::string target = "127.0.0.1:50051";
  /// TLS: on when tls is true or any file below is given. ca: PEM roots to
  /// trust (empty: the system's); cert + key: the client certificate (mTLS).
  bool tls = false;
  std::string tls_ca_file;
  std::string tls_cert_file;
  std::string tls_key_file;
  /// The name the server certificate must carry, if not the target's host.
  std::string tls_server_name;
  /// Deadline of every call (0: none); a call may give its own.
  std::chrono::milliseconds timeout{0};
  /// Largest message received (results with long shapes are large).
  int max_message_bytes = 64 << 20;
  /// A TCP connection of this client's own; else channels to the same
  /// target with the same options share one (gRPC's subchannel pool).
  bool dedicated_connection = false;
  /// The channel's gRPC service config (JSON): how calls spread over the
  /// target's addresses and which failures are retried. Empty:
  /// kDefaultServiceConfig.
  std::string service_config_json;
};

/// round_robin over every address of the target (several ccrd replicas
/// behind one name) that reports SERVING on grpc.health.v1 (a draining
/// replica is left out at once), and a call that fails UNAVAILABLE (its replica went
/// away or is draining) tried again, on another replica, up to 5 attempts in
/// all with backoff 20 ms doubling to at most 500 ms (gRPC adds jitter). Every
/// ccr RPC is safe to repeat: none changes state but RegisterSystem, which is
/// idempotent for the same description.
extern const char* const kDefaultServiceConfig;
/// The health probe's: the same balancing and retries, no health checking.
extern const char* const kProbeServiceConfig;
/// Calls of an id that carry its registration after a NOT_FOUND (more than
/// the replicas behind one target are expected to be).
constexpr int kAttachWindow = 16;

/// The value of a --service-config flag: the JSON itself, or @FILE to read
/// it from a file. Throws std::invalid_argument naming the flag when the file
/// cannot be read or gRPC refuses the config (checked here, so that a typo
/// is a usage error rather than every call failing UNAVAILABLE).
std::string serviceConfigFromFlag(const std::string& value);

class Client {
 public:
  /// Connects lazily (the first call dials). Throws std::runtime_error if a
  /// TLS file cannot be read.
  explicit Client(const ClientOptions& options);

  using Timeout = std::chrono::milliseconds;
  static constexpr Timeout kDefault{-1};  ///< use ClientOptions::timeout

  grpc::Status solve(const v1::Case& request, v1::SolveResult* result, Timeout timeout = kDefault);
  grpc::Status solve(const CaseSpec& spec, v1::SolveResult* result, Timeout timeout = kDefault);
  /// A registered system at an actuation (one entry per robot).
  grpc::Status solveRegistered(const std::string& system_id, const std::vector<Actuation>& actuation,
                               v1::SolveResult* result, Timeout timeout = kDefault);
  grpc::Status jacobian(const v1::JacobianRequest& request, v1::JacobianResult* result,
                        Timeout timeout = kDefault);
  grpc::Status inverseKinematics(const v1::IkRequest& request, v1::IkResult* result,
                                 Timeout timeout = kDefault);
  /// The Workspace stream: progress(done, total) for each progress message,
  /// the result at the end.
  grpc::Status workspace(const v1::WorkspaceRequest& request, v1::WorkspaceResult* result,
                         const std::function<void(long long, long long)>& progress = nullptr,
                         Timeout timeout = kDefault);
  grpc::Status dexterity(const v1::DexterityRequest& request, v1::DexterityResult* result,
                         Timeout timeout = kDefault);
  grpc::Status registerSystem(const std::string& id, const v1::Case& description, v1::SystemInfo* info,
                              Timeout timeout = kDefault);
  grpc::Status listSystems(v1::ListSystemsResponse* systems, Timeout timeout = kDefault);
  /// The Calibrate stream: progress(iteration, rms_position_mm) for each
  /// progress message, the result at the end.
  grpc::Status calibrate(const v1::CalibrateRequest& request, v1::CalibrateResult* result,
                         const std::function<void(long long, double)>& progress = nullptr,
                         Timeout timeout = kDefault);
  /// Makes id's description known to this client without a call, as if
  /// registered through it (a description the caller keeps elsewhere).
  /// id is not "" (a hash id: the SystemInfo.id ccrd gave).
  void rememberSystem(const std::string& id, const v1::Case& description);
  /// The registration this client would attach for system_id, or null.
  std::shared_ptr<const v1::RegisterSystemRequest> registrationOf(const std::string& system_id) const;
  /// grpc.health.v1.Health/Check of `service` ("" is the whole server);
  /// *status is "SERVING", "NOT_SERVING", ... Asked over a channel of its
  /// own without client-side health checking (kProbeServiceConfig): the
  /// calls' channel leaves a NOT_SERVING replica out, so it could never say so.
  grpc::Status health(const std::string& service, std::string* status, Timeout timeout = kDefault);

  /// One SolveStream: each solve() writes a case and reads its result.
  class Stream {
   public:
    /// false when the stream has ended; then finish() says why.
    bool solve(const v1::Case& request, v1::SolveResult* result);
    grpc::Status finish();
    ~Stream();

   private:
    friend class Client;
    explicit Stream(const Client& client) : client_(client) {}
    const Client& client_;
    std::vector<std::string> attached_;  ///< ids whose registration this stream has sent
    grpc::ClientContext context_;
    std::unique_ptr<grpc::ClientReaderWriter<v1::Case, v1::SolveResult>> stream_;
    bool finished_ = false;
    grpc::Status status_;
  };
  /// The stream must not outlive this client.
  std::unique_ptr<Stream> openStream(Timeout timeout = kDefault);

  /// The raw stub and channel, for what this class does not wrap.
  v1::ModelService::Stub& stub() { return *stub_; }
  std::shared_ptr<grpc::Channel> channel() { return channel_; }

  /// The channel ccr::Client would make for these options (also used by
  /// tools that drive the async API themselves, e.g. ccr-load).
  static std::shared_ptr<grpc::Channel> makeChannel(const ClientOptions& options,
                                                    const grpc::ChannelArguments& extra = {});
  /// Sets the deadline of a context from a timeout (kDefault: the options').
  void applyTimeout(grpc::ClientContext* context, Timeout timeout) const;
  /// For a target that lists its replicas (ipv4:A:P1,B:P2,... or ipv6:...,
  /// two or more): one client per replica, with these options otherwise;
  /// else none. Jobs split into a few big calls (solveIkBatch,
  /// workspaceSplit) deal their parts out over these: round_robin picks
  /// among ready replicas, but a handful of calls at once landed unevenly
  /// (4 Workspace parts: 3 + 1 + 0, or all 4 on one of 3 replicas).
  std::vector<std::unique_ptr<Client>> replicaClients() const;

 private:
  /// call(request) once, and once more with the registration attached when a
  /// by-id request comes back NOT_FOUND and its system is remembered.
  template <typename Request, typename Call>
  grpc::Status withRegistration(const Request& request, Call call);

  ClientOptions options_;
  /// The registration to attach to a call of system_id now (its window open
  /// after a NOT_FOUND), or null.
  std::shared_ptr<const v1::RegisterSystemRequest> attachNow(const std::string& system_id);
  void openAttachWindow(const std::string& system_id);

  mutable std::mutex registrations_mutex_;
  std::unordered_map<std::string, std::shared_ptr<const v1::RegisterSystemRequest>> registrations_;
  std::unordered_map<std::string, int> attach_window_;  ///< calls left that carry the registration
  std::atomic<int> open_windows_{0};                    ///< ids with calls left: 0 skips the lock
  std::shared_ptr<grpc::Channel> channel_;
  std::unique_ptr<v1::ModelService::Stub> stub_;
  std::once_flag probe_once_;
  std::shared_ptr<grpc::Channel> probe_channel_;  ///< for health(), made on first use
};

}  // namespace ccr
