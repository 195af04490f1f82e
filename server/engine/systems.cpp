#include "engine/systems.hpp"

#include <openssl/sha.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <sstream>

#include "ccr/case_io.hpp"
#include "ccr/v1/ccr.pb.h"
#include "ccr/validate.hpp"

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

namespace {

namespace fs = std::filesystem;

/// The first line of a saved registration; the rest of the file is the
/// description as a serialised ccr.v1.Case.
constexpr const char* kRegistrationMagic = "ccrd-registration 1 owner=";
constexpr const char* kRegistrationSuffix = ".registration";

/// Written to a temporary file and renamed: a crash leaves the old file or
/// the new one, never half of one.
void saveRegistration(const std::string& dir, const std::string& id, const std::string& owner,
                      const CaseSpec& spec) {
  std::string safe_owner = owner;
  std::replace(safe_owner.begin(), safe_owner.end(), '\n', ' ');
  const std::string path = dir + "/" + id + kRegistrationSuffix;
  const std::string temp = path + ".tmp";
  {
    std::ofstream file(temp, std::ios::binary | std::ios::trunc);
    file << kRegistrationMagic << safe_owner << "\n" << caseToProto(spec).SerializeAsString();
    if (!file) return;
  }
  std::rename(temp.c_str(), path.c_str());
}

std::string readWhole(const fs::path& path) {
  std::ifstream file(path, std::ios::binary);
  std::stringstream text;
  text << file.rdbuf();
  return text.str();
}

/// Regular files of dir (symbolic links followed) ending in suffix, sorted;
/// names starting with "." are left out when skip_hidden.
std::vector<fs::path> filesOf(const std::string& dir, const std::string& suffix, bool skip_hidden) {
  std::vector<fs::path> out;
  for (const fs::directory_entry& entry : fs::directory_iterator(dir)) {
    const std::string name = entry.path().filename().string();
    if (name.empty() || (skip_hidden && name[0] == '.') || name.size() <= suffix.size() ||
        name.compare(name.size() - suffix.size(), suffix.size(), suffix) != 0)
      continue;
    if (fs::is_regular_file(entry.path())) out.push_back(entry.path());
  }
  std::sort(out.begin(), out.end());
  return out;
}

void count(SystemRegistry::Outcome outcome, const std::string& what, RestoreReport* report) {
  switch (outcome) {
    case SystemRegistry::Outcome::kRegistered:
      ++report->registered;
      return;
    case SystemRegistry::Outcome::kAlreadyRegistered:
      ++report->already;
      return;
    case SystemRegistry::Outcome::kIdTaken:
      report->problems.push_back(what + ": its id is registered with another description");
      return;
    case SystemRegistry::Outcome::kBadId:
      report->problems.push_back(what + ": the file name is not an id of 1-64 characters of [A-Za-z0-9_.-]");
      return;
    default:
      report->problems.push_back(what + ": over the registry's limits (--max-systems, --max-*-bytes)");
      return;
  }
}

}  // namespace

void SystemRegistry::persistTo(const std::string& dir) {
  fs::create_directories(dir);
  std::unique_lock lock(mutex_);
  persist_dir_ = dir;
}

RestoreReport registerCaseFiles(SystemRegistry& registry, const std::string& dir) {
  RestoreReport report;
  for (const fs::path& path : filesOf(dir, ".json", true)) {
    const std::string id = path.stem().string();
    try {
      const CaseSpec spec = loadCaseFile(path.string());
      if (auto error = validateCase(spec)) throw InvalidInput(*error);
      SystemRegistry::Outcome outcome;
      registry.registerSystem(id, spec, false, &outcome);
      count(outcome, path.string(), &report);
    } catch (const InvalidInput& e) {
      report.problems.push_back(path.string() + ": " + e.what());
    }
  }
  return report;
}

RestoreReport restoreRegistrations(SystemRegistry& registry, const std::string& dir) {
  RestoreReport report;
  if (!fs::is_directory(dir)) return report;
  for (const fs::path& path : filesOf(dir, kRegistrationSuffix, false)) {
    const std::string name = path.filename().string();
    const std::string id = name.substr(0, name.size() - std::string(kRegistrationSuffix).size());
    const std::string text = readWhole(path);
    const size_t newline = text.find('\n');
    v1::Case message;
    if (text.rfind(kRegistrationMagic, 0) != 0 || newline == std::string::npos ||
        !message.ParseFromString(text.substr(newline + 1))) {
      report.problems.push_back(path.string() + ": not a saved registration");
      continue;
    }
    const std::string owner =
        text.substr(std::string(kRegistrationMagic).size(), newline - std::string(kRegistrationMagic).size());
    try {
      CaseSpec spec = caseFromProto(message);
      if (auto error = validateCase(spec)) throw InvalidInput(*error);
      SystemRegistry::Outcome outcome;
      registry.registerSystem(id, spec, false, &outcome, owner);
      count(outcome, path.string(), &report);
    } catch (const InvalidInput& e) {
      report.problems.push_back(path.string() + ": " + e.what());
    }
  }
  return report;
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
  // A given id names ROS topics and frames; the hash (no id given, or the
  // hash itself resent with a by-id request's registration) is ccrd's own
  // and never published there.
  if (!requested_id.empty() && requested_id != hash && !rosNameProblem(requested_id).empty()) {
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
  const std::string dir = limited ? persist_dir_ : std::string();
  lock.unlock();
  if (!dir.empty()) saveRegistration(dir, id, owner, spec);
  return entry;
}

std::shared_ptr<const SystemEntry> SystemRegistry::replaceSystem(const std::string& id, const CaseSpec& spec,
                                                                 Outcome* outcome) {
  std::shared_ptr<const SystemEntry> old = find(id);
  if (!old) {
    *outcome = Outcome::kBadId;
    return nullptr;
  }
  const std::string description = canonicalDescription(spec);
  const bool limited = !old->owner.empty();
  if (limited && description.size() > limits_.max_system_bytes) {
    *outcome = Outcome::kTooBig;
    return nullptr;
  }
  // Built outside the lock, as registerSystem does.
  const std::shared_ptr<SystemEntry> built = build(spec, systemHash(spec), id, old->builtin);
  built->owner = old->owner;
  built->description_bytes = description.size();
  std::unique_lock lock(mutex_);
  const auto it = by_id_.find(id);
  if (it == by_id_.end()) {
    *outcome = Outcome::kBadId;
    return nullptr;
  }
  const std::shared_ptr<const SystemEntry>& current = it->second;
  built->version = current->version + 1;
  if (limited) {
    const size_t without = registered_bytes_ - current->description_bytes;
    if (without + description.size() > limits_.max_registered_bytes) {
      *outcome = Outcome::kBytesFull;
      return nullptr;
    }
    registered_bytes_ = without + description.size();
  }
  std::shared_ptr<const SystemEntry> entry = built;
  const auto by_hash = by_hash_.find(current->hash);
  if (by_hash != by_hash_.end() && by_hash->second == current) by_hash_.erase(by_hash);
  it->second = entry;
  const auto previous = by_hash_.find(entry->hash);
  if (previous == by_hash_.end() || previous->second->id.empty()) {
    if (previous != by_hash_.end())
      adhoc_order_.erase(std::remove(adhoc_order_.begin(), adhoc_order_.end(), entry->hash),
                         adhoc_order_.end());
    by_hash_[entry->hash] = entry;
  }
  generation_.fetch_add(1, std::memory_order_acq_rel);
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
