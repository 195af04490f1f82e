// Calibration (calibration.hpp): bounded Levenberg-Marquardt of a case's
// parameters on a tracker recording, the equilibria followed in time order
// and differentiated by the implicit function theorem.
#include "ccr/calibration.hpp"

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <Eigen/LU>
#include <Eigen/SVD>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <limits>
#include <map>
#include <set>

#include "calibration/calibration_internal.hpp"
#include "ccr/parameter_sensitivity.hpp"
#include "ccr/solver.hpp"
#include "ccr/system.hpp"
#include "ccr/tracker.hpp"
#include "ccr/validate.hpp"
#include "ccr/warm_then_cold.hpp"
#include "numerics/number_text.hpp"

namespace ccr {
namespace calibration_internal {

namespace {

[[noreturn]] void bad(const std::string& path, const std::string& reason) {
  throw InvalidInput(FieldError{path, reason});
}

/// The robot of `name`'s "ROBOT.rest" form, longest robot name first (names
/// may hold dots): its index and the rest, or -1.
int splitRobot(const CaseSpec& spec, const std::string& name, std::string& rest) {
  int best = -1;
  size_t best_length = 0;
  for (size_t i = 0; i < spec.robots.size(); ++i) {
    const std::string& r = spec.robots[i].name;
    if (name.size() > r.size() + 1 && name.compare(0, r.size(), r) == 0 && name[r.size()] == '.' &&
        r.size() >= best_length) {
      best = static_cast<int>(i);
      best_length = r.size();
    }
  }
  if (best >= 0) rest = name.substr(best_length + 1);
  return best;
}

double steerableLength(const RobotSpec& robot) {
  double length = 0.0;
  for (const SegmentSpec& s : robot.segments)
    if (s.steerable) length += s.length_mm;
  return length;
}

}  // namespace

/// Jl(phi): exp((phi + d)^) = exp((Jl d)^) exp(phi^) to first order.
Mat3 leftJacobian(const Vec3& phi) {
  const double theta = phi.norm();
  const Mat3 W = skew(phi);
  if (theta < 1e-6) return Mat3::Identity() + 0.5 * W + (W * W) / 6.0;
  const double t2 = theta * theta;
  return Mat3::Identity() + (1.0 - std::cos(theta)) / t2 * W +
         (theta - std::sin(theta)) / (t2 * theta) * (W * W);
}

/// Jl(phi)^-1: log(exp(d^) exp(phi^)) = phi + Jl^-1 d to first order.
Mat3 leftJacobianInverse(const Vec3& phi) {
  const double theta = phi.norm();
  const Mat3 W = skew(phi);
  if (theta < 1e-6) return Mat3::Identity() - 0.5 * W + (W * W) / 12.0;
  const double c = 1.0 / (theta * theta) - (1.0 + std::cos(theta)) / (2.0 * theta * std::sin(theta));
  return Mat3::Identity() - 0.5 * W + c * (W * W);
}

std::vector<Scalar> expandParameters(const CaseSpec& spec, const Recording& recording,
                                     const std::vector<std::string>& fit) {
  if (fit.empty()) bad("fit", "names no parameter (calibrationParameterNames lists them)");
  std::vector<Scalar> out;
  std::set<std::string> seen;
  std::map<std::string, bool> tracked_orientation;  // robot -> any orientation recorded
  for (const RecordingSample& s : recording.samples)
    for (const TrackedPose& t : s.tracked) tracked_orientation[t.robot] |= t.orientation_wxyz.has_value();
  const Transform registration = trackerRegistration(spec.tracker);
  const Vec3 registration_rotation = so3Log(registration.R);
  static const char* kXyz[3] = {"x_mm", "y_mm", "z_mm"};
  static const char* kRxyz[3] = {"rx_rad", "ry_rad", "rz_rad"};

  auto add = [&](Scalar s) { out.push_back(std::move(s)); };
  auto addSensor = [&](int robot, const std::string& group) {
    const std::string& name = spec.robots[robot].name;
    const Transform mount = sensorMount(spec.tracker, name);
    const Vec3 w = so3Log(mount.R);
    for (int k = 0; k < 3; ++k)
      add({group + "." + kXyz[k], group, "mm", Kind::kSensorPosition, robot, -1, k, mount.p(k),
           mount.p(k) - 100.0, mount.p(k) + 100.0});
    if (!tracked_orientation[name]) return;  // a 5-DoF sensor or a marker: position only
    for (int k = 0; k < 3; ++k)
      add({group + "." + kRxyz[k], group, "rad", Kind::kSensorRotation, robot, -1, k, w(k), w(k) - 2 * M_PI,
           w(k) + 2 * M_PI});
  };

  for (const std::string& name : fit) {
    if (!seen.insert(name).second) bad("fit", "names " + name + " twice");
    if (name == "tracker") {
      for (int k = 0; k < 3; ++k)
        add({std::string("tracker.") + kXyz[k], name, "mm", Kind::kTrackerPosition, -1, -1, k,
             registration.p(k), registration.p(k) - 1e4, registration.p(k) + 1e4});
      for (int k = 0; k < 3; ++k)
        add({std::string("tracker.") + kRxyz[k], name, "rad", Kind::kTrackerRotation, -1, -1, k,
             registration_rotation(k), registration_rotation(k) - 2 * M_PI,
             registration_rotation(k) + 2 * M_PI});
      continue;
    }
    if (name == "sensor") {
      bool any = false;
      for (size_t i = 0; i < spec.robots.size(); ++i)
        if (tracked_orientation.count(spec.robots[i].name)) {
          addSensor(static_cast<int>(i), spec.robots[i].name + ".sensor");
          any = true;
        }
      if (!any) bad("fit", "sensor: the recording tracks no robot");
      continue;
    }
    std::string rest;
    const int robot = splitRobot(spec, name, rest);
    if (robot < 0) bad("fit", "unknown parameter " + name + " (no robot of that name)");
    const RobotSpec& r = spec.robots[robot];
    if (rest == "sensor") {
      if (!tracked_orientation.count(r.name))
        bad("fit", name + ": the recording never tracks robot " + r.name);
      addSensor(robot, name);
    } else if (rest == "knob_gain") {
      add({name, name, "1", Kind::kKnobGain, robot, -1, 0, r.knob_gain, 0.05, 20.0});
    } else if (rest == "knob_offset_per_mm") {
      const double kappa = steerableLength(r) > 0.0 ? M_PI / steerableLength(r) : 1.0;
      add({name, name, "1/mm", Kind::kKnobOffset, robot, -1, 0, r.knob_offset_per_mm,
           r.knob_offset_per_mm - kappa, r.knob_offset_per_mm + kappa});
    } else if (rest == "insertion_offset_mm") {
      const double range = 0.25 * r.segments.front().length_mm;
      add({name, name, "mm", Kind::kInsertionOffset, robot, -1, 0, r.insertion_offset_mm,
           r.insertion_offset_mm - range, r.insertion_offset_mm + range});
    } else if (rest == "rotation_offset_rad") {
      add({name, name, "rad", Kind::kRotationOffset, robot, -1, 0, r.rotation_offset_rad,
           r.rotation_offset_rad - M_PI, r.rotation_offset_rad + M_PI});
    } else if (rest == "base") {
      for (int k = 0; k < 3; ++k)
        add({name + "." + kXyz[k], name, "mm", Kind::kBasePosition, robot, -1, k, r.base.position_mm(k),
             r.base.position_mm(k) - 50.0, r.base.position_mm(k) + 50.0});
      for (int k = 0; k < 2; ++k)
        add({name + (k == 0 ? ".tilt1_rad" : ".tilt2_rad"), name, "rad", Kind::kBaseTilt, robot, -1, k, 0.0,
             -0.5, 0.5});
    } else {
      int segment = -1;
      std::string what;
      for (size_t j = 0; j < r.segments.size(); ++j) {
        const std::string& s = r.segments[j].name;
        if (rest.size() > s.size() + 1 && rest.compare(0, s.size(), s) == 0 && rest[s.size()] == '.') {
          segment = static_cast<int>(j);
          what = rest.substr(s.size() + 1);
        }
      }
      Kind kind;
      if (segment >= 0 && what == "stiffness")
        kind = Kind::kStiffness;
      else if (segment >= 0 && what == "ei")
        kind = Kind::kEi;
      else if (segment >= 0 && what == "gj")
        kind = Kind::kGj;
      else
        bad("fit", "unknown parameter " + name +
                       " (a robot's: sensor, knob_gain, knob_offset_per_mm, insertion_offset_mm, "
                       "rotation_offset_rad, base, SEGMENT.stiffness, SEGMENT.ei, SEGMENT.gj)");
      add({name, name, "1", kind, robot, segment, 0, 1.0, 0.05, 20.0});
    }
  }
  return out;
}

bool movesModel(Kind kind) {
  return kind != Kind::kTrackerPosition && kind != Kind::kTrackerRotation && kind != Kind::kSensorPosition &&
         kind != Kind::kSensorRotation;
}

CaseSpec applyParameters(const CaseSpec& nominal, const std::vector<Scalar>& scalars,
                         const Eigen::VectorXd& values) {
  CaseSpec spec = nominal;
  Vec3 tracker_p = trackerRegistration(nominal.tracker).p;
  Vec3 tracker_w = so3Log(trackerRegistration(nominal.tracker).R);
  bool tracker = false;
  std::map<int, std::pair<Vec3, Vec3>> sensors;  // robot -> (position, rotation vector)
  std::map<int, Eigen::Vector2d> tilts;
  for (size_t k = 0; k < scalars.size(); ++k) {
    const Scalar& s = scalars[k];
    const double v = values(static_cast<int>(k));
    RobotSpec* r = s.robot >= 0 ? &spec.robots[s.robot] : nullptr;
    switch (s.kind) {
      case Kind::kTrackerPosition:
        tracker_p(s.component) = v;
        tracker = true;
        break;
      case Kind::kTrackerRotation:
        tracker_w(s.component) = v;
        tracker = true;
        break;
      case Kind::kSensorPosition:
      case Kind::kSensorRotation: {
        if (!sensors.count(s.robot)) {
          const Transform mount = sensorMount(nominal.tracker, nominal.robots[s.robot].name);
          sensors[s.robot] = {mount.p, so3Log(mount.R)};
        }
        auto& m = sensors[s.robot];
        (s.kind == Kind::kSensorPosition ? m.first : m.second)(s.component) = v;
        break;
      }
      case Kind::kStiffness: {
        SegmentSpec& seg = r->segments[s.segment];
        seg.ei1_nmm2 *= v;
        seg.ei2_nmm2 *= v;
        seg.gj_nmm2 *= v;
        break;
      }
      case Kind::kEi: {
        SegmentSpec& seg = r->segments[s.segment];
        seg.ei1_nmm2 *= v;
        seg.ei2_nmm2 *= v;
        break;
      }
      case Kind::kGj:
        r->segments[s.segment].gj_nmm2 *= v;
        break;
      case Kind::kKnobGain:
        r->knob_gain = v;
        break;
      case Kind::kKnobOffset:
        r->knob_offset_per_mm = v;
        break;
      case Kind::kInsertionOffset:
        r->insertion_offset_mm = v;
        break;
      case Kind::kRotationOffset:
        r->rotation_offset_rad = v;
        break;
      case Kind::kBasePosition:
        r->base.position_mm(s.component) = v;
        break;
      case Kind::kBaseTilt:
        tilts[s.robot] = tilts.count(s.robot) ? tilts[s.robot] : Eigen::Vector2d::Zero();
        tilts[s.robot](s.component) = v;
        break;
    }
  }
  if (tracker) spec.tracker.registration = poseSpec(Transform{so3Exp(tracker_w), tracker_p});
  for (const auto& [robot, m] : sensors) {
    const std::string& name = spec.robots[robot].name;
    SensorMountSpec* mount = nullptr;
    for (SensorMountSpec& s : spec.tracker.sensors)
      if (s.robot == name) mount = &s;
    if (!mount) {
      spec.tracker.sensors.push_back({name, PoseSpec{}});
      mount = &spec.tracker.sensors.back();
    }
    mount->on_tip = poseSpec(Transform{so3Exp(m.second), m.first});
  }
  for (const auto& [robot, t] : tilts) {
    // Tilts about the base's own d1 and d2: the entry direction d3 leans.
    PoseSpec& base = spec.robots[robot].base;
    const Mat3 R = base.orientation.normalized().toRotationMatrix() * so3Exp(Vec3(t(0), t(1), 0.0));
    base.orientation = Quat(R).normalized();
  }
  return spec;
}

/// splitmix64: a fixed, platform-independent hash, so that the holdout is
/// the same on every machine and every run.
uint64_t mix(uint64_t z) {
  z += 0x9e3779b97f4a7c15ull;
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
  return z ^ (z >> 31);
}

std::vector<bool> holdoutMask(size_t samples, double share, unsigned seed) {
  std::vector<bool> out(samples);
  for (size_t i = 0; i < samples; ++i) {
    const double u = static_cast<double>(mix(mix(seed) ^ i) >> 11) * 0x1.0p-53;
    out[i] = u < share;
  }
  return out;
}

Transform kabsch(const std::vector<Vec3>& from, const std::vector<Vec3>& to) {
  Vec3 cf = Vec3::Zero(), ct = Vec3::Zero();
  for (size_t i = 0; i < from.size(); ++i) {
    cf += from[i];
    ct += to[i];
  }
  cf /= static_cast<double>(from.size());
  ct /= static_cast<double>(to.size());
  Mat3 H = Mat3::Zero();
  for (size_t i = 0; i < from.size(); ++i) H += (from[i] - cf) * (to[i] - ct).transpose();
  Eigen::JacobiSVD<Mat3> svd(H, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Mat3 D = Mat3::Identity();
  if ((svd.matrixV() * svd.matrixU().transpose()).determinant() < 0.0) D(2, 2) = -1.0;
  const Mat3 R = svd.matrixV() * D * svd.matrixU().transpose();
  return {R, ct - R * cf};
}

// ---------------------------------------------------------------------------

Problem::Problem(const CaseSpec& nominal, const Recording& recording, const CalibrationOptions& options)
    : nominal_(nominal), recording_(recording), options_(options) {
  if (!(options.holdout > 0.0 && options.holdout < 1.0))
    bad("holdout", numberText(options.holdout) + " is outside (0, 1)");
  if (!(options.position_sigma_mm > 0.0) || !std::isfinite(options.position_sigma_mm))
    bad("position_sigma_mm", "must be a positive number");
  if (!(options.orientation_sigma_rad > 0.0) || !std::isfinite(options.orientation_sigma_rad))
    bad("orientation_sigma_rad", "must be a positive number");
  if (auto error = validateCase(nominal)) throw InvalidInput(*error);
  for (size_t s = 0; s < recording.samples.size(); ++s)
    if (recording.samples[s].actuation.size() != nominal.robots.size())
      bad("recording.samples[" + std::to_string(s) + "].actuation",
          "has " + std::to_string(recording.samples[s].actuation.size()) + " entries; the case has " +
              std::to_string(nominal.robots.size()) + " robots");
  scalars_ = expandParameters(nominal, recording, options.fit);
  prior_sigma_.assign(scalars_.size(), 0.0);
  for (const auto& [name, sigma] : options.priors) {
    if (!(sigma > 0.0) || !std::isfinite(sigma))
      bad("prior", name + "=" + numberText(sigma) + ": sigma must be positive");
    bool any = false;
    for (size_t k = 0; k < scalars_.size(); ++k)
      if (scalars_[k].name == name || scalars_[k].group == name) {
        prior_sigma_[k] = sigma;
        any = true;
      }
    if (!any) bad("prior", name + " is not a fitted parameter");
  }
  held_out_ = holdoutMask(recording.samples.size(), options.holdout, options.holdout_seed);
  robot_index_.clear();
  for (size_t i = 0; i < nominal.robots.size(); ++i)
    robot_index_[nominal.robots[i].name] = static_cast<int>(i);
  int fit_residuals = 0;
  for (size_t s = 0; s < recording.samples.size(); ++s) {
    if (held_out_[s]) continue;
    for (const TrackedPose& t : recording.samples[s].tracked) fit_residuals += t.orientation_wxyz ? 6 : 3;
  }
  if (fit_residuals < static_cast<int>(scalars_.size()))
    bad("recording", "its fit samples give " + std::to_string(fit_residuals) + " residuals for " +
                         std::to_string(scalars_.size()) +
                         " parameters (more samples, or a smaller holdout)");
  fit_residuals_ = fit_residuals;
  active_.assign(scalars_.size(), true);
}

Eigen::VectorXd Problem::nominalValues() const {
  Eigen::VectorXd v(scalars_.size());
  for (size_t k = 0; k < scalars_.size(); ++k) v(static_cast<int>(k)) = scalars_[k].nominal;
  return v;
}

double Problem::step(const Scalar& s, double value) const {
  switch (s.kind) {
    case Kind::kKnobOffset:
      return 1e-7;
    case Kind::kInsertionOffset:
      return 1e-4;
    case Kind::kRotationOffset:
    case Kind::kBaseTilt:
      return 1e-6;
    case Kind::kBasePosition:
      return 1e-4;
    default:
      return 1e-5 * std::max(1.0, std::abs(value));
  }
}

bool Problem::buildSystems(const CaseSpec& spec, const Eigen::VectorXd& values, bool jacobian,
                           std::vector<System>& systems, std::vector<int>& model_columns,
                           std::vector<SystemVariation>& variations, PassResult& out) const {
  // Reserved up front: the variations point into the vector.
  systems.reserve(1 + 2 * scalars_.size());
  try {
    systems.push_back(System::build(spec));
    if (jacobian)
      for (size_t k = 0; k < scalars_.size(); ++k) {
        if (!active_[k] || !movesModel(scalars_[k].kind)) continue;
        const double h = step(scalars_[k], values(static_cast<int>(k)));
        Eigen::VectorXd plus = values, minus = values;
        plus(static_cast<int>(k)) += h;
        minus(static_cast<int>(k)) -= h;
        systems.push_back(System::build(applyParameters(nominal_, scalars_, plus)));
        systems.push_back(System::build(applyParameters(nominal_, scalars_, minus)));
        model_columns.push_back(static_cast<int>(k));
      }
  } catch (const InvalidInput& e) {
    out.failure = std::string("the parameters make an invalid case: ") + e.what();
    return false;
  }
  for (size_t c = 0; c < model_columns.size(); ++c) {
    const double h = step(scalars_[model_columns[c]], values(model_columns[c]));
    variations.push_back({&systems[1 + 2 * c], &systems[2 + 2 * c], 2.0 * h});
  }
  return true;
}

bool Problem::solveSample(const System& system, size_t s, const SolveOptions& solve_options, Workspace& ws,
                          SolverState& previous, PassResult& out) const {
  const RecordingSample& sample = recording_.samples[s];
  const std::string name =
      "sample " + std::to_string(s) + (sample.line > 0 ? " (line " + std::to_string(sample.line) + ")" : "");
  if (auto error = system.checkActuation(sample.actuation)) {
    out.failure = name + ": " + error->message();
    return false;
  }
  // Warm from the previous sample's equilibrium, as the live bridge
  // follows history; cold only where no warm state exists or it fails.
  const WarmThenCold answer =
      solveWarmThenCold(system, sample.actuation, solve_options, ws, previous.valid() ? &previous : nullptr);
  out.solves += answer.solves();
  const SolveSummary& summary = answer.summary;
  if (!summary.converged) {
    out.failure =
        name + ": no equilibrium found (residual " + numberText(summary.residual_dimensionless) + ")";
    return false;
  }
  ws.saveState(previous);
  return true;
}

void Problem::addPriorRows(const Eigen::VectorXd& values, bool jacobian, std::vector<double>& rows,
                           std::vector<Eigen::RowVectorXd>& jacobian_rows) const {
  const int P = static_cast<int>(scalars_.size());
  for (int k = 0; k < P; ++k) {
    if (prior_sigma_[k] <= 0.0) continue;
    rows.push_back((values(k) - scalars_[k].nominal) / prior_sigma_[k]);
    if (jacobian) {
      Eigen::RowVectorXd row = Eigen::RowVectorXd::Zero(P);
      if (active_[k]) row(k) = 1.0 / prior_sigma_[k];
      jacobian_rows.push_back(row);
    }
  }
}

// The per-sample arithmetic stays in this one function, as it was written:
// moved into helpers, the compiler contracts its products into multiply-adds
// differently and the residuals' last bits (and so the fit's) change.
bool Problem::pass(const Eigen::VectorXd& values, bool jacobian, bool all_samples, PassResult& out,
                   const std::atomic<bool>* cancel) {
  const CaseSpec spec = applyParameters(nominal_, scalars_, values);
  out = PassResult{};
  std::vector<System> systems;
  std::vector<int> model_columns;  // scalar index of each variation
  std::vector<SystemVariation> variations;
  if (!buildSystems(spec, values, jacobian, systems, model_columns, variations, out)) return false;
  const System& system = systems.front();
  const Transform registration = trackerRegistration(spec.tracker);
  const Vec3 registration_w = so3Log(registration.R);
  std::vector<Transform> mounts(spec.robots.size());
  std::vector<Vec3> mount_w(spec.robots.size());
  for (size_t i = 0; i < spec.robots.size(); ++i) {
    mounts[i] = sensorMount(spec.tracker, spec.robots[i].name);
    mount_w[i] = so3Log(mounts[i].R);
  }
  const double sp = options_.position_sigma_mm, sr = options_.orientation_sigma_rad;
  const int P = static_cast<int>(scalars_.size());

  Workspace ws(system);
  SolverState previous;
  const SolveOptions& solve_options = spec.solver;
  std::vector<double> rows;  // residuals, fit samples, then priors
  std::vector<Eigen::RowVectorXd> jacobian_rows;
  for (size_t s = 0; s < recording_.samples.size(); ++s) {
    if (cancel && cancel->load()) {
      out.failure = "cancelled";
      out.cancelled = true;
      return false;
    }
    const RecordingSample& sample = recording_.samples[s];
    const bool held = held_out_[s];
    if (!solveSample(system, s, solve_options, ws, previous, out)) return false;
    if (held && !all_samples) continue;
    ParameterSensitivity sens;
    std::vector<Transform> tips(spec.robots.size());
    if (jacobian && !held) {
      sens = parameterSensitivity(system, sample.actuation, solve_options, ws, variations);
      for (size_t i = 0; i < tips.size(); ++i)
        tips[i] = {sens.tips[i].orientation.toRotationMatrix(), sens.tips[i].position_mm};
    } else {
      for (size_t i = 0; i < tips.size(); ++i) {
        const PoseResult pose = tipPose(system, ws, static_cast<int>(i));
        tips[i] = {pose.orientation.normalized().toRotationMatrix(), pose.position_mm};
      }
    }
    for (const TrackedPose& t : sample.tracked) {
      const int i = robot_index_.at(t.robot);
      const Transform sensor = modelledSensorPose(tips[i], mounts[i]);
      const Vec3 p_trk = t.position_mm;
      const Vec3 p_world = registration.R * p_trk + registration.p;
      const Vec3 rp = p_world - sensor.p;
      SampleError e;
      e.sample = static_cast<int>(s);
      e.time_s = sample.time_s;
      e.robot = t.robot;
      e.held_out = held;
      e.position_before_mm = rp.norm();
      Vec3 rr = Vec3::Zero();
      if (t.orientation_wxyz) {
        const Mat3 R_world = registration.R * t.orientation_wxyz->normalized().toRotationMatrix();
        rr = so3Log(R_world * sensor.R.transpose());
        e.orientation_before_rad = rr.norm();
      }
      out.errors.push_back(e);
      out.tracked_mm.push_back(p_trk);
      out.modelled_mm.push_back(sensor.p);
      if (held) continue;
      const int dims = t.orientation_wxyz ? 6 : 3;
      for (int k = 0; k < 3; ++k) rows.push_back(rp(k) / sp);
      for (int k = 0; k < 3 && dims == 6; ++k) rows.push_back(rr(k) / sr);
      if (!jacobian) continue;
      Eigen::MatrixXd J = Eigen::MatrixXd::Zero(dims, P);
      const Vec3 lever = tips[i].R * mounts[i].p;  // tip to sensor, world frame
      const Mat3 jr_inv = leftJacobianInverse(-rr), jl_inv = leftJacobianInverse(rr);
      for (size_t c = 0; c < model_columns.size(); ++c) {
        const int k = model_columns[c];
        const Eigen::Matrix<double, 6, 1> d = sens.per_robot[i].col(static_cast<int>(c));
        const Vec3 dp = d.head<3>() - skew(lever) * d.tail<3>();
        J.block<3, 1>(0, k) = -dp / sp;
        if (dims == 6) J.block<3, 1>(3, k) = -jr_inv * d.tail<3>() / sr;
      }
      for (int k = 0; k < P; ++k) {
        if (!active_[k]) continue;
        const Scalar& sc = scalars_[k];
        const Vec3 e_k = Vec3::Unit(sc.component);
        if (sc.kind == Kind::kTrackerPosition) {
          J.block<3, 1>(0, k) = e_k / sp;
        } else if (sc.kind == Kind::kTrackerRotation) {
          const Vec3 delta = leftJacobian(registration_w) * e_k;
          J.block<3, 1>(0, k) = delta.cross(registration.R * p_trk) / sp;
          if (dims == 6) J.block<3, 1>(3, k) = jl_inv * delta / sr;
        } else if (sc.kind == Kind::kSensorPosition && sc.robot == i) {
          J.block<3, 1>(0, k) = -tips[i].R * e_k / sp;
        } else if (sc.kind == Kind::kSensorRotation && sc.robot == i) {
          const Vec3 delta = tips[i].R * (leftJacobian(mount_w[i]) * e_k);
          if (dims == 6) J.block<3, 1>(3, k) = -jr_inv * delta / sr;
        }
      }
      for (int r = 0; r < dims; ++r) jacobian_rows.push_back(J.row(r));
    }
  }
  addPriorRows(values, jacobian, rows, jacobian_rows);
  out.residual = Eigen::Map<const Eigen::VectorXd>(rows.data(), static_cast<int>(rows.size()));
  if (jacobian) {
    out.jacobian.resize(static_cast<int>(jacobian_rows.size()), P);
    for (size_t r = 0; r < jacobian_rows.size(); ++r)
      out.jacobian.row(static_cast<int>(r)) = jacobian_rows[r];
  }
  out.ok = true;
  return true;
}

ErrorStatistics statistics(const std::vector<SampleError>& errors, bool held_out, bool after) {
  ErrorStatistics st;
  double sp = 0.0, so = 0.0;
  for (const SampleError& e : errors) {
    if (e.held_out != held_out) continue;
    const double p = after ? e.position_after_mm : e.position_before_mm;
    const double o = after ? e.orientation_after_rad : e.orientation_before_rad;
    ++st.samples;
    sp += p * p;
    st.worst_position_mm = std::max(st.worst_position_mm, p);
    if (o >= 0.0) {
      ++st.orientation_samples;
      so += o * o;
      st.worst_orientation_rad = std::max(st.worst_orientation_rad, o);
    }
  }
  if (st.samples > 0) st.rms_position_mm = std::sqrt(sp / st.samples);
  if (st.orientation_samples > 0) st.rms_orientation_rad = std::sqrt(so / st.orientation_samples);
  return st;
}

}  // namespace calibration_internal

using namespace calibration_internal;

std::vector<std::string> calibrationParameterNames(const CaseSpec& spec) {
  std::vector<std::string> out = {"tracker", "sensor"};
  for (const RobotSpec& r : spec.robots) {
    out.push_back(r.name + ".sensor");
    out.push_back(r.name + ".base");
    for (const SegmentSpec& s : r.segments)
      for (const char* what : {".stiffness", ".ei", ".gj"}) out.push_back(r.name + "." + s.name + what);
    for (const char* what :
         {".knob_gain", ".knob_offset_per_mm", ".insertion_offset_mm", ".rotation_offset_rad"})
      out.push_back(r.name + what);
  }
  return out;
}

CalibrationLinearisation linearizeCalibration(const CaseSpec& nominal, const Recording& recording,
                                              const CalibrationOptions& options,
                                              const Eigen::VectorXd* values, bool jacobian) {
  Problem problem(nominal, recording, options);
  CalibrationLinearisation out;
  for (const Scalar& s : problem.scalars()) out.names.push_back(s.name);
  out.values = values ? *values : problem.nominalValues();
  PassResult result;
  out.ok = problem.pass(out.values, jacobian, false, result, nullptr);
  out.failure = result.failure;
  out.residual = result.residual;
  out.jacobian = result.jacobian;
  return out;
}

namespace {

/// One calibrate() call: the problem, the values being fitted and what the
/// report collects as the rounds go (the shared state of its steps).
class Fit {
 public:
  Fit(const CaseSpec& nominal, const Recording& recording, const CalibrationOptions& options,
      const CalibrationProgressFn& progress, const std::atomic<bool>* cancel)
      : started_(std::chrono::steady_clock::now()),
        nominal_(nominal),
        recording_(recording),
        options_(options),
        progress_(progress),
        cancel_(cancel),
        problem_(nominal, recording, options),
        scalars_(problem_.scalars()),
        P_(static_cast<int>(scalars_.size())) {
    report_.calibrated = nominal;
  }

