// The coupled solve. Pieces, in the order a solve uses them:
//  - setupRobots: actuation -> rod pieces in solver units (SND or unscaled)
//  - evaluate: unknowns x at path parameter t -> point loads in every robot's
//    local frame -> backward/forward sweeps -> residual (model.md Sec. 4, 9)
//  - lm: Levenberg-Marquardt with Marquardt scaling on x at fixed t
//  - followAssemblyPath: predictor-corrector continuation in t from the free
//    robots (t = 0, x known exactly) to the assembled system (t = 1)
#include "ccr/solver.hpp"

#include <Eigen/Cholesky>
#include <Eigen/LU>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <stdexcept>

#include "ccr/jacobian.hpp"
#include "ccr/rod.hpp"
#include "ccr/rod_lanes.hpp"
#include "ccr/rod_pair.hpp"
#include "eigenvalues.hpp"
#include "normal_equations.hpp"

namespace ccr {
namespace {

/// Solver units: lengths in L, forces in EI/L^2, moments in EI/L (eq. 12).
struct Scales {
  double length_mm = 1.0;
  double rigidity_nmm2 = 1.0;
  double force_n() const { return rigidity_nmm2 / (length_mm * length_mm); }
  double moment_nmm() const { return rigidity_nmm2 / length_mm; }
};

Scales sndScales(const System& system, const SolveOptions& options) {
  Scales s;
  s.length_mm = options.length_scale_mm > 0.0 ? options.length_scale_mm : system.sndLengthScale_mm();
  s.rigidity_nmm2 =
      options.rigidity_scale_nmm2 > 0.0 ? options.rigidity_scale_nmm2 : system.sndRigidityScale_nmm2();
  return s;
}

Scales solverScales(const System& system, const SolveOptions& options) {
  if (options.formulation == Formulation::kUnscaled) return Scales{};
  return sndScales(system, options);
}

/// Q = Rz(twist) * exp(swing) with the swing normal to e3: how an open
/// AXIAL_REVOLUTE gap is split into the part the assembly path closes (the
/// swing) and the free axial angle. model.md Sec. 9 speaks of "the first two
/// components" of log(Q); measured that way the path from the free robots of
/// the public revolute case passes within a hair of a singular point (det J
/// dips to a tenth of its start near t = 0.047) and ends on another
/// equilibrium (-88.2, 74.2, 55.4) mm once the steps are fine, while this
/// split follows a regular path to the published one for any step count, as
/// the independent reference solver in tests/reference also finds.
void twistSwing(const Mat3& Q, double& twist, Vec3& swing) {
  // First the swing-first split Q = exp(s') Rz(twist): s' turns e3 onto Q e3
  // by the shortest way. Then exp(s') Rz(t) = Rz(t) exp(Rz(-t) s').
  const Vec3 z = Q.col(2);
  const Vec3 axis = Vec3::UnitZ().cross(z);
  const double sine = axis.norm();
  const double angle = std::atan2(sine, z.z());
  const Vec3 swing_first = sine > 1e-300 ? Vec3(axis * (angle / sine)) : Vec3::Zero();
  const Mat3 T = so3Exp(swing_first).transpose() * Q;
  twist = std::atan2(T(1, 0), T(0, 0));
  swing = rotZ(-twist) * swing_first;
}

/// Forward-difference columns swept together (rod_lanes.hpp): eight fill one
/// AVX-512 register of doubles; measured, eight lanes cost 1.3 single sweeps
/// on this machine where six cost 3.2.
constexpr int kLanes = 8;

struct RobotWork {
  std::vector<RodPiece> pieces;
  std::vector<rod::LaneJump<kLanes>> lane_jumps;
  rod::LaneSweep<kLanes> lanes;
  std::vector<Vec6> jumps;            // per piece end, local frame, solver units
  std::vector<int> segment_piece;     // piece whose distal end is segment j's end
  std::vector<Transform> saved_ends;  // poses at piece ends of the base point (FD)
  RodSweep sweep;
  Transform base;
  int piece_count = 0;

  const Transform& segmentEnd(int segment) const { return sweep.pieces[segment_piece[segment]].pose_end; }
};

/// Robot i's actuation input a (0 insertion mm, 1 rotation rad, 2 knob 1/mm).
template <class Actuations>
auto& actuationInput(Actuations& q, int i, int a) {
  return a == 0 ? q[i].insertion_mm : a == 1 ? q[i].rotation_rad : q[i].curvature_per_mm;
}

/// Sets qp and qm (copies of q) to the two sides of a difference of step h
/// in robot i's input a: q + h and q - h (central), or q + h and q itself
/// (forward). One-sided where the insertion would leave [0, shaft length].
/// Returns qp's input minus qm's.
double actuationDifference(const System& system, const std::vector<Actuation>& q, int i, int a, double h,
                           bool central, std::vector<Actuation>& qp, std::vector<Actuation>& qm) {
  qp = q;
  qm = q;
  double& vp = actuationInput(qp, i, a);
  double& vm = actuationInput(qm, i, a);
  const double v = vp;
  if (a != 0) {
    vp = v + h;
    if (central) vm = v - h;
  } else {
    const double hi = system.robots()[i].segments.front().length_mm;
    if (central) {
      vp = std::min(hi, v + h);
      vm = std::max(0.0, v - h);
    } else if (v + h <= hi) {
      vp = v + h;
    } else {
      vm = v - h;
    }
  }
  return vp - vm;
}

/// The inserted shaft's layout (setupRobots): whole steps of max_step_mm
/// from its distal end, their total length returned here, and one partial
/// step at the base for what is left, if anything is.
double shaftWholeSteps_mm(double length_mm, double max_step_mm) {
  return std::floor(length_mm / max_step_mm + 1e-12) * max_step_mm;
}
bool shaftHasPartialStep(double length_mm, double max_step_mm) {
  const double whole = shaftWholeSteps_mm(length_mm, max_step_mm);
  return whole > 0.0 && length_mm - whole > 1e-12 * max_step_mm;
}

/// Actuation steps of the differences: small against each input's range,
/// large against the rounding of one sweep.
constexpr double kActuationSteps[3] = {1e-4, 1e-6, 1e-7};  // mm, rad, 1/mm

}  // namespace

struct Workspace::Impl {
  const System* system = nullptr;
  int n = 0;
  std::vector<RobotWork> robots;
  Scales scales;
  Scales snd;  // for the formulation-independent convergence measure
  Integrator integrator = Integrator::kMagnus;
  double t = 1.0;

  // Path data, per coupling (solver units).
  std::vector<Vec3> gap_position_free;
  std::vector<Vec3> gap_orientation_free;  // free robots: log((R_a R_rel)^T R_b), or the revolute swing
  // exp((1 - t) gap_orientation_free) at open_rotation_t: the same for every
  // lane and corrector iteration at one t, so computed once per t.
  std::vector<Mat3> open_rotation;
  double open_rotation_t = NAN;
  std::vector<Mat3> transfer_R;       // prescribed relative rotation of b in a's frame
  std::vector<Vec3> transfer_r;       // prescribed offset of b in a's frame
  std::vector<Mat3> lane_transfer_R;  // the same per lane of evaluateLanes: [lane * couplings + c]
  std::vector<Vec3> lane_transfer_r;
  std::vector<Vec6> wrench_on_b;    // (N, M), b's frame, solver units
  std::vector<Vec6> object_wrench;  // on each object, object frame, about its origin
  std::vector<Transform> object_pose;
  std::vector<uint64_t> block_robots;  // robots each unknown block acts on
  std::vector<int> load_block_offset;  // per load: its block's offset, -1 if LOCAL

  Eigen::VectorXd x, r, x_trial, r_trial, x_start, x_pred, tangent, tangent_before, path_curvature, g, dx,
      diag, weights, r_t;
  Eigen::MatrixXd J, A;
  Eigen::MatrixXd lane_residuals;  // n x kLanes
  Eigen::LDLT<Eigen::MatrixXd> ldlt;
  Eigen::MatrixXd cholesky;  // ldltSolveInPlace's factor
  Eigen::PartialPivLU<Eigen::MatrixXd> lu;
  // spectrum(): J's copy (overwritten) and its eigenvalues.
  Eigen::MatrixXd spectrum_scratch;
  Eigen::VectorXd eigen_re, eigen_im;

  std::vector<Actuation> q_solved;  // the actuation of the last solve
  RodSweep base_step;               // insertedResidual(): the base's partial step
  Eigen::VectorXd x_predicted;      // a warm state's prediction, physical units
  double max_step_mm = 0.0;         // the step layout of the last setupRobots
  // motionTangent()'s scratch
  Eigen::MatrixXd motion_rates, motion_tangent;
  Eigen::VectorXd r_moved;
  Eigen::VectorXd dq;  // q - the warm state's actuation

  SolveSummary summary;
  bool jacobian_fresh = false;
  int probe_robot = -1;              // tipJacobian: an extra tip load on this robot
  Vec6 probe_wrench = Vec6::Zero();  // local frame, solver units  // J is an exact forward difference at x

  explicit Impl(const System& sys) : system(&sys), n(sys.unknownCount()), ldlt(n), lu(n) {
    robots.resize(sys.robots().size());
    for (size_t i = 0; i < robots.size(); ++i) {
      const int segments = static_cast<int>(sys.robots()[i].segments.size());
      robots[i].segment_piece.resize(segments);
    }
    const size_t couplings = sys.couplings().size();
    gap_position_free.assign(couplings, Vec3::Zero());
    gap_orientation_free.assign(couplings, Vec3::Zero());
    open_rotation.assign(couplings, Mat3::Identity());
    transfer_R.assign(couplings, Mat3::Identity());
    transfer_r.assign(couplings, Vec3::Zero());
    lane_transfer_R.assign(couplings * kLanes, Mat3::Identity());
    lane_transfer_r.assign(couplings * kLanes, Vec3::Zero());
    wrench_on_b.assign(couplings, Vec6::Zero());
    object_wrench.assign(sys.objects().size(), Vec6::Zero());
    object_pose.assign(sys.objects().size(), Transform{});
    for (Eigen::VectorXd* v : {&x, &r, &x_trial, &r_trial, &x_start, &x_pred, &tangent, &tangent_before,
                               &path_curvature, &g, &dx, &diag, &weights, &r_t, &x_predicted})
      v->setZero(n);
    dq.setZero(3 * static_cast<int>(sys.robots().size()));
    base_step.reserve(1, 1);
    q_solved.resize(sys.robots().size());
    J.setZero(n, n);
    spectrum_scratch.setZero(n, n);
    cholesky.setZero(n, n);
    eigen_re.setZero(n);
    eigen_im.setZero(n);
    lane_residuals.setZero(n, kLanes);
    A.setZero(n, n);
    load_block_offset.assign(sys.loads().size(), -1);
    for (const UnknownBlock& block : sys.unknownBlocks())
      if (block.kind == UnknownBlock::kWorldLoad) load_block_offset[block.index] = block.offset;
    for (const UnknownBlock& block : sys.unknownBlocks()) {
      uint64_t mask = 0;
      auto addPoint = [&](const PointRef& p) {
        if (p.isObject()) {
          const Coupling& d = sys.couplings()[sys.objects()[p.object].defining_coupling];
          mask |= uint64_t{1} << d.b.robot;
        } else {
          mask |= uint64_t{1} << p.robot;
        }
      };
      if (block.kind == UnknownBlock::kCoupling) {
        addPoint(sys.couplings()[block.index].a);
        addPoint(sys.couplings()[block.index].b);
      } else {
        addPoint(sys.loads()[block.index].at);
      }
      block_robots.push_back(mask);
    }
  }

