// The web view's copy of what the DDS bridge publishes (docs/live.md). The
// bridge calls it on its own threads (BridgeListener): each call copies the
// sample's numbers into a fresh record and swaps it in under a mutex held
// only for that swap, so the bridge's worker never waits for the web side.
// The web thread takes the newest records (newest wins) at its own rate and
// turns them into one "live" JSON frame for every page.
#pragma once

#include <array>
#include <cstdint>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "dds/dds_bridge.hpp"

namespace ccr::server::web {

struct LiveShape {
  uint64_t sequence = 0;
  int64_t system_version = 0;  ///< the registered version solved (SystemInfo.version)
  bool converged = false, warm_started = false, branch_ambiguous = false;
  int termination = 0, iterations = 0;
  double solve_time_us = 0, residual_position_mm = 0, elastic_energy_nmm = 0;
  int64_t actuation_timestamp_ns = 0, published_ns = 0;
  struct Robot {
    std::string name;
    std::array<double, 3> input{};  ///< insertion_mm, rotation_rad, curvature_per_mm
    uint64_t input_sequence = 0;
    std::array<double, 3> tip_position_mm{};
    std::array<double, 4> tip_orientation_wxyz{};
    std::vector<double> s_mm;
    std::vector<std::array<double, 3>> points_mm;
  };
  std::vector<Robot> robots;
  struct Object {
    std::string name;
    std::array<double, 3> position_mm{};
    std::array<double, 4> orientation_wxyz{};
  };
  std::vector<Object> objects;  ///< the solved poses of the system's objects
};

struct LiveStatus {
  int state = 0;  ///< ccr_BridgeState: 0 NO_INPUT, 1 RUNNING, 2 STALE
  uint64_t received = 0, rejected = 0, solved = 0, published = 0, not_converged = 0, errors_published = 0;
  int64_t timestamp_ns = 0;
  std::string last_problem;
};

struct LiveTracker {
  std::array<double, 3> position_mm{};
  std::array<double, 4> orientation_wxyz{};
  int64_t timestamp_ns = 0;
  uint64_t count = 0;  ///< samples of this sensor so far
};

struct LiveError {
  std::string robot;
  double position_error_mm = 0, orientation_error_deg = 0;
  std::array<double, 3> model_position_mm{}, tracker_position_mm{};
  int64_t tracker_timestamp_ns = 0;
  int64_t system_version = 0;  ///< the registered version the tracker was compared with
  uint64_t count = 0;          ///< comparisons of this sensor so far
};

class LiveState : public BridgeListener {
 public:
  void solvedShape(const ccr_SolvedShape& shape, const Solution& solution, int64_t system_version) override;
  void modelError(const ccr_ModelError& error, int64_t system_version) override;
  void bridgeStatus(const ccr_BridgeStatus& status) override;
  void trackerPose(const std::string& system_id, const std::string& sensor_id, const Vec3& position_mm,
                   const Quat& orientation, int64_t timestamp_ns) override;

  /// Bumped by every call above: the web thread sends a frame only when it moved.
  uint64_t version() const;
  /// The "live" frame of everything newest (web thread; copies pointers under the lock, formats outside it).
  std::string frame(uint64_t frame_sequence) const;

 private:
  struct System {
    std::shared_ptr<const LiveShape> shape;
    std::shared_ptr<const LiveStatus> status;
    std::map<std::string, std::shared_ptr<const LiveTracker>> trackers;
    std::map<std::string, std::shared_ptr<const LiveError>> errors;
  };
  System& systemLocked(const std::string& id);

  mutable std::mutex mutex_;
  uint64_t version_ = 0;
  std::map<std::string, System> systems_;
};

}  // namespace ccr::server::web