  CalibrationReport run() {
    // The nominal case as it stands: the "before" errors.
    PassResult before;
    if (!problem_.pass(problem_.nominalValues(), false, true, before, cancel_))
      return finish(before.failure, before.cancelled);
    report_.solves += before.solves;

    values_ = problem_.nominalValues();
    startTracker(before);
    clampToBounds(values_);

    // Levenberg-Marquardt on the active parameters; rounds drop the ones the
    // recording cannot tell (held at nominal) and fit again.
    notes_.assign(P_, std::string());
    covariance_ = Eigen::MatrixXd::Zero(P_, P_);
    for (int round = 0; round < 3; ++round) {
      if (!problem_.pass(values_, true, false, current_, cancel_))
        return finish(current_.failure, current_.cancelled);
      report_.solves += current_.solves;
      if (dropUnidentified() && !problem_.pass(values_, true, false, current_, cancel_))
        return finish(current_.failure, current_.cancelled);
      if (!levenbergMarquardt()) return finish("cancelled", true);
      if (!estimateCovariance()) break;
    }

    // The calibrated case and the errors after, on every sample.
    PassResult after;
    if (!problem_.pass(values_, false, true, after, cancel_)) return finish(after.failure, after.cancelled);
    report_.solves += after.solves;
    reportErrors(before, after);
    reportParameters();
    report_.iterations = iteration_;
    report_.calibrated = applyParameters(nominal_, scalars_, values_);
    if (auto error = validateCase(report_.calibrated))
      return finish("the calibrated case is invalid: " + error->message(), false);
    report_.ok = true;
    report_.time_s = elapsed();
    return report_;
  }

