// The tip Jacobian of jacobian.hpp: central differences of single sweeps
// about a converged solve, in the unknowns, the actuations and a tip wrench,
// combined by the implicit function theorem (no re-solve).
#include "ccr/jacobian.hpp"

#include <cmath>
#include <stdexcept>

#include "solver/solver_impl.hpp"

namespace ccr {
namespace {

/// The tip wrench probes as lanes of evaluateLanes: lane k of the first six
/// adds +h to component k of the probe wrench, of the next six -h.
struct ProbeSteps {
  Workspace::Impl* impl;
  double h;
  int offset = 0;
  ProbeSteps shifted(int by) const {
    ProbeSteps p = *this;
    p.offset = by;
    return p;
  }
  void apply(Eigen::VectorXd&, int l) {
    const int k = offset + l;
    impl->probe_wrench.setZero();
    impl->probe_wrench(k % 6) = k < 6 ? h : -h;
  }
  void undo(Eigen::VectorXd&, int) { impl->probe_wrench.setZero(); }
};

/// The central differences of one tipJacobian call, as the columns of the
/// residual's and the tip pose's rates: F_x, P_x in the unknowns; F_rhs,
/// P_rhs in the actuations (3 per robot) and then the tip wrench probes.
/// A class because every difference shares the workspace, the scratch
/// residuals and these four matrices; each fills its own columns and leaves
/// the workspace's poses as the solve left them.
class TipDifferences {
 public:
  TipDifferences(const System& system, const std::vector<Actuation>& q, const SolveOptions& options,
                 Workspace::Impl& w, int robot, int probes)
      : system_(system),
        q_(q),
        options_(options),
        w_(w),
        robot_(robot),
        probes_(probes),
        L_(w.scales.length_mm),
        n_(w.n),
        robots_(static_cast<int>(system.robots().size())),
        columns_(3 * robots_),
        lanes_(w.integrator == Integrator::kMagnus),  // Kirchhoff or Cosserat lanes, robot by robot
        F_x_(n_, n_),
        F_rhs_(n_, columns_ + probes_),
        P_x_(6, n_),
        P_rhs_(6, columns_ + probes_),
        r_plus_(n_),
        r_minus_(n_),
        lane_r_(n_, kLanes) {}

  /// The tip pose of the last sweep of the tip robot (solver units).
  Transform tipPose() const {
    const RobotWork& tip_work = w_.robots[robot_];
    return tip_work.sweep.pieces[tip_work.piece_count - 1].pose_end;
  }

  void unknownColumns();
  void actuationColumns();
  void probeColumns();
  void linearise(const Transform& tip, TipJacobian& out) const;

 private:
  // Pose difference of two perturbed tips, per unit of the perturbation:
  // position in mm, rotation as a world-frame rotation vector. Out of line:
  // inlined, GCC fuses the multiply-adds of plus.R * minus.R^T differently
  // at each call, and the rotation rates' last bits (exact zeros of a
  // planar case) would depend on the caller.
  [[gnu::noinline]] Vec6 poseRate(const Transform& plus, const Transform& minus, double two_h) const {
    Vec6 d;
    d.head<3>() = (plus.p - minus.p) * (L_ / two_h);
    d.tail<3>() = so3Log(plus.R * minus.R.transpose()) / two_h;
    return d;
  }
  // The residual and tip rates of one pair of sweeps into column `column`.
  void storeColumn(Eigen::MatrixXd& rates, Eigen::MatrixXd& pose_rates, int column, const Transform& plus,
                   const Transform& minus, double two_h) {
    rates.col(column) = (r_plus_ - r_minus_) / two_h;
    pose_rates.col(column) = poseRate(plus, minus, two_h);
  }
  template <class Perturbation>
  void centralLanes(Perturbation& perturb, const double* h, int count, uint64_t mask, Eigen::MatrixXd& rates,
                    Eigen::MatrixXd& pose_rates, int first_column);
  void unknownBlockLanes(const UnknownBlock& block, uint64_t mask);
  void unknownBlockSweeps(const UnknownBlock& block, uint64_t mask);
  void turnedPair(int i, double two_h, Transform& plus, Transform& minus);
  bool insertedPair(int i, Transform& plus, Transform& minus);
  void resweptPair(int i, Transform& plus, Transform& minus);

