// The pieces every handler of ModelServiceImpl shares (service.cpp,
// service_analysis.cpp): the unary reactor, status mapping, small writers.
// Internal to server/.
#pragma once

#include <atomic>
#include <boost/asio/post.hpp>
#include <chrono>
#include <functional>
#include <memory>
#include <mutex>
#include <string>
#include <type_traits>
#include <utility>

#include "ccr/case.hpp"
#include "rpc/service.hpp"

namespace ccr::server {

/// Thrown from a long analysis' progress callback once the client went or
/// the deadline passed: unwinds the library call, carries the status.
struct Stopped {
  grpc::Status status;
};

using Clock = std::chrono::steady_clock;

/// A stop this close before the deadline is the deadline's. When a client's
/// deadline passes, its gRPC cancels the call, and that cancel can reach us
/// a little before our copy of the deadline (its grpc-timeout counted from
/// the request's arrival, rounded up in the header, moved between clocks);
/// a solver that polls right then sees a "cancel" that is the deadline. The
/// margin is far above that rounding and far below any deadline a client
/// sets (tens of ms and up), so an expired deadline is counted as one.
constexpr Clock::duration kDeadlineSkew = std::chrono::milliseconds(2);

/// A solve the library stopped: the deadline passed or the client went.
inline grpc::Status stoppedStatus(Clock::time_point deadline) {
  if (Clock::now() + kDeadlineSkew >= deadline)
    return grpc::Status(grpc::StatusCode::DEADLINE_EXCEEDED, "deadline exceeded; the solve was stopped");
  return grpc::Status(grpc::StatusCode::CANCELLED, "cancelled by the client; the solve was stopped");
}

/// Runs a handler's work and maps the library's exceptions to statuses.
template <typename Work>
grpc::Status guarded(Work&& work) {
  try {
    return work();
  } catch (const Stopped& stopped) {
    return stopped.status;
  } catch (const InvalidInput& e) {
    return grpc::Status(grpc::StatusCode::INVALID_ARGUMENT, e.what());
  } catch (const SystemNotFound& e) {
    return grpc::Status(grpc::StatusCode::NOT_FOUND, e.what());
  } catch (const std::exception& e) {
    return grpc::Status(grpc::StatusCode::INTERNAL, std::string("internal error: ") + e.what());
  }
}

inline void fillWarmStart(const SolveRun& run, const SystemEntry& system, v1::WarmStart* out) {
  out->set_warm_started(run.warm_started);
  out->set_distance(run.seed_distance);
  out->set_cold_fallback(run.went_cold);
  out->set_system_hash(system.hash);
  out->set_mode(solveModeName(run.mode));
}

inline void recordIterations(Metrics& metrics, const SolveRun& run) {
  metrics.solveIterations(run.warm_started ? "warm"
                          : run.went_cold  ? "fallback"
                                           : "cold",
                          run.summary.iterations);
}

inline void writeActuation(const Actuation& a, v1::Actuation* out) {
  out->set_insertion_mm(a.insertion_mm);
  out->set_rotation_rad(a.rotation_rad);
  out->set_curvature_per_mm(a.curvature_per_mm);
}

/// The status of a request a stop ended, or OK while it may go on.
inline grpc::Status checkStop(const std::atomic<bool>* cancel, Clock::time_point deadline) {
  if ((cancel && cancel->load(std::memory_order_relaxed)) || Clock::now() >= deadline)
    return stoppedStatus(deadline);
  return grpc::Status::OK;
}

/// The problem (a Case) a request carries, or null (RegisterSystem, ListSystems).
template <typename Request, typename = void>
struct HasProblem : std::false_type {};
template <typename Request>
struct HasProblem<Request, std::void_t<decltype(std::declval<const Request&>().problem())>> : std::true_type {
};
template <typename Request>
const v1::Case* problemOf(const Request& request) {
  if constexpr (std::is_same_v<Request, v1::Case>)
    return &request;
  else if constexpr (HasProblem<Request>::value)
    return &request.problem();
  else
    return nullptr;
}

/// One unary call: owns its parsed request and its response message,
/// serialises the response into gRPC's buffer when it finishes, records its
/// metrics and releases its admission.
class ModelServiceImpl::UnaryCall final : public grpc::ServerUnaryReactor {
 public:
  UnaryCall(ModelServiceImpl& service, Rpc rpc, std::unique_ptr<google::protobuf::Message> request,
            std::unique_ptr<google::protobuf::Message> response, grpc::ByteBuffer* response_bytes)
      : service_(service),
        rpc_(rpc),
        start_(Clock::now()),
        request_(std::move(request)),
        response_(std::move(response)),
        response_bytes_(response_bytes) {
    service_.callOpened();
  }