 private:
  double elapsed() const {
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - started_).count();
  }

  /// A failed fit: the nominal case unchanged and why.
  CalibrationReport finish(const std::string& failure, bool cancelled) {
    report_.ok = false;
    report_.failure = failure;
    report_.cancelled = cancelled;
    report_.calibrated = nominal_;
    report_.time_s = elapsed();
    return report_;
  }

  /// A tracker registration to start from: the point fit of the tracked
  /// positions to the nominal model's sensor positions (Kabsch), unless the
  /// case states one.
  void startTracker(const PassResult& before) {
    bool fits_tracker = false;
    for (const Scalar& s : scalars_) fits_tracker |= s.kind == Kind::kTrackerPosition;
    if (!fits_tracker) return;
    report_.tracker_start = "case";
    if (nominal_.tracker.registration) return;
    // The before pass ran with the identity registration: its tracked
    // positions are in the tracker frame, its sensors in the world.
    const std::vector<Vec3>& from = before.tracked_mm;
    const std::vector<Vec3>& to = before.modelled_mm;
    if (to.size() == from.size() && from.size() >= 3) {
      const Transform guess = kabsch(from, to);
      const Vec3 w = so3Log(guess.R);
      for (int k = 0; k < P_; ++k) {
        if (scalars_[k].kind == Kind::kTrackerPosition) values_(k) = guess.p(scalars_[k].component);
        if (scalars_[k].kind == Kind::kTrackerRotation) values_(k) = w(scalars_[k].component);
      }
      report_.tracker_start = "point_fit";
    }
  }

