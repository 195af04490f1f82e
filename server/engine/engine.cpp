#include "engine/engine.hpp"

#include <cmath>
#include <limits>
#include <unordered_map>

#include "ccr/case_io.hpp"
#include "ccr/v1/ccr.pb.h"
#include "ccr/validate.hpp"
#include "ccr/warm_then_cold.hpp"

namespace ccr::server {
namespace {

/// A system request's actuation is `actuation[i]`, not the registered
/// description's `robots[i].actuation`: name the field the client sent.
FieldError asRequestField(FieldError error) {
  const std::string prefix = "robots[";
  if (error.path.rfind(prefix, 0) != 0) return error;
  const size_t close = error.path.find(']');
  const std::string rest = error.path.substr(close + 1);
  if (close != std::string::npos && rest.rfind(".actuation", 0) == 0)
    error.path = "actuation[" + error.path.substr(prefix.size(), close - prefix.size()) + "]" +
                 rest.substr(std::string(".actuation").size());
  return error;
}

const char* firstDescriptionField(const v1::Case& request) {
  if (request.robots_size() > 0) return "robots";
  if (request.objects_size() > 0) return "objects";
  if (request.couplings_size() > 0) return "couplings";
  if (request.loads_size() > 0) return "loads";
  if (request.has_tracker()) return "tracker";
  return nullptr;
}

}  // namespace

Problem resolveProblem(const v1::Case& request, SystemRegistry& registry, const RequestLimits& limits) {
  Problem p;
  CaseSpec spec;
  if (!request.system_id().empty()) {
    p.system = registry.find(request.system_id());
    if (!p.system)
      throw SystemNotFound("system_id: no system \"" + request.system_id() +
                           "\" is registered (ListSystems names them)");
    if (const char* field = firstDescriptionField(request))
      throw InvalidInput(
          FieldError{field, "must be left out with a system_id (the registered description is used)"});
    spec = p.system->spec;
    if (request.actuation_size() > 0) {
      if (request.actuation_size() != static_cast<int>(spec.robots.size()))
        throw InvalidInput(FieldError{"actuation", "has " + std::to_string(request.actuation_size()) +
                                                       " entries; system \"" + request.system_id() +
                                                       "\" has " + std::to_string(spec.robots.size()) +
                                                       " robots"});
      for (int i = 0; i < request.actuation_size(); ++i) {
        const v1::Actuation& a = request.actuation(i);
        spec.robots[i].actuation = Actuation{a.insertion_mm(), a.rotation_rad(), a.curvature_per_mm()};
      }
    }
    if (request.has_solver()) spec.solver = solverOptionsFromProto(request.solver());
    if (request.shape_points() != 0) spec.shape_points = request.shape_points();
    std::vector<Actuation> q;
    for (const RobotSpec& robot : spec.robots) q.push_back(robot.actuation);
    if (auto error = p.system->system->checkActuation(q)) throw InvalidInput(asRequestField(*error));
    if (auto error = validateCase(spec)) throw InvalidInput(asRequestField(*error));
  } else {
    spec = caseFromProto(request);
    if (auto error = validateCase(spec)) throw InvalidInput(*error);
    p.system = registry.resolve(spec);
  }
  if (spec.shape_points > limits.max_shape_points)
    throw InvalidInput(FieldError{"shape_points", std::to_string(spec.shape_points) +
                                                      " exceeds this server's limit of " +
                                                      std::to_string(limits.max_shape_points)});
  for (const RobotSpec& robot : spec.robots) p.q.push_back(robot.actuation);
  if (auto error = p.system->system->checkActuation(p.q)) throw InvalidInput(*error);
  p.options = spec.solver;
  p.shape_points = spec.shape_points;
  p.spec = std::move(spec);
  return p;
}

namespace {

struct WorkspaceSlot {
  std::shared_ptr<const System> system;  // keeps the workspace's System alive
  std::unique_ptr<Workspace> workspace;
  uint64_t last_used = 0;
};
thread_local std::unordered_map<std::string, WorkspaceSlot> tl_slots;

}  // namespace

void Engine::dropWorkspace(const SystemEntry& entry) { tl_slots.erase(entry.hash); }

std::optional<WarmCache::Seed> Engine::coldSeedFor(const SystemEntry& entry,
                                                   const std::vector<Actuation>& q) const {
  if (!cache_ || cache_->options().max_entries == 0) return std::nullopt;
  std::optional<WarmCache::Seed> seed =
      cache_->exact(bucketOf(entry, SolveMode::kColdEquivalent), entry.cacheKey(q));
  if (!seed || seed->state->unknowns.size() != entry.system->unknownCount()) return std::nullopt;
  return seed;
}

void Engine::offer(const SystemEntry& entry, const std::vector<Actuation>& q,
                   const SolverState& state) const {
  if (!cache_ || cache_->options().max_entries == 0) return;
  SolveSummary converged;
  converged.converged = true;
  cache_->store(entry.hash, entry.cacheKey(q), converged, state, std::numeric_limits<double>::infinity());
}

Workspace& Engine::workspaceFor(const SystemEntry& entry) {
  constexpr size_t kMaxSlots = 16;
  auto& slots = tl_slots;
  thread_local uint64_t clock = 0;
  WorkspaceSlot& slot = slots[entry.hash];
  if (slot.system != entry.system) {  // new, or the registry rebuilt the system
    slot.system = entry.system;
    slot.workspace = std::make_unique<Workspace>(*entry.system);
  }
  slot.last_used = ++clock;
  if (slots.size() > kMaxSlots) {
    auto oldest = slots.end();
    for (auto it = slots.begin(); it != slots.end(); ++it)
      if (it->first != entry.hash &&
          (oldest == slots.end() || it->second.last_used < oldest->second.last_used))
        oldest = it;
    if (oldest != slots.end()) slots.erase(oldest);
  }
  return *slots[entry.hash].workspace;
}

const char* solveModeName(SolveMode mode) {
  return mode == SolveMode::kColdEquivalent ? "COLD_EQUIVALENT" : "FOLLOW_HISTORY";
}

std::string Engine::bucketOf(const SystemEntry& entry, SolveMode mode) {
  // The history bucket keeps the system's own hash (what cache files written
  // by earlier versions hold); cold answers live under a suffix.
  return mode == SolveMode::kFollowHistory ? entry.hash : entry.hash + "/cold";
}

SolveRun Engine::solve(const Problem& p, const std::atomic<bool>* cancel,
                       std::chrono::steady_clock::time_point deadline, SolveMode mode, ColdSolve cold) const {
  SolveOptions options = p.options;
  options.cancel = cancel;
  options.deadline = deadline;
  const SystemEntry& entry = *p.system;
  const System& system = *entry.system;
  SolveRun run;
  run.mode = mode;

  const bool cold_equivalent = mode == SolveMode::kColdEquivalent;
  const bool may_go_cold = cold != ColdSolve::kSkip;
  const bool known_miss = cold == ColdSolve::kAllowedKnownMiss;
  const bool use_cache = cache_ && cache_->options().max_entries > 0 && options.initial_wrench.empty();
  const std::string bucket = bucketOf(entry, mode);
  std::vector<double> key;
  std::optional<WarmCache::Seed> seed;
  if (use_cache) {
    key = entry.cacheKey(p.q);
    // kColdEquivalent: only the cold answer at this very actuation seeds a
    // solve (a warm start from it converges where it starts: it is the cold
    // answer). A seed elsewhere cannot vouch for the cold answer here, however
    // near: the cold path at q may meet a fold that the seed's did not and end
    // on another branch, while a warm move from the seed crosses no fold and
    // keeps the seed's spectrum (measured on a random walk of the paper pair:
    // a check of the spectrum and of the first-order prediction, as the
    // assembly path's, still let 3 of 150 answers land 86-125 mm from the
    // cold ones). So the cold solve answers, and the cache saves its cost
    // for a question asked again.
    // The exact lookup scans one shard, not every entry as nearest() does:
    // a lookup per call must stay small beside the solve it saves.
    // Under kSkip the lookup counts only if it answers (else the pool's
    // solve looks again and counts).
    if (known_miss)
      cache_->countLookup(false);
    else
      seed = cold_equivalent ? cache_->exact(bucket, key, may_go_cold)
                             : cache_->nearest(bucket, key, may_go_cold);
    // A seed of another layout (a foreign cache file whose hash matched)
    // is no seed.
    if (seed && seed->state->unknowns.size() != system.unknownCount()) seed.reset();
  }
  // The work of every attempt is the work of this request.
  auto addWork = [](SolveSummary& to, const SolveSummary& from) {
    to.iterations += from.iterations;
    to.sweeps += from.sweeps;
    to.solve_time_us += from.solve_time_us;
  };
  if (!seed && !may_go_cold) {
    run.answered = false;
    return run;
  }
  // The thread's workspace only for a solve that runs: the inline attempt
  // of a unary Solve on gRPC's thread mostly misses, and a workspace there
  // costs a lookup per call and memory per gRPC thread and system.
  run.workspace = &workspaceFor(entry);
  Workspace& ws = *run.workspace;
  if (seed) run.seed_distance = seed->distance;
  const WarmThenCold answer =
      solveWarmThenCold(system, p.q, options, ws, seed ? seed->state.get() : nullptr, may_go_cold);
  run.summary = answer.summary;
  run.warm_started = answer.warm_started;
  if (seed && !run.warm_started && run.summary.termination != Termination::kCancelled && !may_go_cold) {
    run.answered = false;  // kSkip: the warm solve failed and no cold one may run
    return run;
  }
  run.went_cold = answer.went_cold;
  addWork(run.summary, answer.failed_warm);                  // the failed warm attempt's work too
  if (use_cache && !may_go_cold) cache_->countLookup(true);  // kSkip answered: its lookup counts
  // kColdEquivalent caches cold answers of a regular, unflagged path only:
  // a warm solve from one reports what the cold solve would (REGULAR, no
  // flag), apart from the work done.
  const bool storable =
      run.summary.converged && (!cold_equivalent || (!run.warm_started && !run.summary.branch_ambiguous &&
                                                     run.summary.path_outcome == PathOutcome::kRegular));
  if (use_cache && storable) {
    // No seed within max_distance means the nearest entry is at least that
    // far: no second scan needed unless the bounds are unusual.
    const WarmCacheOptions& co = cache_->options();
    // A cold answer is stored unless the same actuation's is (exact() just
    // found none): a neighbour within min_store_distance is another question.
    const double nearest = cold_equivalent ? co.min_store_distance
                           : seed          ? seed->distance
                           : co.max_distance >= co.min_store_distance
                               ? co.max_distance
                               : std::numeric_limits<double>::infinity();
    if (nearest >= co.min_store_distance) {
      SolverState state;
      ws.saveState(state);  // the whole tangent replaces state()'s part of it
      // History entries seed solves nearby: with the whole actuation tangent
      // (about 20 us, paid once per entry) they start at the first-order
      // prediction. A cold answer seeds only its own actuation, where the
      // prediction is the answer: no tangent.
      if (!cold_equivalent) addActuationTangent(system, options, ws, state);
      cache_->store(bucket, key, run.summary, state, nearest);
    }
  }
  return run;
}

}  // namespace ccr::server
