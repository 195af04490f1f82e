// Trackers over OpenIGTLink (docs/live.md): many labs run PlusServer
// beside the tracker, streaming TRANSFORM messages. IgtlTrackerClient
// connects to such a server (Debian's libopenigtlink-dev 1.11), hands every
// TRANSFORM to a sink as a tracker pose, and reconnects when the server goes
// away. Its own thread; the sink runs on it.
#pragma once

#include <atomic>
#include <functional>
#include <string>
#include <thread>

#include "ccr/math.hpp"

namespace ccr::server {

class IgtlTrackerClient {
 public:
  /// device name, position (mm: OpenIGTLink's convention), orientation,
  /// the message's time stamp (ns of CLOCK_REALTIME).
  using Sink = std::function<void(const std::string& device, const Vec3& position_mm, const Quat& orientation,
                                  int64_t timestamp_ns)>;
  using Log = std::function<void(const std::string&)>;

  /// Starts connecting to host:port (again every `retry_ms` while it cannot).
  IgtlTrackerClient(std::string host, int port, Sink sink, Log log, int retry_ms = 250);
  ~IgtlTrackerClient();
  IgtlTrackerClient(const IgtlTrackerClient&) = delete;
  IgtlTrackerClient& operator=(const IgtlTrackerClient&) = delete;

 private:
  void run();

  std::string host_;
  int port_;
  Sink sink_;
  Log log_;
  int retry_ms_;
  std::atomic<bool> stop_{false};
  std::thread thread_;
};

}  // namespace ccr::server