  void clampToBounds(Eigen::VectorXd& v) const {
    for (int k = 0; k < P_; ++k) v(k) = std::min(scalars_[k].hi, std::max(scalars_[k].lo, v(k)));
  }

  std::vector<int> activeScalars() const {
    std::vector<int> act;
    for (int k = 0; k < P_; ++k)
      if (problem_.active(k)) act.push_back(k);
    return act;
  }

  /// Holds scalar k at nominal from now on, noting why.
  void drop(int k, const std::string& note) {
    notes_[k] = note;
    problem_.setActive(k, false);
    values_(k) = scalars_[k].nominal;
  }

  /// Identifiability at the start of a round: a scalar the recording does
  /// not move, or the largest component of a near-null direction of the
  /// column-scaled normal matrix, is dropped, until none is left. True if
  /// any was.
  bool dropUnidentified() {
    bool dropped = false;
    for (;;) {
      const std::vector<int> act = activeScalars();
      if (act.empty()) break;
      Eigen::MatrixXd A(act.size(), act.size());
      Eigen::VectorXd scale(act.size());
      for (size_t a = 0; a < act.size(); ++a) scale(a) = current_.jacobian.col(act[a]).norm();
      int zero = -1;
      for (size_t a = 0; a < act.size(); ++a)
        if (!(scale(a) > 0.0)) zero = static_cast<int>(a);
      if (zero >= 0) {
        drop(act[zero], "not identified: the recording does not move the model in it");
        dropped = true;
        continue;
      }
      for (size_t a = 0; a < act.size(); ++a)
        for (size_t b = 0; b < act.size(); ++b)
          A(a, b) = current_.jacobian.col(act[a]).dot(current_.jacobian.col(act[b])) / (scale(a) * scale(b));
      Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(A);
      const double largest = eig.eigenvalues().maxCoeff();
      if (eig.eigenvalues()(0) >= options_.singular_ratio * largest) break;
      int worst = 0;
      eig.eigenvectors().col(0).cwiseAbs().maxCoeff(&worst);
      std::string partners;
      for (size_t a = 0; a < act.size(); ++a)
        if (static_cast<int>(a) != worst && std::abs(eig.eigenvectors()(a, 0)) > 0.1)
          partners += (partners.empty() ? "" : ", ") + scalars_[act[a]].name;
      drop(act[worst], "not identified: the recording cannot tell it from " +
                           (partners.empty() ? std::string("the others") : partners));
      dropped = true;
    }
    return dropped;
  }