  const SolveOptions* active_options = nullptr;  // the solve in progress

  bool stopRequested() const {
    if (!active_options) return false;
    if (active_options->cancel && active_options->cancel->load(std::memory_order_relaxed)) return true;
    return active_options->deadline != std::chrono::steady_clock::time_point::max() &&
           std::chrono::steady_clock::now() >= active_options->deadline;
  }

  // ---- set-up for one actuation and options --------------------------------

  /// Rod pieces of every robot in solver units: one piece per segment, or, for
  /// shape output, segments split at the sample points `samples_mm`.
  void setupRobots(const std::vector<Actuation>& q, const SolveOptions& options,
                   const std::vector<double>* samples_mm = nullptr) {
    integrator = options.integrator;
    max_step_mm = options.max_step_mm;
    const double L = scales.length_mm, EI = scales.rigidity_nmm2;
    for (size_t i = 0; i < robots.size(); ++i) {
      const Robot& robot = system->robots()[i];
      RobotWork& work = robots[i];
      double total_mm = q[i].insertion_mm;
      for (size_t j = 1; j < robot.segments.size(); ++j) total_mm += robot.segments[j].length_mm;
      const int segments = static_cast<int>(robot.segments.size());
      int pieces = segments + 1;  // + the inserted shaft's partial step
      if (samples_mm) pieces += static_cast<int>(samples_mm[i].size());
      if (static_cast<int>(work.pieces.size()) < pieces) {
        work.pieces.resize(pieces);
        work.jumps.resize(pieces);
        work.saved_ends.resize(pieces);
        work.lane_jumps.resize(pieces);
      }
      int piece = 0, steps_total = 0;
      double start_mm = 0.0;
      size_t next_sample = 0;
      for (int j = 0; j < segments; ++j) {
        const Segment& seg = robot.segments[j];
        const double length_mm = j == 0 ? q[i].insertion_mm : seg.length_mm;
        const double end_mm = start_mm + length_mm;
        Vec3 u0 = seg.precurvature_per_mm;
        if (seg.steerable) u0.y() += q[i].curvature_per_mm;
        const Vec3 compliance =
            Vec3(EI / seg.stiffness_nmm2.x(), EI / seg.stiffness_nmm2.y(), EI / seg.stiffness_nmm2.z());
        // Split points strictly inside this segment (shape output only).
        double piece_start_mm = start_mm;
        auto addPiece = [&](double piece_end_mm) {
          RodPiece& p = work.pieces[piece];
          const double len_mm = piece_end_mm - piece_start_mm;
          p.length = len_mm / L;
          p.compliance = compliance;
          p.precurvature = u0 * L;
          if (integrator == Integrator::kEuler) {
            const double share = total_mm > 0.0 ? len_mm / total_mm : 0.0;
            p.steps = std::max(1, static_cast<int>(std::lround(options.euler_elements_per_rod * share)));
          } else {
            p.steps = std::max(1, static_cast<int>(std::ceil(len_mm / options.max_step_mm - 1e-9)));
          }
          steps_total += p.steps;
          ++piece;
          piece_start_mm = piece_end_mm;
        };
        if (samples_mm) {
          const std::vector<double>& s = samples_mm[i];
          while (next_sample < s.size() && s[next_sample] <= start_mm) ++next_sample;
          while (next_sample < s.size() && s[next_sample] < end_mm) addPiece(s[next_sample++]);
        } else if (j == 0 && integrator != Integrator::kEuler) {
          // The inserted shaft: whole steps of max_step_mm from its distal end
          // and one partial step at the base, so that the discrete model is
          // continuous in the insertion (a step count that jumped with it
          // would make the tip jump by the discretisation error). The partial
          // step is a piece of its own with no load at its end.
          if (shaftHasPartialStep(length_mm, options.max_step_mm))
            addPiece(end_mm - shaftWholeSteps_mm(length_mm, options.max_step_mm));
        }
        addPiece(end_mm);
        work.segment_piece[j] = piece - 1;
        start_mm = end_mm;
      }
      work.piece_count = piece;
      work.sweep.reserve(piece, steps_total);
      work.lanes.reserve(piece, steps_total);
      work.base.R = robot.base.R * rotZ(q[i].rotation_rad);
      work.base.p = robot.base.p / L;
    }
  }

  void setupScales(const SolveOptions& options) {
    scales = solverScales(*system, options);
    snd = sndScales(*system, options);
    // Weights that express every residual in SND units for the stopping test.
    const double wp = scales.length_mm / snd.length_mm;
    const double wf = scales.force_n() / snd.force_n();
    const double wm = scales.moment_nmm() / snd.moment_nmm();
    for (const UnknownBlock& block : system->unknownBlocks()) {
      if (block.kind == UnknownBlock::kCoupling) {
        weights.segment<3>(block.offset).setConstant(wp);
        weights.segment<3>(block.offset + 3).setConstant(1.0);
      } else {
        weights.segment<3>(block.offset).setConstant(wf);
        weights.segment<3>(block.offset + 3).setConstant(wm);
      }
    }
  }

  // ---- the residual --------------------------------------------------------

  static Vec6 wrench(const Vec3& f, const Vec3& m) {
    Vec6 w;
    w << f, m;
    return w;
  }

  void addJump(const PointRef& p, const Vec6& w) {
    RobotWork& work = robots[p.robot];
    work.jumps[work.segment_piece[p.segment]] += w;
  }

  const Transform& pointPose(const PointRef& p) const {
    return p.isObject() ? object_pose[p.object] : robots[p.robot].segmentEnd(p.segment);
  }

  /// Point loads of every robot in local frames, from x and t. Fills the
  /// prescribed relative poses (transfer_R/r) used to pass a coupling wrench
  /// from b to a: the joint is a rigid massless link with the pose the path
  /// prescribes (model.md Sec. 9); at t = 1 it is (R_rel, r).
  void assembleLoads(const Eigen::VectorXd& xv) {
    const System& sys = *system;
    const double L = scales.length_mm;
    for (RobotWork& work : robots)
      for (int p = 0; p < work.piece_count; ++p) work.jumps[p].setZero();
    for (Vec6& w : object_wrench) w.setZero();
    const double open = 1.0 - t;  // fraction of each free gap still open
    if (open != 0.0 && !(open_rotation_t == t)) {
      for (size_t c = 0; c < sys.couplings().size(); ++c)
        open_rotation[c] = so3Exp(open * gap_orientation_free[c]);
      open_rotation_t = t;
    }

    for (const UnknownBlock& block : sys.unknownBlocks()) {
      const Vec6 xb = xv.segment<6>(block.offset);
      if (block.kind == UnknownBlock::kCoupling) {
        const int c = block.index;
        const Coupling& cp = sys.couplings()[c];
        Vec3 N = xb.head<3>(), M = xb.tail<3>();
        Mat3 R_ab = cp.R_rel;
        if (cp.kind == CouplingKind::kAxialRevolute) {
          // (R_a R_rel)^T R_b = Rz(axial angle) * exp(swing), swing normal to
          // e3: the swing is the gap that closes, the axial angle is free (an
          // unknown, in the slot of the axial moment, which is zero).
          const double axial_angle = M.z();
          R_ab = cp.R_rel * rotZ(axial_angle);
          if (open != 0.0) R_ab = R_ab * open_rotation[c];
          M.z() = 0.0;  // the joint transmits no moment about the shared axis
        } else if (open != 0.0) {
          R_ab = cp.R_rel * open_rotation[c];
        }
        const Vec3 r_ab = cp.offset_mm / L - open * gap_position_free[c];
        transfer_R[c] = R_ab;
        transfer_r[c] = r_ab;
        wrench_on_b[c] = wrench(N, M);
        addJump(cp.b, wrench_on_b[c]);
        const Vec3 F_a = -(R_ab * N);
        const Vec6 on_a = wrench(F_a, -(R_ab * M) + r_ab.cross(F_a));
        if (cp.a.isObject())
          object_wrench[cp.a.object] += on_a;
        else
          addJump(cp.a, on_a);
      }
    }
    const double F = scales.force_n(), Mm = scales.moment_nmm();
    int load_index = 0;
    for (const Load& load : sys.loads()) {
      Vec6 w;
      if (load.frame == LoadFrame::kLocal) {
        w = wrench(t * load.force_n / F, t * load.moment_nmm / Mm);
      } else {
        w = worldLoadLocal(xv, load_index);
      }
      if (load.at.isObject()) {
        const Vec3 p = load.point_mm / L;
        object_wrench[load.at.object] += wrench(w.head<3>(), w.tail<3>() + p.cross(w.head<3>()));
      } else {
        addJump(load.at, w);
      }
      ++load_index;
    }
    if (probe_robot >= 0) {
      RobotWork& work = robots[probe_robot];
      work.jumps[work.piece_count - 1] += probe_wrench;
    }
    // An object's defining coupling carries whatever keeps the object in
    // equilibrium: R_rel N1 = F_O, R_rel M1 + r x F_O = M_O.
    for (const Object& object : sys.objects()) {
      const int d = object.defining_coupling;
      const Coupling& cp = sys.couplings()[d];
      const Vec6& W = object_wrench[&object - sys.objects().data()];
      const Vec3 r = cp.offset_mm / L;
      const Vec3 N1 = cp.R_rel.transpose() * W.head<3>();
      const Vec3 M1 = cp.R_rel.transpose() * (W.tail<3>() - r.cross(W.head<3>()));
      transfer_R[d] = cp.R_rel;
      transfer_r[d] = r;
      wrench_on_b[d] = wrench(N1, M1);
      addJump(cp.b, wrench_on_b[d]);
    }
  }

