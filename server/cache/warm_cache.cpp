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
#include "warm_cache_file.pb.h"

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

// The file is a WarmCacheFile message (warm_cache_file.proto says why it has
// two layers); these bounds of one entry come from the request limits
// (validate.hpp): anything larger cannot have been written by ccrd.
constexpr char kFileFormat[] = "ccrd warm-start cache";
constexpr uint32_t kContentVersion = 3;
// The hand-written binary format of earlier ccrd (versions 1 and 2) began so.
constexpr char kBinaryFormatMagic[8] = {'C', 'C', 'R', 'W', 'A', 'R', 'M', '\0'};
constexpr size_t kMaxFileBytes = size_t{1} << 30;
constexpr size_t kMaxKeyDim = 3 * kMaxRobots;
constexpr size_t kMaxUnknowns = 6 * (kMaxCouplings + kMaxLoads);
constexpr size_t kMaxSystemHashLength = 256;

uint64_t fnv1a(const std::string& data) {
  uint64_t hash = 1469598103934665603ull;
  for (const char c : data) {
    hash ^= static_cast<unsigned char>(c);
    hash *= 1099511628211ull;
  }
  return hash;
}

void putMatrix(const Eigen::MatrixXd& m, ccrd::WarmCacheEntry* entry,
               void (ccrd::WarmCacheEntry::*setRows)(uint32_t),
               void (ccrd::WarmCacheEntry::*setCols)(uint32_t),
               google::protobuf::RepeatedField<double>* values) {
  (entry->*setRows)(static_cast<uint32_t>(m.rows()));
  (entry->*setCols)(static_cast<uint32_t>(m.cols()));
  values->Add(m.data(), m.data() + m.size());
}

void toEntry(const std::string& system, const double* key, size_t dim, const SolverState& state,
             ccrd::WarmCacheEntry* entry) {
  entry->set_system(system);
  entry->mutable_key()->Add(key, key + dim);
  entry->mutable_unknowns()->Add(state.unknowns.data(), state.unknowns.data() + state.unknowns.size());
  putMatrix(state.jacobian, entry, &ccrd::WarmCacheEntry::set_jacobian_rows,
            &ccrd::WarmCacheEntry::set_jacobian_cols, entry->mutable_jacobian());
  entry->set_length_scale_mm(state.length_scale_mm);
  entry->set_rigidity_scale_nmm2(state.rigidity_scale_nmm2);
  for (const ccr::Actuation& a : state.actuation) {
    ccrd::Actuation* out = entry->add_actuation();
    out->set_insertion_mm(a.insertion_mm);
    out->set_rotation_rad(a.rotation_rad);
    out->set_curvature_per_mm(a.curvature_per_mm);
  }
  putMatrix(state.unknowns_per_actuation, entry, &ccrd::WarmCacheEntry::set_tangent_rows,
            &ccrd::WarmCacheEntry::set_tangent_cols, entry->mutable_tangent());
}

bool allFinite(const google::protobuf::RepeatedField<double>& values) {
  return std::all_of(values.begin(), values.end(), [](double v) { return std::isfinite(v); });
}

/// `rows` x `cols` values into `m`, or a reason why they do not fit.
std::string getMatrix(uint32_t rows, uint32_t cols, const google::protobuf::RepeatedField<double>& values,
                      const char* what, Eigen::MatrixXd* m) {
  if (size_t{rows} * cols != static_cast<size_t>(values.size()))
    return std::string("bad ") + what + " size " + std::to_string(rows) + "x" + std::to_string(cols) +
           " with " + std::to_string(values.size()) + " values";
  if (!allFinite(values)) return std::string("non-finite number in an entry's ") + what;
  m->resize(rows, cols);
  std::copy(values.begin(), values.end(), m->data());
  return {};
}

