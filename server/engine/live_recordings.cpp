#include "engine/live_recordings.hpp"

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <stdexcept>

namespace ccr::server {
namespace {

void appendNumber(std::string* out, double v) {
  char buffer[32];
  const int n = std::snprintf(buffer, sizeof buffer, "%.17g", v);
  out->append(buffer, static_cast<size_t>(n));
}

}  // namespace

void recordingLine(const LiveSample& sample, std::string* line) {
  std::string& s = *line;
  s.clear();
  s += "{\"time_s\": ";
  appendNumber(&s, sample.time_s);
  s += ", \"actuation\": [";
  for (size_t r = 0; r < sample.actuation.size(); ++r) {
    const Actuation& q = sample.actuation[r];
    s += r ? ", {\"insertion_mm\": " : "{\"insertion_mm\": ";
    appendNumber(&s, q.insertion_mm);
    s += ", \"rotation_rad\": ";
    appendNumber(&s, q.rotation_rad);
    s += ", \"curvature_per_mm\": ";
    appendNumber(&s, q.curvature_per_mm);
    s += "}";
  }
  // Robot names are case names: letters, digits, '_' and '-', nothing to escape.
  s += "], \"tracked\": [{\"robot\": \"";
  s += sample.robot;
  s += "\", \"position_mm\": [";
  for (int k = 0; k < 3; ++k) {
    if (k) s += ", ";
    appendNumber(&s, sample.position_mm[k]);
  }
  s += "]";
  if (sample.has_orientation) {
    const Quat& o = sample.orientation;
    s += ", \"orientation_wxyz\": [";
    appendNumber(&s, o.w());
    s += ", ";
    appendNumber(&s, o.x());
    s += ", ";
    appendNumber(&s, o.y());
    s += ", ";
    appendNumber(&s, o.z());
    s += "]";
  }
  s += "}]}";
}

LiveRecordings::LiveRecordings(size_t max_per_system, const std::string& file, const std::string& file_system)
    : max_per_system_(std::max<size_t>(max_per_system, 1)), file_system_(file_system) {
  if (!file.empty()) {
    file_ = std::fopen(file.c_str(), "a");
    if (file_ == nullptr)
      throw std::runtime_error("--record " + file + ": cannot open the file for appending (" +
                               std::strerror(errno) + ")");
  }
}

LiveRecordings::~LiveRecordings() {
  if (file_ != nullptr) std::fclose(file_);
}

void LiveRecordings::add(const std::string& system_id, const LiveSample& sample) {
  std::lock_guard<std::mutex> lock(mutex_);
  Ring& ring = rings_[system_id];
  if (ring.size > 0 && sample.time_s < ring.newest_s) {
    ++dropped_;
    return;
  }
  if (ring.slots.size() < max_per_system_ && ring.next == ring.slots.size()) {
    ring.slots.push_back(sample);
  } else {
    // Assignment into the slot reuses its vectors' and string's capacity.
    LiveSample& slot = ring.slots[ring.next];
    slot.time_s = sample.time_s;
    slot.actuation.assign(sample.actuation.begin(), sample.actuation.end());
    slot.robot.assign(sample.robot);
    slot.position_mm = sample.position_mm;
    slot.orientation = sample.orientation;
    slot.has_orientation = sample.has_orientation;
  }
  ring.next = (ring.next + 1) % max_per_system_;
  ring.size = std::min(ring.size + 1, max_per_system_);
  ring.newest_s = sample.time_s;
  if (file_ != nullptr && system_id == file_system_) {
    // One line at a time, flushed: a lab may follow the file while ccrd runs,
    // and a crash loses at most the line being written.
    recordingLine(sample, &line_);
    line_ += '\n';
    std::fwrite(line_.data(), 1, line_.size(), file_);
    std::fflush(file_);
  }
}

std::vector<LiveSample> LiveRecordings::snapshot(const std::string& system_id, size_t newest) const {
  std::vector<LiveSample> out;
  std::lock_guard<std::mutex> lock(mutex_);
  const auto it = rings_.find(system_id);
  if (it == rings_.end()) return out;
  const Ring& ring = it->second;
  const size_t n = newest == 0 ? ring.size : std::min(newest, ring.size);
  out.reserve(n);
  // The oldest wanted one is n slots behind the next to be written.
  const size_t cap = ring.slots.size();
  for (size_t k = 0; k < n; ++k) out.push_back(ring.slots[(ring.next + cap - n + k) % cap]);
  return out;
}

size_t LiveRecordings::size(const std::string& system_id) const {
  std::lock_guard<std::mutex> lock(mutex_);
  const auto it = rings_.find(system_id);
  return it == rings_.end() ? 0 : it->second.size;
}

void LiveRecordings::setConfigMount(const std::string& system_id, const std::string& robot,
                                    const Transform& on_tip) {
  std::lock_guard<std::mutex> lock(mutex_);
  mounts_[system_id].emplace_back(robot, on_tip);
}

std::vector<std::pair<std::string, Transform>> LiveRecordings::configMounts(
    const std::string& system_id) const {
  std::lock_guard<std::mutex> lock(mutex_);
  const auto it = mounts_.find(system_id);
  return it == mounts_.end() ? std::vector<std::pair<std::string, Transform>>{} : it->second;
}

uint64_t LiveRecordings::dropped() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return dropped_;
}

}  // namespace ccr::server
