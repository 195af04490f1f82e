#include "cache/warm_cache.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <limits>
#include <mutex>
#include <shared_mutex>
#include <unordered_map>

#include "ccr/validate.hpp"

namespace ccr::server {
namespace {

uint64_t nowStamp() {
  return static_cast<uint64_t>(std::chrono::steady_clock::now().time_since_epoch().count());
}

size_t stateBytes(const SolverState& state, size_t key_dim) {
  // The payload plus a rough allowance for the entry, its shared_ptr control
  // block and the allocator's headers.
  return 160 + sizeof(double) *
                   (key_dim + static_cast<size_t>(state.unknowns.size()) +
                    static_cast<size_t>(state.jacobian.size()) +
                    static_cast<size_t>(state.unknowns_per_actuation.size()) + 3 * state.actuation.size());
}

// ---------------------------------------------------------------------------
// The file format (native byte order, checked by a marker; ccrd writes and
// reads it on the same machine):
//   "CCRWARM\0", u32 version, u32 byte-order marker, u64 entry count,
//   entries (least recently used first):
//     u32 length + system hash, u32 dim + dim doubles (normalised key),
//     u32 n + n doubles (unknowns), u32 rows, u32 cols + rows*cols doubles
//     (Jacobian, column-major), double length scale, double rigidity scale,
//     u32 robots + 3 doubles each (the state's actuation: insertion,
//     rotation, knob), u32 rows, u32 cols + rows*cols doubles (actuation
//     tangent, column-major; 0 x 0 when none),
//   u64 FNV-1a of everything before it.
// Version 2 added the actuation and its tangent; a version-1 file is
// reported and ignored like any foreign one.
// ---------------------------------------------------------------------------
constexpr char kMagic[8] = {'C', 'C', 'R', 'W', 'A', 'R', 'M', '\0'};
constexpr uint32_t kVersion = 2;
constexpr uint32_t kByteOrderMarker = 0x01020304u;
constexpr size_t kMaxFileBytes = size_t{1} << 30;
// Bounds of one entry, from the request limits (validate.hpp): anything
// larger cannot have been written by ccrd.
constexpr uint32_t kMaxKeyDim = 3 * kMaxRobots;
constexpr uint32_t kMaxUnknowns = 6 * (kMaxCouplings + kMaxLoads);
constexpr uint32_t kMaxSystemHashLength = 256;

uint64_t fnv1a(const char* data, size_t size) {
  uint64_t hash = 1469598103934665603ull;
  for (size_t i = 0; i < size; ++i) {
    hash ^= static_cast<unsigned char>(data[i]);
    hash *= 1099511628211ull;
  }
  return hash;
}

class Writer {
 public:
  template <typename T>
  void put(const T& value) {
    out_.append(reinterpret_cast<const char*>(&value), sizeof value);
  }
  void putDoubles(const double* values, size_t count) {
    if (count > 0) out_.append(reinterpret_cast<const char*>(values), sizeof(double) * count);
  }
  void putString(const std::string& text) {
    put(static_cast<uint32_t>(text.size()));
    out_.append(text);
  }
  std::string& bytes() { return out_; }

 private:
  std::string out_;
};

/// Bounds-checked reading; the first failure sticks and names what broke.
class Reader {
 public:
  Reader(const char* data, size_t size) : data_(data), size_(size) {}

  template <typename T>
  bool get(T* value, const char* what) {
    if (!need(sizeof(T), what)) return false;
    std::memcpy(value, data_ + pos_, sizeof(T));
    pos_ += sizeof(T);
    return true;
  }
  bool getDoubles(double* values, size_t count, const char* what) {
    if (count > (size_ - pos_) / sizeof(double)) return truncated(what);
    // An empty Eigen block has data() == nullptr, which memcpy must not see
    // even for zero bytes (UBSan: nonnull attribute).
    if (count > 0) std::memcpy(values, data_ + pos_, sizeof(double) * count);
    pos_ += sizeof(double) * count;
    for (size_t i = 0; i < count; ++i)
      if (!std::isfinite(values[i])) return broken(std::string("non-finite number in ") + what);
    return true;
  }
  bool getString(std::string* text, uint32_t max_length, const char* what) {
    uint32_t length = 0;
    if (!get(&length, what)) return false;
    if (length == 0 || length > max_length) return broken(std::string("bad length of ") + what);
    if (!need(length, what)) return false;
    text->assign(data_ + pos_, length);
    pos_ += length;
    return true;
  }
  bool broken(std::string why) {
    if (problem_.empty()) problem_ = std::move(why);
    return false;
  }
  size_t position() const { return pos_; }
  const std::string& problem() const { return problem_; }