  void OnCancel() override { cancelled_.store(true, std::memory_order_relaxed); }
  void OnDone() override {
    service_.finished(rpc_, code_, start_);
    service_.callDone();
    delete this;
  }

  /// The work is done, so its admission ends here. OnDone comes only once
  /// gRPC has sent the response and cleaned up, which on a busy machine lags
  /// behind: counted until then, a closed-loop client of 32 lanes was refused
  /// RESOURCE_EXHAUSTED by a limit of 256 (deploy/load-test.sh, warm-full-case).
  void finish(grpc::Status status) {
    if (status.ok()) status = serializeResponse(*response_, response_bytes_);
    code_ = status.error_code();
    if (admitted_) {
      admitted_ = false;
      service_.release();
    }
    Finish(status);
  }
  const std::atomic<bool>* cancelFlag() const { return &cancelled_; }
  bool admitted_ = false;

 private:
  ModelServiceImpl& service_;
  Rpc rpc_;
  Clock::time_point start_;
  grpc::StatusCode code_ = grpc::StatusCode::OK;
  std::atomic<bool> cancelled_{false};
  std::unique_ptr<google::protobuf::Message> request_, response_;
  grpc::ByteBuffer* response_bytes_;
};

/// A server stream of progress messages, then the final message with the
/// status (Workspace, Calibrate). The work runs on the pool and offers
/// progress from there; one write is in flight at a time and reports that
/// come while one is are dropped (the client sees the latest it can keep up
/// with). A failed write means the client is gone: the work is cancelled.
template <typename Request, typename Message>
class ModelServiceImpl::ProgressStreamCall final : public grpc::ServerWriteReactor<grpc::ByteBuffer> {
 public:
  /// On the pool: fills finalMessage() and returns the call's status (exceptions
  /// are mapped by guarded()).
  using Work = std::function<grpc::Status(ProgressStreamCall& call)>;

  ProgressStreamCall(ModelServiceImpl& service, grpc::CallbackServerContext* context, Rpc rpc, Work work)
      : service_(service), context_(context), rpc_(rpc), work_(std::move(work)), start_(Clock::now()) {
    service_.callOpened();
  }

  /// Parses and admits the request, then posts the work.
  void start(const grpc::ByteBuffer& request_bytes) {
    if (const grpc::Status parsed = parseRequest(request_bytes, &request_); !parsed.ok()) {
      code_ = parsed.error_code();
      Finish(parsed);
      return;
    }
    grpc::Status refusal;
    if (!service_.admit(rpc_, &refusal)) {
      code_ = refusal.error_code();
      Finish(refusal);
      return;
    }
    admitted_ = true;
    boost::asio::post(service_.pool(), [this] { finishWith(guarded([&] { return work_(*this); })); });
  }

  ModelServiceImpl& service() { return service_; }
  grpc::CallbackServerContext& context() { return *context_; }
  const Request& request() const { return request_; }
  /// The last message; the work's alone until it returns.
  Message& finalMessage() { return final_; }
  const std::atomic<bool>* cancelFlag() const { return &cancelled_; }

  /// From the work: a progress message, written unless one is in flight or
  /// the call is finishing. `fill(Message&)` sets its fields.
  template <typename Fill>
  void offer(Fill&& fill) {
    {
      std::lock_guard lock(mutex_);
      if (writing_ || finish_pending_) return;
      writing_ = true;
      fill(progress_);
      if (!serializeResponse(progress_, &progress_bytes_).ok()) {
        writing_ = false;  // a report less; the result still comes
        return;
      }
    }
    StartWrite(&progress_bytes_);
  }