  /// One round's Levenberg-Marquardt iterations from current_, bounded
  /// steps on the active scalars; report_.termination says how it ended.
  /// False if cancelled.
  bool levenbergMarquardt() {
    double cost = 0.5 * current_.residual.squaredNorm();
    double lambda = 1e-3;
    report_.termination = "max_iterations";
    for (int it = 0; it < options_.max_iterations; ++it) {
      ++iteration_;
      const std::vector<int> act = activeScalars();
      if (act.empty()) {
        report_.termination = "converged";
        break;
      }
      const int m = static_cast<int>(act.size());
      Eigen::MatrixXd Ja(current_.jacobian.rows(), m);
      for (int a = 0; a < m; ++a) Ja.col(a) = current_.jacobian.col(act[a]);
      const Eigen::MatrixXd A = Ja.transpose() * Ja;
      const Eigen::VectorXd g = Ja.transpose() * current_.residual;
      bool accepted = false;
      for (int attempt = 0; attempt < 12 && !accepted; ++attempt) {
        Eigen::MatrixXd damped = A;
        for (int a = 0; a < m; ++a) damped(a, a) += lambda * std::max(A(a, a), 1e-12);
        const Eigen::VectorXd delta = -damped.ldlt().solve(g);
        Eigen::VectorXd trial = values_;
        for (int a = 0; a < m; ++a) trial(act[a]) += delta(a);
        clampToBounds(trial);
        PassResult next;
        const bool ok = problem_.pass(trial, true, false, next, cancel_);
        report_.solves += next.solves;
        if (next.cancelled) return false;
        const double next_cost =
            ok ? 0.5 * next.residual.squaredNorm() : std::numeric_limits<double>::infinity();
        if (ok && next_cost < cost) {
          const double drop = cost - next_cost;
          values_ = trial;
          current_ = std::move(next);
          const double old_cost = cost;
          cost = next_cost;
          lambda = std::max(lambda / 3.0, 1e-9);
          accepted = true;
          if (drop < options_.relative_tolerance * old_cost) report_.termination = "converged";
        } else {
          lambda *= 4.0;
        }
        reportProgress(cost, lambda);
      }
      if (!accepted) {
        report_.termination = "no_progress";
        break;
      }
      if (report_.termination == "converged") break;
    }
    return true;
  }

