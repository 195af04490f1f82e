// ccr.v1.ModelService over the gRPC callback API. Thin: every handler turns
// the request into the library's inputs (engine.hpp), calls the library and
// turns the answer into the response message; the work runs on a
// boost::asio::thread_pool (the handlers return at once and the reactors
// finish from the pool), never on gRPC's threads.
//
// Admission: at most max_in_flight requests (stream messages each count)
// are admitted at once; beyond that a request fails at once with
// RESOURCE_EXHAUSTED. Cancellation and deadlines reach the solver through
// SolveOptions::cancel / deadline, checked between LM iterations and path
// steps.
#pragma once

#include <grpcpp/grpcpp.h>

#include <atomic>
#include <boost/asio/thread_pool.hpp>
#include <chrono>
#include <functional>

#include "ccr/v1/ccr.grpc.pb.h"
#include "config.pb.h"
#include "engine.hpp"
#include "metrics.hpp"
#include "systems.hpp"

namespace ccr::server {

class ModelServiceImpl final : public v1::ModelService::CallbackService {
 public:
  ModelServiceImpl(const ccrd::Config& config, SystemRegistry& registry, const Engine& engine,
                   Metrics& metrics, boost::asio::thread_pool& pool);

  grpc::ServerUnaryReactor* Solve(grpc::CallbackServerContext* context, const v1::Case* request,
                                  v1::SolveResult* response) override;
  grpc::ServerBidiReactor<v1::Case, v1::SolveResult>* SolveStream(
      grpc::CallbackServerContext* context) override;
  grpc::ServerUnaryReactor* Jacobian(grpc::CallbackServerContext* context, const v1::JacobianRequest* request,
                                     v1::JacobianResult* response) override;
  grpc::ServerUnaryReactor* InverseKinematics(grpc::CallbackServerContext* context,
                                              const v1::IkRequest* request, v1::IkResult* response) override;
  grpc::ServerWriteReactor<v1::WorkspaceProgress>* Workspace(grpc::CallbackServerContext* context,
                                                             const v1::WorkspaceRequest* request) override;
  grpc::ServerUnaryReactor* Dexterity(grpc::CallbackServerContext* context,
                                      const v1::DexterityRequest* request,
                                      v1::DexterityResult* response) override;
  grpc::ServerUnaryReactor* RegisterSystem(grpc::CallbackServerContext* context,
                                           const v1::RegisterSystemRequest* request,
                                           v1::SystemInfo* response) override;
  grpc::ServerUnaryReactor* ListSystems(grpc::CallbackServerContext* context,
                                        const v1::ListSystemsRequest* request,
                                        v1::ListSystemsResponse* response) override;

  /// From now on new requests (and new stream messages) get UNAVAILABLE.
  void stopAdmitting() { accepting_.store(false); }
  int inFlight() const { return in_flight_.load(); }

  // For the reactors (service.cpp).
  class UnaryCall;
  class StreamCall;
  class WorkspaceCall;
  /// Admits one request or stream message; false with *refusal set if not.
  bool admit(Rpc rpc, grpc::Status* refusal);
  /// A finished admitted request or stream message.
  void release();
  void finished(Rpc rpc, grpc::StatusCode code, std::chrono::steady_clock::time_point start);
  /// One solve of a Case message into a SolveResult (Solve and SolveStream).
  grpc::Status solveOne(const v1::Case& request, v1::SolveResult* response, const std::atomic<bool>* cancel,
                        std::chrono::steady_clock::time_point deadline,
                        SolveMode mode = SolveMode::kColdEquivalent);
  boost::asio::thread_pool& pool() { return pool_; }
  /// The Workspace RPC's work (on the pool): samples, progress reports
  /// through `report(done, total)`, the result into *result.
  grpc::Status sampleWorkspaceFor(const v1::WorkspaceRequest& request, v1::WorkspaceResult* result,
                                  const std::function<void(long long, long long)>& report,
                                  const std::atomic<bool>* cancel,
                                  std::chrono::steady_clock::time_point deadline);

 private:
  template <typename Work>
  grpc::ServerUnaryReactor* unary(grpc::CallbackServerContext* context, Rpc rpc, bool on_pool, Work work);
  void fillSystemInfo(const SystemEntry& entry, v1::SystemInfo* info) const;

  SystemRegistry& registry_;
  const Engine& engine_;
  Metrics& metrics_;
  boost::asio::thread_pool& pool_;
  RequestLimits limits_;
  long long max_workspace_samples_;
  int max_in_flight_;
  std::atomic<int> in_flight_{0};
  std::atomic<bool> accepting_{true};
};

/// The steady-clock form of a gRPC deadline (max() when there is none).
std::chrono::steady_clock::time_point steadyDeadline(const grpc::ServerContextBase& context);

}  // namespace ccr::server
