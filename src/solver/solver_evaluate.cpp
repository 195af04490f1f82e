// The residual r(x, t) of the coupled system and its forward-difference
// Jacobian: rod set-up in solver units, point loads from the unknowns,
// backward-forward sweeps (two robots at a time, or as lanes), coupling gaps.
#include "solver/solver_impl.hpp"

#include "rod/rod_pair.hpp"

namespace ccr {

Workspace::Impl::Impl(const System& sys)
    : system(&sys), n(sys.unknownCount()), ldlt(n), lu(n), bordered_lu(n + 1) {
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
  lane_object_wrench.assign(sys.objects().size() * kLanes, Vec6::Zero());
  object_pose.assign(sys.objects().size(), Transform{});
  // A Jacobian lane moves one coupling's unknowns: with three or more
  // couplings, most of each lane's transfers are the last call's.
  if (couplings >= 3) coupling_loads.assign(couplings, CouplingLoads{});
  for (Eigen::VectorXd* v : {&x, &r, &x_trial, &r_trial, &x_start, &x_pred, &tangent, &tangent_before,
                             &path_curvature, &g, &dx, &diag, &weights, &r_t, &x_predicted})
    v->setZero(n);
  dq.setZero(3 * static_cast<int>(sys.robots().size()));
  restart_points.setZero(n, kRestartPoints);
  best_x.setZero(n);
  bordered.setZero(n + 1, n + 1);
  for (Eigen::VectorXd* v : {&bordered_rhs, &arc_tangent, &arc_tangent_next, &arc_start, &arc_pred})
    v->setZero(n + 1);
  base_step.reserve(1, 1, /*extensible=*/true);
  q_solved.resize(sys.robots().size());
  q_between.resize(sys.robots().size());
  q_line_start.resize(sys.robots().size());
  J.setZero(n, n);
  setupLengthPowers();
  spectrum_scratch.setZero(n, n);
  cholesky.setZero(n, n);
  eigen_re.setZero(n);
  eigen_im.setZero(n);
  lane_residuals.setZero(n, kLanes);
  A.setZero(n, n);
  for (const Object& object : sys.objects()) free_objects |= object.free_pose;
  load_block_offset.assign(sys.loads().size(), -1);
  for (const UnknownBlock& block : sys.unknownBlocks())
    if (block.kind == UnknownBlock::kWorldLoad) load_block_offset[block.index] = block.offset;
  for (const UnknownBlock& block : sys.unknownBlocks()) {
    uint64_t mask = 0;
    auto addPoint = [&](const PointRef& p) {
      if (p.isObject()) {
        // A free object's pose is x's, not a robot's: nothing to sweep.
        const Object& object = sys.objects()[p.object];
        if (object.free_pose) return;
        mask |= uint64_t{1} << sys.couplings()[object.defining_coupling].b.robot;
      } else {
        mask |= uint64_t{1} << p.robot;
      }
    };
    if (block.kind == UnknownBlock::kObjectPose) {
      // The pose moves no load of any robot: its columns need no sweep.
    } else if (block.kind == UnknownBlock::kCoupling) {
      addPoint(sys.couplings()[block.index].a);
      addPoint(sys.couplings()[block.index].b);
    } else {
      addPoint(sys.loads()[block.index].at);
    }
    block_robots.push_back(mask);
  }
}

void Workspace::Impl::setupRobots(const std::vector<Actuation>& q, const SolveOptions& options,
                                  const std::vector<double>* samples_mm) {
  integrator = options.integrator;
  max_step_mm = options.max_step_mm;
  const double L = scales.length_mm, EI = scales.rigidity_nmm2;
  any_extensible = false;
  for (size_t i = 0; i < robots.size(); ++i) {
    const Robot& robot = system->robots()[i];
    RobotWork& work = robots[i];
    // The one place where a commanded actuation becomes the model's (the
    // case's knob gain and offset, encoder zeros): everything before it,
    // states, tangents and Jacobian columns, is in commanded values, and the
    // differences taken of them carry the map's chain rule by themselves.
    const Actuation a = robot.modelActuation(q[i]);
    double total_mm = a.insertion_mm;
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
    work.extensible = false;
    double start_mm = 0.0;
    size_t next_sample = 0;
    for (int j = 0; j < segments; ++j) {
      const Segment& seg = robot.segments[j];
      const double length_mm = j == 0 ? a.insertion_mm : seg.length_mm;
      const double end_mm = start_mm + length_mm;
      Vec3 u0 = seg.precurvature_per_mm;
      if (seg.steerable) u0.y() += a.curvature_per_mm;
      const Vec3 compliance =
          Vec3(EI / seg.stiffness_nmm2.x(), EI / seg.stiffness_nmm2.y(), EI / seg.stiffness_nmm2.z());
      // K_se^-1 in solver units: v = K_se^-1 n is dimensionless and n is
      // in units of EI/L^2, so each entry is (EI/L^2) / (GA or EA).
      const double force_unit = EI / (L * L);
      const Vec3 shear_compliance = seg.extensible ? Vec3(force_unit / seg.shear_stiffness_n.x(),
                                                          force_unit / seg.shear_stiffness_n.y(),
                                                          force_unit / seg.shear_stiffness_n.z())
                                                   : Vec3::Zero();
      work.extensible |= seg.extensible;
      // Split points strictly inside this segment (shape output only).
      double piece_start_mm = start_mm;
      auto addPiece = [&](double piece_end_mm) {
        RodPiece& p = work.pieces[piece];
        const double len_mm = piece_end_mm - piece_start_mm;
        p.length = len_mm / L;
        p.compliance = compliance;
        p.precurvature = u0 * L;
        p.shear_compliance = shear_compliance;
        p.extensible = seg.extensible;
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
    work.sweep.reserve(piece, steps_total, work.extensible);
    work.lanes.reserve(piece, steps_total);
    if (work.extensible) work.cosserat_lanes.reserve(piece, steps_total);
    any_extensible |= work.extensible;
    work.base.R = robot.base.R * rotZ(a.rotation_rad);
    work.base.p = robot.base.p / L;
  }
}

void Workspace::Impl::setupScales(const SolveOptions& options, const std::vector<Actuation>& q,
                                  double solver_length_factor) {
  scales = solverScales(*system, options, q);
  if (options.formulation != Formulation::kUnscaled) scales.length_mm *= solver_length_factor;
  snd = sndScales(*system, options, q);
  // Weights that express every residual in SND units for the stopping test.
  const double wp = scales.length_mm / snd.length_mm;
  const double wf = scales.force_n() / snd.force_n();
  const double wm = scales.moment_nmm() / snd.moment_nmm();
  // The path's joint compliance, SND units -> solver units.
  joint_compliance =
      system->pathJointCompliance() * (snd.length_mm / snd.force_n()) * (scales.force_n() / scales.length_mm);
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

void Workspace::Impl::assembleLoads(const Eigen::VectorXd& xv) {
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
      if (lane_loads) {
        assembleCouplingCached(c, xb, open);
        continue;
      }
      Vec6 on_a;
      couplingLoads(c, xb, open, transfer_R[c], transfer_r[c], wrench_on_b[c], on_a);
      addJump(cp.b, wrench_on_b[c]);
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
    if (object.free_pose) continue;  // its equilibrium is a residual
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

void Workspace::Impl::sweepRobots(uint64_t mask) {
  if (__builtin_expect(any_extensible, false)) {  // laid out off the Kirchhoff path
    sweepRobotsExtensible(mask);
    return;
  }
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

[[gnu::noinline]] void Workspace::Impl::sweepRobotsExtensible(uint64_t mask) {
  // The backward sweeps of the Cosserat robots side by side, up to a vector
  // of them at a time (sweepBackwardExtensibleRods), except the Euler preset's.
  constexpr int kRods = rod::kVectorDoubles;
  const RodPiece* pieces[kRods];
  const Vec6* jumps[kRods];
  RodSweep* sweeps[kRods];
  int counts[kRods];
  int waiting = 0;
  auto sweepWaiting = [&]() {
    if (waiting == 1)
      rod::sweepBackwardExtensible(pieces[0], counts[0], jumps[0], false, *sweeps[0]);
    else if (waiting > 1)
      rod::sweepBackwardExtensibleRods<kRods>(pieces, counts, jumps, sweeps, waiting);
    waiting = 0;
  };
  if (integrator != Integrator::kEuler) {
    for (size_t i = 0; i < robots.size(); ++i) {
      if (!(mask >> i & 1u) || !robots[i].extensible) continue;
      RobotWork& w = robots[i];
      pieces[waiting] = w.pieces.data();
      counts[waiting] = w.piece_count;
      jumps[waiting] = w.jumps.data();
      sweeps[waiting] = &w.sweep;
      if (++waiting == kRods) sweepWaiting();
    }
    sweepWaiting();
  }
  for (size_t i = 0; i < robots.size(); ++i) {
    if (!(mask >> i & 1u)) continue;
    RobotWork& w = robots[i];
    if (w.extensible) {
      if (integrator == Integrator::kEuler)
        rod::sweepBackwardExtensible(w.pieces.data(), w.piece_count, w.jumps.data(), true, w.sweep);
      rod::sweepForwardExtensible(w.pieces.data(), w.piece_count, w.base, integrator, w.sweep);
    } else {
      rod::sweepBackward(w.pieces.data(), w.piece_count, w.jumps.data(), integrator, w.sweep);
      rod::sweepForward(w.pieces.data(), w.piece_count, w.base, integrator, w.sweep);
    }
  }
  updateObjectPoses();
}

void Workspace::Impl::updateObjectPoses() {
  for (const Object& object : system->objects()) {
    if (object.free_pose) continue;  // residual() sets it from x
    const Coupling& cp = system->couplings()[object.defining_coupling];
    const Transform& b1 = robots[cp.b.robot].segmentEnd(cp.b.segment);
    Transform& O = object_pose[&object - system->objects().data()];
    O.R = b1.R * cp.R_rel.transpose();
    O.p = b1.p - O.R * (cp.offset_mm / scales.length_mm);
  }
}

void Workspace::Impl::fitObjectPoses() {
  const System& sys = *system;
  const double L = scales.length_mm;
  for (const UnknownBlock& block : sys.unknownBlocks()) {
    if (block.kind != UnknownBlock::kObjectPose) continue;
    const Object& object = sys.objects()[block.index];
    int first_weld = -1, revolutes = 0;
    Mat3 rotation_sum = Mat3::Zero(), spherical_sum = Mat3::Zero();
    Vec3 points_mean = Vec3::Zero(), held_mean = Vec3::Zero();
    for (int c : object.couplings) {
      const Coupling& cp = sys.couplings()[c];
      const Transform& b = pointPose(cp.b);
      if (cp.kind == CouplingKind::kWeld && first_weld < 0) first_weld = c;
      if (cp.kind == CouplingKind::kAxialRevolute) ++revolutes;
      (cp.kind == CouplingKind::kSpherical ? spherical_sum : rotation_sum) += b.R * cp.R_rel.transpose();
      points_mean += b.p;
      held_mean += cp.offset_mm / L;
    }
    const double count = static_cast<double>(object.couplings.size());
    points_mean /= count;
    held_mean /= count;
    Mat3 R;
    if (first_weld >= 0) {
      const Coupling& cp = sys.couplings()[first_weld];
      R = pointPose(cp.b).R * cp.R_rel.transpose();
    } else {
      if (revolutes == 0) {
        rotation_sum = spherical_sum;
        // SPHERICAL joints only: Kabsch, the rotation taking the attachment
        // points (object frame, about their mean) onto the robots' points;
        // with fewer than three non-collinear points it is not determined,
        // and the chordal mean of the joints' rotations stands.
        Mat3 H = Mat3::Zero();
        for (int c : object.couplings) {
          const Coupling& cp = sys.couplings()[c];
          H += (pointPose(cp.b).p - points_mean) * (cp.offset_mm / L - held_mean).transpose();
        }
        Eigen::JacobiSVD<Mat3> svd(H, Eigen::ComputeFullU | Eigen::ComputeFullV);
        const Vec3 sv = svd.singularValues();
        if (sv(1) > 1e-9 * std::max(1.0, sv(0))) rotation_sum = H;
      }
      // The rotation nearest the sum (polar factor): the chordal mean.
      Eigen::JacobiSVD<Mat3> svd(rotation_sum, Eigen::ComputeFullU | Eigen::ComputeFullV);
      Mat3 D = Mat3::Identity();
      D(2, 2) = (svd.matrixU() * svd.matrixV().transpose()).determinant() < 0.0 ? -1.0 : 1.0;
      R = svd.matrixU() * D * svd.matrixV().transpose();
    }
    Vec3 p = Vec3::Zero();
    if (first_weld >= 0) {
      const Coupling& cp = sys.couplings()[first_weld];
      p = pointPose(cp.b).p - R * (cp.offset_mm / L);
    } else {
      p = points_mean - R * held_mean;
    }
    x.segment<3>(block.offset) = p;
    x.segment<3>(block.offset + 3) = so3Log(R);
    object_pose[block.index] = freeObjectPose(x, block);
  }
}

void Workspace::Impl::residual(const Eigen::VectorXd& xv, Eigen::VectorXd& out) const {
  const System& sys = *system;
  if (__builtin_expect(free_objects, false))
    for (const UnknownBlock& block : sys.unknownBlocks())
      if (block.kind == UnknownBlock::kObjectPose) object_pose[block.index] = freeObjectPose(xv, block);
  for (const UnknownBlock& block : sys.unknownBlocks()) {
    if (block.kind == UnknownBlock::kCoupling) {
      const int c = block.index;
      const Coupling& cp = sys.couplings()[c];
      const Transform& a = pointPose(cp.a);
      const Transform& b = pointPose(cp.b);
      out.segment<3>(block.offset) = a.R.transpose() * (b.p - a.p) - transfer_r[c];
      out.segment<3>(block.offset + 3) = so3Log(transfer_R[c].transpose() * a.R.transpose() * b.R);
    } else if (block.kind == UnknownBlock::kWorldLoad) {
      const Load& load = sys.loads()[block.index];
      const Mat3& R = pointPose(load.at).R;
      const Vec6 local = xv.segment<6>(block.offset);
      out.segment<3>(block.offset) = R * local.head<3>() - t * load.force_n / scales.force_n();
      out.segment<3>(block.offset + 3) = R * local.tail<3>() - t * load.worldMoment(R) / scales.moment_nmm();
    } else {
      // A free object's equilibrium: the net wrench on it, about its origin.
      out.segment<6>(block.offset) = object_wrench[block.index];
    }
  }
}

void Workspace::Impl::turnedResidual(int i, double angle, Eigen::VectorXd& out) {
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

bool Workspace::Impl::insertedResidual(int i, double from_commanded_mm, double to_commanded_mm, double step,
                                       Eigen::VectorXd& out) {
  if (integrator == Integrator::kEuler) return false;
  // The shaft's layout is setupRobots', in the model's insertion.
  const Robot& robot = system->robots()[i];
  const double from_mm = robot.modelInsertion_mm(from_commanded_mm);
  const double to_mm = robot.modelInsertion_mm(to_commanded_mm);
  const double whole_mm = shaftWholeSteps_mm(to_mm, step);
  if (shaftWholeSteps_mm(from_mm, step) != whole_mm || !shaftHasPartialStep(from_mm, step) ||
      !shaftHasPartialStep(to_mm, step))
    return false;
  RobotWork& work = robots[i];
  if (work.piece_count < 2 || work.pieces[0].steps != 1) return false;
  RodPiece partial = work.pieces[0];
  partial.length = (to_mm - whole_mm) / scales.length_mm;
  const Vec6 y_end = work.sweep.pieces[1].y_start + work.jumps[0];
  if (work.extensible) {
    // A Cosserat robot's partial step by rod_cosserat.hpp's sweeps: the
    // local-frame sweep beyond it is as unchanged as a Kirchhoff robot's.
    rod::sweepBackwardExtensible(&partial, 1, &y_end, false, base_step);
    rod::sweepForwardExtensible(&partial, 1, work.base, integrator, base_step);
  } else {
    rod::sweepBackward(&partial, 1, &y_end, integrator, base_step);
    rod::sweepForward(&partial, 1, work.base, integrator, base_step);
  }
  const Transform moved = base_step.pieces[0].pose_end * work.sweep.pieces[0].pose_end.inverse();
  work.sweep.pieces[0].pose_end = base_step.pieces[0].pose_end;
  for (int p = 1; p < work.piece_count; ++p)
    work.sweep.pieces[p].pose_end = moved * work.sweep.pieces[p].pose_end;
  updateObjectPoses();
  residual(x, out);
  return true;
}

bool Workspace::Impl::jacobian(bool with_t_rate) {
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

}  // namespace ccr