  void reportProgress(double cost, double lambda) const {
    if (!progress_) return;
    CalibrationProgress p;
    p.iteration = iteration_;
    p.max_iterations = options_.max_iterations;
    p.cost = cost;
    p.rms_position_mm = current_.rmsPosition();
    p.lambda = lambda;
    progress_(p);
  }

  /// Covariance of the active parameters at the answer: s^2 (J^T J)^-1,
  /// s^2 the weighted residual's variance (1 when the sigmas are the noise).
  /// A scalar whose standard error is wider than its bounds' range is
  /// dropped; true if one was (the fit runs another round without it).
  bool estimateCovariance() {
    const std::vector<int> act = activeScalars();
    covariance_.setZero();
    bool unresolved = false;
    if (act.empty()) return unresolved;
    const int m = static_cast<int>(act.size());
    Eigen::MatrixXd Ja(current_.jacobian.rows(), m);
    for (int a = 0; a < m; ++a) Ja.col(a) = current_.jacobian.col(act[a]);
    const double dof = std::max<double>(1.0, static_cast<double>(current_.residual.size() - m));
    const double s2 = current_.residual.squaredNorm() / dof;
    const Eigen::MatrixXd C = (Ja.transpose() * Ja).inverse() * s2;
    for (int a = 0; a < m; ++a)
      for (int b = 0; b < m; ++b) covariance_(act[a], act[b]) = C(a, b);
    for (int a = 0; a < m; ++a) {
      const int k = act[a];
      const double se = std::sqrt(std::max(0.0, C(a, a)));
      if (!(se <= scalars_[k].hi - scalars_[k].lo)) {
        drop(k, "not identified: its standard error " + numberText(se) + " " + scalars_[k].unit +
                    " is wider than its range");
        unresolved = true;
      }
    }
    return unresolved;
  }