/// The state of one entry, or why the entry cannot have been written by ccrd.
std::string fromEntry(const ccrd::WarmCacheEntry& entry, std::vector<double>* key, SolverState* state) {
  if (entry.system().empty() || entry.system().size() > kMaxSystemHashLength)
    return "bad length of an entry's system";
  const size_t dim = static_cast<size_t>(entry.key_size());
  if (dim == 0 || dim > kMaxKeyDim) return "bad key dimension " + std::to_string(dim);
  if (!allFinite(entry.key())) return "non-finite number in an entry's key";
  const size_t unknowns = static_cast<size_t>(entry.unknowns_size());
  if (unknowns == 0 || unknowns > kMaxUnknowns) return "bad unknown count " + std::to_string(unknowns);
  if (!allFinite(entry.unknowns())) return "non-finite number in an entry's unknowns";
  const size_t robots = static_cast<size_t>(entry.actuation_size());
  if (robots > kMaxRobots) return "bad robot count " + std::to_string(robots);
  const bool jacobian_fits = (entry.jacobian_rows() == 0 && entry.jacobian_cols() == 0) ||
                             (entry.jacobian_rows() == unknowns && entry.jacobian_cols() == unknowns);
  if (!jacobian_fits)
    return "bad Jacobian size " + std::to_string(entry.jacobian_rows()) + "x" +
           std::to_string(entry.jacobian_cols());
  const bool tangent_fits = (entry.tangent_rows() == 0 && entry.tangent_cols() == 0) ||
                            (entry.tangent_rows() == unknowns && entry.tangent_cols() == 3 * robots);
  if (!tangent_fits)
    return "bad tangent size " + std::to_string(entry.tangent_rows()) + "x" +
           std::to_string(entry.tangent_cols());
  if (!std::isfinite(entry.length_scale_mm()) || !std::isfinite(entry.rigidity_scale_nmm2()))
    return "non-finite number in an entry's scales";
  key->assign(entry.key().begin(), entry.key().end());
  state->unknowns = Eigen::Map<const Eigen::VectorXd>(entry.unknowns().data(), entry.unknowns_size());
  std::string problem =
      getMatrix(entry.jacobian_rows(), entry.jacobian_cols(), entry.jacobian(), "Jacobian", &state->jacobian);
  if (!problem.empty()) return problem;
  state->length_scale_mm = entry.length_scale_mm();
  state->rigidity_scale_nmm2 = entry.rigidity_scale_nmm2();
  state->actuation.clear();
  for (const ccrd::Actuation& a : entry.actuation()) {
    if (!std::isfinite(a.insertion_mm()) || !std::isfinite(a.rotation_rad()) ||
        !std::isfinite(a.curvature_per_mm()))
      return "non-finite number in an entry's actuation";
    state->actuation.push_back({a.insertion_mm(), a.rotation_rad(), a.curvature_per_mm()});
  }
  return getMatrix(entry.tangent_rows(), entry.tangent_cols(), entry.tangent(), "tangent",
                   &state->unknowns_per_actuation);
}

/// Why `bytes` is not a cache file this ccrd reads, or "" with its content
/// parsed into `content`.
std::string parseFile(const std::string& bytes, ccrd::WarmCacheContent* content) {
  if (bytes.size() >= sizeof kBinaryFormatMagic &&
      std::memcmp(bytes.data(), kBinaryFormatMagic, sizeof kBinaryFormatMagic) == 0) {
    uint32_t version = 0;
    if (bytes.size() >= sizeof kBinaryFormatMagic + sizeof version)
      std::memcpy(&version, bytes.data() + sizeof kBinaryFormatMagic, sizeof version);
    return "the binary format of an earlier ccrd (format version " + std::to_string(version) +
           "), this ccrd reads version " + std::to_string(kContentVersion);
  }
  // The format string is the first field written: compare the bytes it
  // serializes to before parsing anything.
  ccrd::WarmCacheFile head;
  head.set_format(kFileFormat);
  const std::string expected_start = head.SerializeAsString();
  if (bytes.compare(0, expected_start.size(), expected_start) != 0)
    return "not a ccrd warm-start cache file (it does not begin with \"" + std::string(kFileFormat) + "\")";
  ccrd::WarmCacheFile file;
  if (!file.ParseFromString(bytes))
    return "corrupt or truncated (not a whole message, so no checksum to compare)";
  if (file.version() != kContentVersion)
    return "format version " + std::to_string(file.version()) + ", this ccrd reads version " +
           std::to_string(kContentVersion);
  if (file.content_fnv1a() != fnv1a(file.content())) return "checksum mismatch (corrupt or truncated)";
  if (!content->ParseFromString(file.content())) return "corrupt content under an intact checksum";
  return {};
}