 private:
  bool need(size_t bytes, const char* what) { return bytes <= size_ - pos_ ? true : truncated(what); }
  bool truncated(const char* what) { return broken(std::string("truncated in ") + what); }

  const char* data_;
  size_t size_;
  size_t pos_ = 0;
  std::string problem_;
};

}  // namespace

struct WarmCache::Shard {
  struct Entry {
    std::shared_ptr<const SolverState> state;
    size_t bytes = 0;
    std::atomic<uint64_t> last_used{0};
  };
  /// The entries of one system in this shard; keys flat (dim per entry) so
  /// a lookup scans contiguous memory.
  struct Bucket {
    size_t dim = 0;
    std::vector<double> keys;
    std::vector<std::unique_ptr<Entry>> entries;
  };

  mutable std::shared_mutex mutex;
  std::unordered_map<std::string, Bucket> buckets;
  size_t entries = 0;
  size_t bytes = 0;

  /// Nearest entry of `bucket` to key within squared distance `bound_d2`:
  /// index and squared distance (index entries.size() if none). An entry
  /// is left as soon as its partial sum passes the bound.
  static std::pair<size_t, double> nearestIn(const Bucket& bucket, const std::vector<double>& key,
                                             double bound_d2 = std::numeric_limits<double>::infinity()) {
    size_t best = bucket.entries.size();
    double best_d2 = bound_d2;
    const size_t dim = bucket.dim;
    const double* k = bucket.keys.data();
    for (size_t i = 0; i < bucket.entries.size(); ++i, k += dim) {
      double d2 = 0.0;
      for (size_t j = 0; j < dim && d2 <= best_d2; ++j) {
        const double diff = k[j] - key[j];
        d2 += diff * diff;
      }
      if (d2 < best_d2 || (d2 == best_d2 && best == bucket.entries.size())) {
        best_d2 = d2;
        best = i;
      }
    }
    return {best, best_d2};
  }

