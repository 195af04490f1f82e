// Calibrate: a fit of a registered system to the samples the DDS bridge
// matched live (engine/live_recordings.hpp), on the worker pool; progress
// messages, then the result. `apply` registers the calibrated case under
// the same id with the next version (SystemRegistry::replaceSystem), which
// the bridge takes up; a fit that fails registers nothing.
#include <google/protobuf/util/json_util.h>

#include <cmath>

#include "ccr/calibration.hpp"
#include "ccr/case_io.hpp"
#include "ccr/recording.hpp"
#include "ccr/tracker.hpp"
#include "rpc/service_calls.hpp"

namespace ccr::server {

grpc::ServerWriteReactor<grpc::ByteBuffer>* ModelServiceImpl::Calibrate(grpc::CallbackServerContext* context,
                                                                        const grpc::ByteBuffer* request) {
  using Call = ProgressStreamCall<v1::CalibrateRequest, v1::CalibrateProgress>;
  auto* call = new Call(*this, context, Rpc::kCalibrate, [](Call& c) {
    return c.service().calibrateFor(
        c.context(), c.request(), c.finalMessage().mutable_result(),
        [&c](long long iteration, double rms_mm) {
          c.offer([&](v1::CalibrateProgress& progress) {
            progress.set_iteration(iteration);
            progress.set_rms_position_mm(rms_mm);
          });
        },
        c.cancelFlag(), steadyDeadline(c.context()));
  });
  call->start(*request);
  return call;
}

namespace {

/// The kept live samples in the recording form the fit takes.
Recording recordingOf(const std::vector<LiveSample>& samples) {
  Recording out;
  out.samples.reserve(samples.size());
  for (const LiveSample& live : samples) {
    RecordingSample sample;
    sample.time_s = live.time_s;
    sample.actuation = live.actuation;
    TrackedPose pose;
    pose.robot = live.robot;
    pose.position_mm = live.position_mm;
    if (live.has_orientation) pose.orientation_wxyz = live.orientation;
    sample.tracked.push_back(pose);
    out.samples.push_back(std::move(sample));
  }
  return out;
}

}  // namespace

grpc::Status ModelServiceImpl::calibrateFor(const grpc::ServerContextBase& context,
                                            const v1::CalibrateRequest& request, v1::CalibrateResult* result,
                                            const std::function<void(long long, double)>& report,
                                            const std::atomic<bool>* cancel,
                                            std::chrono::steady_clock::time_point deadline) {
  auto bad = [](const std::string& message) {
    return grpc::Status(grpc::StatusCode::INVALID_ARGUMENT, message);
  };
  if (request.system_id().empty()) return bad("system_id: must not be empty");
  if (request.fit_size() == 0) return bad("fit: give at least one parameter");
  for (int i = 0; i < request.fit_size(); ++i)
    if (request.fit(i).empty()) return bad("fit[" + std::to_string(i) + "]: must not be empty");
  if (request.has_holdout() && !(request.holdout() > 0.0 && request.holdout() < 1.0))
    return bad("holdout: " + std::to_string(request.holdout()) + " is not in (0, 1)");
  for (int i = 0; i < request.priors_size(); ++i) {
    const v1::CalibrationPrior& prior = request.priors(i);
    if (prior.parameter().empty())
      return bad("priors[" + std::to_string(i) + "].parameter: must not be empty");
    if (!(prior.sigma() > 0.0) || !std::isfinite(prior.sigma()))
      return bad("priors[" + std::to_string(i) + "].sigma: must be a finite number > 0");
  }
  if (request.max_samples() < 0) return bad("max_samples: must be >= 0");
  // Applying registers a description: the register allow-list holds for it.
  if (request.apply() && !register_clients_.empty() && !certificateNamed(context, register_clients_))
    return grpc::Status(grpc::StatusCode::PERMISSION_DENIED,
                        "apply: the client certificate (" + clientIdentity(context) +
                            ") is not on ccrd's register allow-list (register_clients); a fit without "
                            "apply is open to it");
  const std::shared_ptr<const SystemEntry> entry = registry_.find(request.system_id());
  if (!entry)
    return grpc::Status(grpc::StatusCode::NOT_FOUND,
                        "system_id: \"" + request.system_id() + "\" is not registered");
  if (recordings_ == nullptr)
    return grpc::Status(grpc::StatusCode::FAILED_PRECONDITION,
                        "no DDS bridge (ccrd --dds): there are no live samples to fit");
  const std::vector<LiveSample> kept =
      recordings_->snapshot(request.system_id(), static_cast<size_t>(request.max_samples()));
  if (kept.empty())
    return grpc::Status(grpc::StatusCode::FAILED_PRECONDITION,
                        "system_id: no matched samples of \"" + request.system_id() +
                            "\" yet (the bridge needs its drivers and a configured tracker sensor)");
  const Recording recording = recordingOf(kept);
  // The fit starts from the model the bridge compares with: where the case
  // states no mount, the sensor sits where the dds config puts it (and the
  // calibrated case then states it).
  CaseSpec nominal = entry->spec;
  for (const auto& [robot, on_tip] : recordings_->configMounts(request.system_id()))
    if (!nominal.tracker.sensorOf(robot)) nominal.tracker.sensors.push_back({robot, poseSpec(on_tip)});
  result->set_samples(static_cast<int64_t>(recording.samples.size()));

  CalibrationOptions options;
  options.fit.assign(request.fit().begin(), request.fit().end());
  if (request.has_holdout()) options.holdout = request.holdout();
  for (const v1::CalibrationPrior& prior : request.priors())
    options.priors.emplace_back(prior.parameter(), prior.sigma());
  // Every step reports; a client gone or a deadline passed stops the fit.
  const CalibrationReport fit = calibrate(
      nominal, recording, options,
      [&](const CalibrationProgress& p) {
        if (const grpc::Status stop = checkStop(cancel, deadline); !stop.ok()) throw Stopped{stop};
        report(p.iteration, p.rms_position_mm);
      },
      cancel);
  if (fit.cancelled) return stoppedStatus(deadline);
  if (!fit.ok) return grpc::Status(grpc::StatusCode::FAILED_PRECONDITION, "the fit failed: " + fit.failure);
  result->set_report_json(calibrationReportToJson(fit, false));
  *result->mutable_calibrated() = caseToProto(fit.calibrated);

  std::shared_ptr<const SystemEntry> now = entry;
  if (request.apply()) {
    if (const grpc::Status stop = checkStop(cancel, deadline); !stop.ok()) return stop;
    SystemRegistry::Outcome outcome;
    now = registry_.replaceSystem(request.system_id(), fit.calibrated, &outcome);
    if (!now) {
      if (outcome == SystemRegistry::Outcome::kBadId)
        return grpc::Status(grpc::StatusCode::NOT_FOUND,
                            "system_id: \"" + request.system_id() + "\" was removed during the fit");
      return grpc::Status(grpc::StatusCode::RESOURCE_EXHAUSTED,
                          "apply: the calibrated description passes ccrd's byte limits (--max-system-bytes, "
                          "--max-registered-bytes); nothing was registered");
    }
    result->set_applied(true);
  }
  result->set_version(now->version);
  result->set_system_hash(now->hash);
  return grpc::Status::OK;
}

}  // namespace ccr::server
