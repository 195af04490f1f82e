// What a ccrd worker does with a request: resolve it into the library's
// inputs (system, actuation, options), then call the library, seeding the
// solve from the warm-start cache. No gRPC here: the service (service.hpp)
// translates messages and statuses around it.
#pragma once

#include <atomic>
#include <chrono>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include "cache/warm_cache.hpp"
#include "ccr/solver.hpp"
#include "engine/systems.hpp"

namespace ccr::v1 {
class Case;
}

namespace ccr::server {

/// A request naming a system that is not registered (NOT_FOUND).
struct SystemNotFound : std::runtime_error {
  using std::runtime_error::runtime_error;
};

/// Request bounds beyond the library's own (validate.hpp).
struct RequestLimits {
  int max_shape_points = 2000;
};

/// A request resolved against the registry: what the library is called with.
struct Problem {
  std::shared_ptr<const SystemEntry> system;
  std::vector<Actuation> q;
  SolveOptions options;
  int shape_points = 0;
  CaseSpec spec;  ///< the whole case as resolved (actuation q, these options)
};

/// A full case (caseFromProto, validateCase, the shared System of its
/// description) or a system_id with an actuation (checked as a case of that
/// system would be). Throws InvalidInput naming the field, or SystemNotFound.
Problem resolveProblem(const v1::Case& request, SystemRegistry& registry, const RequestLimits& limits);

/// What a warm start from the cache may change about an answer.
enum class SolveMode {
  /// Solve, Jacobian, IK: the answer is the cold solve's equilibrium
  /// whatever the cache holds (a planner asking twice gets one answer): the cold solve answers, unless the
  /// cache holds the cold answer of this very actuation (of a REGULAR,
  /// unflagged path), which then seeds it: a warm start from it converges
  /// where it starts. Such entries live in a bucket of their own (bucketOf).
  kColdEquivalent,
  /// SolveStream: follow the stream's own history, as a live robot does:
  /// any converged cached neighbour seeds the solve, warm answers are
  /// cached and seed the next (a moving robot follows its branch).
  kFollowHistory,
};

/// "COLD_EQUIVALENT" / "FOLLOW_HISTORY" (WarmStart.mode).
const char* solveModeName(SolveMode mode);

/// Whether Engine::solve may run the cold solve (tens of ms at worst) when
/// no cached seed answers.
enum class ColdSolve {
  kAllowed,  ///< on a worker thread: always an answer
  kSkip,     ///< on gRPC's own thread: only the cheap warm answer, else none
  /// As kAllowed, right after a kSkip attempt of the same problem found no
  /// answer: the cache is not asked again (the miss is counted here).
  kAllowedKnownMiss,
};

/// One solve as the engine ran it.
struct SolveRun {
  /// false only under ColdSolve::kSkip: no seed, or the warm solve did
  /// not converge; nothing ran to an answer and nothing was stored.
  bool answered = true;
  SolveSummary summary;
  Workspace* workspace = nullptr;  ///< holds the solve (this worker's, for this system)
  bool warm_started = false;       ///< the result came from a cached seed
  bool went_cold = false;          ///< a seed was tried, did not converge, the cold solve followed
  double seed_distance = 0.0;      ///< normalised distance to the seed tried (0: none)
  SolveMode mode = SolveMode::kColdEquivalent;
};

class Engine {
 public:
  /// cache may be null: every solve is cold.
  explicit Engine(WarmCache* cache) : cache_(cache) {}

  /// On a worker thread: the solve of p. With a cached seed within reach, a
  /// warm solve from it; if that does not converge (and was not stopped), the
  /// cold solve. A converged result is offered to the cache. `cancel` and
  /// `deadline` stop it between LM iterations and path steps
  /// (Termination::kCancelled). A given solver.initial_wrench means the
  /// caller asked for exactly that start: the cache is neither read nor written.
  SolveRun solve(const Problem& p, const std::atomic<bool>* cancel,
                 std::chrono::steady_clock::time_point deadline, SolveMode mode = SolveMode::kColdEquivalent,
                 ColdSolve cold = ColdSolve::kAllowed) const;

  /// This worker thread's workspace for a system (one per system per
  /// thread, kept across requests; the least recently used goes past 16).
  static Workspace& workspaceFor(const SystemEntry& system);
  /// Forgets this thread's workspace for a system (after an analysis was
  /// abandoned half-way by an exception).
  static void dropWorkspace(const SystemEntry& system);

  /// The cache's bucket of a system for a mode: cold answers
  /// (kColdEquivalent) and followed histories (kFollowHistory) are kept
  /// apart, so that a stream's history never seeds a cold-equivalent answer.
  static std::string bucketOf(const SystemEntry& system, SolveMode mode);

  /// The cached cold answer at exactly q (SolveMode::kColdEquivalent's
  /// bucket, distance 0), if any: the only seed that leaves an IK's start
  /// what a cold solve there gives (the IK's answer must not depend on the
  /// cache either).
  std::optional<WarmCache::Seed> coldSeedFor(const SystemEntry& system,
                                             const std::vector<Actuation>& q) const;
  /// Offers a converged equilibrium at q to the cache.
  void offer(const SystemEntry& system, const std::vector<Actuation>& q, const SolverState& state) const;

  WarmCache* cache() const { return cache_; }

 private:
  WarmCache* cache_;
};

}  // namespace ccr::server