  /// Drops the `count` least recently used entries of the shard (exclusive
  /// lock held). One scan for many: a full cache evicts on every store, and
  /// a scan per store was 4.5% of ccrd's time under the warm-trajectory load.
  /// Returns how many went.
  size_t evictOldest(size_t count) {
    struct Victim {
      uint64_t stamp;
      Bucket* bucket;
      size_t index;
    };
    std::vector<Victim> all;
    all.reserve(entries);
    for (auto& [system, bucket] : buckets)
      for (size_t i = 0; i < bucket.entries.size(); ++i)
        all.push_back({bucket.entries[i]->last_used.load(std::memory_order_relaxed), &bucket, i});
    count = std::min(count, all.size());
    if (count == 0) return 0;
    std::nth_element(all.begin(), all.begin() + static_cast<std::ptrdiff_t>(count - 1), all.end(),
                     [](const Victim& a, const Victim& b) { return a.stamp < b.stamp; });
    all.resize(count);
    // Highest index first within a bucket: a swap with the last entry then
    // never moves another victim.
    std::sort(all.begin(), all.end(), [](const Victim& a, const Victim& b) {
      return a.bucket != b.bucket ? a.bucket < b.bucket : a.index > b.index;
    });
    for (const Victim& v : all) {
      Bucket& bucket = *v.bucket;
      const size_t last = bucket.entries.size() - 1;
      bytes -= bucket.entries[v.index]->bytes;
      --entries;
      if (v.index != last) {
        bucket.entries[v.index] = std::move(bucket.entries[last]);
        std::copy_n(bucket.keys.begin() + static_cast<std::ptrdiff_t>(last * bucket.dim), bucket.dim,
                    bucket.keys.begin() + static_cast<std::ptrdiff_t>(v.index * bucket.dim));
      }
      bucket.entries.pop_back();
      bucket.keys.resize(bucket.keys.size() - bucket.dim);
    }
    for (auto it = buckets.begin(); it != buckets.end();)
      it = it->second.entries.empty() ? buckets.erase(it) : ++it;
    return count;
  }
};

WarmCache::WarmCache(const WarmCacheOptions& options) : options_(options) {
  const size_t max_entries = std::max<size_t>(options_.max_entries, 1);
  const size_t shard_count =
      std::clamp<size_t>(static_cast<size_t>(std::max(options_.shards, 1)), 1, max_entries);
  options_.shards = static_cast<int>(shard_count);
  shard_max_entries_ = max_entries / shard_count;
  shard_max_bytes_ = std::max<size_t>(options_.max_bytes / shard_count, 1);
  for (size_t i = 0; i < shard_count; ++i) shards_.push_back(std::make_unique<Shard>());
}

WarmCache::~WarmCache() = default;

WarmCache::Shard& WarmCache::shardFor(const std::string& system, const std::vector<double>& key) {
  // Neighbouring keys fall in different cells, so one system's entries
  // spread over every shard (and with them the stores' exclusive locks).
  const double cell = std::max(options_.min_store_distance, 1e-9);
  size_t hash = std::hash<std::string>{}(system);
  for (double k : key) {
    const auto index = static_cast<long long>(std::floor(k / cell));
    hash ^= std::hash<long long>{}(index) + 0x9e3779b97f4a7c15ull + (hash << 6) + (hash >> 2);
  }
  return *shards_[hash % shards_.size()];
}

std::optional<WarmCache::Seed> WarmCache::nearest(const std::string& system, const std::vector<double>& key,
                                                  bool count) {
  Shard::Entry* best = nullptr;
  std::shared_ptr<const SolverState> best_state;
  double best_d2 = options_.max_distance * options_.max_distance;
  bool found = false;
  for (const auto& shard : shards_) {
    std::shared_lock lock(shard->mutex);
    const auto it = shard->buckets.find(system);
    if (it == shard->buckets.end() || it->second.dim != key.size()) continue;
    const auto [index, d2] = Shard::nearestIn(it->second, key, best_d2);
    if (index < it->second.entries.size() && d2 <= best_d2) {
      best_d2 = d2;
      best = it->second.entries[index].get();
      best_state = best->state;  // copied under the lock: the entry may go once it is released
      best->last_used.store(nowStamp(), std::memory_order_relaxed);
      found = true;
    }
  }
  if (count) countLookup(found);
  if (!found) return std::nullopt;
  return Seed{std::move(best_state), std::sqrt(best_d2)};
}

std::optional<WarmCache::Seed> WarmCache::exact(const std::string& system, const std::vector<double>& key,
                                                bool count) {
  std::shared_ptr<const SolverState> state;
  {
    Shard& shard = shardFor(system, key);
    std::shared_lock lock(shard.mutex);
    const auto it = shard.buckets.find(system);
    if (it != shard.buckets.end() && it->second.dim == key.size()) {
      const auto [index, d2] = Shard::nearestIn(it->second, key, 0.0);
      if (index < it->second.entries.size()) {
        Shard::Entry& entry = *it->second.entries[index];
        state = entry.state;  // copied under the lock: the entry may go once it is released
        entry.last_used.store(nowStamp(), std::memory_order_relaxed);
      }
    }
  }
  if (count) countLookup(state != nullptr);
  if (!state) return std::nullopt;
  return Seed{std::move(state), 0.0};
}

bool WarmCache::store(const std::string& system, const std::vector<double>& key, const SolveSummary& summary,
                      const SolverState& state, double nearest_distance) {
  if (!summary.converged || !state.valid() || system.empty() || key.empty()) return false;
  for (double k : key)
    if (!std::isfinite(k)) return false;
  if (!state.unknowns.allFinite() || !state.jacobian.allFinite()) return false;
  if (!std::isfinite(nearest_distance)) {
    // Not looked up just now: scan (without counting a hit or a miss).
    double best_d2 = std::numeric_limits<double>::infinity();
    for (const auto& shard : shards_) {
      std::shared_lock lock(shard->mutex);
      const auto it = shard->buckets.find(system);
      if (it == shard->buckets.end() || it->second.dim != key.size()) continue;
      best_d2 = std::min(best_d2, Shard::nearestIn(it->second, key).second);
    }
    nearest_distance = std::sqrt(best_d2);
  }
  if (nearest_distance < options_.min_store_distance) return false;
  if (!insert(system, key, std::make_shared<const SolverState>(state), nowStamp())) return false;
  stores_.fetch_add(1, std::memory_order_relaxed);
  return true;
}

bool WarmCache::insert(const std::string& system, const std::vector<double>& key,
                       std::shared_ptr<const SolverState> state, uint64_t stamp) {
  const size_t bytes = stateBytes(*state, key.size());
  if (bytes > shard_max_bytes_) return false;
  Shard& shard = shardFor(system, key);
  std::unique_lock lock(shard.mutex);
  {
    // A system keeps one key dimension (a hash collision aside, which would
    // need SHA-256 to collide): a differing key is not stored.
    const auto it = shard.buckets.find(system);
    if (it != shard.buckets.end() && it->second.dim != key.size()) return false;
  }
  // A full shard makes room for this entry and for 1/32 of its entries
  // more in one scan, so that the next stores need none.
  while (shard.entries > 0 &&
         (shard.entries + 1 > shard_max_entries_ || shard.bytes + bytes > shard_max_bytes_)) {
    const size_t over = shard.entries + 1 > shard_max_entries_ ? shard.entries + 1 - shard_max_entries_ : 0;
    const size_t gone = shard.evictOldest(std::max<size_t>({over, shard.entries / 32, 1}));
    evictions_.fetch_add(gone, std::memory_order_relaxed);
  }
  Shard::Bucket& bucket = shard.buckets[system];
  bucket.dim = key.size();
  bucket.keys.insert(bucket.keys.end(), key.begin(), key.end());
  auto entry = std::make_unique<Shard::Entry>();
  entry->state = std::move(state);
  entry->bytes = bytes;
  entry->last_used.store(stamp, std::memory_order_relaxed);
  bucket.entries.push_back(std::move(entry));
  ++shard.entries;
  shard.bytes += bytes;
  return true;
}

WarmCacheStats WarmCache::stats() const {
  WarmCacheStats s;
  s.hits = hits_.load(std::memory_order_relaxed);
  s.misses = misses_.load(std::memory_order_relaxed);
  s.stores = stores_.load(std::memory_order_relaxed);
  s.evictions = evictions_.load(std::memory_order_relaxed);
  for (const auto& shard : shards_) {
    std::shared_lock lock(shard->mutex);
    s.entries += shard->entries;
    s.bytes += shard->bytes;
  }
  return s;
}

size_t WarmCache::entriesOf(const std::string& system) const {
  size_t n = 0;
  for (const auto& shard : shards_) {
    std::shared_lock lock(shard->mutex);
    const auto it = shard->buckets.find(system);
    if (it != shard->buckets.end()) n += it->second.entries.size();
  }
  return n;
}

void WarmCache::clear() {
  for (const auto& shard : shards_) {
    std::unique_lock lock(shard->mutex);
    shard->buckets.clear();
    shard->entries = 0;
    shard->bytes = 0;
  }
}

bool WarmCache::save(const std::string& path, std::string* error) const {
  struct Saved {
    uint64_t stamp;
    const std::string* system;
    const double* key;
    size_t dim;
    std::shared_ptr<const SolverState> state;
  };
  // Keys are copied out under each shard's lock (they move on eviction).
  std::vector<std::string> systems;
  std::vector<std::vector<double>> keys;
  std::vector<Saved> saved;
  for (const auto& shard : shards_) {
    std::shared_lock lock(shard->mutex);
    for (const auto& [system, bucket] : shard->buckets) {
      for (size_t i = 0; i < bucket.entries.size(); ++i) {
        systems.push_back(system);
        keys.emplace_back(bucket.keys.begin() + static_cast<std::ptrdiff_t>(i * bucket.dim),
                          bucket.keys.begin() + static_cast<std::ptrdiff_t>((i + 1) * bucket.dim));
        saved.push_back(Saved{bucket.entries[i]->last_used.load(std::memory_order_relaxed), nullptr, nullptr,
                              bucket.dim, bucket.entries[i]->state});
      }
    }
  }
  for (size_t i = 0; i < saved.size(); ++i) {
    saved[i].system = &systems[i];
    saved[i].key = keys[i].data();
  }
  std::sort(saved.begin(), saved.end(), [](const Saved& a, const Saved& b) { return a.stamp < b.stamp; });

  Writer w;
  w.bytes().append(kMagic, sizeof kMagic);
  w.put(kVersion);
  w.put(kByteOrderMarker);
  w.put(static_cast<uint64_t>(saved.size()));
  for (const Saved& entry : saved) {
    const SolverState& state = *entry.state;
    w.putString(*entry.system);
    w.put(static_cast<uint32_t>(entry.dim));
    w.putDoubles(entry.key, entry.dim);
    w.put(static_cast<uint32_t>(state.unknowns.size()));
    w.putDoubles(state.unknowns.data(), static_cast<size_t>(state.unknowns.size()));
    w.put(static_cast<uint32_t>(state.jacobian.rows()));
    w.put(static_cast<uint32_t>(state.jacobian.cols()));
    w.putDoubles(state.jacobian.data(), static_cast<size_t>(state.jacobian.size()));
    w.put(state.length_scale_mm);
    w.put(state.rigidity_scale_nmm2);
    w.put(static_cast<uint32_t>(state.actuation.size()));
    for (const ccr::Actuation& a : state.actuation) {
      w.put(a.insertion_mm);
      w.put(a.rotation_rad);
      w.put(a.curvature_per_mm);
    }
    w.put(static_cast<uint32_t>(state.unknowns_per_actuation.rows()));
    w.put(static_cast<uint32_t>(state.unknowns_per_actuation.cols()));
    w.putDoubles(state.unknowns_per_actuation.data(),
                 static_cast<size_t>(state.unknowns_per_actuation.size()));
  }
  w.put(fnv1a(w.bytes().data(), w.bytes().size()));

  // Atomic replacement: a crash leaves the old file or the new one, never half.
  const std::string temp = path + ".tmp." + std::to_string(::getpid());
  const int fd = ::open(temp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) {
    if (error) *error = "cannot create " + temp + ": " + std::strerror(errno);
    return false;
  }
  const std::string& bytes = w.bytes();
  size_t written = 0;
  while (written < bytes.size()) {
    const ssize_t n = ::write(fd, bytes.data() + written, bytes.size() - written);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) {
      if (error) *error = "cannot write " + temp + ": " + std::strerror(errno);
      ::close(fd);
      ::unlink(temp.c_str());
      return false;
    }
    written += static_cast<size_t>(n);
  }
  if (::fsync(fd) != 0 || ::close(fd) != 0) {
    if (error) *error = "cannot flush " + temp + ": " + std::strerror(errno);
    ::unlink(temp.c_str());
    return false;
  }
  if (std::rename(temp.c_str(), path.c_str()) != 0) {
    if (error) *error = "cannot rename " + temp + " to " + path + ": " + std::strerror(errno);
    ::unlink(temp.c_str());
    return false;
  }
  return true;
}

