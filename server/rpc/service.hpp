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
#include <optional>
#include <string>
#include <vector>

#include "ccr/v1/ccr.grpc.pb.h"
#include "config.pb.h"
#include "engine/engine.hpp"
#include "engine/live_recordings.hpp"
#include "engine/systems.hpp"
#include "rpc/metrics.hpp"

namespace ccr::server {

/// ccr.v1.ModelService with every method taking its messages as bytes:
/// ccrd parses requests itself, so that bytes that are not the method's
/// request message get INVALID_ARGUMENT saying so. gRPC's own handlers answer
/// such a unary or server-streaming request with a bare UNIMPLEMENTED, and
/// end a bidirectional stream's reads as if the client had closed its side.
using RawModelService = v1::ModelService::WithRawCallbackMethod_Solve<
    v1::ModelService::WithRawCallbackMethod_SolveStream<v1::ModelService::WithRawCallbackMethod_Jacobian<
        v1::ModelService::WithRawCallbackMethod_InverseKinematics<
            v1::ModelService::WithRawCallbackMethod_Workspace<
                v1::ModelService::WithRawCallbackMethod_Dexterity<
                    v1::ModelService::WithRawCallbackMethod_RegisterSystem<
                        v1::ModelService::WithRawCallbackMethod_ListSystems<
                            v1::ModelService::WithRawCallbackMethod_Calibrate<
                                v1::ModelService::Service>>>>>>>>>;

/// Parses a request's bytes as `message`; INVALID_ARGUMENT naming the
/// message type (and `what`, e.g. "message 3 of the stream") if they are not.
grpc::Status parseRequest(const grpc::ByteBuffer& bytes, google::protobuf::Message* message,
                          const std::string& what = "the request");
/// Serialises a response into gRPC's buffer.
grpc::Status serializeResponse(const google::protobuf::Message& message, grpc::ByteBuffer* bytes);

class ModelServiceImpl final : public RawModelService {
 public:
  ModelServiceImpl(const ccrd::Config& config, SystemRegistry& registry, const Engine& engine,
                   Metrics& metrics, boost::asio::thread_pool& pool);

  grpc::ServerUnaryReactor* Solve(grpc::CallbackServerContext* context, const grpc::ByteBuffer* request,
                                  grpc::ByteBuffer* response) override;
  grpc::ServerBidiReactor<grpc::ByteBuffer, grpc::ByteBuffer>* SolveStream(
      grpc::CallbackServerContext* context) override;
  grpc::ServerUnaryReactor* Jacobian(grpc::CallbackServerContext* context, const grpc::ByteBuffer* request,
                                     grpc::ByteBuffer* response) override;
  grpc::ServerUnaryReactor* InverseKinematics(grpc::CallbackServerContext* context,
                                              const grpc::ByteBuffer* request,
                                              grpc::ByteBuffer* response) override;
  grpc::ServerWriteReactor<grpc::ByteBuffer>* Workspace(grpc::CallbackServerContext* context,
                                                        const grpc::ByteBuffer* request) override;
  grpc::ServerUnaryReactor* Dexterity(grpc::CallbackServerContext* context, const grpc::ByteBuffer* request,
                                      grpc::ByteBuffer* response) override;
  grpc::ServerUnaryReactor* RegisterSystem(grpc::CallbackServerContext* context,
                                           const grpc::ByteBuffer* request,
                                           grpc::ByteBuffer* response) override;
  grpc::ServerUnaryReactor* ListSystems(grpc::CallbackServerContext* context, const grpc::ByteBuffer* request,
                                        grpc::ByteBuffer* response) override;
  grpc::ServerWriteReactor<grpc::ByteBuffer>* Calibrate(grpc::CallbackServerContext* context,
                                                        const grpc::ByteBuffer* request) override;
  /// The bridge's matched samples, for Calibrate (null: no bridge, so
  /// Calibrate answers FAILED_PRECONDITION). Set before serving.
  void setRecordings(LiveRecordings* recordings) { recordings_ = recordings; }

  /// From now on new requests (and new stream messages) get UNAVAILABLE.
  void stopAdmitting() { accepting_.store(false); }
  int inFlight() const { return in_flight_.load(); }
  /// Unary and Workspace calls whose reactor gRPC has not released yet:
  /// finished ones may still be sending their response. The drain waits for
  /// these too, so that Shutdown cancels no response under way (a busy host
  /// took longer than Shutdown's grace to send some: CANCELLED at the client).
  int callsOpen() const { return calls_open_.load(); }
  void callOpened() {
    calls_open_.fetch_add(1, std::memory_order_relaxed);
    last_call_opened_ns_.store(std::chrono::steady_clock::now().time_since_epoch().count(),
                               std::memory_order_relaxed);
  }
  /// When the last unary or Workspace call came in (steady clock).
  std::chrono::steady_clock::time_point lastCallOpened() const {
    return std::chrono::steady_clock::time_point(
        std::chrono::steady_clock::duration(last_call_opened_ns_.load(std::memory_order_relaxed)));
  }
  void callDone() { calls_open_.fetch_sub(1, std::memory_order_relaxed); }

