// The warm-start cache of ccrd: recent converged solutions, per system, that
// seed solves at a nearby actuation (a planning loop's next request is close
// to its last one, so a warm start costs a few LM iterations instead of the
// whole assembly path).
//
// - Per system: entries are grouped under the system's hash (the hash of its
//   canonical description), keyed by the actuation normalised by its limits
//   (the caller normalises; the cache sees a point in [0, 1]^d).
// - Lookup: the nearest entry within `max_distance` (Euclidean, normalised).
// - Only converged solutions are stored, and only when no stored one lies
//   within `min_store_distance` (cached IK stores only solutions that differ
//   enough; here too).
// - Bounded by entries and bytes, least recently used out first.
// - Thread-safe without a global lock: entries live in `shards` shards, each
//   with its own reader-writer lock. A lookup takes each shard's lock shared
//   in turn (readers never wait for readers; recency is an atomic stamp, so
//   a hit writes nothing under the lock); a store takes one shard's lock
//   exclusively. The LRU order and the bounds are per shard (each shard holds
//   1/shards of the budget), an approximation of a global LRU that needs no
//   global structure.
// - Persisted by save() (atomic: temporary file, fsync, rename) and load(): a
//   corrupt, truncated or foreign file is reported and ignored, never fatal.
//
// Independent of gRPC: unit-tested on its own (tests/unit/warm_cache_test.cpp).
#pragma once

#include <atomic>
#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "ccr/options.hpp"
#include "ccr/solver.hpp"

namespace ccr::server {

struct WarmCacheOptions {
  /// At most this many entries over every system.
  size_t max_entries = 4096;
  /// At most about this many bytes of entries (keys, unknowns, Jacobians).
  size_t max_bytes = size_t{64} << 20;
  /// Independent locks; more shards, less contention, coarser LRU.
  int shards = 16;
  /// A cached solution farther than this (normalised actuation distance)
  /// is no seed: the solve goes cold. 0.02 is 20 mm on a 1000 mm insertion
  /// range, 0.13 rad of rotation over [-pi, pi].
  double max_distance = 0.02;
  /// A converged solution nearer than this to a cached one is not stored
  /// (5e-5: 0.05 mm on a 1000 mm insertion range; a seed that near costs
  /// two LM iterations).
  double min_store_distance = 5e-5;
};

struct WarmCacheStats {
  uint64_t hits = 0;       ///< lookups that found a seed within max_distance
  uint64_t misses = 0;     ///< lookups that did not
  uint64_t stores = 0;     ///< solutions stored (not counting those loaded from a file)
  uint64_t evictions = 0;  ///< entries dropped for the bounds
  uint64_t entries = 0;    ///< entries now
  uint64_t bytes = 0;      ///< their footprint now
};

/// What load() found in a cache file.
struct WarmCacheLoadReport {
  bool loaded = false;   ///< the file was read and its entries taken in
  bool missing = false;  ///< there is no such file (a first start), not an error
  size_t entries = 0;    ///< entries taken in (the bounds may drop some)
  std::string problem;   ///< why it was ignored (missing, corrupt, foreign), if it was
};

class WarmCache {
 public:
  explicit WarmCache(const WarmCacheOptions& options = {});
  ~WarmCache();
  WarmCache(const WarmCache&) = delete;
  WarmCache& operator=(const WarmCache&) = delete;

  struct Seed {
    std::shared_ptr<const SolverState> state;
    double distance = 0.0;  ///< normalised actuation distance to the request
  };

  /// The nearest cached solution of `system` within max_distance of `key`
  /// (same dimension as stored keys of that system; others are skipped).
  /// Counts a hit or a miss and marks the entry as recently used.
  /// With count == false the lookup is not counted: a caller that may ask
  /// again elsewhere (ccrd's stream: gRPC's thread, then the pool) counts
  /// the lookup that answers, with countLookup.
  std::optional<Seed> nearest(const std::string& system, const std::vector<double>& key, bool count = true);
  /// The cached solution of `system` at exactly `key` (distance 0), if any;
  /// counts a hit or a miss like nearest(). One shard holds every entry of a
  /// key (shardFor), so this scans a 1/shards part of the entries, not all.
  std::optional<Seed> exact(const std::string& system, const std::vector<double>& key, bool count = true);
  /// Counts a lookup made with count == false.
  void countLookup(bool hit) { (hit ? hits_ : misses_).fetch_add(1, std::memory_order_relaxed); }

  /// Stores the solution of a solve at `key` if it converged, the key is
  /// finite and no stored entry lies within min_store_distance.
  /// `nearest_distance` is the distance to the nearest stored entry if the
  /// caller just looked it up (saves a second scan); infinity if unknown.
  /// Returns whether it was stored.
  bool store(const std::string& system, const std::vector<double>& key, const SolveSummary& summary,
             const SolverState& state, double nearest_distance);

  WarmCacheStats stats() const;
  /// Entries of one system now.
  size_t entriesOf(const std::string& system) const;
  void clear();
  const WarmCacheOptions& options() const { return options_; }

  /// Writes every entry (least recently used first) to `path` atomically.
  /// false with *error set if it could not.
  bool save(const std::string& path, std::string* error) const;
  /// Takes in the entries of a file written by save(). Never throws for a
  /// bad file: a missing one reports "no such file", anything else that is
  /// not an intact cache file says what is wrong with it.
  WarmCacheLoadReport load(const std::string& path);

 private:
  struct Shard;
  Shard& shardFor(const std::string& system, const std::vector<double>& key);
  bool insert(const std::string& system, const std::vector<double>& key,
              std::shared_ptr<const SolverState> state, uint64_t stamp);

  WarmCacheOptions options_;
  size_t shard_max_entries_ = 1;
  size_t shard_max_bytes_ = 1;
  std::vector<std::unique_ptr<Shard>> shards_;
  std::atomic<uint64_t> hits_{0}, misses_{0}, stores_{0}, evictions_{0};
};

}  // namespace ccr::server
