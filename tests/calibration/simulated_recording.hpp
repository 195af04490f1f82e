// A recording made by the model itself from a "true" case: the case's
// sensors seen by a tracker registered as the true case says, with the
// noise of a real tracker, along sweeps like the paper's workspace-boundary
// paths. What a calibration fitted from the nominal case must recover.
#pragma once

#include <cmath>
#include <random>
#include <stdexcept>
#include <vector>

#include "ccr/case.hpp"
#include "ccr/recording.hpp"
#include "ccr/solver.hpp"
#include "ccr/system.hpp"
#include "ccr/tracker.hpp"

namespace ccr::test {

struct TrackerNoise {
  double position_rms_mm = 0.0;      ///< RMS of the position error's length
  double orientation_rms_rad = 0.0;  ///< RMS of the orientation error's angle
};

/// Actuations along `sweeps` closed paths about the case's actuation: each
/// path moves the first robot's knob, rotation and insertion together (and,
/// with `move_knob` false, leaves every knob at the case's value); the
/// others' inputs follow at a smaller amplitude.
inline std::vector<std::vector<Actuation>> sweepActuations(const CaseSpec& spec, int samples, int sweeps,
                                                           bool move_knob = true) {
  std::vector<std::vector<Actuation>> out;
  for (int k = 0; k < samples; ++k) {
    const double u = static_cast<double>(k) / samples;  // along all sweeps
    const double phase = 2.0 * M_PI * u * sweeps;
    const int sweep = static_cast<int>(u * sweeps);
    std::vector<Actuation> q;
    for (size_t i = 0; i < spec.robots.size(); ++i) {
      Actuation a = spec.robots[i].actuation;
      const double scale = i == 0 ? 1.0 : 0.4;
      a.insertion_mm += scale * 15.0 * std::sin(phase);
      a.rotation_rad += scale * (0.6 * std::sin(phase + sweep) + 0.2 * sweep - 0.7);
      if (move_knob) a.curvature_per_mm *= 1.0 + scale * 0.6 * std::cos(phase + 0.5 * sweep);
      q.push_back(a);
    }
    out.push_back(q);
  }
  return out;
}

/// The recording the tracker of `truth` (its registration and sensor
/// mounts) would make along `path`, every robot tracked, with orientations
/// unless `positions_only`. Deterministic in `seed`.
inline Recording simulateRecording(const CaseSpec& truth, const std::vector<std::vector<Actuation>>& path,
                                   const TrackerNoise& noise, unsigned seed, bool positions_only = false) {
  const System system = System::build(truth);
  Workspace ws(system);
  std::mt19937 rng(seed);
  // Per axis: an isotropic error whose length has the given RMS.
  std::normal_distribution<double> p_noise(0.0, noise.position_rms_mm / std::sqrt(3.0));
  std::normal_distribution<double> o_noise(0.0, noise.orientation_rms_rad / std::sqrt(3.0));
  const Transform registration = trackerRegistration(truth.tracker);
  Recording recording;
  SolverState previous;
  for (size_t k = 0; k < path.size(); ++k) {
    SolveSummary s = solve(system, path[k], truth.solver, ws, previous.valid() ? &previous : nullptr);
    if (!s.converged) s = solve(system, path[k], truth.solver, ws);
    if (!s.converged)
      throw std::runtime_error("simulateRecording: no equilibrium at sample " + std::to_string(k));
    ws.saveState(previous);
    RecordingSample sample;
    sample.time_s = 0.02 * static_cast<double>(k);
    sample.actuation = path[k];
    for (size_t i = 0; i < truth.robots.size(); ++i) {
      const PoseResult tip = tipPose(system, ws, static_cast<int>(i));
      const Transform sensor =
          modelledSensorPose({tip.orientation.normalized().toRotationMatrix(), tip.position_mm},
                             sensorMount(truth.tracker, truth.robots[i].name));
      // world = registration * tracked  =>  tracked = registration^-1 * world
      Transform tracked;
      tracked.R = registration.R.transpose() * sensor.R;
      tracked.p = registration.R.transpose() * (sensor.p - registration.p);
      TrackedPose pose;
      pose.robot = truth.robots[i].name;
      pose.position_mm = tracked.p + Vec3(p_noise(rng), p_noise(rng), p_noise(rng));
      const Vec3 w(o_noise(rng), o_noise(rng), o_noise(rng));
      if (!positions_only) pose.orientation_wxyz = Quat(so3Exp(w) * tracked.R).normalized();
      sample.tracked.push_back(pose);
    }
    recording.samples.push_back(sample);
  }
  return recording;
}

}  // namespace ccr::test
