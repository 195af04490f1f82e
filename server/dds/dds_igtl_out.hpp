// Live shapes to 3D Slicer (SlicerIGT's OpenIGTLinkIF, or any OpenIGTLink
// server): `ccrd --igtl-out HOST:PORT`. Per system and shape:
//   POLYDATA  "<system>/<robot>"   the centreline (mm, float32) as one polyline,
//                                  the point attribute "diameter_mm" (scalar)
//   TRANSFORM "<system>/<robot>"   the tip pose (mm)
//   TRANSFORM "<system>/<object>"  each object's pose
// stamped with the actuation's time. One IgtlShapeSender per address, its
// own thread: offer() copies the newest shape into a slot (newest wins) and
// returns; the thread sends at most rate_hz shapes a second per system. A
// receiver that stops reading blocks only that thread: after
// kSendTimeoutMs without progress the connection is dropped and made anew.
#pragma once

#include <atomic>
#include <condition_variable>
#include <functional>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "ccr/solver.hpp"
#include "ccr/system.hpp"

namespace ccr::server {

/// One system's shape as OpenIGTLink carries it.
struct IgtlShape {
  int64_t stamp_ns = 0;
  std::vector<std::vector<Vec3>> points_mm;      ///< per robot, base to tip
  std::vector<std::vector<float>> diameters_mm;  ///< per robot and point
  std::vector<PoseResult> tips;                  ///< per robot
  std::vector<PoseResult> objects;               ///< per object
};

/// OpenIGTLink's device names are at most 20 characters (the v1/v2 header).
constexpr size_t kIgtlDeviceNameMax = 20;

/// The device names of a system: per robot "<system>/<robot>", per object
/// "<system>/<object>"; empty when every one fits, else why not.
std::string igtlNameProblem(const std::string& system_id, const System& system);

/// Fills `out` from a solution (reusing its buffers): each point's diameter
/// is its segment's outer_diameter_mm (default_diameter_mm where none).
void fillIgtlShape(const System& system, const Solution& solution, int64_t stamp_ns,
                   double default_diameter_mm, IgtlShape& out);

class IgtlShapeSender {
 public:
  using Log = std::function<void(const std::string&)>;
  static constexpr int kSendTimeoutMs = 1000;

  /// `systems`: (id, system) of every system it may be offered, in index
  /// order; they must outlive the sender. Starts connecting at once.
  IgtlShapeSender(std::string host, int port, double rate_hz,
                  std::vector<std::pair<std::string, const System*>> systems, Log log, int retry_ms = 250);
  ~IgtlShapeSender();
  IgtlShapeSender(const IgtlShapeSender&) = delete;
  IgtlShapeSender& operator=(const IgtlShapeSender&) = delete;

  /// The bridge's worker: system `index`'s newest shape (copied; a shape
  /// not yet sent is replaced). Never waits for the network.
  void offer(int index, const IgtlShape& shape);

  /// Shapes sent, and shapes replaced before they were sent (for the tests and the log).
  uint64_t sent() const { return sent_.load(); }
  uint64_t replaced() const { return replaced_.load(); }

 private:
  void run();

  std::string host_;
  int port_;
  int64_t period_ns_;
  std::vector<std::pair<std::string, const System*>> systems_;
  Log log_;
  int retry_ms_;

  std::mutex mutex_;
  std::condition_variable wake_;
  bool stop_ = false;
  std::vector<IgtlShape> slots_;  ///< guarded by mutex_
  std::vector<char> pending_;     ///< guarded by mutex_
  std::atomic<uint64_t> sent_{0}, replaced_{0};
  std::thread thread_;
};

}  // namespace ccr::server
