#include "rpc/metrics.hpp"

#include <prometheus/client_metric.h>
#include <prometheus/collectable.h>
#include <prometheus/metric_family.h>

#include <stdexcept>

namespace ccr::server {
namespace {

/// The warm-start cache's own counters, read when Prometheus scrapes: the
/// hot path counts nothing twice.
class CacheCollector : public prometheus::Collectable {
 public:
  explicit CacheCollector(const WarmCache* cache) : cache_(cache) {}

  std::vector<prometheus::MetricFamily> Collect() const override {
    const WarmCacheStats s = cache_ ? cache_->stats() : WarmCacheStats{};
    std::vector<prometheus::MetricFamily> families;
    auto add = [&](const char* name, const char* help, prometheus::MetricType type, double value) {
      prometheus::MetricFamily family;
      family.name = name;
      family.help = help;
      family.type = type;
      prometheus::ClientMetric metric;
      if (type == prometheus::MetricType::Counter)
        metric.counter.value = value;
      else
        metric.gauge.value = value;
      family.metric.push_back(metric);
      families.push_back(std::move(family));
    };
    using prometheus::MetricType;
    add("ccrd_cache_hits_total",
        "Lookups that found a seed: the cold answer at the very actuation (Solve, Jacobian, IK), "
        "or a solution within reach (SolveStream)",
        MetricType::Counter, static_cast<double>(s.hits));
    add("ccrd_cache_misses_total", "Lookups that found none", MetricType::Counter,
        static_cast<double>(s.misses));
    add("ccrd_cache_stores_total", "Converged solutions stored", MetricType::Counter,
        static_cast<double>(s.stores));
    add("ccrd_cache_evictions_total", "Entries dropped for the entry or byte bound (LRU)",
        MetricType::Counter, static_cast<double>(s.evictions));
    add("ccrd_cache_entries", "Entries in the warm-start cache", MetricType::Gauge,
        static_cast<double>(s.entries));
    add("ccrd_cache_bytes", "Bytes of warm-start cache entries", MetricType::Gauge,
        static_cast<double>(s.bytes));
    return families;
  }

 private:
  const WarmCache* cache_;
};

}  // namespace

const char* rpcName(Rpc rpc) {
  switch (rpc) {
    case Rpc::kSolve:
      return "Solve";
    case Rpc::kSolveStream:
      return "SolveStream";
    case Rpc::kJacobian:
      return "Jacobian";
    case Rpc::kInverseKinematics:
      return "InverseKinematics";
    case Rpc::kWorkspace:
      return "Workspace";
    case Rpc::kDexterity:
      return "Dexterity";
    case Rpc::kRegisterSystem:
      return "RegisterSystem";
    case Rpc::kListSystems:
      return "ListSystems";
    case Rpc::kCalibrate:
      return "Calibrate";
  }
  return "Unknown";
}

Metrics::Metrics(const std::string& listen, const WarmCache* cache)
    : registry_(std::make_shared<prometheus::Registry>()),
      cache_collector_(std::make_shared<CacheCollector>(cache)) {
  requests_ = &prometheus::BuildCounter()
                   .Name("ccrd_requests_total")
                   .Help("Requests finished, per RPC and gRPC status code (stream messages count one each)")
                   .Register(*registry_);
  durations_ = &prometheus::BuildHistogram()
                    .Name("ccrd_request_duration_seconds")
                    .Help("Time from admission to finish, per RPC and gRPC status code")
                    .Register(*registry_);
  auto& rejected = prometheus::BuildCounter()
                       .Name("ccrd_rejected_total")
                       .Help("Requests refused at admission (in-flight limit): RESOURCE_EXHAUSTED")
                       .Register(*registry_);
  for (int r = 0; r < kRpcCount; ++r)
    per_rpc_[r].rejected = &rejected.Add({{"rpc", rpcName(static_cast<Rpc>(r))}});
  in_flight_ = &prometheus::BuildGauge()
                    .Name("ccrd_in_flight")
                    .Help("Requests admitted and not finished")
                    .Register(*registry_)
                    .Add({});
  auto& iterations = prometheus::BuildHistogram()
                         .Name("ccrd_solve_iterations")
                         .Help("Levenberg-Marquardt iterations per solve, by how it started")
                         .Register(*registry_);
  const prometheus::Histogram::BucketBoundaries iteration_buckets{1, 2, 3, 5, 8, 13, 21, 34, 55, 89, 144};
  iterations_warm_ = &iterations.Add({{"start", "warm"}}, iteration_buckets);
  iterations_cold_ = &iterations.Add({{"start", "cold"}}, iteration_buckets);
  iterations_went_cold_ = &iterations.Add({{"start", "fallback"}}, iteration_buckets);

  if (!listen.empty()) {
    try {
      exposer_ = std::make_unique<prometheus::Exposer>(listen, 2);
    } catch (const std::exception& e) {
      throw std::runtime_error("--metrics-listen " + listen + ": cannot serve metrics there (" + e.what() +
                               ")");
    }
    exposer_->RegisterCollectable(registry_);
    exposer_->RegisterCollectable(cache_collector_);
    const std::vector<int> ports = exposer_->GetListeningPorts();
    port_ = ports.empty() ? 0 : ports.front();
  }
}

Metrics::~Metrics() = default;

void Metrics::request(Rpc rpc, int code, double seconds) {
  if (code < 0 || code >= kCodes) code = 2;  // UNKNOWN
  PerRpc& per = per_rpc_[static_cast<int>(rpc)];
  prometheus::Counter* count = per.count[code].load(std::memory_order_acquire);
  prometheus::Histogram* duration = per.duration[code].load(std::memory_order_acquire);
  if (!count || !duration) {
    std::lock_guard lock(create_mutex_);
    count = per.count[code].load(std::memory_order_relaxed);
    duration = per.duration[code].load(std::memory_order_relaxed);
    if (!count || !duration) {
      static const char* const kCodeNames[kCodes] = {
          "OK",        "CANCELLED",      "UNKNOWN",           "INVALID_ARGUMENT",   "DEADLINE_EXCEEDED",
          "NOT_FOUND", "ALREADY_EXISTS", "PERMISSION_DENIED", "RESOURCE_EXHAUSTED", "FAILED_PRECONDITION",
          "ABORTED",   "OUT_OF_RANGE",   "UNIMPLEMENTED",     "INTERNAL",           "UNAVAILABLE",
          "DATA_LOSS", "UNAUTHENTICATED"};
      const prometheus::Labels labels{{"rpc", rpcName(rpc)}, {"code", kCodeNames[code]}};
      count = &requests_->Add(labels);
      // 10 us .. 10 s: a cached solve is tens of microseconds, a workspace seconds.
      duration = &durations_->Add(labels, prometheus::Histogram::BucketBoundaries{
                                              1e-5, 2.5e-5, 5e-5, 1e-4, 2.5e-4, 5e-4, 1e-3, 2.5e-3, 5e-3,
                                              1e-2, 2.5e-2, 5e-2, 0.1, 0.25, 0.5, 1, 2.5, 10});
      per.count[code].store(count, std::memory_order_release);
      per.duration[code].store(duration, std::memory_order_release);
    }
  }
  count->Increment();
  duration->Observe(seconds);
}

void Metrics::rejected(Rpc rpc) { per_rpc_[static_cast<int>(rpc)].rejected->Increment(); }

void Metrics::solveIterations(const char* start, int iterations) {
  prometheus::Histogram* h = start[0] == 'w'   ? iterations_warm_
                             : start[0] == 'c' ? iterations_cold_
                                               : iterations_went_cold_;
  h->Observe(iterations);
}

}  // namespace ccr::server