  /// The local-frame components of WORLD load `load_index` (its unknown block).
  Vec6 worldLoadLocal(const Eigen::VectorXd& xv, int load_index) const {
    return xv.segment<6>(load_block_offset[load_index]);
  }

  void sweepRobots(uint64_t mask) {
    // Backward sweeps two robots at a time (rod_pair.hpp: about the cost of
    // one), except the Euler preset's.
    int waiting = -1;  // a robot in mask whose backward sweep waits for a partner
    for (size_t i = 0; i < robots.size(); ++i) {
      if (!(mask >> i & 1u)) continue;
      RobotWork& w = robots[i];
      if (integrator == Integrator::kEuler) {
        rod::sweepBackward(w.pieces.data(), w.piece_count, w.jumps.data(), integrator, w.sweep);
      } else if (waiting < 0) {
        waiting = static_cast<int>(i);
      } else {
        RobotWork& v = robots[waiting];
        rod::sweepBackwardPair(v.pieces.data(), v.piece_count, v.jumps.data(), v.sweep, w.pieces.data(),
                               w.piece_count, w.jumps.data(), w.sweep);
        waiting = -1;
      }
    }
    if (waiting >= 0) {
      RobotWork& v = robots[waiting];
      rod::sweepBackward(v.pieces.data(), v.piece_count, v.jumps.data(), integrator, v.sweep);
    }
    for (size_t i = 0; i < robots.size(); ++i) {
      if (!(mask >> i & 1u)) continue;
      RobotWork& w = robots[i];
      rod::sweepForward(w.pieces.data(), w.piece_count, w.base, integrator, w.sweep);
    }
    updateObjectPoses();
  }

  /// Objects follow the point of their defining coupling.
  void updateObjectPoses() {
    for (const Object& object : system->objects()) {
      const Coupling& cp = system->couplings()[object.defining_coupling];
      const Transform& b1 = robots[cp.b.robot].segmentEnd(cp.b.segment);
      Transform& O = object_pose[&object - system->objects().data()];
      O.R = b1.R * cp.R_rel.transpose();
      O.p = b1.p - O.R * (cp.offset_mm / scales.length_mm);
    }
  }

  void residual(const Eigen::VectorXd& xv, Eigen::VectorXd& out) const {
    const System& sys = *system;
    for (const UnknownBlock& block : sys.unknownBlocks()) {
      if (block.kind == UnknownBlock::kCoupling) {
        const int c = block.index;
        const Coupling& cp = sys.couplings()[c];
        const Transform& a = pointPose(cp.a);
        const Transform& b = pointPose(cp.b);
        out.segment<3>(block.offset) = a.R.transpose() * (b.p - a.p) - transfer_r[c];
        out.segment<3>(block.offset + 3) = so3Log(transfer_R[c].transpose() * a.R.transpose() * b.R);
      } else {
        const Load& load = sys.loads()[block.index];
        const Mat3& R = pointPose(load.at).R;
        const Vec6 local = xv.segment<6>(block.offset);
        out.segment<3>(block.offset) = R * local.head<3>() - t * load.force_n / scales.force_n();
        out.segment<3>(block.offset + 3) =
            R * local.tail<3>() - t * load.worldMoment(R) / scales.moment_nmm();
      }
    }
  }

  /// r(x, t) with robot i turned by a further `angle` (rad) about its base's
  /// axis, from its current poses and without a sweep: the loads of the
  /// backward sweep are all local, so an axial rotation of the whole catheter
  /// turns the swept rod rigidly (its base point and axis fixed). Leaves
  /// robot i's poses turned (restorePoses() undoes it).
  void turnedResidual(int i, double angle, Eigen::VectorXd& out) {
    RobotWork& work = robots[i];
    const Mat3 Q = so3Exp(angle * work.base.R.col(2));
    for (int p = 0; p < work.piece_count; ++p) {
      Transform& g = work.sweep.pieces[p].pose_end;
      g.p = work.base.p + Q * (g.p - work.base.p);
      g.R = Q * g.R;
    }
    updateObjectPoses();
    residual(x, out);
  }

  /// r(x, t) with robot i's insertion moved from `from_mm` to `to_mm`, from
  /// its current sweep, when only the partial step at the base changes with
  /// it (see setupRobots: whole steps from the shaft's distal end, one
  /// partial step at the base, no load at its end). Then the local-frame
  /// sweep of every other piece is unchanged: that one step is redone and
  /// the rest of the rod moves rigidly with its end, as the forward
  /// composition would move it. Returns false, changing nothing, when the
  /// layout changes in another way (a whole step more or less, no partial
  /// step): then a full sweep is needed. Leaves robot i's poses moved
  /// (restorePoses() undoes it).
  bool insertedResidual(int i, double from_mm, double to_mm, double step, Eigen::VectorXd& out) {
    if (integrator == Integrator::kEuler) return false;
    const double whole_mm = shaftWholeSteps_mm(to_mm, step);
    if (shaftWholeSteps_mm(from_mm, step) != whole_mm || !shaftHasPartialStep(from_mm, step) ||
        !shaftHasPartialStep(to_mm, step))
      return false;
    RobotWork& work = robots[i];
    if (work.piece_count < 2 || work.pieces[0].steps != 1) return false;
    RodPiece partial = work.pieces[0];
    partial.length = (to_mm - whole_mm) / scales.length_mm;
    const Vec6 y_end = work.sweep.pieces[1].y_start + work.jumps[0];
    rod::sweepBackward(&partial, 1, &y_end, integrator, base_step);
    rod::sweepForward(&partial, 1, work.base, integrator, base_step);
    const Transform moved = base_step.pieces[0].pose_end * work.sweep.pieces[0].pose_end.inverse();
    work.sweep.pieces[0].pose_end = base_step.pieces[0].pose_end;
    for (int p = 1; p < work.piece_count; ++p)
      work.sweep.pieces[p].pose_end = moved * work.sweep.pieces[p].pose_end;
    updateObjectPoses();
    residual(x, out);
    return true;
  }

  /// Full evaluation: r(x, t). Returns false if a sweep went non-finite.
  bool evaluate(const Eigen::VectorXd& xv, Eigen::VectorXd& out, uint64_t mask = ~uint64_t{0}) {
    assembleLoads(xv);
    sweepRobots(mask);
    ++summary.sweeps;
    residual(xv, out);
    return out.allFinite();
  }

  double measure(const Eigen::VectorXd& res) const {
    return n == 0 ? 0.0 : res.cwiseProduct(weights).cwiseAbs().maxCoeff();
  }

  void savePoses() {
    for (RobotWork& w : robots)
      for (int p = 0; p < w.piece_count; ++p) w.saved_ends[p] = w.sweep.pieces[p].pose_end;
  }
  void restorePoses(uint64_t mask) {
    for (size_t i = 0; i < robots.size(); ++i) {
      if (!(mask >> i & 1u)) continue;
      RobotWork& w = robots[i];
      for (int p = 0; p < w.piece_count; ++p) w.sweep.pieces[p].pose_end = w.saved_ends[p];
    }
  }

  /// A perturbation per lane for evaluateLanes: lane l moves the unknown
  /// columns[first + l] by deltas[first + l], except lane t_lane (if >= 0),
  /// which moves the path parameter *t by dt instead.
  struct ColumnSteps {
    const int* columns;
    const double* deltas;
    int first = 0;
    int t_lane = -1;
    double* t = nullptr;
    double dt = 0.0;
    double saved = 0.0;
    /// The same steps from entry `by` on (lanes of a later batch).
    ColumnSteps shifted(int by) const {
      ColumnSteps s = *this;
      s.first = by;
      return s;
    }
    void apply(Eigen::VectorXd& xv, int l) {
      if (l == t_lane) {
        saved = *t;
        *t = saved + dt;
        return;
      }
      saved = xv(columns[first + l]);
      xv(columns[first + l]) = saved + deltas[first + l];
    }
    void undo(Eigen::VectorXd& xv, int l) {
      if (l == t_lane)
        *t = saved;
      else
        xv(columns[first + l]) = saved;
    }
  };

  /// Residuals of up to kLanes perturbed problems (`perturb.apply(x, l)` /
  /// `undo`, acting on the robots in `mask` only), swept as lanes (Magnus
  /// integrator): residual l to out.col(l), and the pose of robot
  /// tip_robot's tip (if tips) to tips[l]. Leaves the robots in `mask`
  /// holding the last lane's poses (restorePoses() undoes it) and the loads
  /// of x. Returns false if a residual is not finite.
  template <class Perturbation>
  bool evaluateLanes(Perturbation& perturb, int count, uint64_t mask, Eigen::MatrixXd& out,
                     int tip_robot = -1, Transform* tips = nullptr) {
    const size_t couplings = system->couplings().size();
    for (int l = 0; l < kLanes; ++l) {
      // Lanes past `count` repeat the last one: valid numbers, results unused.
      const int source = std::min(l, count - 1);
      perturb.apply(x, source);
      assembleLoads(x);
      perturb.undo(x, source);
      for (size_t i = 0; i < robots.size(); ++i) {
        if (!(mask >> i & 1u)) continue;
        RobotWork& work = robots[i];
        for (int p = 0; p < work.piece_count; ++p)
          for (int k = 0; k < 6; ++k) work.lane_jumps[p].w[k][l] = work.jumps[p][k];
      }
      for (size_t c = 0; c < couplings; ++c) {
        lane_transfer_R[l * couplings + c] = transfer_R[c];
        lane_transfer_r[l * couplings + c] = transfer_r[c];
      }
    }
    for (size_t i = 0; i < robots.size(); ++i) {
      if (!(mask >> i & 1u)) continue;
      RobotWork& work = robots[i];
      rod::sweepBackwardLanes<kLanes>(work.pieces.data(), work.piece_count, work.lane_jumps.data(),
                                      work.lanes);
      rod::sweepForwardLanes<kLanes>(work.pieces.data(), work.piece_count, work.base, work.lanes);
    }
    summary.sweeps += count;
    bool finite = true;
    for (int l = 0; l < count; ++l) {
      for (size_t i = 0; i < robots.size(); ++i) {
        if (!(mask >> i & 1u)) continue;
        RobotWork& work = robots[i];
        for (int p = 0; p < work.piece_count; ++p) work.sweep.pieces[p].pose_end = work.lanes.end(p, l);
      }
      for (size_t c = 0; c < couplings; ++c) {
        transfer_R[c] = lane_transfer_R[l * couplings + c];
        transfer_r[c] = lane_transfer_r[l * couplings + c];
      }
      updateObjectPoses();
      perturb.apply(x, l);
      residual(x, r_trial);
      perturb.undo(x, l);
      finite &= r_trial.allFinite();
      out.col(l) = r_trial;
      if (tips) tips[l] = robots[tip_robot].sweep.pieces[robots[tip_robot].piece_count - 1].pose_end;
    }
    assembleLoads(x);
    return finite;
  }

