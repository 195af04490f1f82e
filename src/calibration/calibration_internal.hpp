// The calibration's pieces below calibrate() (calibration.hpp): the scalar
// parameters a fit name expands to, the case they make, one pass over a
// recording's samples. Private to the library; the tests reach the public
// linearizeCalibration instead.
#pragma once

#include <Eigen/Core>
#include <atomic>
#include <map>
#include <string>
#include <vector>

#include "ccr/calibration.hpp"
#include "ccr/parameter_sensitivity.hpp"
#include "ccr/solver.hpp"
#include "ccr/system.hpp"

namespace ccr {
namespace calibration_internal {

enum class Kind {
  kTrackerPosition,
  kTrackerRotation,
  kSensorPosition,
  kSensorRotation,
  kStiffness,
  kEi,
  kGj,
  kKnobGain,
  kKnobOffset,
  kInsertionOffset,
  kRotationOffset,
  kBasePosition,
  kBaseTilt,
};

/// One scalar of the fit.
struct Scalar {
  std::string name;   ///< as reported: "tracker.x_mm", "operative.knob_gain"
  std::string group;  ///< the fit name it came from: "tracker", "operative.knob_gain"
  std::string unit;
  Kind kind;
  int robot = -1;
  int segment = -1;
  int component = 0;
  double nominal = 0.0;
  double lo = 0.0, hi = 0.0;
};

Mat3 leftJacobian(const Vec3& phi);
Mat3 leftJacobianInverse(const Vec3& phi);
std::vector<Scalar> expandParameters(const CaseSpec& spec, const Recording& recording,
                                     const std::vector<std::string>& fit);
bool movesModel(Kind kind);
CaseSpec applyParameters(const CaseSpec& nominal, const std::vector<Scalar>& scalars,
                         const Eigen::VectorXd& values);
std::vector<bool> holdoutMask(size_t samples, double share, unsigned seed);
/// The rigid transform T minimising sum |T from_i - to_i|^2 (Kabsch's method).
Transform kabsch(const std::vector<Vec3>& from, const std::vector<Vec3>& to);
ErrorStatistics statistics(const std::vector<SampleError>& errors, bool held_out, bool after);

struct PassResult {
  bool ok = false;
  bool cancelled = false;
  std::string failure;
  /// Weighted residuals of the fit samples' tracked poses (3 position rows,
  /// then 3 orientation rows where one was tracked), then the priors'.
  Eigen::VectorXd residual;
  Eigen::MatrixXd jacobian;  ///< d residual / d values (columns of inactive scalars zero)
  /// Per tracked pose of the samples solved (its errors in the *_before fields).
  std::vector<SampleError> errors;
  std::vector<Vec3> tracked_mm, modelled_mm;  ///< tracker frame; modelled sensor, world
  int solves = 0;
  double rmsPosition() const {
    double sum = 0.0;
    int count = 0;
    for (const SampleError& e : errors)
      if (!e.held_out) {
        sum += e.position_before_mm * e.position_before_mm;
        ++count;
      }
    return count > 0 ? std::sqrt(sum / count) : 0.0;
  }
};

class Problem {
 public:
  /// Checks the options against the case and recording (InvalidInput).
  Problem(const CaseSpec& nominal, const Recording& recording, const CalibrationOptions& options);
  const std::vector<Scalar>& scalars() const { return scalars_; }
  Eigen::VectorXd nominalValues() const;
  bool active(int k) const { return active_[k]; }
  void setActive(int k, bool on) { active_[k] = on; }
  bool heldOut(size_t sample) const { return held_out_[sample]; }
  /// Solves every sample in time order at `values`; residuals (and with
  /// `jacobian` their derivatives) of the fit samples; with `all_samples`
  /// the held-out samples' errors too. False with out.failure on failure.
  bool pass(const Eigen::VectorXd& values, bool jacobian, bool all_samples, PassResult& out,
            const std::atomic<bool>* cancel);

 private:
  double step(const Scalar& s, double value) const;
  // pass()'s pieces without arithmetic of the residuals: the systems at the
  // values and their variations, one sample's equilibrium, the priors' rows.
  bool buildSystems(const CaseSpec& spec, const Eigen::VectorXd& values, bool jacobian,
                    std::vector<System>& systems, std::vector<int>& model_columns,
                    std::vector<SystemVariation>& variations, PassResult& out) const;
  bool solveSample(const System& system, size_t s, const SolveOptions& solve_options, Workspace& ws,
                   SolverState& previous, PassResult& out) const;
  void addPriorRows(const Eigen::VectorXd& values, bool jacobian, std::vector<double>& rows,
                    std::vector<Eigen::RowVectorXd>& jacobian_rows) const;
  const CaseSpec& nominal_;
  const Recording& recording_;
  const CalibrationOptions& options_;
  std::vector<Scalar> scalars_;
  std::vector<double> prior_sigma_;
  std::vector<bool> held_out_, active_;
  std::map<std::string, int> robot_index_;
  int fit_residuals_ = 0;
};

}  // namespace calibration_internal
}  // namespace ccr
