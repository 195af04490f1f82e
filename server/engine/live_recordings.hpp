// The samples the DDS bridge matched live (each robot's actuation and one
// tracker pose at the tracker's time, as ModelError matches them), kept per
// system for the Calibrate RPC: the newest `max_per_system` of each in a
// ring, older ones dropped. With a file, the samples of one system are also
// appended to it as JSON lines of the recording format (docs/calibration-
// live.md), so that `ccr calibrate` can fit them offline.
#pragma once

#include <cstdint>
#include <cstdio>
#include <mutex>
#include <string>
#include <unordered_map>
#include <utility>
#include <vector>

#include "ccr/case.hpp"
#include "ccr/math.hpp"

namespace ccr::server {

/// One matched sample; the tracked pose in the tracker's own frame.
struct LiveSample {
  double time_s = 0.0;               ///< the tracker's timestamp, s
  std::vector<Actuation> actuation;  ///< per robot, in case order, at time_s
  std::string robot;                 ///< the robot the sensor is on
  Vec3 position_mm = Vec3::Zero();
  Quat orientation = Quat::Identity();
  bool has_orientation = true;
};

/// The recording format's line of one sample (no newline):
/// {"time_s", "actuation": [{insertion_mm, rotation_rad, curvature_per_mm}],
///  "tracked": [{robot, position_mm, orientation_wxyz}]}; numbers exact
/// (17 significant digits). Writes into *line, reusing its capacity.
void recordingLine(const LiveSample& sample, std::string* line);

class LiveRecordings {
 public:
  /// file "" writes none; else it is opened for appending (std::runtime_error
  /// naming it if it cannot be) and receives the samples of `file_system`.
  LiveRecordings(size_t max_per_system, const std::string& file, const std::string& file_system);
  ~LiveRecordings();
  LiveRecordings(const LiveRecordings&) = delete;
  LiveRecordings& operator=(const LiveRecordings&) = delete;

  /// The bridge's worker, for every matched sample. A sample older than the
  /// system's newest kept one (two sensors' comparisons can finish out of
  /// order) is counted and dropped: a recording's times never go backwards.
  /// Allocates nothing once a system's ring is full (the slots are reused).
  void add(const std::string& system_id, const LiveSample& sample);

  /// A copy of the newest `newest` samples of a system (0: all kept), oldest
  /// first: what a fit works on while the bridge goes on adding.
  std::vector<LiveSample> snapshot(const std::string& system_id, size_t newest = 0) const;
  size_t size(const std::string& system_id) const;
  uint64_t dropped() const;
  size_t maxPerSystem() const { return max_per_system_; }

  /// The sensor pose on `robot`'s tip the bridge uses where the case states
  /// no mount (the dds config's): a fit on the samples starts from it.
  void setConfigMount(const std::string& system_id, const std::string& robot, const Transform& on_tip);
  std::vector<std::pair<std::string, Transform>> configMounts(const std::string& system_id) const;
  const std::string& fileSystem() const { return file_system_; }

 private:
  struct Ring {
    std::vector<LiveSample> slots;
    size_t next = 0, size = 0;
    double newest_s = 0.0;
  };
  const size_t max_per_system_;
  const std::string file_system_;
  mutable std::mutex mutex_;
  std::unordered_map<std::string, Ring> rings_;
  std::unordered_map<std::string, std::vector<std::pair<std::string, Transform>>> mounts_;
  std::FILE* file_ = nullptr;
  std::string line_;  ///< the file's line being written (capacity kept)
  uint64_t dropped_ = 0;
};

}  // namespace ccr::server
