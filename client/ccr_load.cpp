// ccr-load: the load generator of ccrd (Debian has no gRPC load tool).
//
//   ccr-load --server HOST:PORT --case CASE.json --duration-s D --concurrency C
//            [--rate R] [--rpc solve|stream|jacobian|ik|workspace|mixed|health] [--walk trajectory|random]
//            [--perturb-mm X] [--by-id] [--workspace-samples N] [--seed S]
//            [--warmup-s W] [--timeout-ms T] [--tls-ca F [--tls-cert F --tls-key F]]
//
// Closed loop by default: C requests outstanding, each answered one replaced
// by the next. With --rate R, open loop: requests are sent on a fixed
// schedule of R per second (at most C outstanding; a request that has to
// wait for a free slot is timed from when it was due, so a slow server
// shows in the latency instead of hiding in a lower rate). The open loop
// stops at its end time: requests still waiting for a slot then are not
// sent, and the report counts them ("unsent"), with those sent after
// waiting for a slot ("late"), as an overloaded client would see them.
//
// Each of the C lanes follows its own trajectory through actuation space:
// every robot's insertion moves along a sine of amplitude 20 X mm, about X mm
// per request, lanes and robots out of phase. Consecutive requests of a lane
// are close (as a planning loop's are), and revisits come near but rarely
// exactly to earlier points, so the warm-start cache is exercised honestly.
// --walk random instead draws every input of every robot uniformly inside its
// limits at each request (seeded per lane by --seed): far apart, so nearly
// every solve is cold, as for a planner sampling its configuration space.
// --by-id registers the case's system once and sends only its id and the
// actuation (the planning-tool style); a by-id call that comes back
// NOT_FOUND (a replica without the registration) is sent once more with the
// registration attached (Case.registration), as ccr::Client does, and each
// new stream's first case carries it; otherwise every request carries the
// whole case. --rpc ik follows the first robot's tip along the trajectory:
// each lane's next target is the tip at its next trajectory point (computed
// in-process once, for 128 points), and each IK starts from the lane's last
// answer, as a planner tracking a path would. --rpc health is the
// trivial-RPC baseline. --rpc stream sends each lane's cases on one
// SolveStream of its own (the live-robot style: the server follows the
// stream's history warm instead of answering each case cold; closed loop
// only, one case outstanding per stream). --rpc workspace asks for a small workspace (--workspace-samples,
// default 50, the streamed progress read to the end); --rpc mixed cycles
// through 20 calls: 14 solve, 3 jacobian, 2 ik, 1 workspace (a planning
// tool's day), and reports the calls of each kind that succeeded.
//
// Prints one JSON object: requests, errors, throughput_rps (successful
// responses per second), latency_us {p50, p90, p99, max, mean} of the calls
// that succeeded, error_latency_us {p50, p99, max} of those that failed (only
// when some did: an overloaded server's RESOURCE_EXHAUSTED must be fast), cache_hit_ratio
// (responses that were warm-started), mean_solve_us (the server's own solve
// time per response, solve and jacobian), error_codes, and the settings.
#include <grpcpp/grpcpp.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <iostream>
#include <map>
#include <memory>
#include <mutex>
#include <random>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "ccr/case_io.hpp"
#include "ccr/solver.hpp"
#include "ccr/system.hpp"
#include "ccr_client.hpp"
#include "grpc/health/v1/health.grpc.pb.h"

