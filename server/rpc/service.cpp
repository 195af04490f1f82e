#include "rpc/service.hpp"

#include <grpc/grpc_security_constants.h>

#include <boost/asio/post.hpp>
#include <utility>

#include "ccr/case_io.hpp"
#include "ccr/jacobian.hpp"
#include "ccr/validate.hpp"
#include "rpc/service_calls.hpp"

namespace ccr::server {
namespace {

/// extractSolution reports the workspace's last solve; when a warm solve
/// failed and the cold one followed, the failed attempt's work belongs to the
/// request too.
void countBothAttempts(const SolveRun& run, SolveSummary* summary) {
  summary->iterations = run.summary.iterations;
  summary->sweeps = run.summary.sweeps;
  summary->solve_time_us = run.summary.solve_time_us;
}

/// Errors of a registered description name its fields under "system.".
InvalidInput underSystem(const InvalidInput& e) {
  FieldError error = e.error();
  error.path = error.path.empty() ? "system" : "system." + error.path;
  return InvalidInput(error);
}

}  // namespace

grpc::Status parseRequest(const grpc::ByteBuffer& bytes, google::protobuf::Message* message,
                          const std::string& what) {
  grpc::ByteBuffer buffer(bytes);  // Deserialize consumes its buffer; the copy shares the slices
  if (grpc::SerializationTraits<google::protobuf::Message>::Deserialize(&buffer, message).ok())
    return grpc::Status::OK;
  return grpc::Status(grpc::StatusCode::INVALID_ARGUMENT,
                      what + ": its " + std::to_string(bytes.Length()) + " bytes do not parse as " +
                          message->GetDescriptor()->full_name() + " (the method's request message)");
}

grpc::Status serializeResponse(const google::protobuf::Message& message, grpc::ByteBuffer* bytes) {
  bool own_buffer = false;
  bytes->Clear();  // a stream's buffer holds the last message: gRPC's writer wants an empty one
  const grpc::Status status =
      grpc::SerializationTraits<google::protobuf::Message>::Serialize(message, bytes, &own_buffer);
  if (status.ok()) return status;
  return grpc::Status(grpc::StatusCode::INTERNAL, "internal error: cannot serialise the " +
                                                      message.GetDescriptor()->full_name() + " response");
}

std::string clientIdentity(const grpc::ServerContextBase& context) {
  const std::shared_ptr<const grpc::AuthContext> auth = context.auth_context();
  if (auth && auth->IsPeerAuthenticated())
    for (const grpc::string_ref& name : auth->FindPropertyValues(GRPC_X509_CN_PROPERTY_NAME))
      return "cn:" + std::string(name.data(), name.size());
  // "ipv4:127.0.0.1:40312", "ipv6:[::1]:40312", "unix:/path": the port is
  // per connection, the host is the client.
  std::string peer = context.peer();
  const bool inet = peer.rfind("ipv4:", 0) == 0 || peer.rfind("ipv6:", 0) == 0;
  const size_t colon = peer.rfind(':');
  if (inet && colon > 5) peer.erase(colon);
  return "addr:" + (inet ? peer.substr(5) : peer);
}

bool certificateNamed(const grpc::ServerContextBase& context, const std::vector<std::string>& names) {
  const std::shared_ptr<const grpc::AuthContext> auth = context.auth_context();
  if (!auth || !auth->IsPeerAuthenticated()) return false;
  for (const char* property : {GRPC_X509_CN_PROPERTY_NAME, GRPC_X509_SAN_PROPERTY_NAME})
    for (const grpc::string_ref& value : auth->FindPropertyValues(property))
      for (const std::string& name : names)
        if (name.size() == value.size() && std::equal(name.begin(), name.end(), value.begin())) return true;
  return false;
}

std::chrono::steady_clock::time_point steadyDeadline(const grpc::ServerContextBase& context) {
  const auto deadline = context.deadline();
  if (deadline == std::chrono::system_clock::time_point::max()) return Clock::time_point::max();
  const auto remaining = deadline - std::chrono::system_clock::now();
  return Clock::now() + std::chrono::duration_cast<Clock::duration>(remaining);
}

// ---------------------------------------------------------------------------
// Reactors
// ---------------------------------------------------------------------------

/// SolveStream: read one Case, solve it on the pool, write its result, read
/// the next; the first failing message finishes the stream with its status.
class ModelServiceImpl::StreamCall final
    : public grpc::ServerBidiReactor<grpc::ByteBuffer, grpc::ByteBuffer> {
 public:
  StreamCall(ModelServiceImpl& service, grpc::CallbackServerContext* context)
      : service_(service), context_(context) {
    StartRead(&request_bytes_);
  }

  void OnReadDone(bool ok) override {
    if (!ok) {  // the client closed its side (or went away)
      Finish(grpc::Status::OK);
      return;
    }
    ++messages_;
    const grpc::Status parsed =
        parseRequest(request_bytes_, &request_, "message " + std::to_string(messages_) + " of the stream");
    if (!parsed.ok()) {
      service_.finished(Rpc::kSolveStream, parsed.error_code(), Clock::now());
      Finish(parsed);
      return;
    }
    grpc::Status refusal;
    if (!service_.admit(Rpc::kSolveStream, &refusal)) {
      service_.finished(Rpc::kSolveStream, refusal.error_code(), Clock::now());
      Finish(refusal);
      return;
    }
    const Clock::time_point start = Clock::now();
    // Most messages of a stream move a little from a cached answer (its own
    // last one, or another's nearby): that warm solve takes microseconds,
    // less than the two thread wake-ups of a trip to the pool and back, so it
    // runs here, on gRPC's thread (measured, 0.1 mm steps of the paper pair:
    // 0.62-0.69 of the health RPC's throughput through the pool, 0.78-0.88
    // here). The rest (no seed in reach, or a warm solve that does not
    // converge: a cold solve of up to tens of ms) goes to the pool; the
    // answers are the same either way.
    std::optional<grpc::Status> here;
    const grpc::Status checked = guarded([&] {
      if (request_.has_registration())
        if (grpc::Status registered = service_.ensureRegistered(request_, *context_); !registered.ok())
          return registered;
      response_.Clear();
      here = service_.solveOne(request_, &response_, &cancelled_, steadyDeadline(*context_),
                               SolveMode::kFollowHistory, ColdSolve::kSkip);
      return here ? *here : grpc::Status::OK;
    });
    if (!checked.ok() || here) {
      respond(checked, start);
      return;
    }
    boost::asio::post(service_.pool(), [this, start] {
      const grpc::Status status = guarded([&] {
        response_.Clear();
        // A stream follows its own history (a live robot's trajectory).
        return *service_.solveOne(request_, &response_, &cancelled_, steadyDeadline(*context_),
                                  SolveMode::kFollowHistory);
      });
      respond(status, start);
    });
  }

  void OnWriteDone(bool ok) override {
    if (!ok) {
      Finish(grpc::Status(grpc::StatusCode::CANCELLED, "the stream broke while writing a result"));
      return;
    }
    StartRead(&request_bytes_);
  }

  void OnCancel() override { cancelled_.store(true, std::memory_order_relaxed); }
  void OnDone() override { delete this; }

 private:
  void respond(const grpc::Status& status, Clock::time_point start) {
    const grpc::Status written = status.ok() ? serializeResponse(response_, &response_bytes_) : status;
    service_.release();
    service_.finished(Rpc::kSolveStream, written.error_code(), start);
    if (!written.ok()) {
      Finish(written);
      return;
    }
    StartWrite(&response_bytes_);
  }

  ModelServiceImpl& service_;
  grpc::CallbackServerContext* context_;
  grpc::ByteBuffer request_bytes_, response_bytes_;
  long long messages_ = 0;
  v1::Case request_;
  v1::SolveResult response_;
  std::atomic<bool> cancelled_{false};
};

// ---------------------------------------------------------------------------
// The service
// ---------------------------------------------------------------------------

ModelServiceImpl::ModelServiceImpl(const ccrd::Config& config, SystemRegistry& registry, const Engine& engine,
                                   Metrics& metrics, boost::asio::thread_pool& pool)
    : registry_(registry),
      engine_(engine),
      metrics_(metrics),
      pool_(pool),
      max_workspace_samples_(config.max_workspace_samples()),
      max_in_flight_(config.max_in_flight()),
      register_clients_(config.register_clients().begin(), config.register_clients().end()) {
  limits_.max_shape_points = std::min(config.max_shape_points(), kMaxShapePoints);
}

bool ModelServiceImpl::admit(Rpc rpc, grpc::Status* refusal) {
  if (!accepting_.load(std::memory_order_relaxed)) {
    *refusal = grpc::Status(grpc::StatusCode::UNAVAILABLE, "ccrd is shutting down");
    return false;
  }
  if (in_flight_.fetch_add(1, std::memory_order_relaxed) >= max_in_flight_) {
    in_flight_.fetch_sub(1, std::memory_order_relaxed);
    metrics_.rejected(rpc);
    *refusal = grpc::Status(grpc::StatusCode::RESOURCE_EXHAUSTED,
                            "ccrd is at its limit of " + std::to_string(max_in_flight_) +
                                " requests in flight (--max-in-flight); retry later");
    return false;
  }
  metrics_.inFlight(+1);
  return true;
}

void ModelServiceImpl::release() {
  in_flight_.fetch_sub(1, std::memory_order_relaxed);
  metrics_.inFlight(-1);
}

void ModelServiceImpl::finished(Rpc rpc, grpc::StatusCode code, Clock::time_point start) {
  metrics_.request(rpc, static_cast<int>(code), std::chrono::duration<double>(Clock::now() - start).count());
}

std::optional<grpc::Status> ModelServiceImpl::solveOne(const v1::Case& request, v1::SolveResult* response,
                                                       const std::atomic<bool>* cancel,
                                                       Clock::time_point deadline, SolveMode mode,
                                                       ColdSolve cold) {
  return solveProblem(resolveProblem(request, registry_, limits_), response, cancel, deadline, mode, cold);
}

std::optional<grpc::Status> ModelServiceImpl::solveProblem(const Problem& p, v1::SolveResult* response,
                                                           const std::atomic<bool>* cancel,
                                                           Clock::time_point deadline, SolveMode mode,
                                                           ColdSolve cold) {
  const SolveRun run = engine_.solve(p, cancel, deadline, mode, cold);
  if (run.summary.termination == Termination::kCancelled) return stoppedStatus(deadline);
  if (!run.answered) return std::nullopt;
  recordIterations(metrics_, run);
  Solution solution = extractSolution(*p.system->system, p.q, p.options, *run.workspace, p.shape_points);
  countBothAttempts(run, &solution.summary);
  *response = solutionToProto(solution);
  fillWarmStart(run, *p.system, response->mutable_warm_start());
  return grpc::Status::OK;
}

grpc::ServerUnaryReactor* ModelServiceImpl::Solve(grpc::CallbackServerContext* context,
                                                  const grpc::ByteBuffer* request,
                                                  grpc::ByteBuffer* response) {
  // A question asked before (the cold answer of this very actuation is
  // cached) takes a warm solve of microseconds that converges where it
  // starts: that runs here, on gRPC's thread, saving the two thread wake-ups
  // of a trip to the pool and back; every other Solve is a cold solve, on
  // the pool. The problem the inline attempt resolved goes on to the pool
  // with it (resolving a by-id request copies the registered case), and the
  // cache it asked is not asked again there (kAllowedKnownMiss).
  auto resolved = std::make_shared<std::optional<Problem>>();
  return unary<v1::Case, v1::SolveResult>(
      context, Rpc::kSolve, true, request, response,
      [this, resolved](const v1::Case& request, v1::SolveResult* response, auto cancel, auto deadline) {
        resolved->emplace(resolveProblem(request, registry_, limits_));
        return solveProblem(**resolved, response, cancel, deadline, SolveMode::kColdEquivalent,
                            ColdSolve::kSkip);
      },
      [this, resolved](const v1::Case& request, v1::SolveResult* response, auto cancel, auto deadline) {
        response->Clear();
        if (!resolved->has_value()) resolved->emplace(resolveProblem(request, registry_, limits_));
        return *solveProblem(**resolved, response, cancel, deadline, SolveMode::kColdEquivalent,
                             ColdSolve::kAllowedKnownMiss);
      });
}

grpc::ServerBidiReactor<grpc::ByteBuffer, grpc::ByteBuffer>* ModelServiceImpl::SolveStream(
    grpc::CallbackServerContext* context) {
  return new StreamCall(*this, context);
}

grpc::ServerUnaryReactor* ModelServiceImpl::Jacobian(grpc::CallbackServerContext* context,
                                                     const grpc::ByteBuffer* request_bytes,
                                                     grpc::ByteBuffer* response_bytes) {
  return unary<v1::JacobianRequest, v1::JacobianResult>(
      context, Rpc::kJacobian, true, request_bytes, response_bytes,
      [this](const v1::JacobianRequest& request, v1::JacobianResult* response, auto cancel, auto deadline) {
        const Problem p = resolveProblem(request.problem(), registry_, limits_);
        const System& system = *p.system->system;
        int tip_robot = 0;
        if (!request.tip_robot().empty()) {
          tip_robot = system.robotIndex(request.tip_robot());
          if (tip_robot < 0)
            throw InvalidInput(FieldError{"tip_robot", "no robot named \"" + request.tip_robot() + "\""});
        }
        const SolveRun run = engine_.solve(p, cancel, deadline);
        if (run.summary.termination == Termination::kCancelled) return stoppedStatus(deadline);
        recordIterations(metrics_, run);
        const TipJacobian tj = tipJacobian(system, p.q, p.options, *run.workspace, tip_robot);
        response->set_converged(run.summary.converged && tj.converged);
        response->set_robot(system.robots()[tip_robot].name);
        for (const char* row : {"px", "py", "pz", "rx", "ry", "rz"}) response->add_rows(row);
        for (const std::string& column : tj.columns) response->add_columns(column);
        for (int r = 0; r < 6; ++r)
          for (int c = 0; c < tj.actuation.cols(); ++c) response->add_jacobian(tj.actuation(r, c));
        for (int r = 0; r < 6; ++r)
          for (int c = 0; c < 6; ++c) response->add_compliance(tj.compliance(r, c));
        v1::Pose* tip = response->mutable_tip();
        for (int i = 0; i < 3; ++i) tip->add_position_mm(tj.tip.position_mm[i]);
        for (double v :
             {tj.tip.orientation.w(), tj.tip.orientation.x(), tj.tip.orientation.y(), tj.tip.orientation.z()})
          tip->add_orientation_wxyz(v);
        Solution solution = extractSolution(system, p.q, p.options, *run.workspace, 0);
        countBothAttempts(run, &solution.summary);
        *response->mutable_solve() = solutionToProto(solution);
        fillWarmStart(run, *p.system, response->mutable_warm_start());
        return grpc::Status::OK;
      });
}

void ModelServiceImpl::fillSystemInfo(const SystemEntry& entry, v1::SystemInfo* info) const {
  info->set_id(entry.id);
  info->set_hash(entry.hash);
  info->set_builtin(entry.builtin);
  info->set_version(entry.version);
  info->set_unknowns(entry.system->unknownCount());
  for (const Robot& robot : entry.system->robots()) {
    info->add_robots(robot.name);
    writeActuation(robot.nominal_actuation, info->add_actuation());
    v1::ActuationLimits* limits = info->add_limits();
    limits->add_insertion_mm(robot.limits.insertion_mm.lo);
    limits->add_insertion_mm(robot.limits.insertion_mm.hi);
    limits->add_rotation_rad(robot.limits.rotation_rad.lo);
    limits->add_rotation_rad(robot.limits.rotation_rad.hi);
    limits->add_curvature_per_mm(robot.limits.curvature_per_mm.lo);
    limits->add_curvature_per_mm(robot.limits.curvature_per_mm.hi);
  }
  if (engine_.cache())
    info->set_cached_solutions(
        static_cast<int64_t>(engine_.cache()->entriesOf(Engine::bucketOf(entry, SolveMode::kColdEquivalent)) +
                             engine_.cache()->entriesOf(Engine::bucketOf(entry, SolveMode::kFollowHistory))));
}

grpc::Status ModelServiceImpl::registerFrom(const v1::RegisterSystemRequest& request,
                                            const grpc::ServerContextBase& context,
                                            std::shared_ptr<const SystemEntry>* registered) {
  if (!register_clients_.empty() && !certificateNamed(context, register_clients_))
    return grpc::Status(grpc::StatusCode::PERMISSION_DENIED,
                        "RegisterSystem: the client certificate (" + clientIdentity(context) +
                            ") is not on ccrd's register allow-list (register_clients); the rest of the "
                            "API is open to it");
  const std::string owner = clientIdentity(context);
  CaseSpec spec;
  try {
    spec = caseFromProto(request.system());
    if (auto error = validateCase(spec)) throw InvalidInput(*error);
  } catch (const InvalidInput& e) {
    throw underSystem(e);
  }
  SystemRegistry::Outcome outcome;
  std::shared_ptr<const SystemEntry> entry;
  try {
    entry = registry_.registerSystem(request.id(), spec, false, &outcome, owner);
  } catch (const InvalidInput& e) {
    throw underSystem(e);
  }
  const RegistryLimits& limits = registry_.limits();
  switch (outcome) {
    case SystemRegistry::Outcome::kBadId:
      return grpc::Status(grpc::StatusCode::INVALID_ARGUMENT,
                          "id: \"" + request.id() + "\" " + rosNameProblem(request.id()) +
                              " (a registered system's id names its ROS 2 topics and TF frames)");
    case SystemRegistry::Outcome::kIdTaken:
      return grpc::Status(grpc::StatusCode::ALREADY_EXISTS,
                          "id: \"" + entry->id + "\" is registered with another description");
    case SystemRegistry::Outcome::kFull:
      return grpc::Status(grpc::StatusCode::RESOURCE_EXHAUSTED, "ccrd holds its limit of " +
                                                                    std::to_string(limits.max_registered) +
                                                                    " registered systems (--max-systems)");
    case SystemRegistry::Outcome::kTooBig:
      return grpc::Status(grpc::StatusCode::INVALID_ARGUMENT,
                          "system: its description is " + std::to_string(canonicalDescription(spec).size()) +
                              " bytes, over ccrd's limit of " + std::to_string(limits.max_system_bytes) +
                              " for one system (--max-system-bytes)");
    case SystemRegistry::Outcome::kBytesFull:
      return grpc::Status(grpc::StatusCode::RESOURCE_EXHAUSTED,
                          "ccrd holds its limit of " + std::to_string(limits.max_registered_bytes) +
                              " bytes of registered descriptions (--max-registered-bytes)");
    case SystemRegistry::Outcome::kClientFull:
      return grpc::Status(grpc::StatusCode::RESOURCE_EXHAUSTED,
                          "client " + owner + " holds its limit of " + std::to_string(limits.max_per_client) +
                              " registered systems (--max-systems-per-client)");
    case SystemRegistry::Outcome::kRegistered:
    case SystemRegistry::Outcome::kAlreadyRegistered:
      break;
  }
  if (registered) *registered = entry;
  return grpc::Status::OK;
}

grpc::Status ModelServiceImpl::ensureRegistered(const v1::Case& problem,
                                                const grpc::ServerContextBase& context) {
  if (!problem.has_registration()) return grpc::Status::OK;
  if (problem.system_id().empty())
    return grpc::Status(grpc::StatusCode::INVALID_ARGUMENT,
                        "registration: goes with a system_id (the registration of that id)");
  const v1::RegisterSystemRequest& registration = problem.registration();
  if (!registration.id().empty() && registration.id() != problem.system_id())
    return grpc::Status(grpc::StatusCode::INVALID_ARGUMENT, "registration.id: \"" + registration.id() +
                                                                "\" is not the request's system_id \"" +
                                                                problem.system_id() + "\"");
  std::shared_ptr<const SystemEntry> entry;
  grpc::Status status;
  try {
    status = registerFrom(registration, context, &entry);
  } catch (const InvalidInput& e) {
    FieldError error = e.error();
    error.path = "registration." + error.path;
    throw InvalidInput(error);
  }
  if (status.ok() && entry->id != problem.system_id())  // an empty id registered under the hash
    return grpc::Status(grpc::StatusCode::INVALID_ARGUMENT,
                        "registration: its description's hash " + entry->id +
                            " is not the request's system_id \"" + problem.system_id() + "\"");
  return status;
}

grpc::ServerUnaryReactor* ModelServiceImpl::RegisterSystem(grpc::CallbackServerContext* context,
                                                           const grpc::ByteBuffer* request_bytes,
                                                           grpc::ByteBuffer* response_bytes) {
  return unary<v1::RegisterSystemRequest, v1::SystemInfo>(
      context, Rpc::kRegisterSystem, true, request_bytes, response_bytes,
      [this, context](const v1::RegisterSystemRequest& request, v1::SystemInfo* response, auto, auto) {
        std::shared_ptr<const SystemEntry> entry;
        const grpc::Status status = registerFrom(request, *context, &entry);
        if (status.ok()) fillSystemInfo(*entry, response);
        return status;
      });
}

grpc::ServerUnaryReactor* ModelServiceImpl::ListSystems(grpc::CallbackServerContext* context,
                                                        const grpc::ByteBuffer* request_bytes,
                                                        grpc::ByteBuffer* response_bytes) {
  // A few map reads: cheap enough for gRPC's thread.
  return unary<v1::ListSystemsRequest, v1::ListSystemsResponse>(
      context, Rpc::kListSystems, false, request_bytes, response_bytes,
      [this](const v1::ListSystemsRequest&, v1::ListSystemsResponse* response, auto, auto) {
        for (const auto& entry : registry_.registered()) fillSystemInfo(*entry, response->add_systems());
        return grpc::Status::OK;
      });
}

}  // namespace ccr::server
