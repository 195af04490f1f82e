#include "engine/systems.hpp"

#include <openssl/sha.h>

#include <algorithm>
#include <cmath>
#include <mutex>

#include "ccr/case_io.hpp"
#include "ccr/v1/ccr.pb.h"

namespace ccr::server {

std::string rosNameProblem(const std::string& name) {
  if (name.empty()) return "is empty";
  if (name.size() > 64) return "is " + std::to_string(name.size()) + " characters, over 64";
  for (const char c : name)
    if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '_'))
      return std::string("has '") + c + "', but a ROS name token is letters, digits and '_'";
  if (std::isdigit(static_cast<unsigned char>(name.front())))
    return "starts with a digit, as no ROS name may";
  return {};
}

namespace {

/// The first robot or object name of spec that is no ROS name token.
void checkRosNames(const CaseSpec& spec) {
  auto check = [](const std::string& name, const std::string& path) {
    const std::string problem = rosNameProblem(name);
    if (!problem.empty())
      throw InvalidInput(
          FieldError{path, "\"" + name + "\" " + problem +
                               " (a registered system's names become ROS 2 TF frames and topics)"});
  };
  for (size_t r = 0; r < spec.robots.size(); ++r)
    check(spec.robots[r].name, "robots[" + std::to_string(r) + "].name");
  for (size_t o = 0; o < spec.objects.size(); ++o)
    check(spec.objects[o].name, "objects[" + std::to_string(o) + "].name");
}

}  // namespace

std::string canonicalDescription(const CaseSpec& spec) {
  v1::Case message = caseToProto(spec);
  for (v1::Robot& robot : *message.mutable_robots()) robot.clear_actuation();
  message.clear_solver();
  message.clear_shape_points();
  // No map fields in ccr.v1, so plain serialisation is deterministic.
  return message.SerializeAsString();
}

std::string systemHash(const CaseSpec& spec) {
  const std::string text = canonicalDescription(spec);
  unsigned char digest[SHA256_DIGEST_LENGTH];
  SHA256(reinterpret_cast<const unsigned char*>(text.data()), text.size(), digest);
  static const char* const kHex = "0123456789abcdef";
  std::string hex;
  for (int i = 0; i < 16; ++i) {
    hex += kHex[digest[i] >> 4];
    hex += kHex[digest[i] & 15];
  }
  return hex;
}

std::vector<double> SystemEntry::cacheKey(const std::vector<Actuation>& q) const {
  std::vector<double> key(3 * q.size());
  for (size_t r = 0; r < q.size(); ++r) {
    const double values[3] = {q[r].insertion_mm, q[r].rotation_rad, q[r].curvature_per_mm};
    for (int i = 0; i < 3; ++i) key[3 * r + i] = (values[i] - key_lo[3 * r + i]) / key_span[3 * r + i];
  }
  return key;
}

double SystemEntry::distance(const std::vector<Actuation>& a, const std::vector<Actuation>& b) const {
  const std::vector<double> ka = cacheKey(a), kb = cacheKey(b);
  double d2 = 0.0;
  for (size_t i = 0; i < ka.size(); ++i) d2 += (ka[i] - kb[i]) * (ka[i] - kb[i]);
  return std::sqrt(d2);
}

SystemRegistry::SystemRegistry(const RegistryLimits& limits) : limits_(limits) {
  limits_.max_registered = std::max<size_t>(limits_.max_registered, 1);
  limits_.max_adhoc = std::max<size_t>(limits_.max_adhoc, 1);
}

std::shared_ptr<SystemEntry> SystemRegistry::build(const CaseSpec& spec, const std::string& hash,
                                                   const std::string& id, bool builtin) const {
  auto entry = std::make_shared<SystemEntry>();
  entry->id = id;
  entry->hash = hash;
  entry->builtin = builtin;
  entry->spec = spec;
  entry->system = std::make_shared<const System>(System::build(spec));
  for (const Robot& robot : entry->system->robots()) {
    for (const Range& range :
         {robot.limits.insertion_mm, robot.limits.rotation_rad, robot.limits.curvature_per_mm}) {
      entry->key_lo.push_back(range.lo);
      entry->key_span.push_back(range.hi > range.lo ? range.hi - range.lo : 1.0);
    }
  }
  return entry;
}

std::shared_ptr<const SystemEntry> SystemRegistry::resolve(const CaseSpec& spec) {
  const std::string hash = systemHash(spec);
  {
    std::shared_lock lock(mutex_);
    const auto it = by_hash_.find(hash);
    if (it != by_hash_.end()) return it->second;
  }
  // Built outside the lock (validation and precomputation); a concurrent
  // first request of the same system builds it too, and the first one in wins.
  std::shared_ptr<const SystemEntry> entry = build(spec, hash, "", false);
  std::unique_lock lock(mutex_);
  const auto [it, inserted] = by_hash_.emplace(hash, entry);
  if (!inserted) return it->second;
  adhoc_order_.push_back(hash);
  while (adhoc_order_.size() > limits_.max_adhoc) {
    // Dropping the registry's reference is enough: requests and worker
    // workspaces still using it hold their own.
    by_hash_.erase(adhoc_order_.front());
    adhoc_order_.erase(adhoc_order_.begin());
  }
  return entry;
}

