// The systems ccrd knows: registered ones (RegisterSystem, and the built-in
// "default"), found by id, and those of full-case requests, found by the hash
// of their canonical description so that repeated requests share one built
// ccr::System (and one warm-start cache bucket, and per worker one
// ccr::Workspace).
#pragma once

#include <atomic>
#include <memory>
#include <shared_mutex>
#include <string>
#include <unordered_map>
#include <vector>

#include "ccr/case.hpp"
#include "ccr/system.hpp"

namespace ccr::server {

struct SystemEntry {
  std::string id;    ///< registered id; empty for a full-case request's system
  std::string hash;  ///< hex SHA-256 prefix of the canonical description
  bool builtin = false;
  /// 1 when first registered; each replaceSystem (an applied calibration)
  /// registers the new description under the same id with the next version.
  int64_t version = 1;
  /// Who registered it: "" for ccrd itself (the built-in default, the
  /// config's case files), else the client identity (clientIdentity()).
  std::string owner;
  /// Bytes of its canonical description (what the registry limits count).
  size_t description_bytes = 0;
  /// The description as given (for a registered system: its actuation,
  /// solver options and shape_points are the defaults of requests naming it).
  CaseSpec spec;
  std::shared_ptr<const System> system;

  /// The cache key of an actuation: every robot's (insertion, rotation,
  /// curvature), each mapped to [0, 1] by its limits.
  std::vector<double> cacheKey(const std::vector<Actuation>& q) const;
  /// Normalised Euclidean distance between two actuations (the cache's metric).
  double distance(const std::vector<Actuation>& a, const std::vector<Actuation>& b) const;

  std::vector<double> key_lo;    ///< per input (3 per robot): lower limit
  std::vector<double> key_span;  ///< per input: hi - lo (1 where hi == lo)
};

/// The canonical description of a system: robots without their actuation,
/// objects, couplings, loads; no solver options or shape points. Two cases
/// with the same one are the same system.
std::string canonicalDescription(const CaseSpec& spec);
/// Hex SHA-256 (first 128 bits) of canonicalDescription(spec).
std::string systemHash(const CaseSpec& spec);

/// Why `name` cannot be one token of a ROS 2 name, or "" when it can: a
/// registered system's id and its robots' and objects' names make the TF
/// frames `<system>/<robot>/tip`, `<system>/<object>` and the topics
/// `/ccr/<system>/...` of the DDS bridge. A token is 1-64 characters of
/// [A-Za-z0-9_] and does not start with a digit (ROS 2's rule for the
/// tokens of a topic name; tf2 takes such names unchanged).
std::string rosNameProblem(const std::string& name);

/// What the registry holds at most. Systems registered by ccrd itself
/// (owner "") count towards max_registered only; the byte and per-client
/// limits are for what clients register.
struct RegistryLimits {
  size_t max_registered = 64;              ///< registered systems (--max-systems)
  size_t max_adhoc = 256;                  ///< full-case systems kept built (--max-adhoc-systems)
  size_t max_system_bytes = 1 << 20;       ///< one description's canonical bytes (--max-system-bytes)
  size_t max_registered_bytes = 64 << 20;  ///< all registered descriptions (--max-registered-bytes)
  size_t max_per_client = 16;              ///< systems one client may register (--max-systems-per-client)
};

class SystemRegistry {
 public:
  explicit SystemRegistry(const RegistryLimits& limits);
  const RegistryLimits& limits() const { return limits_; }

  /// The shared system of a validated full-case spec (built on first sight;
  /// System::build may throw InvalidInput).
  std::shared_ptr<const SystemEntry> resolve(const CaseSpec& spec);