namespace {

using Clock = std::chrono::steady_clock;

constexpr const char* kUsage =
    "usage: ccr-load --server TARGET --case CASE.json --duration-s D --concurrency C\n"
    "                [--rate R] [--rpc solve|stream|jacobian|ik|workspace|mixed|health] [--walk "
    "trajectory|random]\n"
    "                [--perturb-mm X] [--by-id] [--workspace-samples N] [--seed S]\n"
    "                [--warmup-s W] [--timeout-ms T] [--tls-ca FILE [--tls-cert FILE --tls-key FILE]]\n"
    "                [--tls-server-name NAME] [--service-config JSON|@FILE]\n"
    "\n"
    "  --server TARGET    HOST:PORT, dns:///NAME:PORT or ipv4:A:P1,B:P2,... (round robin over\n"
    "                     every address; a request failing UNAVAILABLE is retried on another)\n"
    "  --duration-s D     measure for D seconds (after the warm-up)\n"
    "  --concurrency C    requests outstanding at once (closed loop), or at most (open loop)\n"
    "  --rate R           open loop: R requests per second on a fixed schedule\n"
    "  --rpc NAME         solve (default), stream (each lane's cases on one SolveStream, answered\n"
    "                     along the stream's history; closed loop only), jacobian, ik (tracking the\n"
    "                     tip's trajectory), or health (the trivial-RPC baseline), workspace (a small\n"
    "                     Workspace call), mixed (of every 20 calls: 14 solve, 3 jacobian, 2 ik,\n"
    "                     1 workspace)\n"
    "  --walk W           trajectory (default: each lane's insertions along a sine, about X mm per\n"
    "                     call) or random (every input uniform inside its limits: cold solves)\n"
    "  --workspace-samples N  samples of each workspace call (default 50)\n"
    "  --seed S           the random walk's seed (default 1; lane i uses S + i)\n"
    "  --perturb-mm X     actuation step per request along each lane's trajectory (default 0.1;\n"
    "                     0: every request the same)\n"
    "  --by-id            register the system once, then send its id and the actuation\n"
    "  --warmup-s W       run W seconds before measuring (default 1)\n"
    "  --timeout-ms T     deadline of each request (default none)\n"
    "  --service-config C gRPC service config of the channel instead of ccr's default\n"
    "  --in-process T     no server: the same lanes' cold solves (--rpc solve) in this process on T\n"
    "                     threads, each lane's actuations as they would be sent (the in-process\n"
    "                     rate a ccrd with --workers T is compared with)\n"
    "\n"
    "prints {\"requests\", \"errors\", \"throughput_rps\", \"latency_us\": {\"p50\", \"p90\", \"p99\", "
    "\"max\",\n"
    "\"mean\"} (of the calls that succeeded), \"error_latency_us\" (of those that failed, if any),\n"
    "\"cache_hit_ratio\", ...}; exit 0 if every request succeeded, 1 otherwise, 2 bad usage\n";

struct UsageError {
  std::string message;
};

struct Settings {
  ccr::ClientOptions client;
  std::string case_path;
  double duration_s = 0.0;
  int concurrency = 0;
  double rate = 0.0;
  std::string rpc = "solve";
  bool random_walk = false;
  int workspace_samples = 50;
  unsigned seed = 1;
  double perturb_mm = 0.1;
  bool by_id = false;
  double warmup_s = 1.0;
  int timeout_ms = 0;
  int in_process_threads = 0;  ///< --in-process T: no server
};

double parseNumber(const std::string& option, const std::string& text, double lo, double hi) {
  char* end = nullptr;
  errno = 0;
  const double value = std::strtod(text.c_str(), &end);
  if (text.empty() || *end != '\0' || errno == ERANGE || !std::isfinite(value))
    throw UsageError{option + ": \"" + text + "\" is not a number"};
  if (value < lo || value > hi)
    throw UsageError{option + ": " + text + " is outside [" + std::to_string(lo) + ", " + std::to_string(hi) +
                     "]"};
  return value;
}

Settings parseArgs(int argc, char** argv) {
  Settings s;
  bool have_duration = false;
  for (int i = 1; i < argc; ++i) {
    const std::string arg = argv[i];
    if (arg == "--help" || arg == "-h") throw UsageError{""};
    if (arg == "--by-id") {
      s.by_id = true;
      continue;
    }
    if (arg.rfind("--", 0) != 0) throw UsageError{"unexpected argument \"" + arg + "\""};
    if (i + 1 >= argc) throw UsageError{arg + ": needs a value"};
    const std::string value = argv[++i];
    if (arg == "--server") {
      s.client.target = value;
    } else if (arg == "--case") {
      s.case_path = value;
    } else if (arg == "--duration-s") {
      s.duration_s = parseNumber(arg, value, 0.001, 86400);
      have_duration = true;
    } else if (arg == "--in-process") {
      s.in_process_threads = static_cast<int>(parseNumber(arg, value, 1, 1024));
    } else if (arg == "--concurrency") {
      s.concurrency = static_cast<int>(parseNumber(arg, value, 1, 100000));
    } else if (arg == "--rate") {
      s.rate = parseNumber(arg, value, 0.001, 1e7);
    } else if (arg == "--rpc") {
      if (value != "solve" && value != "stream" && value != "jacobian" && value != "ik" &&
          value != "workspace" && value != "mixed" && value != "health")
        throw UsageError{"--rpc: \"" + value +
                         "\" is not solve, stream, jacobian, ik, workspace, mixed or health"};
      s.rpc = value;
    } else if (arg == "--walk") {
      if (value != "trajectory" && value != "random")
        throw UsageError{"--walk: \"" + value + "\" is not trajectory or random"};
      s.random_walk = value == "random";
    } else if (arg == "--workspace-samples") {
      s.workspace_samples = static_cast<int>(parseNumber(arg, value, 1, 1e6));
    } else if (arg == "--seed") {
      s.seed = static_cast<unsigned>(parseNumber(arg, value, 0, 4294967295.0));
    } else if (arg == "--perturb-mm") {
      s.perturb_mm = parseNumber(arg, value, 0, 1000);
    } else if (arg == "--warmup-s") {
      s.warmup_s = parseNumber(arg, value, 0, 3600);
    } else if (arg == "--timeout-ms") {
      s.timeout_ms = static_cast<int>(parseNumber(arg, value, 1, 1e9));
    } else if (arg == "--tls-ca") {
      s.client.tls_ca_file = value;
    } else if (arg == "--tls-cert") {
      s.client.tls_cert_file = value;
    } else if (arg == "--tls-key") {
      s.client.tls_key_file = value;
    } else if (arg == "--tls-server-name") {
      s.client.tls_server_name = value;
    } else if (arg == "--service-config") {
      try {
        s.client.service_config_json = ccr::serviceConfigFromFlag(value);
      } catch (const std::invalid_argument& e) {
        throw UsageError{e.what()};
      }
    } else {
      throw UsageError{"unknown option " + arg};
    }
  }
  if (s.case_path.empty() && s.rpc != "health") throw UsageError{"--case CASE.json is required"};
  if (s.in_process_threads > 0 && (s.rpc != "solve" || s.rate > 0))
    throw UsageError{"--in-process: runs --rpc solve closed loop only"};
  if (s.in_process_threads > s.concurrency) throw UsageError{"--in-process: at most --concurrency threads"};
  if (!have_duration) throw UsageError{"--duration-s D is required"};
  if (s.rpc == "stream" && s.rate > 0)
    throw UsageError{"--rpc stream runs closed loop only (one case outstanding per stream): drop --rate"};
  if (s.concurrency < 1) throw UsageError{"--concurrency C is required"};
  return s;
}

/// The calls --rpc can make (mixed: one of the first four per call).
enum class Call { kSolve, kJacobian, kIk, kWorkspace, kHealth, kStream };
constexpr int kCallKinds = 6;
const char* const kCallNames[kCallKinds] = {"solve", "jacobian", "ik", "workspace", "health", "stream"};

/// One lane's SolveStream (callback API): send(case) writes a case and reads
/// its result, then reports through `answered`; close() half-closes, and the
/// stream's end (or a failure) reports through `ended`. One case is
/// outstanding at a time, so reads and writes never overlap.
class StreamCall : public grpc::ClientBidiReactor<ccr::v1::Case, ccr::v1::SolveResult> {
 public:
  StreamCall(ccr::v1::ModelService::Stub* stub, grpc::ClientContext* context,
             std::function<void(const ccr::v1::SolveResult&)> answered,
             std::function<void(grpc::Status)> ended)
      : answered_(std::move(answered)), ended_(std::move(ended)) {
    stub->async()->SolveStream(context, this);
    AddHold();  // until close(): OnDone must not come before the last case
    StartCall();
  }
  void send(const ccr::v1::Case* request) {
    pending_.store(2, std::memory_order_relaxed);
    StartWrite(request);
    StartRead(&response_);
  }
  void close() {
    StartWritesDone();
    release();
  }
  // The answer may come before the write's own completion: the next case
  // is written only after both (gRPC allows one write outstanding), by
  // whichever of the two callbacks comes last. A failed one means the stream
  // broke: OnDone may then come, with the status.
  void OnWriteDone(bool ok) override { ok ? oneDone() : release(); }
  void OnReadDone(bool ok) override { ok ? oneDone() : release(); }
  // The stream's last callback; the lane's next stream is opened one call
  // later (Lane::previous_stream), never inside this one.
  void OnDone(const grpc::Status& status) override { ended_(status); }

