// The analysis RPCs of ModelServiceImpl: InverseKinematics, Workspace
// (server streaming with progress) and Dexterity. As thin as the solve
// handlers: request -> the library's ik.hpp / reachable_set.hpp call -> message,
// with the semantics of `ccr ik`, `ccr workspace` and `ccr dexterity`.
#include <optional>
#include <string>

#include "ccr/actuation.hpp"
#include "ccr/ik.hpp"
#include "ccr/ik_object.hpp"
#include "ccr/reachable_set.hpp"
#include "rpc/service_calls.hpp"

namespace ccr::server {
namespace {

namespace pb = google::protobuf;

std::vector<ActuationRef> actuationList(const System& system, const pb::RepeatedPtrField<std::string>& names,
                                        const std::string& field) {
  if (names.empty()) return {};
  std::string list;
  for (const std::string& name : names) list += (list.empty() ? "" : ",") + name;
  return parseActuationList(system, list, field);
}

int robotByName(const System& system, const std::string& name, const char* field) {
  if (name.empty()) return 0;
  const int index = system.robotIndex(name);
  if (index < 0) throw InvalidInput(FieldError{field, "no robot named \"" + name + "\""});
  return index;
}

std::vector<double> finiteNumbers(const pb::RepeatedField<double>& values, int count, const char* field,
                                  const char* layout) {
  if (values.size() != count)
    throw InvalidInput(FieldError{field, "has " + std::to_string(values.size()) + " entries, expected " +
                                             std::to_string(count) + " " + layout});
  for (int i = 0; i < count; ++i)
    if (!std::isfinite(values.Get(i)))
      throw InvalidInput(
          FieldError{std::string(field) + "[" + std::to_string(i) + "]", "is not a finite number"});
  return {values.begin(), values.end()};
}

Vec3 vec3Field(const pb::RepeatedField<double>& values, const char* field) {
  const std::vector<double> v = finiteNumbers(values, 3, field, "[x, y, z]");
  return Vec3(v[0], v[1], v[2]);
}

long long sampleCount(long long requested, long long fallback, long long limit, const char* field) {
  const long long samples = requested == 0 ? fallback : requested;
  if (samples < 1) throw InvalidInput(FieldError{field, std::to_string(samples) + " is below 1"});
  if (samples > limit)
    throw InvalidInput(FieldError{field, std::to_string(samples) + " exceeds this server's limit of " +
                                             std::to_string(limit) + " (--max-workspace-samples)"});
  return samples;
}

void writeVec3(const Vec3& v, pb::RepeatedField<double>* out) {
  for (int i = 0; i < 3; ++i) out->Add(v[i]);
}

void writePose(const PoseResult& pose, v1::Pose* out) {
  writeVec3(pose.position_mm, out->mutable_position_mm());
  for (double v : {pose.orientation.w(), pose.orientation.x(), pose.orientation.y(), pose.orientation.z()})
    out->add_orientation_wxyz(v);
}

/// IkRequest.target_orientation_wxyz: none, or a non-zero finite [w, x, y, z].
std::optional<Quat> targetOrientation(const v1::IkRequest& request) {
  if (request.target_orientation_wxyz_size() == 0) return std::nullopt;
  const std::vector<double> q =
      finiteNumbers(request.target_orientation_wxyz(), 4, "target_orientation_wxyz", "[w, x, y, z]");
  const Quat quat(q[0], q[1], q[2], q[3]);
  if (!(quat.norm() > 1e-12))
    throw InvalidInput(
        FieldError{"target_orientation_wxyz", "has norm 0; a rotation needs a non-zero quaternion"});
  return quat;
}

/// A progress callback that unwinds the analysis once the request is stopped.
std::function<void(long long, long long)> stopCheck(const std::atomic<bool>* cancel,
                                                    Clock::time_point deadline) {
  return [cancel, deadline](long long, long long) {
    const grpc::Status status = checkStop(cancel, deadline);
    if (!status.ok()) throw Stopped{status};
  };
}

/// IkRequest.target_object (`ccr ik --target-object`): the object's pose on
/// the target, the solveObjectIk of the in-process command, with its
/// formulation (the object's pose an unknown: no WELD fast path) and defaults.
grpc::Status objectIk(const v1::IkRequest& request, const Problem& p, v1::IkResult* response,
                      const std::atomic<bool>* cancel, Clock::time_point deadline) {
  // The tip IK's own fields mean nothing here: refused, not ignored.
  if (!request.tip_robot().empty())
    throw InvalidInput(FieldError{"tip_robot", "must be left out with a target_object"});
  if (request.has_max_restarts())
    throw InvalidInput(FieldError{"max_restarts", "must be left out with a target_object"});
  if (request.has_seed_samples())
    throw InvalidInput(FieldError{"seed_samples", "must be left out with a target_object"});
  SystemOptions formulation;
  formulation.weld_fast_path = false;
  const System system = System::build(p.spec, formulation);
  ObjectIkTarget target;
  target.object = system.objectIndex(request.target_object());
  if (target.object < 0)
    throw InvalidInput(FieldError{"target_object", "no object named \"" + request.target_object() + "\""});
  target.position_mm = vec3Field(request.target_position_mm(), "target_position_mm");
  target.orientation = targetOrientation(request);
  ObjectIkOptions ik;
  ik.free = actuationList(system, request.free(), "free");
  if (request.has_position_tolerance_mm()) ik.position_tolerance_mm = request.position_tolerance_mm();
  if (request.has_orientation_tolerance_rad())
    ik.orientation_tolerance_rad = request.orientation_tolerance_rad();
  if (request.has_max_iterations()) ik.max_iterations = request.max_iterations();
  if (!(ik.position_tolerance_mm > 0.0) || !std::isfinite(ik.position_tolerance_mm))
    throw InvalidInput(FieldError{"position_tolerance_mm", "must be a positive number"});
  if (!(ik.orientation_tolerance_rad > 0.0) || !std::isfinite(ik.orientation_tolerance_rad))
    throw InvalidInput(FieldError{"orientation_tolerance_rad", "must be a positive number"});
  if (ik.max_iterations < 1) throw InvalidInput(FieldError{"max_iterations", "must be at least 1"});
  SolveOptions options = p.options;
  options.cancel = cancel;
  options.deadline = deadline;
  ccr::Workspace ws(system);
  const ObjectIkSummary s = solveObjectIk(system, p.q, target, options, ik, ws);
  if (!s.converged && ((cancel && cancel->load(std::memory_order_relaxed)) || Clock::now() >= deadline))
    return stoppedStatus(deadline);
  response->set_converged(s.converged);
  response->set_termination(s.converged ? "CONVERGED" : "NOT_CONVERGED");
  response->set_object(request.target_object());
  for (size_t r = 0; r < s.actuation.size(); ++r) {
    response->add_robots(system.robots()[r].name);
    writeActuation(s.actuation[r], response->add_actuation());
  }
  response->set_position_error_mm(s.position_error_mm);
  response->set_orientation_error_rad(s.orientation_error_rad);
  writePose(s.pose, response->mutable_tip());
  response->set_iterations(s.iterations);
  response->set_solves(s.solves);
  response->set_jacobians(s.jacobians);
  response->set_time_us(s.time_us);
  response->mutable_warm_start()->set_system_hash(p.system->hash);
  return grpc::Status::OK;
}

}  // namespace

// ---------------------------------------------------------------------------
// InverseKinematics
// ---------------------------------------------------------------------------

grpc::ServerUnaryReactor* ModelServiceImpl::InverseKinematics(grpc::CallbackServerContext* context,
                                                              const grpc::ByteBuffer* request_bytes,
                                                              grpc::ByteBuffer* response_bytes) {
  return unary<v1::IkRequest, v1::IkResult>(
      context, Rpc::kInverseKinematics, true, request_bytes, response_bytes,
      [this](const v1::IkRequest& request, v1::IkResult* response, auto cancel, auto deadline) {
        const Problem p = resolveProblem(request.problem(), registry_, limits_);
        if (!request.target_object().empty()) return objectIk(request, p, response, cancel, deadline);
        const System& system = *p.system->system;
        IkTarget target;
        target.position_mm = vec3Field(request.target_position_mm(), "target_position_mm");
        target.orientation = targetOrientation(request);
        IkOptions ik;
        ik.tip_robot = robotByName(system, request.tip_robot(), "tip_robot");
        ik.free = actuationList(system, request.free(), "free");
        if (request.has_position_tolerance_mm()) ik.position_tolerance_mm = request.position_tolerance_mm();
        if (request.has_orientation_tolerance_rad())
          ik.orientation_tolerance_rad = request.orientation_tolerance_rad();
        if (request.has_max_iterations()) ik.max_iterations = request.max_iterations();
        // `ccr ik`'s restarts: up to 6 runs from 729 seeds, built only on failure.
        ik.max_restarts = request.has_max_restarts() ? request.max_restarts() : 6;
        ik.seed_samples_on_failure = request.has_seed_samples()
                                         ? request.seed_samples()
                                         : std::min<long long>(729, max_workspace_samples_);
        if (ik.seed_samples_on_failure > max_workspace_samples_ || ik.seed_samples_on_failure < 0)
          throw InvalidInput(FieldError{"seed_samples", std::to_string(ik.seed_samples_on_failure) +
                                                            " is outside [0, " +
                                                            std::to_string(max_workspace_samples_) + "]"});
        if (const std::string problem = ik.validate(); !problem.empty())
          throw InvalidInput(FieldError{"", problem});

        SolveOptions options = p.options;
        options.cancel = cancel;
        options.deadline = deadline;
        ccr::Workspace& ws = Engine::workspaceFor(*p.system);
        // The start as a cold solve gives it (one answer per question): only the cached cold
        // answer at this very actuation seeds it.
        const auto seed = engine_.coldSeedFor(*p.system, p.q);
        IkSummary s;
        try {
          s = solveIk(system, p.q, target, options, ik, ws, seed ? seed->state.get() : nullptr);
        } catch (...) {
          Engine::dropWorkspace(*p.system);
          throw;
        }
        if (s.termination == IkTermination::kCancelled) return stoppedStatus(deadline);
        // Only a converged IK's state is surely a converged solve.
        if (s.converged && s.state.valid()) engine_.offer(*p.system, s.actuation, s.state);

        response->set_converged(s.converged);
        response->set_termination(ikTerminationName(s.termination));
        response->set_robot(system.robots()[ik.tip_robot].name);
        for (size_t r = 0; r < s.actuation.size(); ++r) {
          response->add_robots(system.robots()[r].name);
          writeActuation(s.actuation[r], response->add_actuation());
        }
        response->set_position_error_mm(s.position_error_mm);
        response->set_orientation_error_rad(s.orientation_error_rad);
        writePose(s.tip, response->mutable_tip());
        response->set_iterations(s.iterations);
        response->set_solves(s.solves);
        response->set_jacobians(s.jacobians);
        response->set_restarts(s.restarts);
        response->set_time_us(s.time_us);
        v1::WarmStart* warm = response->mutable_warm_start();
        warm->set_warm_started(seed.has_value());
        warm->set_distance(seed ? seed->distance : 0.0);
        warm->set_system_hash(p.system->hash);
        return grpc::Status::OK;
      });
}

// ---------------------------------------------------------------------------
// Workspace: a server stream of progress, then the result
// ---------------------------------------------------------------------------

grpc::ServerWriteReactor<grpc::ByteBuffer>* ModelServiceImpl::Workspace(grpc::CallbackServerContext* context,
                                                                        const grpc::ByteBuffer* request) {
  using Call = ProgressStreamCall<v1::WorkspaceRequest, v1::WorkspaceProgress>;
  auto* call = new Call(*this, context, Rpc::kWorkspace, [](Call& c) {
    ModelServiceImpl& service = c.service();
    if (grpc::Status registered = service.ensureRegistered(c.request().problem(), c.context());
        !registered.ok())
      return registered;
    const grpc::Status status = service.sampleWorkspaceFor(
        c.request(), c.finalMessage().mutable_result(),
        [&c](long long done, long long total) {
          c.offer([&](v1::WorkspaceProgress& progress) {
            progress.set_done(done);
            progress.set_total(total);
          });
        },
        c.cancelFlag(), steadyDeadline(c.context()));
    if (status.ok()) {
      c.finalMessage().set_done(c.finalMessage().result().samples());
      c.finalMessage().set_total(c.finalMessage().result().samples());
    }
    return status;
  });
  call->start(*request);
  return call;
}

grpc::Status ModelServiceImpl::sampleWorkspaceFor(const v1::WorkspaceRequest& request,
                                                  v1::WorkspaceResult* result,
                                                  const std::function<void(long long, long long)>& report,
                                                  const std::atomic<bool>* cancel,
                                                  Clock::time_point deadline) {
  const Problem p = resolveProblem(request.problem(), registry_, limits_);
  // Built for this request (as `ccr workspace` builds it): the sampling grid
  // starts from the system's own actuation, which a shared system would not
  // have. A sampling takes thousands of solves; one build is nothing.
  CaseSpec spec = p.spec;
  if (!request.robot().empty()) {
    robotByName(*p.system->system, request.robot(), "robot");
    spec = singleRobotCase(p.spec, request.robot(), "robot");
  }
  const System system = System::build(spec);
  ReachableSetOptions wo;
  wo.samples = sampleCount(request.samples(), 1000, max_workspace_samples_, "samples");
  wo.vary = actuationList(system, request.vary(), "vary");
  if (request.answer() == "follow-path") {
    wo.answer = ReachableSetAnswer::kFollowPath;
  } else if (!request.answer().empty() && request.answer() != "cold") {
    throw InvalidInput(FieldError{"answer", "\"" + request.answer() + "\" is not cold or follow-path"});
  }
  if (request.first_sample() < 0 || request.first_sample() >= wo.samples)
    throw InvalidInput(FieldError{"first_sample", std::to_string(request.first_sample()) +
                                                      " is outside [0, " + std::to_string(wo.samples) + ")"});
  if (request.sample_count() < 0 || request.sample_count() > wo.samples - request.first_sample())
    throw InvalidInput(FieldError{
        "sample_count", std::to_string(request.sample_count()) + " is outside [0, samples - first_sample = " +
                            std::to_string(wo.samples - request.first_sample()) + "]"});
  wo.first_sample = request.first_sample();
  wo.sample_count = request.sample_count();
  if ((wo.first_sample > 0 || wo.sample_count > 0) && wo.answer != ReachableSetAnswer::kCold)
    throw InvalidInput(FieldError{"first_sample",
                                  "a part of a sampling needs answer cold (follow-path samples "
                                  "depend on the ones before)"});
  const long long every =
      request.progress_every() > 0 ? request.progress_every() : std::max(1LL, wo.samples / 100);
  wo.progress = [&](long long done, long long total) {
    const grpc::Status status = checkStop(cancel, deadline);
    if (!status.ok()) throw Stopped{status};
    if (done % every == 0 && done < total) report(done, total);
  };
  SolveOptions options = spec.solver;
  options.cancel = cancel;
  options.deadline = deadline;
  ccr::Workspace ws(system);
  const ReachableSetResult w = sampleReachableSet(system, options, wo, ws);
  result->set_samples(w.samples);
  result->set_converged(w.converged);
  if (w.converged > 0) {
    writeVec3(w.min_mm, result->mutable_min_mm());
    writeVec3(w.max_mm, result->mutable_max_mm());
  }
  result->set_volume_mm3(w.hull_volume_mm3);
  result->set_robot(system.robots()[wo.tip_robot].name);
  for (size_t i = 0; i < w.varied.size(); ++i) {
    result->add_varied(actuationName(system, w.varied[i]));
    result->add_grid_counts(w.grid_counts[i]);
  }
  result->set_cold_solves(w.cold_solves);
  result->set_sweeps(w.sweeps);
  result->set_time_s(w.time_s);
  if (request.include_tips())
    for (const Vec3& tip : w.tips_mm) writeVec3(tip, result->mutable_tips_mm());
  result->set_flagged(w.flagged);
  result->set_answer(reachableSetAnswerName(w.answer));
  if (!w.unanswered.empty()) {
    const ActuationGrid grid = makeGrid(system, wo.vary, wo.samples);
    for (const UnansweredSample& u : w.unanswered) {
      v1::UnansweredSample* out = result->add_unanswered();
      out->set_sample(u.sample);
      out->set_termination(terminationName(u.termination));
      out->set_residual_position_mm(u.residual_position_mm);
      out->set_residual_orientation_rad(u.residual_orientation_rad);
      const std::vector<Actuation> q = grid.actuationAt(system, u.path_position);
      for (size_t r = 0; r < q.size(); ++r) {
        out->add_robots(system.robots()[r].name);
        writeActuation(q[r], out->add_actuation());
      }
    }
  }
  return grpc::Status::OK;
}

// ---------------------------------------------------------------------------
// Dexterity
// ---------------------------------------------------------------------------

grpc::ServerUnaryReactor* ModelServiceImpl::Dexterity(grpc::CallbackServerContext* context,
                                                      const grpc::ByteBuffer* request_bytes,
                                                      grpc::ByteBuffer* response_bytes) {
  return unary<v1::DexterityRequest, v1::DexterityResult>(
      context, Rpc::kDexterity, true, request_bytes, response_bytes,
      [this](const v1::DexterityRequest& request, v1::DexterityResult* response, auto cancel, auto deadline) {
        const Problem p = resolveProblem(request.problem(), registry_, limits_);
        const Vec3 point = vec3Field(request.point_mm(), "point_mm");
        // Built for this request, as `ccr dexterity` does (see Workspace).
        const System system = System::build(p.spec);
        DexterityOptions d;
        d.samples = sampleCount(request.samples(), 50, max_workspace_samples_, "samples");
        d.tip_robot = robotByName(system, request.tip_robot(), "tip_robot");
        d.vary = actuationList(system, request.vary(), "vary");
        d.ik.free = actuationList(system, request.free(), "free");
        d.progress = stopCheck(cancel, deadline);
        SolveOptions options = p.options;
        options.cancel = cancel;
        options.deadline = deadline;
        ccr::Workspace ws(system);
        const DexterityResult r = sampleDexterity(system, p.q, point, options, d, ws);
        if (const grpc::Status stopped = checkStop(cancel, deadline); !stopped.ok()) return stopped;
        const std::string tip_name = system.robots()[d.tip_robot].name;
        response->set_samples(r.samples);
        response->set_converged(r.converged);
        writeVec3(point, response->mutable_point_mm());
        response->set_robot(tip_name);
        for (const DexteritySample& sample : r.reached)
          writeVec3(sample.direction, response->mutable_directions());
        writeVec3(r.cone_axis, response->mutable_cone_axis());
        response->set_cone_half_angle_deg(r.cone_half_angle_deg);
        response->set_time_s(r.time_s);
        if (system.robots().size() > 1) {
          // The tip robot alone at the same point: no redundancy, one direction.
          const CaseSpec single_spec = singleRobotCase(p.spec, tip_name);
          const System single = System::build(single_spec);
          ccr::Workspace single_ws(single);
          DexterityOptions so;
          so.samples = 1;
          so.progress = stopCheck(cancel, deadline);
          SolveOptions single_options = single_spec.solver;
          single_options.cancel = cancel;
          single_options.deadline = deadline;
          const DexterityResult alone =
              sampleDexterity(single, single.nominalActuation(), point, single_options, so, single_ws);
          response->set_single_robot_converged(alone.converged > 0);
          if (alone.converged > 0)
            writeVec3(alone.reached.front().direction, response->mutable_single_robot_direction());
        }
        return grpc::Status::OK;
      });
}

}  // namespace ccr::server