  void OnWriteDone(bool ok) override {
    bool finish_now = false;
    {
      std::lock_guard lock(mutex_);
      writing_ = false;
      if (!ok) cancelled_.store(true);  // the client is gone: stop the work
      finish_now = finish_pending_ && !finished_;
      if (finish_now) finished_ = true;
    }
    if (finish_now) doFinish();
  }
  void OnCancel() override { cancelled_.store(true, std::memory_order_relaxed); }
  void OnDone() override {
    if (admitted_) service_.release();  // refused or never finished (see doFinish)
    service_.finished(rpc_, code_, start_);
    service_.callDone();
    delete this;
  }

 private:
  void finishWith(const grpc::Status& status) {
    bool finish_now = false;
    {
      std::lock_guard lock(mutex_);
      status_ = status;
      finish_pending_ = true;
      finish_now = !writing_ && !finished_;
      if (finish_now) finished_ = true;
    }
    if (finish_now) doFinish();
  }

  void doFinish() {
    code_ = status_.error_code();
    // The work is over: its admission ends now, not when OnDone comes (as
    // for unary calls, UnaryCall::finish).
    if (admitted_) {
      admitted_ = false;
      service_.release();
    }
    if (status_.ok()) {
      status_ = serializeResponse(final_, &final_bytes_);
      code_ = status_.error_code();
    }
    if (status_.ok()) {
      StartWriteAndFinish(&final_bytes_, grpc::WriteOptions(), grpc::Status::OK);
    } else {
      Finish(status_);
    }
  }

  ModelServiceImpl& service_;
  grpc::CallbackServerContext* context_;
  Rpc rpc_;
  Work work_;
  Request request_;
  Clock::time_point start_;
  bool admitted_ = false;
  grpc::StatusCode code_ = grpc::StatusCode::OK;
  std::atomic<bool> cancelled_{false};
  std::mutex mutex_;
  bool writing_ = false, finish_pending_ = false, finished_ = false;
  grpc::Status status_;
  Message progress_;
  Message final_;
  grpc::ByteBuffer progress_bytes_, final_bytes_;
};

template <typename Request, typename Response, typename Quick, typename Work>
grpc::ServerUnaryReactor* ModelServiceImpl::unary(grpc::CallbackServerContext* context, Rpc rpc, bool on_pool,
                                                  const grpc::ByteBuffer* request_bytes,
                                                  grpc::ByteBuffer* response_bytes, Quick quick, Work work) {
  auto request = std::make_unique<Request>();
  auto response = std::make_unique<Response>();
  const Request* req = request.get();
  Response* resp = response.get();
  const grpc::Status parsed = parseRequest(*request_bytes, request.get());
  auto* call = new UnaryCall(*this, rpc, std::move(request), std::move(response), response_bytes);
  if (!parsed.ok()) {
    call->finish(parsed);
    return call;
  }
  grpc::Status refusal;
  if (!admit(rpc, &refusal)) {
    call->finish(refusal);
    return call;
  }
  call->admitted_ = true;
  std::optional<grpc::Status> quick_answer;
  const grpc::Status quick_status = guarded([&] {
    // A by-id request may carry its system's registration (sent again after
    // NOT_FOUND): registered here first, so that any replica answers it.
    if (const v1::Case* problem = problemOf(*req); problem && problem->has_registration())
      if (grpc::Status registered = ensureRegistered(*problem, *context); !registered.ok()) return registered;
    quick_answer = quick(*req, resp, call->cancelFlag(), steadyDeadline(*context));
    return quick_answer ? *quick_answer : grpc::Status::OK;
  });
  if (!quick_status.ok() || quick_answer) {
    call->finish(quick_status);
    return call;
  }
  auto task = [call, context, req, resp, work = std::move(work)]() mutable {
    call->finish(guarded([&] { return work(*req, resp, call->cancelFlag(), steadyDeadline(*context)); }));
  };
  if (on_pool) {
    boost::asio::post(pool_, std::move(task));
  } else {
    task();
  }
  return call;
}

}  // namespace ccr::server