  // For the reactors (service.cpp).
  class UnaryCall;
  class StreamCall;
  template <typename Request, typename Message>
  class ProgressStreamCall;
  /// Admits one request or stream message; false with *refusal set if not.
  bool admit(Rpc rpc, grpc::Status* refusal);
  /// A finished admitted request or stream message.
  void release();
  void finished(Rpc rpc, grpc::StatusCode code, std::chrono::steady_clock::time_point start);
  /// One solve of a Case message into a SolveResult (Solve and SolveStream).
  /// Under ColdSolve::kSkip, nullopt when no cheap warm answer exists
  /// (the message then needs solveOne with kAllowed, on the pool).
  std::optional<grpc::Status> solveOne(const v1::Case& request, v1::SolveResult* response,
                                       const std::atomic<bool>* cancel,
                                       std::chrono::steady_clock::time_point deadline,
                                       SolveMode mode = SolveMode::kColdEquivalent,
                                       ColdSolve cold = ColdSolve::kAllowed);
  /// solveOne's work once the request is resolved.
  std::optional<grpc::Status> solveProblem(const Problem& p, v1::SolveResult* response,
                                           const std::atomic<bool>* cancel,
                                           std::chrono::steady_clock::time_point deadline, SolveMode mode,
                                           ColdSolve cold);
  boost::asio::thread_pool& pool() { return pool_; }
  /// The Workspace RPC's work (on the pool): samples, progress reports
  /// through `report(done, total)`, the result into *result.
  grpc::Status sampleWorkspaceFor(const v1::WorkspaceRequest& request, v1::WorkspaceResult* result,
                                  const std::function<void(long long, long long)>& report,
                                  const std::atomic<bool>* cancel,
                                  std::chrono::steady_clock::time_point deadline);
  /// The Calibrate RPC's work (on the pool): the fit, progress through
  /// `report(iteration, rms_position_mm)`, the result into *result; with
  /// apply, the registration of the calibrated case.
  grpc::Status calibrateFor(const grpc::ServerContextBase& context, const v1::CalibrateRequest& request,
                            v1::CalibrateResult* result, const std::function<void(long long, double)>& report,
                            const std::atomic<bool>* cancel, std::chrono::steady_clock::time_point deadline);

 private:
  /// One unary call: parses the request bytes as a Request, admits it, runs
  /// work(const Request&, Response*, cancel, deadline) on the pool (or here
  /// when !on_pool) and serialises the Response into `response`.
  template <typename Request, typename Response, typename Work>
  grpc::ServerUnaryReactor* unary(grpc::CallbackServerContext* context, Rpc rpc, bool on_pool,
                                  const grpc::ByteBuffer* request, grpc::ByteBuffer* response, Work work) {
    return unary<Request, Response>(context, rpc, on_pool, request, response, noQuickAnswer, std::move(work));
  }
  /// The same, trying quick(const Request&, Response*, cancel, deadline)
  /// here first: an answer (std::optional<grpc::Status> set) is final;
  /// nullopt sends the request to work() on the pool.
  template <typename Request, typename Response, typename Quick, typename Work>
  grpc::ServerUnaryReactor* unary(grpc::CallbackServerContext* context, Rpc rpc, bool on_pool,
                                  const grpc::ByteBuffer* request, grpc::ByteBuffer* response, Quick quick,
                                  Work work);
  static constexpr auto noQuickAnswer = [](const auto&, auto*, const std::atomic<bool>*,
                                           std::chrono::steady_clock::time_point) {
    return std::optional<grpc::Status>();
  };
  void fillSystemInfo(const SystemEntry& entry, v1::SystemInfo* info) const;
  /// RegisterSystem's work: the allow-list, the description's checks, the
  /// registry's outcome as a status; *registered set when OK. Throws
  /// InvalidInput naming the field under "system.".
  grpc::Status registerFrom(const v1::RegisterSystemRequest& request, const grpc::ServerContextBase& context,
                            std::shared_ptr<const SystemEntry>* registered);

 public:
  /// A problem's attached registration (Case.registration), made as
  /// RegisterSystem would; OK when there is none.
  grpc::Status ensureRegistered(const v1::Case& problem, const grpc::ServerContextBase& context);

 private:
  SystemRegistry& registry_;
  const Engine& engine_;
  Metrics& metrics_;
  boost::asio::thread_pool& pool_;
  RequestLimits limits_;
  long long max_workspace_samples_;
  int max_in_flight_;
  std::vector<std::string> register_clients_;  ///< empty: any client may register
  std::atomic<int> in_flight_{0};
  std::atomic<int> calls_open_{0};
  std::atomic<std::chrono::steady_clock::rep> last_call_opened_ns_{0};
  std::atomic<bool> accepting_{true};
  LiveRecordings* recordings_ = nullptr;
};

/// Who a client is, for the registry's per-client limit: "cn:NAME" (its
/// certificate's common name) when it authenticated with a certificate, else
/// "addr:HOST" (its address without the port).
std::string clientIdentity(const grpc::ServerContextBase& context);
/// Whether an authenticated client's certificate carries one of `names` as
/// its common name or a subject alternative name.
bool certificateNamed(const grpc::ServerContextBase& context, const std::vector<std::string>& names);

/// The steady-clock form of a gRPC deadline (max() when there is none).
std::chrono::steady_clock::time_point steadyDeadline(const grpc::ServerContextBase& context);

}  // namespace ccr::server