WarmCacheLoadReport WarmCache::load(const std::string& path) {
  WarmCacheLoadReport report;
  std::error_code ignored;
  if (!std::filesystem::exists(path, ignored)) {
    report.missing = true;
    report.problem = "no such file";
    return report;
  }
  std::ifstream file(path, std::ios::binary);
  if (!file) {
    report.problem = "unreadable";
    return report;
  }
  file.seekg(0, std::ios::end);
  const std::streamoff size = file.tellg();
  if (size < 0) {
    report.problem = "unreadable";
    return report;
  }
  if (static_cast<uint64_t>(size) > kMaxFileBytes) {
    report.problem = "larger than 1 GiB, not a ccrd cache file";
    return report;
  }
  std::string bytes(static_cast<size_t>(size), '\0');
  file.seekg(0, std::ios::beg);
  if (!file.read(bytes.data(), size)) {
    report.problem = "unreadable";
    return report;
  }

  const size_t header = sizeof kMagic + 2 * sizeof(uint32_t) + sizeof(uint64_t);
  if (bytes.size() < header + sizeof(uint64_t) || std::memcmp(bytes.data(), kMagic, sizeof kMagic) != 0) {
    report.problem = "not a ccrd warm-start cache file (no CCRWARM header)";
    return report;
  }
  Reader r(bytes.data(), bytes.size() - sizeof(uint64_t));
  char magic[sizeof kMagic];
  r.get(&magic, "header");
  uint32_t version = 0, marker = 0;
  uint64_t count = 0;
  r.get(&version, "header");
  r.get(&marker, "header");
  r.get(&count, "header");
  if (version != kVersion) {
    report.problem =
        "format version " + std::to_string(version) + ", this ccrd reads version " + std::to_string(kVersion);
    return report;
  }
  if (marker != kByteOrderMarker) {
    report.problem = "written with another byte order";
    return report;
  }
  uint64_t stored_sum = 0;
  std::memcpy(&stored_sum, bytes.data() + bytes.size() - sizeof stored_sum, sizeof stored_sum);
  if (stored_sum != fnv1a(bytes.data(), bytes.size() - sizeof stored_sum)) {
    report.problem = "checksum mismatch (corrupt or truncated)";
    return report;
  }

  struct Pending {
    std::string system;
    std::vector<double> key;
    std::shared_ptr<SolverState> state;
  };
  std::vector<Pending> pending;
  for (uint64_t e = 0; e < count; ++e) {
    Pending p;
    p.state = std::make_shared<SolverState>();
    uint32_t dim = 0, unknowns = 0, rows = 0, cols = 0;
    if (!r.getString(&p.system, kMaxSystemHashLength, "an entry's system")) break;
    if (!r.get(&dim, "an entry's key")) break;
    if (dim == 0 || dim > kMaxKeyDim) {
      r.broken("bad key dimension " + std::to_string(dim));
      break;
    }
    p.key.resize(dim);
    if (!r.getDoubles(p.key.data(), dim, "an entry's key")) break;
    if (!r.get(&unknowns, "an entry's unknowns")) break;
    if (unknowns == 0 || unknowns > kMaxUnknowns) {
      r.broken("bad unknown count " + std::to_string(unknowns));
      break;
    }
    p.state->unknowns.resize(unknowns);
    if (!r.getDoubles(p.state->unknowns.data(), unknowns, "an entry's unknowns")) break;
    if (!r.get(&rows, "an entry's Jacobian") || !r.get(&cols, "an entry's Jacobian")) break;
    if (!((rows == 0 && cols == 0) || (rows == unknowns && cols == unknowns))) {
      r.broken("bad Jacobian size " + std::to_string(rows) + "x" + std::to_string(cols));
      break;
    }
    p.state->jacobian.resize(rows, cols);
    if (!r.getDoubles(p.state->jacobian.data(), size_t{rows} * cols, "an entry's Jacobian")) break;
    if (!r.get(&p.state->length_scale_mm, "an entry's scales") ||
        !r.get(&p.state->rigidity_scale_nmm2, "an entry's scales"))
      break;
    uint32_t robots = 0;
    if (!r.get(&robots, "an entry's actuation")) break;
    if (robots > kMaxRobots) {
      r.broken("bad robot count " + std::to_string(robots));
      break;
    }
    p.state->actuation.resize(robots);
    bool actuation_read = true;
    for (ccr::Actuation& a : p.state->actuation)
      actuation_read = actuation_read && r.get(&a.insertion_mm, "an entry's actuation") &&
                       r.get(&a.rotation_rad, "an entry's actuation") &&
                       r.get(&a.curvature_per_mm, "an entry's actuation");
    if (!actuation_read) break;
    uint32_t tangent_rows = 0, tangent_cols = 0;
    if (!r.get(&tangent_rows, "an entry's tangent") || !r.get(&tangent_cols, "an entry's tangent")) break;
    if (!((tangent_rows == 0 && tangent_cols == 0) ||
          (tangent_rows == unknowns && tangent_cols == 3 * robots))) {
      r.broken("bad tangent size " + std::to_string(tangent_rows) + "x" + std::to_string(tangent_cols));
      break;
    }
    p.state->unknowns_per_actuation.resize(tangent_rows, tangent_cols);
    if (!r.getDoubles(p.state->unknowns_per_actuation.data(), size_t{tangent_rows} * tangent_cols,
                      "an entry's tangent"))
      break;
    pending.push_back(std::move(p));
  }
  if (r.problem().empty() && r.position() != bytes.size() - sizeof(uint64_t))
    r.broken("unexpected bytes after the last entry");
  if (!r.problem().empty()) {
    report.problem = r.problem();
    return report;
  }
  // Least recently used first in the file: stamps in file order, all older
  // than anything this process stores.
  uint64_t stamp = 1;
  for (Pending& p : pending)
    if (insert(p.system, p.key, std::move(p.state), stamp++)) ++report.entries;
  report.loaded = true;
  return report;
}

}  // namespace ccr::server
