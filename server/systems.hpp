// The systems ccrd knows: registered ones (RegisterSystem, and the built-in
// "default"), found by id, and those of full-case requests, found by the hash
// of their canonical description so that repeated requests share one built
// ccr::System (and one warm-start cache bucket, and per worker one
// ccr::Workspace).
#pragma once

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

class SystemRegistry {
 public:
  SystemRegistry(size_t max_registered, size_t max_adhoc);

  /// The shared system of a validated full-case spec (built on first sight;
  /// System::build may throw InvalidInput).
  std::shared_ptr<const SystemEntry> resolve(const CaseSpec& spec);

  enum class Outcome { kRegistered, kAlreadyRegistered, kIdTaken, kFull, kBadId };
  /// Registers spec under id (empty: its hash). Validates (InvalidInput).
  std::shared_ptr<const SystemEntry> registerSystem(const std::string& id, const CaseSpec& spec, bool builtin,
                                                    Outcome* outcome);

  /// A registered system by id, or null.
  std::shared_ptr<const SystemEntry> find(const std::string& id) const;
  /// Registered systems, sorted by id.
  std::vector<std::shared_ptr<const SystemEntry>> registered() const;

 private:
  std::shared_ptr<const SystemEntry> build(const CaseSpec& spec, const std::string& hash,
                                           const std::string& id, bool builtin) const;

  size_t max_registered_, max_adhoc_;
  mutable std::shared_mutex mutex_;
  std::unordered_map<std::string, std::shared_ptr<const SystemEntry>> by_id_;
  /// By hash: registered and full-case systems alike (first one wins).
  std::unordered_map<std::string, std::shared_ptr<const SystemEntry>> by_hash_;
  std::vector<std::string> adhoc_order_;  ///< full-case systems, oldest first (dropped first)
};

}  // namespace ccr::server