  /// Forward-difference Jacobian at (x, t) with r = r(x, t) already known;
  /// each column re-sweeps only the robots its block acts on, the six
  /// columns of a block as lanes of one sweep (Magnus integrator).
  bool jacobian(bool with_t_rate = false) {
    savePoses();
    const auto& blocks = system->unknownBlocks();
    const uint64_t all_robots = robots.size() >= 64 ? ~uint64_t{0} : (uint64_t{1} << robots.size()) - 1;
    bool finite = true;
    t_rate_done = false;
    for (size_t b = 0; b < blocks.size(); ++b) {
      const uint64_t mask = block_robots[b];
      int columns[7];
      double steps[7];
      for (int k = 0; k < 6; ++k) {
        const int j = blocks[b].offset + k;
        const double xj = x(j);
        columns[k] = j;
        steps[k] = (xj + 1e-7 * std::max(1.0, std::abs(xj))) - xj;  // exactly representable
      }
      if (integrator == Integrator::kMagnus) {
        // A seventh, unperturbed lane is the base of the differences: the
        // lanes' rounding then cancels exactly. The eighth, if asked and
        // this block's sweep covers every robot, is the path rate dr/dt.
        columns[6] = columns[0];
        steps[6] = 0.0;
        const bool t_lane = with_t_rate && !t_rate_done && (mask & all_robots) == all_robots;
        ColumnSteps perturb{columns, steps};
        if (t_lane) {
          perturb.t_lane = 7;
          perturb.t = &t;
          perturb.dt = kTangentStep;
        }
        finite &= evaluateLanes(perturb, t_lane ? 8 : 7, mask, lane_residuals);
        for (int k = 0; k < 6; ++k)
          J.col(columns[k]) = (lane_residuals.col(k) - lane_residuals.col(6)) / steps[k];
        if (t_lane) {
          r_t = (lane_residuals.col(7) - lane_residuals.col(6)) / kTangentStep;
          t_rate_done = true;
        }
        restorePoses(mask);
        updateObjectPoses();
        continue;
      }
      for (int k = 0; k < 6; ++k) {
        const int j = columns[k];
        const double xj = x(j);
        x(j) = xj + steps[k];
        finite &= evaluate(x, r_trial, mask);
        J.col(j) = (r_trial - r) / steps[k];
        x(j) = xj;
        restorePoses(mask);
      }
    }
    // Leave the workspace describing x itself (loads and transfers).
    assembleLoads(x);
    updateObjectPoses();
    return finite;
  }

  /// Largest angle between the predicted and the exact tangent at the end of
  /// an accepted path step. Measured against paths of 512 equal steps on
  /// 2 x 3000 random actuations of the paper pair: without the check 1 draw
  /// ended on another equilibrium unflagged and 1 flagged; at 45 degrees none
  /// unflagged and 1 flagged, for 8% more time on those draws (none on the
  /// paper case); 30 degrees costs 23%.
  static constexpr double kMaxTangentTurnDeg = 45.0;

  /// Largest mismatch, relative to the step's move, between the move x1 - x0
  /// of an accepted path step and the trapezoidal rule on the exact tangents
  /// at its ends, (t1 - t0) (x0' + x1') / 2. A smooth piece of one branch
  /// keeps it small (0.003-0.13 on the steps of the draw the test pins); a
  /// step past a fold lands on a branch whose tangent has nothing to do
  /// with the one it left (2.8 there), and the spectrum need not see it.
  /// At the smallest step it is a snap-through, and flagged. On 2 x 3000
  /// random draws of the paper pair: no change where a path of 512 equal
  /// steps converges, except one more flag on a draw that ends on its
  /// equilibrium; of the 25 draws where that path fails at a fold, one
  /// that ended unflagged is flagged now (the only unflagged answer left
  /// that the reference could not confirm), and one flagged answer became a
  /// failure.
  static constexpr double kMaxTrapezoidMismatch = 0.5;

  /// Forward-difference step in the path parameter for dr/dt.
  static constexpr double kTangentStep = 1e-7;
  bool t_rate_done = false;  // the last jacobian(true) left dr/dt in r_t

  // ---- Levenberg-Marquardt ---------------------------------------------------

  static constexpr double kCloseLambda = 1e-9;  // start near a solution
  static constexpr double kBlindLambda = 1e-3;  // start from a guess
  struct LmResult {
    bool converged = false;
    Termination termination = Termination::kMaxIterations;
    int iterations = 0;
  };

  /// LM at fixed t from x (r must be r(x, t)). Damping lambda * D with D the
  /// running max of diag(J^T J) (Marquardt scaling, More's safeguard).
  /// `lambda0`: small when x is known to be close (a path corrector, a warm
  /// start), the textbook 1e-3 from a blind guess. With `jacobian_valid` the
  /// J in the workspace is reused; after every step J gets Broyden's rank-1
  /// update, and a fresh forward-difference J is taken only when a step is
  /// rejected or the residual fell by less than half: most iterations then
  /// cost one sweep instead of n + 1.
  LmResult lm(double tolerance, int max_iterations, double lambda0, bool jacobian_valid) {
    // The normal equations of a few unknowns cost more in Eigen's
    // dynamic-size dispatch than in arithmetic: the common sizes (one
    // coupling; two couplings or a world load) get loops of fixed length.
    switch (n) {
      case 6:
        return lmSized<6>(tolerance, max_iterations, lambda0, jacobian_valid);
      case 12:
        return lmSized<12>(tolerance, max_iterations, lambda0, jacobian_valid);
      default:
        return lmSized<Eigen::Dynamic>(tolerance, max_iterations, lambda0, jacobian_valid);
    }
  }

  /// lm() with the unknown count N fixed at compile time (or Eigen::Dynamic).
  template <int N>
  LmResult lmSized(double tolerance, int max_iterations, double lambda0, bool jacobian_valid) {
    using Matrix = Eigen::Matrix<double, N, N>;
    using Vector = Eigen::Matrix<double, N, 1>;
    // Views of the workspace's buffers (x and r swap theirs with the trial's
    // on an accepted step, so they are viewed where used).
    const auto view = [this](Eigen::VectorXd& v) { return Eigen::Map<Vector>(v.data(), n); };
    Eigen::Map<Matrix> Jm(J.data(), n, n), Am(A.data(), n, n);
    Eigen::Map<Vector> gm(g.data(), n), dxm(dx.data(), n), diagm(diag.data(), n);
    const Eigen::Map<const Vector> weightm(weights.data(), n);
    const auto measured = [&](Eigen::VectorXd& v) {
      return view(v).cwiseProduct(weightm).cwiseAbs().maxCoeff();
    };
    LmResult res;
    if (stopRequested()) {
      res.termination = Termination::kCancelled;
      return res;
    }
    double cost = 0.5 * view(r).squaredNorm();
    double lambda = lambda0, nu = 2.0;
    bool need_jacobian = !jacobian_valid;
    diagm.setZero();
    for (;;) {
      if (measured(r) <= tolerance) {
        res.converged = true;
        res.termination = Termination::kConverged;
        return res;
      }
      if (res.iterations >= max_iterations) {
        res.termination = Termination::kMaxIterations;
        return res;
      }
      if (res.iterations > 0 && stopRequested()) {
        res.termination = Termination::kCancelled;
        return res;
      }
      ++res.iterations;
      const bool fresh = need_jacobian;
      if (need_jacobian) {
        if (!jacobian()) {
          res.termination = Termination::kNonFinite;
          return res;
        }
        jacobian_fresh = true;
        need_jacobian = false;
        // A fresh Jacobian is the longest stretch without a look at the stop
        // request: look again before the trial sweep.
        if (stopRequested()) {
          res.termination = Termination::kCancelled;
          return res;
        }
      }
      Am.noalias() = Jm.transpose() * Jm;
      gm.noalias() = Jm.transpose() * view(r);
      for (int i = 0; i < n; ++i) diagm(i) = std::max(diagm(i), std::max(Am(i, i), 1e-30));
      for (;;) {
        for (int i = 0; i < n; ++i) Am(i, i) += lambda * diagm(i);
        dxm = -gm;
        if (!ldltSolveInPlace<N>(A.data(), cholesky.data(), dx.data(), n)) {
          ldlt.compute(A);  // (nearly) singular: the pivoting factorisation
          dx = -g;
          ldlt.solveInPlace(dx);
        }
        for (int i = 0; i < n; ++i) Am(i, i) -= lambda * diagm(i);
        view(x_trial) = view(x) + dxm;
        const bool finite = dxm.allFinite() && evaluate(x_trial, r_trial);
        const double cost_trial = finite ? 0.5 * view(r_trial).squaredNorm() : INFINITY;
        // Predicted reduction of the linear model: dx^T (lambda D dx - g) / 2.
        const double predicted = 0.5 * dxm.dot(lambda * diagm.cwiseProduct(dxm) - gm);
        const double rho = predicted > 0.0 ? (cost - cost_trial) / predicted : -1.0;
        if (finite && cost_trial < cost && rho > 0.0) {
          // Broyden: J += ((r_trial - r) - J dx) dx^T / dx^T dx.
          gm.noalias() = view(r_trial) - view(r);
          gm.noalias() -= Jm * dxm;
          Jm.noalias() += (gm / dxm.squaredNorm()) * dxm.transpose();
          jacobian_fresh = false;
          if (cost_trial > 0.25 * cost) need_jacobian = true;
          x.swap(x_trial);
          r.swap(r_trial);
          cost = cost_trial;
          const double f = 2.0 * rho - 1.0;
          lambda *= std::max(1.0 / 3.0, 1.0 - f * f * f);
          nu = 2.0;
          break;
        }
        if (!fresh) {
          // A reused J misled the step: get an exact one and retry.
          need_jacobian = true;
          evaluate(x, r);
          break;
        }
        lambda *= nu;
        nu *= 2.0;
        if (lambda > 1e20 || !std::isfinite(lambda)) {
          // Cannot decrease the residual any further; restore loads for x.
          evaluate(x, r);
          res.termination = finite ? Termination::kNoProgress : Termination::kNonFinite;
          return res;
        }
      }
    }
  }

  // ---- the assembly path ------------------------------------------------------