SystemRegistry::Outcome SystemRegistry::wouldPassLimit(const std::string& owner, size_t bytes) const {
  if (by_id_.size() >= limits_.max_registered) return Outcome::kFull;
  if (registered_bytes_ + bytes > limits_.max_registered_bytes) return Outcome::kBytesFull;
  if (!owner.empty()) {
    const auto it = per_owner_.find(owner);
    if (it != per_owner_.end() && it->second >= limits_.max_per_client) return Outcome::kClientFull;
  }
  return Outcome::kRegistered;
}

std::shared_ptr<const SystemEntry> SystemRegistry::registerSystem(const std::string& requested_id,
                                                                  const CaseSpec& spec, bool builtin,
                                                                  Outcome* outcome,
                                                                  const std::string& owner) {
  const std::string description = canonicalDescription(spec);
  const std::string hash = systemHash(spec);
  const std::string id = requested_id.empty() ? hash : requested_id;
  // A given id names ROS topics and frames; the hash (no id given) is
  // ccrd's own and never published there.
  if (!requested_id.empty() && !rosNameProblem(requested_id).empty()) {
    *outcome = Outcome::kBadId;
    return nullptr;
  }
  checkRosNames(spec);
  // ccrd's own systems (the default, the config's case files) are the
  // operator's choice: only the count limit applies to them.
  const bool limited = !owner.empty();
  if (limited && description.size() > limits_.max_system_bytes) {
    *outcome = Outcome::kTooBig;
    return nullptr;
  }
  // The cheap answers first, under the shared lock; the limits are checked
  // again under the exclusive one after the (slow) build.
  auto existing =
      [&](const std::unordered_map<std::string, std::shared_ptr<const SystemEntry>>::const_iterator& it) {
        *outcome = it->second->hash == hash ? Outcome::kAlreadyRegistered : Outcome::kIdTaken;
        return it->second;
      };
  {
    std::shared_lock lock(mutex_);
    const auto it = by_id_.find(id);
    if (it != by_id_.end()) return existing(it);
    const Outcome limit = wouldPassLimit(owner, limited ? description.size() : 0);
    if (limit != Outcome::kRegistered) {
      *outcome = limit;
      return nullptr;
    }
  }
  const std::shared_ptr<SystemEntry> built = build(spec, hash, id, builtin);
  built->owner = owner;
  built->description_bytes = description.size();
  std::shared_ptr<const SystemEntry> entry = built;
  std::unique_lock lock(mutex_);
  const auto it = by_id_.find(id);
  if (it != by_id_.end()) return existing(it);
  const Outcome limit = wouldPassLimit(owner, limited ? description.size() : 0);
  if (limit != Outcome::kRegistered) {
    *outcome = limit;
    return nullptr;
  }
  by_id_.emplace(id, entry);
  if (limited) {
    registered_bytes_ += description.size();
    ++per_owner_[owner];
  }
  // Full-case requests of the same description now share the registered
  // system (and its cache bucket, which is keyed by hash anyway).
  const auto previous = by_hash_.find(hash);
  if (previous == by_hash_.end() || previous->second->id.empty()) {
    if (previous != by_hash_.end())
      adhoc_order_.erase(std::remove(adhoc_order_.begin(), adhoc_order_.end(), hash), adhoc_order_.end());
    by_hash_[hash] = entry;
  }
  *outcome = Outcome::kRegistered;
  return entry;
}

size_t SystemRegistry::registeredBy(const std::string& owner) const {
  std::shared_lock lock(mutex_);
  const auto it = per_owner_.find(owner);
  return it == per_owner_.end() ? 0 : it->second;
}

std::shared_ptr<const SystemEntry> SystemRegistry::find(const std::string& id) const {
  std::shared_lock lock(mutex_);
  const auto it = by_id_.find(id);
  return it == by_id_.end() ? nullptr : it->second;
}

std::vector<std::shared_ptr<const SystemEntry>> SystemRegistry::registered() const {
  std::vector<std::shared_ptr<const SystemEntry>> out;
  {
    std::shared_lock lock(mutex_);
    for (const auto& [id, entry] : by_id_) out.push_back(entry);
  }
  std::sort(out.begin(), out.end(), [](const auto& a, const auto& b) { return a->id < b->id; });
  return out;
}

}  // namespace ccr::server
