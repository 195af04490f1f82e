// ccrd's Prometheus metrics (prometheus-cpp), served over HTTP at
// http://<metrics_listen>/metrics:
//   ccrd_requests_total{rpc, code}             counter
//   ccrd_request_duration_seconds{rpc, code}   histogram (admission to finish)
//   ccrd_rejected_total{rpc}                   counter, RESOURCE_EXHAUSTED by admission
//   ccrd_in_flight                             gauge, admitted and not finished
//   ccrd_solve_iterations{start}               histogram, LM iterations per solve (start: warm|cold|fallback)
//   ccrd_cache_{hits,misses,stores,evictions}_total, ccrd_cache_{entries,bytes}   read at scrape time
#pragma once

#include <prometheus/counter.h>
#include <prometheus/exposer.h>
#include <prometheus/gauge.h>
#include <prometheus/histogram.h>
#include <prometheus/registry.h>

#include <array>
#include <atomic>
#include <memory>
#include <mutex>
#include <string>

#include "cache/warm_cache.hpp"

namespace ccr::server {

enum class Rpc {
  kSolve,
  kSolveStream,
  kJacobian,
  kInverseKinematics,
  kWorkspace,
  kDexterity,
  kRegisterSystem,
  kListSystems,
  kCalibrate,
};
inline constexpr int kRpcCount = 9;
const char* rpcName(Rpc rpc);

class Metrics {
 public:
  /// listen empty: metrics are counted but not served. Throws
  /// std::runtime_error if the address cannot be bound.
  Metrics(const std::string& listen, const WarmCache* cache);
  ~Metrics();

  /// The bound HTTP port (0 when not served).
  int port() const { return port_; }

  /// code: a grpc::StatusCode value.
  void request(Rpc rpc, int code, double seconds);
  void rejected(Rpc rpc);
  void inFlight(int delta) { in_flight_->Increment(delta); }
  /// start: "warm", "cold" or "fallback" (a warm solve failed and the cold
  /// one answered; the label's value is what dashboards already select on).
  void solveIterations(const char* start, int iterations);

 private:
  static constexpr int kCodes = 17;  // grpc::StatusCode 0..16
  struct PerRpc {
    std::array<std::atomic<prometheus::Counter*>, kCodes> count{};
    std::array<std::atomic<prometheus::Histogram*>, kCodes> duration{};
    prometheus::Counter* rejected = nullptr;
  };

  std::shared_ptr<prometheus::Registry> registry_;
  std::shared_ptr<prometheus::Collectable> cache_collector_;
  std::unique_ptr<prometheus::Exposer> exposer_;
  int port_ = 0;
  prometheus::Family<prometheus::Counter>* requests_ = nullptr;
  prometheus::Family<prometheus::Histogram>* durations_ = nullptr;
  prometheus::Gauge* in_flight_ = nullptr;
  prometheus::Histogram* iterations_warm_ = nullptr;
  prometheus::Histogram* iterations_cold_ = nullptr;
  prometheus::Histogram* iterations_went_cold_ = nullptr;
  std::array<PerRpc, kRpcCount> per_rpc_;
  std::mutex create_mutex_;  ///< only when a (rpc, code) series is first seen
};

}  // namespace ccr::server