/// Replaces `path` by `bytes` atomically: a crash leaves the old file or the
/// new one, never half.
bool writeAtomically(const std::string& path, const std::string& bytes, std::string* error) {
  const std::string temp = path + ".tmp." + std::to_string(::getpid());
  const int fd = ::open(temp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) {
    if (error) *error = "cannot create " + temp + ": " + std::strerror(errno);
    return false;
  }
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

/// The whole file into `bytes`, or why not ("no such file" with *missing set).
std::string readWhole(const std::string& path, std::string* bytes, bool* missing) {
  std::error_code ignored;
  if (!std::filesystem::exists(path, ignored)) {
    *missing = true;
    return "no such file";
  }
  std::ifstream file(path, std::ios::binary);
  if (!file) return "unreadable";
  file.seekg(0, std::ios::end);
  const std::streamoff size = file.tellg();
  if (size < 0) return "unreadable";
  if (static_cast<uint64_t>(size) > kMaxFileBytes) return "larger than 1 GiB, not a ccrd cache file";
  bytes->assign(static_cast<size_t>(size), '\0');
  file.seekg(0, std::ios::beg);
  if (!file.read(bytes->data(), size)) return "unreadable";
  return {};
}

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
    std::string system;
    std::vector<double> key;
    std::shared_ptr<const SolverState> state;
  };
  // Keys are copied out under each shard's lock (they move on eviction).
  std::vector<Saved> saved;
  for (const auto& shard : shards_) {
    std::shared_lock lock(shard->mutex);
    for (const auto& [system, bucket] : shard->buckets)
      for (size_t i = 0; i < bucket.entries.size(); ++i)
        saved.push_back(Saved{
            bucket.entries[i]->last_used.load(std::memory_order_relaxed), system,
            std::vector<double>(bucket.keys.begin() + static_cast<std::ptrdiff_t>(i * bucket.dim),
                                bucket.keys.begin() + static_cast<std::ptrdiff_t>((i + 1) * bucket.dim)),
            bucket.entries[i]->state});
  }
  std::sort(saved.begin(), saved.end(), [](const Saved& a, const Saved& b) { return a.stamp < b.stamp; });

  ccrd::WarmCacheContent content;
  for (const Saved& entry : saved)
    toEntry(entry.system, entry.key.data(), entry.key.size(), *entry.state, content.add_entries());
  ccrd::WarmCacheFile file;
  file.set_format(kFileFormat);
  file.set_version(kContentVersion);
  if (!content.SerializeToString(file.mutable_content())) {
    if (error) *error = "cannot serialize the cache";
    return false;
  }
  file.set_content_fnv1a(fnv1a(file.content()));
  return writeAtomically(path, file.SerializeAsString(), error);
}

WarmCacheLoadReport WarmCache::load(const std::string& path) {
  WarmCacheLoadReport report;
  std::string bytes;
  report.problem = readWhole(path, &bytes, &report.missing);
  if (!report.problem.empty()) return report;
  ccrd::WarmCacheContent content;
  report.problem = parseFile(bytes, &content);
  if (!report.problem.empty()) return report;

  struct Pending {
    std::vector<double> key;
    std::shared_ptr<SolverState> state;
  };
  std::vector<Pending> pending(static_cast<size_t>(content.entries_size()));
  for (int e = 0; e < content.entries_size(); ++e) {
    Pending& p = pending[static_cast<size_t>(e)];
    p.state = std::make_shared<SolverState>();
    report.problem = fromEntry(content.entries(e), &p.key, p.state.get());
    if (!report.problem.empty()) return report;
  }
  // Least recently used first in the file: stamps in file order, all older
  // than anything this process stores.
  uint64_t stamp = 1;
  for (int e = 0; e < content.entries_size(); ++e) {
    Pending& p = pending[static_cast<size_t>(e)];
    if (insert(content.entries(e).system(), p.key, std::move(p.state), stamp++)) ++report.entries;
  }
  report.loaded = true;
  return report;
}

}  // namespace ccr::server
