// Calibration: fitting a case's parameters to a tracker recording
// (recording.hpp), so that the model with the commanded actuation lands
// where the tracker saw the robot. Offline (ccr calibrate) and live (ccrd's
// Calibrate RPC on its recent samples) use this one function.
//
//   ccr::CalibrationOptions options;
//   options.fit = {"tracker", "operative.distal.stiffness", "operative.knob_gain"};
//   ccr::CalibrationReport report = ccr::calibrate(spec, recording, options);
//   if (report.ok) write(ccr::caseToJson(report.calibrated));
//
// Parameters, by name (docs/calibration.md):
//   tracker                       the tracker frame in the world (6: x, y, z mm; a rotation, rad)
//   sensor, ROBOT.sensor          each tracked robot's sensor on its tip (6, or 3 without orientations)
//   ROBOT.SEGMENT.stiffness       one scale on EI1, EI2 and GJ (nominal 1)
//   ROBOT.SEGMENT.ei, .gj         a scale on EI1 and EI2, on GJ
//   ROBOT.knob_gain, ROBOT.knob_offset_per_mm, ROBOT.insertion_offset_mm, ROBOT.rotation_offset_rad
//   ROBOT.base                    the entry point: position (3, mm) and direction (2 tilts, rad)
// Each expands to scalar parameters named NAME.x_mm, NAME.rx_rad, ... in
// the report (a scalar one keeps its name).
//
// The method: bounded Levenberg-Marquardt on the weighted residuals
// (tracked pose mapped into the world minus the modelled sensor pose,
// position / position_sigma_mm and rotation / orientation_sigma_rad); every
// sample's equilibrium followed in time order, warm from the previous
// sample's; derivatives by the implicit function theorem at each
// equilibrium (parameter_sensitivity.hpp); the tracker and sensor poses'
// in closed form. A parameter the recording cannot
// tell (a near-singular normal matrix, or a standard error wider than its
// range) is reported as not identified and held at its nominal value.
#pragma once

#include <Eigen/Core>
#include <atomic>
#include <functional>
#include <string>
#include <utility>
#include <vector>

#include "ccr/case.hpp"
#include "ccr/recording.hpp"