  /// Every tracked pose's errors before and after, and their statistics
  /// per set.
  void reportErrors(const PassResult& before, const PassResult& after) {
    report_.per_sample = before.errors;
    for (size_t e = 0; e < report_.per_sample.size() && e < after.errors.size(); ++e) {
      report_.per_sample[e].position_after_mm = after.errors[e].position_before_mm;
      report_.per_sample[e].orientation_after_rad = after.errors[e].orientation_before_rad;
    }
    report_.fit_before = statistics(report_.per_sample, false, false);
    report_.fit_after = statistics(report_.per_sample, false, true);
    report_.holdout_before = statistics(report_.per_sample, true, false);
    report_.holdout_after = statistics(report_.per_sample, true, true);
    for (size_t s = 0; s < recording_.samples.size(); ++s)
      (problem_.heldOut(s) ? report_.holdout_samples : report_.fit_samples)++;
  }

  /// The estimates with their standard errors and notes, and their
  /// correlation (a not identified one: a row of zeros, 1 on the diagonal).
  void reportParameters() {
    report_.parameters.resize(P_);
    report_.correlation = Eigen::MatrixXd::Identity(P_, P_);
    for (int k = 0; k < P_; ++k) {
      ParameterEstimate& e = report_.parameters[k];
      e.name = scalars_[k].name;
      e.unit = scalars_[k].unit;
      e.nominal = scalars_[k].nominal;
      e.fitted = values_(k);
      e.lo = scalars_[k].lo;
      e.hi = scalars_[k].hi;
      e.identified = problem_.active(k);
      e.std_error = e.identified ? std::sqrt(std::max(0.0, covariance_(k, k))) : 0.0;
      e.note = notes_[k];
      if (e.identified && (e.fitted <= e.lo || e.fitted >= e.hi)) e.note = "at a bound of the fit";
    }
    for (int a = 0; a < P_; ++a)
      for (int b = 0; b < P_; ++b)
        if (a != b && problem_.active(a) && problem_.active(b) && covariance_(a, a) > 0.0 &&
            covariance_(b, b) > 0.0)
          report_.correlation(a, b) = covariance_(a, b) / std::sqrt(covariance_(a, a) * covariance_(b, b));
        else if (a != b)
          report_.correlation(a, b) = 0.0;
  }

  const std::chrono::steady_clock::time_point started_;
  const CaseSpec& nominal_;
  const Recording& recording_;
  const CalibrationOptions& options_;
  const CalibrationProgressFn& progress_;
  const std::atomic<bool>* cancel_;
  Problem problem_;
  const std::vector<Scalar>& scalars_;
  const int P_;
  CalibrationReport report_;
  Eigen::VectorXd values_;
  std::vector<std::string> notes_;  // per scalar: why it is not identified
  Eigen::MatrixXd covariance_;      // of the active scalars, at the last round's answer
  PassResult current_;              // the pass at values_
  int iteration_ = 0;               // over every round
};

}  // namespace

CalibrationReport calibrate(const CaseSpec& nominal, const Recording& recording,
                            const CalibrationOptions& options, const CalibrationProgressFn& progress,
                            const std::atomic<bool>* cancel) {
  return Fit(nominal, recording, options, progress, cancel).run();
}

}  // namespace ccr