  const System& system_;
  const std::vector<Actuation>& q_;
  const SolveOptions& options_;
  Workspace::Impl& w_;
  const int robot_;
  const int probes_;
  const double L_;
  const int n_;
  const int robots_;
  const int columns_;
  const bool lanes_;
  Eigen::MatrixXd F_x_, F_rhs_, P_x_, P_rhs_;
  Eigen::VectorXd r_plus_, r_minus_;
  std::vector<Actuation> qp_, qm_;  // the two sides of an actuation difference
  Eigen::MatrixXd lane_r_;
  Transform lane_tips_[kLanes];
};

// Central differences of 2 * count perturbations acting on `mask`, as
// lanes (plus steps first, then minus): column k of the rates to rates.col(k).
template <class Perturbation>
void TipDifferences::centralLanes(Perturbation& perturb, const double* h, int count, uint64_t mask,
                                  Eigen::MatrixXd& rates, Eigen::MatrixXd& pose_rates, int first_column) {
  Eigen::MatrixXd res(n_, 2 * count);
  std::vector<Transform> tips(2 * count);
  for (int start = 0; start < 2 * count; start += kLanes) {
    const int batch = std::min(kLanes, 2 * count - start);
    auto shifted = perturb.shifted(start);
    w_.evaluateLanes(shifted, batch, mask, lane_r_, robot_, lane_tips_);
    w_.restorePoses(mask);
    for (int l = 0; l < batch; ++l) {
      res.col(start + l) = lane_r_.col(l);
      tips[start + l] = lane_tips_[l];
    }
  }
  w_.updateObjectPoses();
  for (int k = 0; k < count; ++k) {
    rates.col(first_column + k) = (res.col(k) - res.col(count + k)) / (2.0 * h[k]);
    pose_rates.col(first_column + k) = poseRate(tips[k], tips[count + k], 2.0 * h[k]);
  }
}

/// F_x and P_x, block by block: an unknown block moves only the robots of
/// its mask, so only they are swept again.
void TipDifferences::unknownColumns() {
  const auto& blocks = system_.unknownBlocks();
  for (size_t b = 0; b < blocks.size(); ++b) {
    if (lanes_)
      unknownBlockLanes(blocks[b], w_.block_robots[b]);
    else
      unknownBlockSweeps(blocks[b], w_.block_robots[b]);
  }
}

// x +- h e_j for the block's six unknowns, twelve lanes.
void TipDifferences::unknownBlockLanes(const UnknownBlock& block, uint64_t mask) {
  int columns_pm[12];
  double deltas_pm[12];
  double h[6];
  for (int k = 0; k < 6; ++k) {
    const int j = block.offset + k;
    h[k] = 1e-5 * std::max(1.0, std::abs(w_.x(j)));
    columns_pm[k] = columns_pm[6 + k] = j;
    deltas_pm[k] = h[k];
    deltas_pm[6 + k] = -h[k];
  }
  Workspace::Impl::ColumnSteps perturb{columns_pm, deltas_pm};
  centralLanes(perturb, h, 6, mask, F_x_, P_x_, block.offset);
}

// x +- h e_j for the block's six unknowns, one sweep each (no lanes for
// this integrator).
void TipDifferences::unknownBlockSweeps(const UnknownBlock& block, uint64_t mask) {
  for (int k = 0; k < 6; ++k) {
    const int j = block.offset + k;
    const double xj = w_.x(j);
    const double h = 1e-5 * std::max(1.0, std::abs(xj));
    w_.x(j) = xj + h;
    w_.evaluate(w_.x, r_plus_, mask);
    const Transform plus = tipPose();
    w_.restorePoses(mask);
    w_.x(j) = xj - h;
    w_.evaluate(w_.x, r_minus_, mask);
    const Transform minus = tipPose();
    w_.restorePoses(mask);
    w_.x(j) = xj;
    storeColumn(F_x_, P_x_, j, plus, minus, 2.0 * h);
  }
}

/// The actuation columns of F_rhs and P_rhs: each input of each robot moves
/// that robot alone, by the cheapest sweep that changes it.
void TipDifferences::actuationColumns() {
  for (int i = 0; i < robots_; ++i) {
    for (int a = 0; a < 3; ++a) {
      const double two_h = actuationDifference(system_, q_, i, a, kActuationSteps[a], true, qp_, qm_);
      Transform plus, minus;
      if (a == 1)
        turnedPair(i, two_h, plus, minus);
      else if (a != 0 || !insertedPair(i, plus, minus))
        resweptPair(i, plus, minus);
      storeColumn(F_rhs_, P_rhs_, 3 * i + a, plus, minus, two_h);
    }
  }
}

// A rotation turns the rod rigidly: no sweep needed.
void TipDifferences::turnedPair(int i, double two_h, Transform& plus, Transform& minus) {
  const uint64_t mask = uint64_t{1} << i;
  w_.turnedResidual(i, two_h / 2.0, r_plus_);
  plus = tipPose();
  w_.restorePoses(mask);
  w_.turnedResidual(i, -two_h / 2.0, r_minus_);
  minus = tipPose();
  w_.restorePoses(mask);
  w_.updateObjectPoses();
}

// An insertion that keeps the step layout changes only the base's partial
// step: no full sweep for its plus side (and for its minus side unless that
// one changes the layout). False, with nothing changed, when the plus side
// changes the layout.
bool TipDifferences::insertedPair(int i, Transform& plus, Transform& minus) {
  const uint64_t mask = uint64_t{1} << i;
  if (!w_.insertedResidual(i, q_[i].insertion_mm, qp_[i].insertion_mm, options_.max_step_mm, r_plus_))
    return false;
  plus = tipPose();
  w_.restorePoses(mask);
  if (!w_.insertedResidual(i, q_[i].insertion_mm, qm_[i].insertion_mm, options_.max_step_mm, r_minus_)) {
    w_.setupRobots(qm_, options_);
    w_.evaluate(w_.x, r_minus_, mask);
    w_.setupRobots(q_, options_);
  }
  minus = tipPose();
  w_.restorePoses(mask);
  w_.updateObjectPoses();
  return true;
}

// Both sides swept in full. (The layout of robot i may change with its
// insertion: restore the nominal one before restoring its saved poses.)
void TipDifferences::resweptPair(int i, Transform& plus, Transform& minus) {
  const uint64_t mask = uint64_t{1} << i;
  w_.setupRobots(qp_, options_);
  w_.evaluate(w_.x, r_plus_, mask);
  plus = tipPose();
  w_.setupRobots(qm_, options_);
  w_.evaluate(w_.x, r_minus_, mask);
  minus = tipPose();
  w_.setupRobots(q_, options_);
  w_.restorePoses(mask);
}

/// Tip wrench probes in the tip's local frame (solver units), the columns
/// after the actuations'; tipJacobian maps them to the world frame. Around
/// zero extra load the local components of a dead load are R_tip^T W to
/// first order.
void TipDifferences::probeColumns() {
  w_.probe_robot = robot_;
  const uint64_t mask = uint64_t{1} << robot_;
  if (lanes_ && probes_ > 0) {
    // +- h on each of the six wrench components at the tip.
    ProbeSteps perturb{&w_, 1e-6};
    const double h[6] = {1e-6, 1e-6, 1e-6, 1e-6, 1e-6, 1e-6};
    centralLanes(perturb, h, 6, mask, F_rhs_, P_rhs_, columns_);
  }
  for (int k = 0; k < probes_ && !lanes_; ++k) {
    const double h = 1e-6;
    w_.probe_wrench.setZero();
    w_.probe_wrench(k) = h;
    w_.evaluate(w_.x, r_plus_, mask);
    const Transform plus = tipPose();
    w_.restorePoses(mask);
    w_.probe_wrench(k) = -h;
    w_.evaluate(w_.x, r_minus_, mask);
    const Transform minus = tipPose();
    w_.restorePoses(mask);
    storeColumn(F_rhs_, P_rhs_, columns_ + k, plus, minus, 2.0 * h);
  }
  w_.probe_robot = -1;
  w_.probe_wrench.setZero();
}

/// Implicit function theorem on the differences: d pose = (P_rhs - P_x
/// F_x^-1 F_rhs) d input, and the unknowns' own sensitivity; the compliance
/// from the probe columns, mapped from local solver-unit probes to a world
/// force (N) and moment (N*mm).
void TipDifferences::linearise(const Transform& tip, TipJacobian& out) const {
  Eigen::MatrixXd total = P_rhs_;
  Eigen::MatrixXd dx_dinput = Eigen::MatrixXd::Zero(n_, columns_ + probes_);
  if (n_ > 0) {
    dx_dinput = -F_x_.partialPivLu().solve(F_rhs_);
    total.noalias() += P_x_ * dx_dinput;
  }
  out.actuation = total.leftCols(columns_);
  // The unknowns' sensitivity in SolverState units (N, N*mm, rad).
  out.unknowns_per_actuation = dx_dinput.leftCols(columns_);
  out.coupling_jacobian = F_x_;
  w_.rowsToPhysical(out.unknowns_per_actuation);
  const double F = w_.scales.force_n(), M = w_.scales.moment_nmm();
  if (probes_ > 0) {
    const Mat6 per_local = total.rightCols<6>();
    Mat6 world_to_local = Mat6::Zero();
    world_to_local.topLeftCorner<3, 3>() = tip.R.transpose() / F;
    world_to_local.bottomRightCorner<3, 3>() = tip.R.transpose() / M;
    out.compliance = per_local * world_to_local;
  }
}

}  // namespace

TipJacobian tipJacobian(const System& system, const std::vector<Actuation>& q, const SolveOptions& options,
                        Workspace& ws, int robot) {
  TipJacobianOptions request;
  request.robot = robot;
  return tipJacobian(system, q, options, ws, request);
}

TipJacobian tipJacobian(const System& system, const std::vector<Actuation>& q, const SolveOptions& options,
                        Workspace& ws, const TipJacobianOptions& request) {
  const int robot = request.robot;
  Workspace::Impl& w = ws.impl();
  if (w.system != &system)
    throw std::invalid_argument("ccr::tipJacobian: the workspace was made for another System");
  if (robot < 0 || robot >= static_cast<int>(system.robots().size()))
    throw std::invalid_argument("ccr::tipJacobian: no robot " + std::to_string(robot));
  const int sweeps_before = w.summary.sweeps;

  TipJacobian out;
  out.converged = w.summary.converged;
  out.robot = robot;
  for (const Robot& r : system.robots())
    for (const char* a : {".insertion_mm", ".rotation_rad", ".curvature_per_mm"})
      out.columns.push_back(r.name + a);

  w.t = 1.0;
  w.setupRobots(q, options);
  w.evaluate(w.x, w.r);
  TipDifferences d(system, q, options, w, robot, request.compliance ? 6 : 0);
  const Transform tip = d.tipPose();
  out.tip = {tip.p * w.scales.length_mm, Quat(tip.R)};
  w.savePoses();
  d.unknownColumns();
  d.actuationColumns();
  d.probeColumns();
  d.linearise(tip, out);

  // Leave the workspace describing the solve.
  w.evaluate(w.x, w.r);
  out.sweeps = w.summary.sweeps - sweeps_before;
  w.summary.sweeps = sweeps_before;
  return out;
}

}  // namespace ccr