 private:
  std::function<void(const ccr::v1::SolveResult&)> answered_;
  void oneDone() {
    if (pending_.fetch_sub(1, std::memory_order_acq_rel) == 1) answered_(response_);
  }
  void release() {
    if (!released_.exchange(true)) RemoveHold();
  }
  std::function<void(grpc::Status)> ended_;
  ccr::v1::SolveResult response_;
  std::atomic<int> pending_{0};
  std::atomic<bool> released_{false};
};

/// A Workspace call (server streaming) on the callback API: reads the
/// progress messages to the last, then reports the status.
class WorkspaceCall : public grpc::ClientReadReactor<ccr::v1::WorkspaceProgress> {
 public:
  WorkspaceCall(ccr::v1::ModelService::Stub* stub, grpc::ClientContext* context,
                const ccr::v1::WorkspaceRequest* request, std::function<void(grpc::Status)> done)
      : done_(std::move(done)) {
    stub->async()->Workspace(context, request, this);
    StartRead(&progress_);
    StartCall();
  }
  void OnReadDone(bool ok) override {
    if (!ok) return;
    if (progress_.has_result()) converged_ = progress_.result().converged();
    StartRead(&progress_);
  }
  // The last callback: the lane may issue its next call from here, so the
  // reactor itself is released one call later (Lane::previous_workspace).
  void OnDone(const grpc::Status& status) override { done_(status); }
  long long converged() const { return converged_; }

 private:
  std::function<void(grpc::Status)> done_;
  ccr::v1::WorkspaceProgress progress_;
  long long converged_ = -1;
};

/// One outstanding-request slot with its own trajectory.
struct Lane {
  int index = 0;
  long long step = 0;
  std::unique_ptr<grpc::ClientContext> context, previous_context;
  ccr::v1::Case case_request;
  ccr::v1::SolveResult solve_response;
  ccr::v1::JacobianRequest jacobian_request;
  ccr::v1::JacobianResult jacobian_response;
  ccr::v1::IkRequest ik_request;
  ccr::v1::IkResult ik_response;
  std::vector<ccr::Actuation> ik_start;  ///< the lane's last IK answer
  grpc::health::v1::HealthCheckRequest health_request;
  grpc::health::v1::HealthCheckResponse health_response;
  ccr::v1::WorkspaceRequest workspace_request;
  std::unique_ptr<WorkspaceCall> workspace, previous_workspace;
  std::unique_ptr<StreamCall> stream, previous_stream;
  std::unique_ptr<grpc::ClientContext> stream_context, previous_stream_context;
  bool stream_open = false;  ///< a case may be sent on `stream`
  bool stream_busy = false;  ///< a case was sent and its answer has not come
  std::mt19937_64 rng;       ///< --walk random
  Call call = Call::kSolve;  ///< what the outstanding call is
  bool resent = false;       ///< the outstanding call is a NOT_FOUND one sent again
  Clock::time_point due;     ///< when the request was due (open loop) or sent
  // Results, touched only by this lane's (sequential) completions.
  std::vector<float> latencies_us;        ///< of the calls that succeeded
  std::vector<float> error_latencies_us;  ///< of the calls that failed (e.g. RESOURCE_EXHAUSTED)
  long long ok = 0, warm = 0;
  long long ok_by_call[kCallKinds] = {};
  double solve_us = 0.0;  ///< the server's solve_time_us, summed (solve and jacobian)
  std::map<int, long long> errors;
  std::map<int, std::string> first_error;  ///< the first message of each code
};

class Load {
 public:
  Load(const Settings& settings) : s_(settings) {
    channel_ = ccr::Client::makeChannel(s_.client);
    stub_ = ccr::v1::ModelService::NewStub(channel_);
    health_ = grpc::health::v1::Health::NewStub(channel_);
    if (s_.rpc != "health") prepareCase(s_.in_process_threads == 0);
    for (int i = 0; i < s_.concurrency; ++i) {
      lanes_.push_back(std::make_unique<Lane>());
      lanes_.back()->index = i;
      lanes_.back()->rng.seed(s_.seed + static_cast<unsigned>(i));
    }
  }