  enum class Outcome {
    kRegistered,
    kAlreadyRegistered,  ///< the same description under the same id: nothing changes
    kIdTaken,            ///< another description holds the id
    kFull,               ///< max_registered reached
    kBadId,
    kTooBig,      ///< the description alone is over max_system_bytes
    kBytesFull,   ///< max_registered_bytes would be passed
    kClientFull,  ///< the owner holds max_per_client systems
  };
  /// Registers spec under id (empty: its hash) for `owner` ("" is ccrd
  /// itself). Validates (InvalidInput), and refuses a given id that is no
  /// ROS name token (kBadId) and robot or object names that are none
  /// (InvalidInput naming the field: they become TF frames and topics). The limits are checked under the
  /// registry's lock, so concurrent registrations never pass them.
  std::shared_ptr<const SystemEntry> registerSystem(const std::string& id, const CaseSpec& spec, bool builtin,
                                                    Outcome* outcome, const std::string& owner = "");
  /// Replaces the description registered under `id` by `spec` (validated;
  /// InvalidInput), keeping its id, owner and built-in flag, with the next
  /// version: requests naming the id get the new one from now on, those
  /// running keep the entry they hold. Null (nothing changed) when no system
  /// has that id or the byte limit would be passed (`outcome` says which:
  /// kBadId for an unknown id).
  std::shared_ptr<const SystemEntry> replaceSystem(const std::string& id, const CaseSpec& spec,
                                                   Outcome* outcome);
  /// Counts replaceSystem calls that changed something: a holder of entries
  /// (the DDS bridge) looks again when it moves.
  uint64_t generation() const { return generation_.load(std::memory_order_acquire); }
  /// Systems registered by `owner` now.
  size_t registeredBy(const std::string& owner) const;

  /// A registered system by id, or null.
  std::shared_ptr<const SystemEntry> find(const std::string& id) const;
  /// Registered systems, sorted by id.
  std::vector<std::shared_ptr<const SystemEntry>> registered() const;

  /// From now on every new registration of a client (owner not "") is also
  /// written to `dir` (one file an id, see restoreRegistrations), so that a
  /// restarted ccrd serves it again. Files are written outside the lock:
  /// lookups never wait for the disk.
  void persistTo(const std::string& dir);

 private:
  std::shared_ptr<SystemEntry> build(const CaseSpec& spec, const std::string& hash, const std::string& id,
                                     bool builtin) const;

  /// The limit a new registration would pass, or kRegistered (under the lock).
  Outcome wouldPassLimit(const std::string& owner, size_t bytes) const;

  RegistryLimits limits_;
  mutable std::shared_mutex mutex_;
  size_t registered_bytes_ = 0;
  std::atomic<uint64_t> generation_{0};
  std::unordered_map<std::string, size_t> per_owner_;  ///< client owners only
  std::unordered_map<std::string, std::shared_ptr<const SystemEntry>> by_id_;
  /// By hash: registered and full-case systems alike (first one wins).
  std::unordered_map<std::string, std::shared_ptr<const SystemEntry>> by_hash_;
  std::vector<std::string> adhoc_order_;  ///< full-case systems, oldest first (dropped first)
  std::string persist_dir_;               ///< "" none
};

/// What restoring a directory of systems did, for ccrd's log.
struct RestoreReport {
  size_t registered = 0;              ///< systems registered now
  size_t already = 0;                 ///< held already under the same description
  std::vector<std::string> problems;  ///< one line a file that was not registered
};

/// Registers every NAME.json case file of `dir` under the id NAME as ccrd's
/// own (owner ""). Files whose name starts with "." are skipped (a
/// Kubernetes ConfigMap volume keeps its versions in such entries). A file
/// that does not load is a problem: the caller decides (ccrd refuses to
/// start: a lab's configured system must not go missing silently).
RestoreReport registerCaseFiles(SystemRegistry& registry, const std::string& dir);

/// Registers again what SystemRegistry::persistTo wrote to `dir`, each with
/// its owner. A file that does not parse, or whose id another description
/// holds now (a configured system took the name), is reported and left.
RestoreReport restoreRegistrations(SystemRegistry& registry, const std::string& dir);

}  // namespace ccr::server