  /// The free robots (no wrench, no load) give the gaps the path closes and,
  /// for AXIAL_REVOLUTE joints, the starting axial angle. x <- x(0) exactly.
  void startPath() {
    const System& sys = *system;
    t = 0.0;
    x.setZero();
    for (size_t c = 0; c < sys.couplings().size(); ++c) {
      gap_position_free[c].setZero();
      gap_orientation_free[c].setZero();
    }
    open_rotation_t = NAN;
    evaluate(x, r);
    for (const UnknownBlock& block : sys.unknownBlocks()) {
      if (block.kind != UnknownBlock::kCoupling) continue;
      const int c = block.index;
      const Coupling& cp = sys.couplings()[c];
      const Transform& a = pointPose(cp.a);
      const Transform& b = pointPose(cp.b);
      // Gap in a's joint frame: dP = R_a^T (P_a + R_a r - P_b), dO = log((R_a R_rel)^T R_b).
      gap_position_free[c] = cp.offset_mm / scales.length_mm - a.R.transpose() * (b.p - a.p);
      const Mat3 Q = cp.R_rel.transpose() * a.R.transpose() * b.R;
      if (cp.kind == CouplingKind::kAxialRevolute) {
        double axial_angle = 0.0;
        twistSwing(Q, axial_angle, gap_orientation_free[c]);
        x(block.offset + 5) = axial_angle;
      } else {
        gap_orientation_free[c] = so3Log(Q);
      }
    }
    open_rotation_t = NAN;  // the gaps changed
    evaluate(x, r);
  }

  /// Exact path tangent at the current point: dx/dt = -J^-1 dr/dt, with a
  /// fresh forward-difference J (also left in `lu`) and dr/dt by a forward
  /// difference in t at fixed x. Leaves the workspace describing (x, t).
  bool exactTangent() {
    if (!jacobian(/*with_t_rate=*/true)) return false;
    jacobian_fresh = true;
    lu.compute(J);
    if (!t_rate_done) {
      const double t0 = t;
      t = t0 + kTangentStep;
      evaluate(x, r_t);
      r_t = (r_t - r) / kTangentStep;
      t = t0;
      evaluate(x, r);
    }
    tangent.noalias() = lu.solve(r_t);
    tangent = -tangent;
    return tangent.allFinite();
  }

  /// Where J's eigenvalues lie: how many have a negative real part, and how
  /// many of those are real. A real eigenvalue crossing zero (a fold or a
  /// bifurcation: det J changes sign) changes both counts alike, and so do two
  /// crossing within one step (both bending axes of a nearly isotropic column
  /// buckling close together), which the sign of det J cannot see. A complex
  /// pair crossing the imaginary axis changes only the first, a pair meeting
  /// on the negative real axis only the second (by two); neither is a
  /// singular point (both happen on the public cases). An odd change of the
  /// real count is a sign change of det J whatever else happened in the
  /// step: some real eigenvalue crossed zero (with a pair meeting on the
  /// real axis, the counts change by -1 and +1), or the step jumped to
  /// another branch; on random actuations of the paper pair both happen.
  struct Spectrum {
    bool known = true;      // false: the QR iteration did not converge
    int negative = 0;       // eigenvalues with negative real part
    int real_negative = 0;  // real eigenvalues below zero
    bool crossedFrom(const Spectrum& before) const {
      const int d_all = negative - before.negative, d_real = real_negative - before.real_negative;
      return d_real % 2 != 0 || (d_real != 0 && d_all == d_real);
    }
  };
  Spectrum spectrum() {
    Spectrum out;
    if (n == 0) return out;
    spectrum_scratch = J;
    if (!hessenbergQrEigenvalues(spectrum_scratch.data(), n, eigen_re.data(), eigen_im.data())) {
      // Not seen on any case. No second eigenvalue routine behind it (Eigen's
      // general one allocates, and was a third of this file's compile time):
      // the path says the branch could not be checked here instead.
      out.known = false;
      return out;
    }
    for (int i = 0; i < n; ++i) {
      if (eigen_re(i) >= 0.0) continue;
      ++out.negative;
      if (eigen_im(i) == 0.0) ++out.real_negative;
    }
    return out;
  }

  void flagAmbiguous(double at_t) {
    if (summary.branch_ambiguous) return;
    summary.branch_ambiguous = true;
    summary.ambiguous_at_t = at_t;
  }

  /// A fold or bifurcation found within a longer step is located by crossing
  /// it again in steps of at most this. Fine, because a path that passes
  /// close to a bifurcation without crossing it (a nearly planar pair: an
  /// imperfect pitchfork) seems to cross it in coarse steps: on 3000 random
  /// actuations of the paper pair, 1/32 flagged 6 such paths that a path of
  /// 512 equal steps follows without a crossing, 1/256 one.
  static constexpr double kLocateStep = 1.0 / 256.0;

  /// Predictor-corrector continuation from t = 0 to 1 with an adaptive step.
  /// Predictor: the secant through the last two path points (free), or the
  /// exact tangent at the start and after a rejected step. Corrector: LM at
  /// the new t. Branch check: the corrector must land near the predicted
  /// point (within half the predictor's move), else the step is retried with
  /// an exact tangent, then halved. Fold/bifurcation detection: the sign of
  /// det J between accepted points (a sign change is confirmed with a fresh
  /// J), and a corrector that still jumps at the smallest step.
  ///
  /// The path is followed on a grid path_step_coarsening times coarser than
  /// the answer's (the same branch, at a fraction of the sweeps); the point
  /// reached at t = 1 is then polished on the full grid.
  LmResult followAssemblyPath(const std::vector<Actuation>& q, const SolveOptions& options) {
    const bool coarse = options.path_step_coarsening > 1.0 && options.integrator != Integrator::kEuler;
    if (coarse) {
      SolveOptions path_options = options;
      path_options.max_step_mm = options.max_step_mm * options.path_step_coarsening;
      setupRobots(q, path_options);
    }
    startPath();
    LmResult total;
    // Corrector tolerance on the way: tight enough to stay on the branch.
    const double path_tolerance = std::max(options.tolerance, options.path_tolerance);
    // At t = 1: the answer's own tolerance, unless a polish follows.
    const double end_tolerance = coarse ? path_tolerance : options.tolerance;
    if (!exactTangent()) {
      total.termination = Termination::kNonFinite;
      return total;
    }
    bool tangent_exact = true;
    bool have_curvature = false;  // path_curvature holds d2x/dt2 from the last step
    Spectrum spectrum_before = spectrum();
    double dt = std::min(options.initial_path_step, options.max_path_step);
    int attempts = 0;
    // Back to an accepted step's start (x_start at t_start) after its end was
    // accepted by the corrector, with the exact tangent there and a shorter
    // step; false if that tangent is not finite.
    auto backToStart = [&](double t_start, double step) {
      t = t_start;
      x = x_start;
      dt = std::max(options.min_path_step, step);
      return exactTangent();
    };
    while (t < 1.0) {
      if (++attempts > options.max_continuation_steps) {
        total.termination = Termination::kPathFailed;
        return total;
      }
      const double t0 = t;
      const double t1 = std::min(1.0, t0 + dt);
      t = t1;
      // Second-order predictor: the exact tangent plus the change of the
      // tangent over the last accepted step. The path bends (the corrector
      // moved a predicted point by a fifth of the step on the paper case with
      // the tangent alone); the curvature term lets the steps be longer.
      x_pred = x + (t1 - t0) * tangent;
      if (have_curvature) x_pred += (0.5 * (t1 - t0) * (t1 - t0)) * path_curvature;
      x_start = x;
      x = x_pred;
      LmResult step;
      bool ok = x.allFinite() && evaluate(x, r);
      if (stopRequested()) {
        total.termination = Termination::kCancelled;
        return total;
      }
      if (ok) {
        step = t1 < 1.0 ? lm(path_tolerance, 12, kCloseLambda, true)
                        : lm(end_tolerance, options.max_iterations, kCloseLambda, true);
        total.iterations += step.iterations;
        ok = step.converged;
      }
      const double predicted = (x_pred - x_start).norm();
      const double corrected = (x - x_pred).norm();
      const bool near = corrected <= 0.5 * predicted + 1e-6 * (1.0 + x_start.norm());
      const bool last_resort = tangent_exact && dt <= options.min_path_step;
      if (!(ok && (near || last_resort))) {
        // Back to the last accepted point; retry with an exact tangent
        // first, then with half the step.
        t = t0;
        x = x_start;
        evaluate(x, r);
        if (last_resort) {
          // No solution near the branch past t0 even at the smallest step: a
          // fold, where the assembling device snaps through. Snap: solve at t1
          // from the last point with blind-start LM, and say the endpoint
          // depends on how this point is crossed.
          t = t1;
          evaluate(x, r);
          const LmResult snap =
              lm(t1 < 1.0 ? path_tolerance : end_tolerance, options.max_iterations, kBlindLambda, false);
          total.iterations += snap.iterations;
          if (!snap.converged) {
            total.termination =
                snap.termination == Termination::kConverged ? Termination::kPathFailed : snap.termination;
            return total;
          }
          flagAmbiguous(t0);
          ++summary.continuation_steps;
          if (!exactTangent()) {
            total.termination = Termination::kNonFinite;
            return total;
          }
          spectrum_before = spectrum();
          tangent_exact = true;
          continue;
        }
        if (tangent_exact) {
          dt = std::max(options.min_path_step, 0.5 * dt);
        } else if (!exactTangent()) {
          total.termination = Termination::kNonFinite;
          return total;
        }
        tangent_exact = true;
        continue;
      }
      // Accepted. A fresh Jacobian at the new point gives the exact tangent
      // for the next step, and its spectrum: an eigenvalue that crossed zero
      // means a fold or a bifurcation lies in (t0, t1].
      tangent_before.swap(tangent);
      if (!exactTangent()) {
        total.termination = Termination::kNonFinite;
        return total;
      }
      {
        // The path turned faster than the predictor knew: the exact tangent
        // at t1 is far from the one the second-order model predicted there.
        // The corrector may then have converged on a neighbouring branch
        // with a small correction (seen on random draws of the paper pair):
        // retry with half the step.
        x_trial = tangent_before;
        if (have_curvature) x_trial += (t1 - t0) * path_curvature;
        const double c = tangent.dot(x_trial) / (tangent.norm() * x_trial.norm());
        const double turn_deg = std::acos(std::max(-1.0, std::min(1.0, c))) * (180.0 / M_PI);
        // The move against the trapezoidal rule on the two exact tangents:
        // a jump across a fold to another branch, which the spectrum may
        // not see (both branches can have the same count of negative
        // eigenvalues).
        x_trial = (x - x_start) - (0.5 * (t1 - t0)) * (tangent_before + tangent);
        const double move = (x - x_start).norm();
        const bool jumped = x_trial.norm() > kMaxTrapezoidMismatch * move + 1e-9 * (1.0 + x_start.norm());
        if ((turn_deg > kMaxTangentTurnDeg || jumped) && t1 - t0 > options.min_path_step) {
          if (!backToStart(t0, 0.5 * (t1 - t0))) {
            total.termination = Termination::kNonFinite;
            return total;
          }
          continue;
        }
        if (jumped) flagAmbiguous(t0);  // still at the smallest step: a snap-through
      }
      path_curvature = (tangent - tangent_before) / (t1 - t0);
      have_curvature = true;
      tangent_exact = true;
      const Spectrum spectrum_now = spectrum();
      if (!spectrum_now.known || !spectrum_before.known) {
        // No count to compare: whether an eigenvalue crossed zero in this
        // step is not known, and locating a crossing needs the counts.
        flagAmbiguous(0.5 * (t0 + t1));
      } else if (spectrum_now.crossedFrom(spectrum_before)) {
        if (t1 - t0 > kLocateStep) {
          // Go back and cross it again in small steps, to say where it is.
          if (!backToStart(t0, 0.25 * (t1 - t0))) {
            total.termination = Termination::kNonFinite;
            return total;
          }
          continue;
        }
        flagAmbiguous(0.5 * (t0 + t1));
      }
      spectrum_before = spectrum_now;
      if (!near) flagAmbiguous(0.5 * (t0 + t1));  // a jump at the smallest step
      ++summary.continuation_steps;
      // Step control on the corrector's work and on how far it had to move
      // the predicted point (the branch check rejects a half): a long step
      // that needed a large correction is not lengthened further.
      const double correction = predicted > 0.0 ? corrected / predicted : 0.0;
      if (step.iterations <= 3 && correction < 0.15)
        dt = std::min(options.max_path_step, 2.0 * dt);
      else if (step.iterations > 6 || correction > 0.3)
        dt = std::max(options.min_path_step, 0.5 * dt);
    }
    if (coarse) {
      // Polish on the full grid: the coarse answer is within the coarse
      // grid's discretisation error of it, and the coarse J is a good start.
      setupRobots(q, options);
      if (!evaluate(x, r)) {
        total.termination = Termination::kNonFinite;
        return total;
      }
      const LmResult polish = lm(options.tolerance, options.max_iterations, kCloseLambda, true);
      total.iterations += polish.iterations;
      if (!polish.converged) {
        total.termination = polish.termination;
        return total;
      }
    }
    total.converged = true;
    total.termination = Termination::kConverged;
    return total;
  }