  int run() {
    start_ = Clock::now();
    measure_from_ =
        start_ + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(s_.warmup_s));
    end_ = measure_from_ +
           std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(s_.duration_s));
    if (s_.in_process_threads > 0) return runInProcess();
    if (s_.rate > 0) {
      runOpenLoop();
    } else {
      active_ = s_.concurrency;
      for (auto& lane : lanes_) issue(*lane, Clock::now());
    }
    {
      std::unique_lock lock(mutex_);
      done_.wait(lock, [&] { return active_ == 0; });
    }
    return report();
  }

 private:
  void prepareCase(bool with_server) {
    std::ifstream file(s_.case_path, std::ios::binary);
    if (!file) throw UsageError{"--case " + s_.case_path + ": cannot open the case file"};
    std::stringstream text;
    text << file.rdbuf();
    base_case_ = ccr::caseMessageFromJson(text.str());
    const ccr::CaseSpec spec = ccr::caseFromProto(base_case_);
    const ccr::System system = ccr::System::build(spec);  // bad input fails here, not 10^5 times
    nominal_ = system.nominalActuation();
    for (const ccr::Robot& robot : system.robots()) {
      insertion_max_.push_back(robot.segments.front().length_mm);
      limits_.push_back(robot.limits);
    }
    if (s_.rpc == "ik" || s_.rpc == "mixed") prepareTargets(spec, system);
    if (s_.by_id && with_server) {
      ccr::Client client(s_.client);
      ccr::v1::SystemInfo info;
      const grpc::Status status = client.registerSystem("", base_case_, &info);
      if (!status.ok()) throw std::runtime_error("RegisterSystem: " + status.error_message());
      system_id_ = info.id();
      registration_.set_id(info.id());
      *registration_.mutable_system() = base_case_;
    }
  }

  /// Lane `lane`'s actuation at its step k: see the header.
  std::vector<ccr::Actuation> actuationAt(const Lane& lane, long long k) const {
    std::vector<ccr::Actuation> q = nominal_;
    if (s_.perturb_mm <= 0) return q;
    const double amplitude_mm = 20.0 * s_.perturb_mm;
    const double omega = s_.perturb_mm / amplitude_mm;  // about perturb_mm per step
    const double phase = 2.0 * M_PI * lane.index / s_.concurrency;
    for (size_t r = 0; r < q.size(); ++r) {
      const double x =
          q[r].insertion_mm + amplitude_mm * std::sin(omega * static_cast<double>(k) + phase + 1.3 * r);
      q[r].insertion_mm = std::clamp(x, 0.0, insertion_max_[r]);
    }
    return q;
  }

  /// The lane's next actuation: along its trajectory, or drawn inside the limits.
  std::vector<ccr::Actuation> nextActuation(Lane& lane) const {
    if (!s_.random_walk) return actuationAt(lane, lane.step);
    std::vector<ccr::Actuation> q = nominal_;
    auto draw = [&lane](const ccr::Range& range) {
      return std::uniform_real_distribution<double>(range.lo, range.hi)(lane.rng);
    };
    for (size_t r = 0; r < q.size(); ++r) {
      q[r].insertion_mm = draw(limits_[r].insertion_mm);
      q[r].rotation_rad = draw(limits_[r].rotation_rad);
      q[r].curvature_per_mm = draw(limits_[r].curvature_per_mm);
    }
    return q;
  }

  void buildCase(Lane& lane, ccr::v1::Case* request) const {
    const std::vector<ccr::Actuation> q = nextActuation(lane);
    if (s_.by_id) {
      request->Clear();
      request->set_system_id(system_id_);
      for (const ccr::Actuation& a : q) {
        ccr::v1::Actuation* out = request->add_actuation();
        out->set_insertion_mm(a.insertion_mm);
        out->set_rotation_rad(a.rotation_rad);
        out->set_curvature_per_mm(a.curvature_per_mm);
      }
      return;
    }
    if (request->robots_size() == 0) *request = base_case_;
    for (size_t r = 0; r < q.size(); ++r) {
      ccr::v1::Actuation* a = request->mutable_robots(static_cast<int>(r))->mutable_actuation();
      a->set_insertion_mm(q[r].insertion_mm);
      a->set_rotation_rad(q[r].rotation_rad);
      a->set_curvature_per_mm(q[r].curvature_per_mm);
    }
  }

  /// The tip of the first robot at the trajectory's points (for --rpc ik).
  void prepareTargets(const ccr::CaseSpec& spec, const ccr::System& system) {
    ccr::Workspace ws(system);
    Lane probe;
    for (int k = 0; k < kTargets; ++k) {
      const long long step = static_cast<long long>(std::llround(k * kTargetPeriod / kTargets));
      const std::vector<ccr::Actuation> q = actuationAt(probe, step);
      ccr::solve(system, q, spec.solver, ws);
      targets_.push_back(ccr::extractSolution(system, q, spec.solver, ws, 0).robots.front().tip.position_mm);
      target_actuation_.push_back(q);
    }
  }

  void buildIk(Lane& lane) {
    // Lanes spread over the trajectory; each tracks it from its last answer.
    const long long offset = static_cast<long long>(lane.index) * kTargets / s_.concurrency;
    const size_t k = static_cast<size_t>((lane.step + offset) % kTargets);
    if (lane.ik_start.empty()) lane.ik_start = target_actuation_[(k + kTargets - 1) % kTargets];
    ccr::v1::Case* problem = lane.ik_request.mutable_problem();
    if (s_.by_id) {
      problem->Clear();
      problem->set_system_id(system_id_);
      for (const ccr::Actuation& a : lane.ik_start) {
        ccr::v1::Actuation* out = problem->add_actuation();
        out->set_insertion_mm(a.insertion_mm);
        out->set_rotation_rad(a.rotation_rad);
        out->set_curvature_per_mm(a.curvature_per_mm);
      }
    } else {
      if (problem->robots_size() == 0) *problem = base_case_;
      for (size_t r = 0; r < lane.ik_start.size(); ++r) {
        ccr::v1::Actuation* a = problem->mutable_robots(static_cast<int>(r))->mutable_actuation();
        a->set_insertion_mm(lane.ik_start[r].insertion_mm);
        a->set_rotation_rad(lane.ik_start[r].rotation_rad);
        a->set_curvature_per_mm(lane.ik_start[r].curvature_per_mm);
      }
    }
    lane.ik_request.clear_target_position_mm();
    for (int i = 0; i < 3; ++i) lane.ik_request.add_target_position_mm(targets_[k][i]);
    // Tracking: no restart machinery (a step of the path is small).
    lane.ik_request.set_max_restarts(0);
    lane.ik_request.set_seed_samples(0);
  }

  /// Sends lane's next request (closed loop: unless time is up). again: the
  /// lane's last request once more, its registration attached (by id, it
  /// came back NOT_FOUND).
  void issue(Lane& lane, Clock::time_point due, bool again = false) {
    if (!again && s_.rate <= 0 && Clock::now() >= end_) {
      if (lane.stream_open) {
        lane.stream_open = false;
        lane.stream->close();  // the lane finishes when the stream ends
      } else {
        finishLane();
      }
      return;
    }
    // The finished call's context is dropped one call later, never inside
    // its own completion callback.
    lane.previous_context = std::move(lane.context);
    lane.context = std::make_unique<grpc::ClientContext>();
    if (s_.timeout_ms > 0)
      lane.context->set_deadline(std::chrono::system_clock::now() + std::chrono::milliseconds(s_.timeout_ms));
    lane.due = due;
    lane.resent = again;
    if (!again) lane.call = callFor(lane);
    lane.previous_workspace = std::move(lane.workspace);
    auto done = [this, &lane](grpc::Status status) { complete(lane, status); };
    switch (lane.call) {
      case Call::kHealth:
        health_->async()->Check(lane.context.get(), &lane.health_request, &lane.health_response, done);
        break;
      case Call::kIk:
        if (!again) buildIk(lane);
        if (again || attachNow()) *lane.ik_request.mutable_problem()->mutable_registration() = registration_;
        stub_->async()->InverseKinematics(lane.context.get(), &lane.ik_request, &lane.ik_response, done);
        break;
      case Call::kJacobian:
        if (!again) buildCase(lane, lane.jacobian_request.mutable_problem());
        if (again || attachNow())
          *lane.jacobian_request.mutable_problem()->mutable_registration() = registration_;
        stub_->async()->Jacobian(lane.context.get(), &lane.jacobian_request, &lane.jacobian_response, done);
        break;
      case Call::kWorkspace:
        if (!again) buildCase(lane, lane.workspace_request.mutable_problem());
        if (again || attachNow())
          *lane.workspace_request.mutable_problem()->mutable_registration() = registration_;
        lane.workspace_request.set_samples(s_.workspace_samples);
        lane.workspace_request.set_progress_every(s_.workspace_samples);
        lane.workspace =
            std::make_unique<WorkspaceCall>(stub_.get(), lane.context.get(), &lane.workspace_request, done);
        break;
      case Call::kSolve:
        if (!again) buildCase(lane, &lane.case_request);
        if (again || attachNow()) *lane.case_request.mutable_registration() = registration_;
        stub_->async()->Solve(lane.context.get(), &lane.case_request, &lane.solve_response, done);
        break;
      case Call::kStream:
        buildCase(lane, &lane.case_request);
        if (!lane.stream_open) {
          openStream(lane);
          // A stream stays on one replica: its first case registers the
          // system there if that replica lacks it.
          if (s_.by_id) *lane.case_request.mutable_registration() = registration_;
        }
        lane.stream_busy = true;
        lane.stream->send(&lane.case_request);
        break;
    }
    if (!again) ++lane.step;
  }

  /// Whether this call carries the registration (a window after NOT_FOUND).
  bool attachNow() {
    if (!s_.by_id || attach_window_.load(std::memory_order_relaxed) <= 0) return false;
    return attach_window_.fetch_sub(1, std::memory_order_relaxed) > 0;
  }

  /// A new SolveStream for the lane (its first case, or after one failed).
  /// Its context lives as long as the stream (not one call), and a stream
  /// that ended is released when the next one opens.
  void openStream(Lane& lane) {
    lane.previous_stream = std::move(lane.stream);
    lane.previous_stream_context = std::move(lane.stream_context);
    lane.stream_context = std::make_unique<grpc::ClientContext>();
    lane.stream_open = true;
    lane.stream = std::make_unique<StreamCall>(
        stub_.get(), lane.stream_context.get(),
        [this, &lane](const ccr::v1::SolveResult& result) {
          lane.stream_busy = false;
          lane.solve_response = result;
          complete(lane, grpc::Status::OK);
        },
        [this, &lane](grpc::Status status) {
          const bool was_open = lane.stream_open, was_busy = lane.stream_busy;
          lane.stream_open = false;
          lane.stream_busy = false;
          if (was_busy) {  // the case in flight failed with the stream: count it, go on
            if (status.ok())
              status = grpc::Status(grpc::StatusCode::UNKNOWN, "the stream ended without an answer");
            complete(lane, status);
          } else if (!was_open) {
            finishLane();  // closed by issue() at the end of the run
          }
        });
  }

  /// --rpc mixed: of every 20 calls of a lane, 14 solve, 3 jacobian, 2 ik, 1 workspace.
  Call callFor(const Lane& lane) const {
    if (s_.rpc == "health") return Call::kHealth;
    if (s_.rpc == "ik") return Call::kIk;
    if (s_.rpc == "jacobian") return Call::kJacobian;
    if (s_.rpc == "workspace") return Call::kWorkspace;
    if (s_.rpc == "solve") return Call::kSolve;
    if (s_.rpc == "stream") return Call::kStream;
    const long long k = (lane.step + lane.index) % 20;
    return k < 14 ? Call::kSolve : k < 17 ? Call::kJacobian : k < 19 ? Call::kIk : Call::kWorkspace;
  }

  void complete(Lane& lane, const grpc::Status& status) {
    if (status.error_code() == grpc::StatusCode::NOT_FOUND && s_.by_id && !lane.resent &&
        lane.call != Call::kHealth && lane.call != Call::kStream) {
      attach_window_.store(ccr::kAttachWindow, std::memory_order_relaxed);  // as ccr::Client
      issue(lane, lane.due, true);
      return;
    }
    const Clock::time_point now = Clock::now();
    if (lane.due >= measure_from_ && lane.due < end_) {
      const float latency_us = std::chrono::duration<float, std::micro>(now - lane.due).count();
      (status.ok() ? lane.latencies_us : lane.error_latencies_us).push_back(latency_us);
      if (status.ok()) {
        ++lane.ok;
        ++lane.ok_by_call[static_cast<int>(lane.call)];
        if (lane.call == Call::kIk && lane.ik_response.converged()) {
          lane.ik_start.clear();
          for (const auto& a : lane.ik_response.actuation())
            lane.ik_start.push_back({a.insertion_mm(), a.rotation_rad(), a.curvature_per_mm()});
        }
        const bool solved = lane.call == Call::kSolve || lane.call == Call::kStream;
        const bool warm = solved                         ? lane.solve_response.warm_start().warm_started()
                          : lane.call == Call::kJacobian ? lane.jacobian_response.warm_start().warm_started()
                          : lane.call == Call::kIk       ? lane.ik_response.warm_start().warm_started()
                                                         : false;
        if (warm) ++lane.warm;
        lane.solve_us += solved                         ? lane.solve_response.solve_time_us()
                         : lane.call == Call::kJacobian ? lane.jacobian_response.solve().solve_time_us()
                                                        : 0.0;
      } else {
        const int code = static_cast<int>(status.error_code());
        if (++lane.errors[code] == 1) lane.first_error[code] = status.error_message();
      }
      std::lock_guard lock(mutex_);
      last_completion_ = std::max(last_completion_, now);
    }
    if (s_.rate > 0) {
      std::lock_guard lock(mutex_);
      free_lanes_.push_back(&lane);
      --active_;
      done_.notify_all();
      return;
    }
    issue(lane, Clock::now());
  }

  void finishLane() {
    std::lock_guard lock(mutex_);
    --active_;
    done_.notify_all();
  }

  /// --in-process: thread t takes lanes t, t + T, ... in turn, each lane's
  /// next actuation solved cold (as ccrd answers a unary Solve there, the
  /// case's solver options) in the thread's own workspace.
  int runInProcess() {
    const ccr::CaseSpec spec = ccr::caseFromProto(base_case_);
    const ccr::System system = ccr::System::build(spec);
    const int threads = s_.in_process_threads;
    std::vector<long long> solved(threads, 0), converged(threads, 0);
    std::vector<double> solve_us(threads, 0.0);
    std::vector<std::thread> pool;
    for (int t = 0; t < threads; ++t)
      pool.emplace_back([&, t] {
        ccr::Workspace ws(system);
        for (size_t k = static_cast<size_t>(t);; k += static_cast<size_t>(threads)) {
          if (k >= lanes_.size()) k = static_cast<size_t>(t);  // its own lanes only
          const Clock::time_point now = Clock::now();
          if (now >= end_) break;
          Lane& lane = *lanes_[k];
          const std::vector<ccr::Actuation> q = nextActuation(lane);
          ++lane.step;
          const ccr::SolveSummary summary = ccr::solve(system, q, spec.solver, ws);
          if (now >= measure_from_) {
            ++solved[t];
            converged[t] += summary.converged ? 1 : 0;
            solve_us[t] += summary.solve_time_us;
          }
        }
      });
    for (std::thread& thread : pool) thread.join();
    long long total = 0, total_converged = 0;
    double total_us = 0.0;
    for (int t = 0; t < threads; ++t) {
      total += solved[t];
      total_converged += converged[t];
      total_us += solve_us[t];
    }
    char line[512];
    std::snprintf(line, sizeof line,
                  "{\"requests\": %lld, \"errors\": 0, \"throughput_rps\": %.1f, \"converged\": %lld, "
                  "\"mean_solve_us\": %.2f, \"rpc\": \"solve\", \"mode\": \"in-process\", \"threads\": %d, "
                  "\"concurrency\": %d, \"duration_s\": %.3f, \"walk\": \"%s\"}",
                  total, total / s_.duration_s, total_converged, total > 0 ? total_us / total : 0.0, threads,
                  s_.concurrency, s_.duration_s, s_.random_walk ? "random" : "trajectory");
    std::cout << line << std::endl;
    return 0;
  }

  void runOpenLoop() {
    for (auto& lane : lanes_) free_lanes_.push_back(lane.get());
    const double interval_s = 1.0 / s_.rate;
    auto dueAt = [&](long long k) {
      return start_ +
             std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(k * interval_s));
    };
    for (long long k = 0;; ++k) {
      const Clock::time_point due = dueAt(k);
      if (due >= end_) break;
      std::this_thread::sleep_until(due);
      Lane* lane = nullptr;
      {
        std::unique_lock lock(mutex_);
        if (free_lanes_.empty()) {
          if (due >= measure_from_) ++late_;
          // No slot until the end time: this request and every later one
          // due before the end are not sent.
          if (!done_.wait_until(lock, end_, [&] { return !free_lanes_.empty(); })) {
            for (long long j = k; dueAt(j) < end_; ++j)
              if (dueAt(j) >= measure_from_) ++unsent_;
            if (due >= measure_from_) --late_;  // counted as unsent instead
            break;
          }
        }
        lane = free_lanes_.back();
        free_lanes_.pop_back();
        ++active_;
      }
      issue(*lane, due);
    }
  }

  int report() {
    std::vector<float> latencies, error_latencies;
    long long ok = 0, warm = 0, errors = 0;
    long long ok_by_call[kCallKinds] = {};
    double solve_us = 0.0;
    std::map<int, long long> codes;
    std::map<int, std::string> messages;
    for (const auto& lane : lanes_) {
      latencies.insert(latencies.end(), lane->latencies_us.begin(), lane->latencies_us.end());
      error_latencies.insert(error_latencies.end(), lane->error_latencies_us.begin(),
                             lane->error_latencies_us.end());
      ok += lane->ok;
      warm += lane->warm;
      for (int c = 0; c < kCallKinds; ++c) ok_by_call[c] += lane->ok_by_call[c];
      solve_us += lane->solve_us;
      for (const auto& [code, message] : lane->first_error) messages.emplace(code, message);
      for (const auto& [code, n] : lane->errors) {
        codes[code] += n;
        errors += n;
      }
    }
    std::sort(latencies.begin(), latencies.end());
    std::sort(error_latencies.begin(), error_latencies.end());
    auto quantileOf = [](const std::vector<float>& sorted, double p) -> double {
      if (sorted.empty()) return 0.0;
      const size_t rank = static_cast<size_t>(std::ceil(p * sorted.size()));
      return sorted[std::max<size_t>(rank, 1) - 1];
    };
    auto quantile = [&](double p) { return quantileOf(latencies, p); };
    double mean = 0.0;
    for (float l : latencies) mean += l;
    if (!latencies.empty()) mean /= latencies.size();
    const Clock::time_point stop =
        std::max(std::min(last_completion_, end_ + std::chrono::seconds(3600)), end_);
    const double measured_s = std::chrono::duration<double>(stop - measure_from_).count();
    static const char* const kNames[] = {
        "OK",        "CANCELLED",      "UNKNOWN",           "INVALID_ARGUMENT",   "DEADLINE_EXCEEDED",
        "NOT_FOUND", "ALREADY_EXISTS", "PERMISSION_DENIED", "RESOURCE_EXHAUSTED", "FAILED_PRECONDITION",
        "ABORTED",   "OUT_OF_RANGE",   "UNIMPLEMENTED",     "INTERNAL",           "UNAVAILABLE",
        "DATA_LOSS", "UNAUTHENTICATED"};
    char line[512];
    std::ostringstream out;
    out << "{\"requests\": " << ok + errors << ", \"errors\": " << errors;
    if (s_.rate > 0) out << ", \"late\": " << late_ << ", \"unsent\": " << unsent_;
    std::snprintf(line, sizeof line,
                  ", \"throughput_rps\": %.1f, \"latency_us\": {\"p50\": %.1f, \"p90\": %.1f, \"p99\": %.1f, "
                  "\"max\": %.1f, \"mean\": %.1f}, \"cache_hit_ratio\": %.4f",
                  ok / std::max(measured_s, 1e-9), quantile(0.5), quantile(0.9), quantile(0.99),
                  latencies.empty() ? 0.0 : latencies.back(), mean,
                  ok > 0 ? static_cast<double>(warm) / static_cast<double>(ok) : 0.0);
    out << line;
    const long long solved = ok_by_call[static_cast<int>(Call::kSolve)] +
                             ok_by_call[static_cast<int>(Call::kStream)] +
                             ok_by_call[static_cast<int>(Call::kJacobian)];
    if (solved > 0) {
      std::snprintf(line, sizeof line, ", \"mean_solve_us\": %.2f", solve_us / static_cast<double>(solved));
      out << line;
    }
    if (s_.rpc == "mixed") {
      out << ", \"ok_by_rpc\": {";
      for (int c = 0; c < 4; ++c)  // the kinds mixed makes
        out << (c ? ", " : "") << "\"" << kCallNames[c] << "\": " << ok_by_call[c];
      out << "}";
    }
    if (!error_latencies.empty()) {
      std::snprintf(
          line, sizeof line, ", \"error_latency_us\": {\"p50\": %.1f, \"p99\": %.1f, \"max\": %.1f}",
          quantileOf(error_latencies, 0.5), quantileOf(error_latencies, 0.99), error_latencies.back());
      out << line;
    }
    out << ", \"error_codes\": {";
    bool first = true;
    for (const auto& [code, n] : codes) {
      out << (first ? "" : ", ") << "\"" << (code >= 0 && code <= 16 ? kNames[code] : "UNKNOWN")
          << "\": " << n;
      first = false;
    }
    out << "}";
    if (!messages.empty()) {
      // What the server (or gRPC) said, once per code: the first seen.
      out << ", \"error_messages\": {";
      first = true;
      for (const auto& [code, message] : messages) {
        std::string escaped;
        for (char c : message) {
          if (c == '"' || c == '\\') escaped += '\\';
          if (static_cast<unsigned char>(c) >= 0x20) escaped += c;
        }
        out << (first ? "" : ", ") << "\"" << (code >= 0 && code <= 16 ? kNames[code] : "UNKNOWN") << "\": \""
            << escaped << "\"";
        first = false;
      }
      out << "}";
    }
    std::snprintf(line, sizeof line,
                  ", \"rpc\": \"%s\", \"mode\": \"%s\", \"concurrency\": %d, \"rate\": %.1f, \"duration_s\": "
                  "%.3f, \"perturb_mm\": %g, \"walk\": \"%s\", \"by_id\": %s}",
                  s_.rpc.c_str(), s_.rate > 0 ? "open" : "closed", s_.concurrency, s_.rate, measured_s,
                  s_.perturb_mm, s_.random_walk ? "random" : "trajectory", s_.by_id ? "true" : "false");
    out << line;
    std::cout << out.str() << std::endl;
    if (unsent_ > 0)
      std::cerr << "ccr-load: " << unsent_ << " of the requests due in the measured time were not sent: "
                << "every lane was busy until the end (the server took fewer than --rate per second "
                   "with --concurrency lanes)\n";
    return errors == 0 ? 0 : 1;
  }

  const Settings s_;
  std::shared_ptr<grpc::Channel> channel_;
  std::unique_ptr<ccr::v1::ModelService::Stub> stub_;
  std::unique_ptr<grpc::health::v1::Health::Stub> health_;
  ccr::v1::Case base_case_;
  std::vector<ccr::Actuation> nominal_;
  std::vector<double> insertion_max_;
  std::vector<ccr::ActuationLimits> limits_;
  std::string system_id_;
  ccr::v1::RegisterSystemRequest registration_;  ///< --by-id: sent again on NOT_FOUND
  std::atomic<int> attach_window_{0};            ///< calls left that carry it after a NOT_FOUND
  long long late_ = 0;    ///< open loop: measured requests sent after waiting for a free lane
  long long unsent_ = 0;  ///< open loop: measured requests not sent by the end time
  static constexpr int kTargets = 128;
  /// The trajectory's period in steps (2 pi / omega, omega = 0.05): the
  /// targets cover one period.
  static constexpr double kTargetPeriod = 2.0 * M_PI / 0.05;
  std::vector<ccr::Vec3> targets_;
  std::vector<std::vector<ccr::Actuation>> target_actuation_;
  std::vector<std::unique_ptr<Lane>> lanes_;
  Clock::time_point start_, measure_from_, end_, last_completion_{};
  std::mutex mutex_;
  std::condition_variable done_;
  int active_ = 0;
  std::vector<Lane*> free_lanes_;
};

}  // namespace

int main(int argc, char** argv) {
  try {
    const Settings settings = parseArgs(argc, argv);
    Load load(settings);
    return load.run();
  } catch (const UsageError& e) {
    if (e.message.empty()) {
      std::cout << kUsage;
      return 0;
    }
    std::cerr << "ccr-load: " << e.message << "\n";
    return 2;
  } catch (const ccr::InvalidInput& e) {
    std::cerr << "ccr-load: " << e.what() << "\n";
    return 2;
  } catch (const std::exception& e) {
    std::cerr << "ccr-load: " << e.what() << "\n";
    return 1;
  }
}