namespace ccr {

struct CalibrationOptions {
  /// Parameter names as above; at least one. Unknown names throw
  /// InvalidInput with path "fit".
  std::vector<std::string> fit;
  /// Share of the samples held out of the fit to judge it, in (0, 1);
  /// chosen reproducibly (every sample whose index hashes below it with
  /// `holdout_seed`). Path "holdout".
  double holdout = 0.25;
  unsigned holdout_seed = 1;
  /// Priors: (name, sigma) pulls a fitted scalar (or each scalar of a group)
  /// towards its nominal value with weight 1/sigma, in the parameter's unit.
  /// Path "prior".
  std::vector<std::pair<std::string, double>> priors;
  /// Residual weights: the tracker's noise, per axis, RMS. Defaults: an
  /// NDI Aurora 6-DoF sensor's 0.48 mm and 0.30 degrees. Only their ratio
  /// changes the fit (the standard errors scale with the residual's RMS).
  double position_sigma_mm = 0.48;
  double orientation_sigma_rad = 0.30 * 3.14159265358979323846 / 180.0;
  int max_iterations = 30;
  /// Stop when an accepted step lowers the cost by less than this share of it.
  double relative_tolerance = 1e-6;
  /// The normal matrix is near-singular in a direction whose eigenvalue is
  /// below this share of the largest (after scaling to unit diagonal): the
  /// parameters in it are not identified.
  double singular_ratio = 1e-8;
};

/// After every accepted or rejected Levenberg-Marquardt step.
struct CalibrationProgress {
  int iteration = 0;
  int max_iterations = 0;
  double cost = 0.0;  ///< half the sum of squared weighted residuals (fit samples)
  double rms_position_mm = 0.0;
  double lambda = 0.0;
};
using CalibrationProgressFn = std::function<void(const CalibrationProgress&)>;

struct ParameterEstimate {
  std::string name;  ///< "operative.distal.stiffness", "tracker.x_mm", ...
  std::string unit;  ///< "1" (a scale or gain), "mm", "rad", "1/mm"
  double nominal = 0.0;
  double fitted = 0.0;  ///< = nominal when not identified
  double std_error = 0.0;
  double lo = 0.0, hi = 0.0;  ///< the bounds of the fit
  bool identified = true;
  std::string note;  ///< why not identified, or that it sits on a bound
};

struct ErrorStatistics {
  int samples = 0;              ///< tracked poses counted
  int orientation_samples = 0;  ///< of which with an orientation
  double rms_position_mm = 0.0;
  double worst_position_mm = 0.0;
  double rms_orientation_rad = 0.0;
  double worst_orientation_rad = 0.0;
};

/// One tracked pose's error before and after, for the plot.
struct SampleError {
  int sample = 0;  ///< index in the recording
  double time_s = 0.0;
  std::string robot;
  bool held_out = false;
  double position_before_mm = 0.0, position_after_mm = 0.0;
  double orientation_before_rad = -1.0, orientation_after_rad = -1.0;  ///< -1: no orientation
};

struct CalibrationReport {
  /// The fit finished and every sample's equilibrium was found; false:
  /// `failure` says why (nothing should be written then).
  bool ok = false;
  bool cancelled = false;
  std::string failure;
  std::string termination;  ///< "converged", "max_iterations", "no_progress"
  std::vector<ParameterEstimate> parameters;
  /// Correlations of the fitted (identified) parameters, in their order
  /// within `parameters` (rows of the not identified ones are zero with a 1
  /// on the diagonal).
  Eigen::MatrixXd correlation;
  ErrorStatistics fit_before, fit_after, holdout_before, holdout_after;
  std::vector<SampleError> per_sample;
  int fit_samples = 0, holdout_samples = 0;
  int iterations = 0;
  int solves = 0;  ///< equilibria solved, every iteration's samples
  double time_s = 0.0;
  /// Initial tracker registration's source: "case", "point_fit" (Kabsch on
  /// the nominal model's tip positions) or "" when `tracker` is not fitted.
  std::string tracker_start;
  CaseSpec calibrated;  ///< the nominal case with the fitted values
};

/// Fits `options.fit` to `recording` starting from `nominal`. Throws
/// InvalidInput on bad options (unknown names, holdout outside (0, 1), bad
/// priors, fewer fit samples' residuals than parameters) or a case that does
/// not build; a fit that fails later (a sample's equilibrium not found) or
/// is cancelled returns ok = false. `cancel` is polled between samples.
CalibrationReport calibrate(const CaseSpec& nominal, const Recording& recording,
                            const CalibrationOptions& options, const CalibrationProgressFn& progress = {},
                            const std::atomic<bool>* cancel = nullptr);

/// The fit's weighted residuals and their derivatives at `values` (the
/// scalars' values in `names` order; null: the start, the case's values),
/// on the fit samples: what calibrate() iterates on, for tests and tools.
struct CalibrationLinearisation {
  bool ok = false;
  std::string failure;
  std::vector<std::string> names;  ///< the scalar parameters, as reported
  Eigen::VectorXd values;
  Eigen::VectorXd residual;
  Eigen::MatrixXd jacobian;  ///< rows as residual, columns as names (empty without `jacobian`)
};
CalibrationLinearisation linearizeCalibration(const CaseSpec& nominal, const Recording& recording,
                                              const CalibrationOptions& options,
                                              const Eigen::VectorXd* values = nullptr, bool jacobian = true);

/// Every parameter name `calibrate` takes for this case (groups, as in `fit`).
std::vector<std::string> calibrationParameterNames(const CaseSpec& spec);

/// The report as a JSON document (the calibrated case not included: it is
/// written with caseToJson).
std::string calibrationReportToJson(const CalibrationReport& report, bool pretty = true);

}  // namespace ccr