  // ---- unit conversion of the state ------------------------------------------

  void stateToSolver(const Eigen::VectorXd& physical) {
    const double F = scales.force_n(), M = scales.moment_nmm();
    for (const UnknownBlock& block : system->unknownBlocks()) {
      x.segment<3>(block.offset) = physical.segment<3>(block.offset) / F;
      x.segment<3>(block.offset + 3) = physical.segment<3>(block.offset + 3) / M;
      if (block.kind == UnknownBlock::kCoupling &&
          system->couplings()[block.index].kind == CouplingKind::kAxialRevolute)
        x(block.offset + 5) = physical(block.offset + 5);  // an angle: no scale
    }
  }
  /// Rows of a derivative of the unknowns from solver units to those of
  /// SolverState::unknowns (N, N*mm, rad).
  void rowsToPhysical(Eigen::MatrixXd& m) const {
    const double F = scales.force_n(), M = scales.moment_nmm();
    for (const UnknownBlock& block : system->unknownBlocks()) {
      m.middleRows<3>(block.offset) *= F;
      const bool angle = block.kind == UnknownBlock::kCoupling &&
                         system->couplings()[block.index].kind == CouplingKind::kAxialRevolute;
      m.middleRows(block.offset + 3, angle ? 2 : 3) *= M;
    }
  }

  /// saveState() and, for a converged solve, the columns of the actuation
  /// tangent that cost no sweep (motionTangent()).
  SolverState state() {
    SolverState st;
    saveState(st);
    if (summary.converged && motionTangent()) st.unknowns_per_actuation = motion_tangent;
    return st;
  }

  /// motion_tangent <- d unknowns / d actuation (physical units, columns as
  /// SolverState's) for the inputs whose residual rate needs no sweep: each
  /// robot's rotation (a rigid turn, turnedResidual) and its insertion when
  /// the step layout keeps (insertedResidual); the knobs' columns, and an
  /// insertion that would change the layout, stay zero, so that a warm
  /// start predicts nothing for them, as from a bare state. J is the solve's
  /// (Broyden-updated: a predictor needs a few digits). From the converged
  /// workspace, which it leaves as it found it. About 1 us on the paper
  /// pair; a warm start after a 1 mm insertion move then needs 2 LM
  /// iterations instead of 4.
  bool motionTangent() {
    if (n == 0 || integrator == Integrator::kEuler || q_solved.size() != robots.size()) return false;
    const int columns = 3 * static_cast<int>(robots.size());
    motion_rates.setZero(n, columns);
    r_moved.resize(n);
    savePoses();
    for (int i = 0; i < static_cast<int>(robots.size()); ++i) {
      const uint64_t mask = uint64_t{1} << i;
      const double turn = kActuationSteps[1];
      turnedResidual(i, turn, r_moved);
      restorePoses(mask);
      motion_rates.col(3 * i + 1) = (r_moved - r) / turn;
      const double from = q_solved[i].insertion_mm;
      for (const double move : {-kActuationSteps[0], kActuationSteps[0]}) {
        const bool moved = insertedResidual(i, from, from + move, max_step_mm, r_moved);
        restorePoses(mask);
        if (!moved) continue;
        motion_rates.col(3 * i) = (r_moved - r) / move;
        break;
      }
    }
    updateObjectPoses();
    lu.compute(J);
    motion_tangent.noalias() = lu.solve(motion_rates);
    motion_tangent = -motion_tangent;
    rowsToPhysical(motion_tangent);
    return motion_tangent.allFinite();
  }
  void saveState(SolverState& st) const {
    st.unknowns.resize(n);
    const double F = scales.force_n(), M = scales.moment_nmm();
    for (const UnknownBlock& block : system->unknownBlocks()) {
      st.unknowns.segment<3>(block.offset) = x.segment<3>(block.offset) * F;
      st.unknowns.segment<3>(block.offset + 3) = x.segment<3>(block.offset + 3) * M;
      if (block.kind == UnknownBlock::kCoupling &&
          system->couplings()[block.index].kind == CouplingKind::kAxialRevolute)
        st.unknowns(block.offset + 5) = x(block.offset + 5);
    }
    st.jacobian = J;  // same size: Eigen reuses the buffer
    st.length_scale_mm = scales.length_mm;
    st.rigidity_scale_nmm2 = scales.rigidity_nmm2;
    st.actuation = q_solved;                 // same size: no allocation
    st.unknowns_per_actuation.resize(0, 0);  // a tangent belongs to the state it was made for
  }

  /// The start of a warm solve: the state's unknowns, moved along its
  /// actuation tangent to q if it has one (to x, solver units).
  void warmStart(const SolverState& warm, const std::vector<Actuation>& q) {
    const int columns = 3 * static_cast<int>(q.size());
    if (!warm.hasTangent() || warm.actuation.size() != q.size() || warm.unknowns_per_actuation.rows() != n ||
        warm.unknowns_per_actuation.cols() != columns) {
      stateToSolver(warm.unknowns);
      return;
    }
    for (size_t i = 0; i < q.size(); ++i) {
      dq(3 * i) = q[i].insertion_mm - warm.actuation[i].insertion_mm;
      dq(3 * i + 1) = q[i].rotation_rad - warm.actuation[i].rotation_rad;
      dq(3 * i + 2) = q[i].curvature_per_mm - warm.actuation[i].curvature_per_mm;
    }
    x_predicted = warm.unknowns;
    x_predicted.noalias() += warm.unknowns_per_actuation * dq;
    stateToSolver(x_predicted.allFinite() ? x_predicted : warm.unknowns);
  }

  /// Takes a warm state's Jacobian if it was made with the current scales.
  bool adoptJacobian(const SolverState& warm) {
    if (warm.jacobian.rows() != n || warm.jacobian.cols() != n || warm.length_scale_mm != scales.length_mm ||
        warm.rigidity_scale_nmm2 != scales.rigidity_nmm2 || !warm.jacobian.allFinite())
      return false;
    J = warm.jacobian;
    jacobian_fresh = false;
    return true;
  }

  /// Plain-LM start from the paper's initial wrench guess: coupling wrenches
  /// as given; world loads rotated into the frames of the robots as they
  /// stand under that guess.
  void startFromInitialWrench(const SolveOptions& options) {
    const System& sys = *system;
    x.setZero();
    for (const UnknownBlock& block : sys.unknownBlocks()) {
      if (block.kind != UnknownBlock::kCoupling) continue;
      const InitialWrench& w = options.initial_wrench[block.index];
      x.segment<3>(block.offset) = w.force_n / scales.force_n();
      x.segment<3>(block.offset + 3) = w.moment_nmm / scales.moment_nmm();
      if (sys.couplings()[block.index].kind == CouplingKind::kAxialRevolute) x(block.offset + 5) = 0.0;
    }
    // A guess so large that the rods cannot be integrated at this step (a
    // curvature of radians per step overflows the sweep) is pulled towards
    // zero until they can: LM cannot start from a non-finite residual.
    for (int halvings = 0; !evaluate(x, r) && halvings < 64; ++halvings) x *= 0.5;
    for (const UnknownBlock& block : sys.unknownBlocks()) {
      if (block.kind != UnknownBlock::kWorldLoad) continue;
      const Load& load = sys.loads()[block.index];
      const Mat3& R = pointPose(load.at).R;
      x.segment<3>(block.offset) = R.transpose() * load.force_n / scales.force_n();
      x.segment<3>(block.offset + 3) = R.transpose() * load.worldMoment(R) / scales.moment_nmm();
    }
    evaluate(x, r);
  }

  void finishSummary() {
    double pos = 0.0, ori = 0.0;
    for (const UnknownBlock& block : system->unknownBlocks()) {
      if (block.kind != UnknownBlock::kCoupling) continue;
      pos = std::max(pos, r.segment<3>(block.offset).norm() * scales.length_mm);
      ori = std::max(ori, r.segment<3>(block.offset + 3).norm());
    }
    summary.residual_position_mm = pos;
    summary.residual_orientation_rad = ori;
    summary.residual_dimensionless = measure(r);
  }
};

Workspace::Workspace(const System& system) : impl_(std::make_unique<Impl>(system)) {}
Workspace::~Workspace() = default;
Workspace::Workspace(Workspace&&) noexcept = default;
Workspace& Workspace::operator=(Workspace&&) noexcept = default;

SolverState Workspace::state() const { return impl_->state(); }  // scratch only changes
void Workspace::saveState(SolverState& out) const { impl_->saveState(out); }

PoseResult tipPose(const System& system, const Workspace& ws, int robot) {
  const Workspace::Impl& w = ws.impl();
  if (w.system != &system)
    throw std::invalid_argument("ccr::tipPose: the workspace was made for another System");
  if (robot < 0 || robot >= static_cast<int>(system.robots().size()))
    throw std::invalid_argument("ccr::tipPose: no robot " + std::to_string(robot));
  const RobotWork& work = w.robots[robot];
  const Transform& tip = work.sweep.pieces[work.piece_count - 1].pose_end;
  return {tip.p * w.scales.length_mm, Quat(tip.R)};
}

SolveSummary solve(const System& system, const std::vector<Actuation>& q, const SolveOptions& options,
                   Workspace& ws, const SolverState* warm) {
  const auto start = std::chrono::steady_clock::now();
  Workspace::Impl& w = ws.impl();
  if (w.system != &system)
    throw std::invalid_argument("ccr::solve: the workspace was made for another System");
  w.summary = SolveSummary{};
  w.active_options = &options;
  w.q_solved = q;  // same size: no allocation
  w.setupScales(options);
  w.setupRobots(q, options);

  Workspace::Impl::LmResult result;
  if (w.n == 0) {
    // Every load is known in its local frame: one backward-forward sweep.
    w.t = 1.0;
    w.evaluate(w.x, w.r);
    result.converged = true;
    result.termination = Termination::kConverged;
  } else if (warm && warm->unknowns.size() == w.n) {
    w.t = 1.0;
    w.warmStart(*warm, q);
    w.summary.warm_started = true;
    const bool have_jacobian = w.adoptJacobian(*warm);
    result = w.evaluate(w.x, w.r) ? w.lm(options.tolerance, options.max_iterations,
                                         Workspace::Impl::kCloseLambda, have_jacobian)
                                  : Workspace::Impl::LmResult{};
  } else if (!options.initial_wrench.empty()) {
    w.t = 1.0;
    w.startFromInitialWrench(options);
    result = w.lm(options.tolerance, options.max_iterations, Workspace::Impl::kBlindLambda, false);
  } else {
    result = w.followAssemblyPath(q, options);
  }
  if (!w.r.allFinite()) result = {false, Termination::kNonFinite, result.iterations};
  w.summary.converged = result.converged;
  w.summary.termination = result.termination;
  w.summary.iterations += result.iterations;
  w.finishSummary();
  w.summary.solve_time_us =
      std::chrono::duration<double, std::micro>(std::chrono::steady_clock::now() - start).count();
  w.active_options = nullptr;
  return w.summary;
}

Solution extractSolution(const System& system, const std::vector<Actuation>& q, const SolveOptions& options,
                         Workspace& ws, int shape_points) {
  Workspace::Impl& w = ws.impl();
  Solution out;
  out.summary = w.summary;
  out.state = w.state();
  const double L = w.scales.length_mm, F = w.scales.force_n(), M = w.scales.moment_nmm();

  // Tip poses, base wrenches and coupling wrenches from the solve's own sweep.
  w.setupRobots(q, options);
  w.evaluate(w.x, w.r);
  for (size_t c = 0; c < system.couplings().size(); ++c) {
    const Coupling& cp = system.couplings()[c];
    const Transform& b = w.pointPose(cp.b);
    out.couplings.push_back({b.R * w.wrench_on_b[c].head<3>() * F, b.R * w.wrench_on_b[c].tail<3>() * M});
  }
  for (size_t o = 0; o < system.objects().size(); ++o) {
    const Transform& O = w.object_pose[o];
    out.objects.push_back({system.objects()[o].name, {O.p * L, Quat(O.R)}});
  }
  double energy = 0.0;
  for (size_t i = 0; i < system.robots().size(); ++i) {
    const RobotWork& work = w.robots[i];
    RobotResult robot;
    robot.name = system.robots()[i].name;
    const Transform& tip = work.sweep.pieces[work.piece_count - 1].pose_end;
    robot.tip = {tip.p * L, Quat(tip.R)};
    const RodPieceState& first = work.sweep.pieces[0];
    robot.base_force_n = first.pose_start.R * first.y_start.head<3>() * F;
    robot.base_moment_nmm = first.pose_start.R * first.y_start.tail<3>() * M;
    // Elastic energy: 1/2 int (u - u0)^T K (u - u0) ds by Simpson per step.
    for (int p = 0; p < work.piece_count; ++p) {
      const RodPiece& piece = work.pieces[p];
      if (work.sweep.pieces[p].unloaded) continue;
      const Vec3 K = piece.compliance.cwiseInverse();
      const double h = piece.length / piece.steps;
      for (int k = 0; k < piece.steps; ++k) {
        const RodStep& s = work.sweep.steps[work.sweep.pieces[p].first_step + k];
        auto e = [&](const Vec3& u) {
          const Vec3 d = u - piece.precurvature;
          return d.dot(K.cwiseProduct(d));
        };
        energy += 0.5 * h / 6.0 * (e(s.u_lo) + 4.0 * e(s.u_mid) + e(s.u_hi));
      }
    }
    out.robots.push_back(std::move(robot));
  }
  out.summary.elastic_energy_nmm = energy * w.scales.rigidity_nmm2 / L;

  if (shape_points > 0) {
    // Re-sweep with pieces split at the sample points, same unknowns.
    std::vector<std::vector<double>> samples(system.robots().size());
    for (size_t i = 0; i < samples.size(); ++i) {
      double total = q[i].insertion_mm;
      for (size_t j = 1; j < system.robots()[i].segments.size(); ++j)
        total += system.robots()[i].segments[j].length_mm;
      for (int k = 0; k < shape_points; ++k)
        samples[i].push_back(shape_points == 1 ? 0.0 : total * k / (shape_points - 1));
    }
    w.setupRobots(q, options, samples.data());
    w.evaluate(w.x, w.r);
    for (size_t i = 0; i < samples.size(); ++i) {
      const RobotWork& work = w.robots[i];
      // Every sample but the tip starts a piece; take the first such piece
      // (the distal side of a load point, s+).
      std::vector<double> piece_start_mm;
      double s_mm = 0.0;
      for (int p = 0; p < work.piece_count; ++p) {
        piece_start_mm.push_back(s_mm);
        s_mm += work.pieces[p].length * L;
      }
      for (double target : samples[i]) {
        int piece = -1;
        for (int p = 0; p < work.piece_count && piece < 0; ++p)
          if (std::abs(piece_start_mm[p] - target) <= 1e-9 * (1.0 + target)) piece = p;
        const bool at_tip = piece < 0;
        const RodPieceState& st = work.sweep.pieces[at_tip ? work.piece_count - 1 : piece];
        const Transform& g = at_tip ? st.pose_end : st.pose_start;
        const Vec6& y = at_tip ? st.y_end : st.y_start;
        ShapeSample sample;
        sample.s_mm = target;
        sample.position_mm = g.p * L;
        sample.orientation = Quat(g.R);
        sample.force_n = g.R * y.head<3>() * F;
        sample.moment_nmm = g.R * y.tail<3>() * M;
        out.robots[i].shape.push_back(sample);
      }
    }
    // Leave the workspace as the solve left it.
    w.setupRobots(q, options);
    w.evaluate(w.x, w.r);
  }
  w.summary.sweeps = out.summary.sweeps;
  return out;
}

Solution solveCase(const CaseSpec& spec) {
  const System system = System::build(spec);
  Workspace ws(system);
  const std::vector<Actuation> q = system.nominalActuation();
  if (auto error = system.checkActuation(q)) throw InvalidInput(*error);
  solve(system, q, spec.solver, ws);
  return extractSolution(system, q, spec.solver, ws, spec.shape_points);
}

TipJacobian tipJacobian(const System& system, const std::vector<Actuation>& q, const SolveOptions& options,
                        Workspace& ws, int robot) {
  TipJacobianOptions request;
  request.robot = robot;
  return tipJacobian(system, q, options, ws, request);
}

TipJacobian tipJacobian(const System& system, const std::vector<Actuation>& q, const SolveOptions& options,
                        Workspace& ws, const TipJacobianOptions& request) {
  const int robot = request.robot;
  const int probes = request.compliance ? 6 : 0;
  Workspace::Impl& w = ws.impl();
  if (w.system != &system)
    throw std::invalid_argument("ccr::tipJacobian: the workspace was made for another System");
  if (robot < 0 || robot >= static_cast<int>(system.robots().size()))
    throw std::invalid_argument("ccr::tipJacobian: no robot " + std::to_string(robot));
  const int sweeps_before = w.summary.sweeps;
  const double L = w.scales.length_mm;
  const int n = w.n;
  const int robots = static_cast<int>(system.robots().size());
  const int columns = 3 * robots;

  TipJacobian out;
  out.converged = w.summary.converged;
  out.robot = robot;
  for (const Robot& r : system.robots())
    for (const char* a : {".insertion_mm", ".rotation_rad", ".curvature_per_mm"})
      out.columns.push_back(r.name + a);

  w.t = 1.0;
  w.setupRobots(q, options);
  w.evaluate(w.x, w.r);
  const RobotWork& tip_work = w.robots[robot];
  auto tipPose = [&]() { return tip_work.sweep.pieces[tip_work.piece_count - 1].pose_end; };
  const Transform tip = tipPose();
  out.tip = {tip.p * L, Quat(tip.R)};
  // Pose difference of two perturbed tips, per unit of the perturbation:
  // position in mm, rotation as a world-frame rotation vector.
  auto poseRate = [&](const Transform& plus, const Transform& minus, double two_h) {
    Vec6 d;
    d.head<3>() = (plus.p - minus.p) * (L / two_h);
    d.tail<3>() = so3Log(plus.R * minus.R.transpose()) / two_h;
    return d;
  };

  // Right-hand sides: F_q (actuations) and F_w (tip wrench probes), with the
  // direct pose derivatives p_q, p_w; and F_x, p_x for the unknowns.
  Eigen::MatrixXd F_x(n, n), F_rhs(n, columns + probes), P_x(6, n), P_rhs(6, columns + probes);
  Eigen::VectorXd r_plus(n), r_minus(n);
  w.savePoses();
  const auto& blocks = system.unknownBlocks();
  const bool lanes = w.integrator == Integrator::kMagnus;
  Eigen::MatrixXd lane_r(n, kLanes);
  Transform lane_tips[kLanes];
  // Central differences of 2 * count perturbations acting on `mask`, as
  // lanes (plus steps first, then minus): column k of the rates to rates.col(k).
  auto centralLanes = [&](auto& perturb, const double* h, int count, uint64_t mask, Eigen::MatrixXd& rates,
                          Eigen::MatrixXd& pose_rates, int first_column) {
    Eigen::MatrixXd res(n, 2 * count);
    std::vector<Transform> tips(2 * count);
    for (int start = 0; start < 2 * count; start += kLanes) {
      const int batch = std::min(kLanes, 2 * count - start);
      auto shifted = perturb.shifted(start);
      w.evaluateLanes(shifted, batch, mask, lane_r, robot, lane_tips);
      w.restorePoses(mask);
      for (int l = 0; l < batch; ++l) {
        res.col(start + l) = lane_r.col(l);
        tips[start + l] = lane_tips[l];
      }
    }
    w.updateObjectPoses();
    for (int k = 0; k < count; ++k) {
      rates.col(first_column + k) = (res.col(k) - res.col(count + k)) / (2.0 * h[k]);
      pose_rates.col(first_column + k) = poseRate(tips[k], tips[count + k], 2.0 * h[k]);
    }
  };
  for (size_t b = 0; b < blocks.size(); ++b) {
    const uint64_t mask = w.block_robots[b];
    if (lanes) {
      // x +- h e_j for the block's six unknowns.
      int columns_pm[12];
      double deltas_pm[12];
      double h[6];
      for (int k = 0; k < 6; ++k) {
        const int j = blocks[b].offset + k;
        h[k] = 1e-5 * std::max(1.0, std::abs(w.x(j)));
        columns_pm[k] = columns_pm[6 + k] = j;
        deltas_pm[k] = h[k];
        deltas_pm[6 + k] = -h[k];
      }
      Workspace::Impl::ColumnSteps perturb{columns_pm, deltas_pm};
      centralLanes(perturb, h, 6, mask, F_x, P_x, blocks[b].offset);
      continue;
    }
    for (int k = 0; k < 6; ++k) {
      const int j = blocks[b].offset + k;
      const double xj = w.x(j);
      const double h = 1e-5 * std::max(1.0, std::abs(xj));
      w.x(j) = xj + h;
      w.evaluate(w.x, r_plus, mask);
      const Transform plus = tipPose();
      w.restorePoses(mask);
      w.x(j) = xj - h;
      w.evaluate(w.x, r_minus, mask);
      const Transform minus = tipPose();
      w.restorePoses(mask);
      w.x(j) = xj;
      F_x.col(j) = (r_plus - r_minus) / (2.0 * h);
      P_x.col(j) = poseRate(plus, minus, 2.0 * h);
    }
  }
  std::vector<Actuation> qp, qm;
  for (int i = 0; i < robots; ++i) {
    const uint64_t mask = uint64_t{1} << i;
    for (int a = 0; a < 3; ++a) {
      const double two_h = actuationDifference(system, q, i, a, kActuationSteps[a], true, qp, qm);
      Transform plus, minus;
      if (a == 1) {
        // A rotation turns the rod rigidly: no sweep needed.
        w.turnedResidual(i, two_h / 2.0, r_plus);
        plus = tipPose();
        w.restorePoses(mask);
        w.turnedResidual(i, -two_h / 2.0, r_minus);
        minus = tipPose();
        w.restorePoses(mask);
        w.updateObjectPoses();
      } else if (a == 0 &&
                 w.insertedResidual(i, q[i].insertion_mm, qp[i].insertion_mm, options.max_step_mm, r_plus)) {
        // Only the base's partial step changes: no full sweep.
        plus = tipPose();
        w.restorePoses(mask);
        if (!w.insertedResidual(i, q[i].insertion_mm, qm[i].insertion_mm, options.max_step_mm, r_minus)) {
          w.setupRobots(qm, options);
          w.evaluate(w.x, r_minus, mask);
          w.setupRobots(q, options);
        }
        minus = tipPose();
        w.restorePoses(mask);
        w.updateObjectPoses();
      } else {
        // (The layout of robot i may change with its insertion: restore the
        // nominal one before restoring its saved poses.)
        w.setupRobots(qp, options);
        w.evaluate(w.x, r_plus, mask);
        plus = tipPose();
        w.setupRobots(qm, options);
        w.evaluate(w.x, r_minus, mask);
        minus = tipPose();
        w.setupRobots(q, options);
        w.restorePoses(mask);
      }
      F_rhs.col(3 * i + a) = (r_plus - r_minus) / two_h;
      P_rhs.col(3 * i + a) = poseRate(plus, minus, two_h);
    }
  }
  // Tip wrench probes in the tip's local frame (solver units); mapped to the
  // world frame below. Around zero extra load the local components of a dead
  // load are R_tip^T W to first order.
  w.probe_robot = robot;
  if (lanes && probes > 0) {
    // +- h on each of the six wrench components at the tip.
    struct Probes {
      Workspace::Impl* impl;
      double h;
      int offset = 0;
      Probes shifted(int by) const {
        Probes p = *this;
        p.offset = by;
        return p;
      }
      void apply(Eigen::VectorXd&, int l) {
        const int k = offset + l;
        impl->probe_wrench.setZero();
        impl->probe_wrench(k % 6) = k < 6 ? h : -h;
      }
      void undo(Eigen::VectorXd&, int) { impl->probe_wrench.setZero(); }
    } perturb{&w, 1e-6};
    const double h[6] = {1e-6, 1e-6, 1e-6, 1e-6, 1e-6, 1e-6};
    centralLanes(perturb, h, 6, uint64_t{1} << robot, F_rhs, P_rhs, columns);
  }
  for (int k = 0; k < probes && !lanes; ++k) {
    const double h = 1e-6;
    const uint64_t mask = uint64_t{1} << robot;
    w.probe_wrench.setZero();
    w.probe_wrench(k) = h;
    w.evaluate(w.x, r_plus, mask);
    const Transform plus = tipPose();
    w.restorePoses(mask);
    w.probe_wrench(k) = -h;
    w.evaluate(w.x, r_minus, mask);
    const Transform minus = tipPose();
    w.restorePoses(mask);
    F_rhs.col(columns + k) = (r_plus - r_minus) / (2.0 * h);
    P_rhs.col(columns + k) = poseRate(plus, minus, 2.0 * h);
  }
  w.probe_robot = -1;
  w.probe_wrench.setZero();

  // Implicit function theorem: d pose = (P_rhs - P_x F_x^-1 F_rhs) d input.
  Eigen::MatrixXd total = P_rhs;
  Eigen::MatrixXd dx_dinput = Eigen::MatrixXd::Zero(n, columns + probes);
  if (n > 0) {
    dx_dinput = -F_x.partialPivLu().solve(F_rhs);
    total.noalias() += P_x * dx_dinput;
  }
  out.actuation = total.leftCols(columns);
  // The unknowns' sensitivity in SolverState units (N, N*mm, rad).
  out.unknowns_per_actuation = dx_dinput.leftCols(columns);
  out.coupling_jacobian = F_x;
  w.rowsToPhysical(out.unknowns_per_actuation);
  const double F = w.scales.force_n(), M = w.scales.moment_nmm();
  if (request.compliance) {
    const Mat6 per_local = total.rightCols<6>();
    // Local solver-unit probe -> world force (N) and moment (N*mm).
    Mat6 world_to_local = Mat6::Zero();
    world_to_local.topLeftCorner<3, 3>() = tip.R.transpose() / F;
    world_to_local.bottomRightCorner<3, 3>() = tip.R.transpose() / M;
    out.compliance = per_local * world_to_local;
  }

  // Leave the workspace describing the solve.
  w.evaluate(w.x, w.r);
  out.sweeps = w.summary.sweeps - sweeps_before;
  w.summary.sweeps = sweeps_before;
  return out;
}

void addActuationTangent(const System& system, const SolveOptions& options, Workspace& ws,
                         SolverState& state) {
  Workspace::Impl& w = ws.impl();
  if (w.system != &system)
    throw std::invalid_argument("ccr::addActuationTangent: the workspace was made for another System");
  const int n = w.n;
  const int robots = static_cast<int>(system.robots().size());
  if (state.unknowns.size() != n || state.actuation.size() != static_cast<size_t>(robots))
    throw std::invalid_argument("ccr::addActuationTangent: the state is not one of this system's solves");
  state.unknowns_per_actuation.resize(0, 0);
  if (n == 0) return;
  const std::vector<Actuation> q = w.q_solved;
  const int sweeps_before = w.summary.sweeps;
  w.t = 1.0;
  w.setupRobots(q, options);
  if (!w.evaluate(w.x, w.r) || !w.jacobian()) {
    w.summary.sweeps = sweeps_before;
    return;  // no tangent: a warm start from the state is a plain one
  }
  // F_q by forward differences (a predictor needs a few digits, not ten):
  // one sweep of the robot whose input moves; F_x from jacobian() above.
  Eigen::MatrixXd F_q(n, 3 * robots);
  Eigen::VectorXd r_moved(n);
  std::vector<Actuation> qp, qm;
  for (int i = 0; i < robots; ++i) {
    const uint64_t mask = uint64_t{1} << i;
    for (int a = 0; a < 3; ++a) {
      const double dv = actuationDifference(system, q, i, a, kActuationSteps[a], false, qp, qm);
      // q itself is one side: qm, unless the insertion had to step down.
      const bool up = actuationInput(qm, i, a) == actuationInput(q, i, a);
      const double moved_mm = up ? qp[i].insertion_mm : qm[i].insertion_mm;
      if (a == 1) {
        w.turnedResidual(i, dv, r_moved);  // a rigid turn: no sweep needed
      } else if (a == 0 && w.insertedResidual(i, q[i].insertion_mm, moved_mm, options.max_step_mm, r_moved)) {
        // only the base's partial step changed
      } else {
        w.setupRobots(up ? qp : qm, options);
        w.evaluate(w.x, r_moved, mask);
        w.setupRobots(q, options);
      }
      w.restorePoses(mask);
      F_q.col(3 * i + a) = (up ? r_moved - w.r : w.r - r_moved) / dv;
    }
  }
  w.updateObjectPoses();
  Eigen::MatrixXd tangent = -w.J.partialPivLu().solve(F_q);
  if (tangent.allFinite()) {
    w.rowsToPhysical(tangent);
    state.unknowns_per_actuation = std::move(tangent);
    state.jacobian = w.J;  // exact at the state, not Broyden-aged
  }
  w.evaluate(w.x, w.r);  // leave the workspace describing the solve
  w.summary.sweeps = sweeps_before;
}

}  // namespace ccr
