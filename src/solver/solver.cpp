// The public solver API (solver.hpp) on top of the workspace
// of solver_impl.hpp, and the unit conversions of the solver's state.
#include "ccr/solver.hpp"

#include <stdexcept>

#include "solver/solver_impl.hpp"

namespace ccr {

void Workspace::Impl::stateToSolver(const Eigen::VectorXd& physical) {
  const double M = scales.moment_nmm();
  for (const UnknownBlock& block : system->unknownBlocks()) {
    // (An object's position is a length: mm.)
    x.segment<3>(block.offset) = physical.segment<3>(block.offset) / headScale(block);
    x.segment<3>(block.offset + 3) = physical.segment<3>(block.offset + 3) / M;
    for (int k = 6 - angleEntries(block); k < 6; ++k)
      x(block.offset + k) = physical(block.offset + k);  // an angle: no scale
  }
}

void Workspace::Impl::rowsToPhysical(Eigen::MatrixXd& m) const {
  const double M = scales.moment_nmm();
  for (const UnknownBlock& block : system->unknownBlocks()) {
    m.middleRows<3>(block.offset) *= headScale(block);
    m.middleRows(block.offset + 3, 3 - angleEntries(block)) *= M;
  }
}

SolverState Workspace::Impl::state() {
  SolverState st;
  saveState(st);
  if (summary.converged && motionTangent()) st.unknowns_per_actuation = motion_tangent;
  return st;
}

bool Workspace::Impl::motionTangent() {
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

void Workspace::Impl::saveState(SolverState& st) const {
  st.unknowns.resize(n);
  const double M = scales.moment_nmm();
  for (const UnknownBlock& block : system->unknownBlocks()) {
    st.unknowns.segment<3>(block.offset) = x.segment<3>(block.offset) * headScale(block);
    st.unknowns.segment<3>(block.offset + 3) = x.segment<3>(block.offset + 3) * M;
    for (int k = 6 - angleEntries(block); k < 6; ++k) st.unknowns(block.offset + k) = x(block.offset + k);
  }
  st.jacobian = J;  // same size: Eigen reuses the buffer
  st.length_scale_mm = scales.length_mm;
  st.rigidity_scale_nmm2 = scales.rigidity_nmm2;
  st.actuation = q_solved;                 // same size: no allocation
  st.unknowns_per_actuation.resize(0, 0);  // a tangent belongs to the state it was made for
}

void Workspace::Impl::warmStart(const SolverState& warm, const std::vector<Actuation>& q) {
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

void Workspace::Impl::setupLengthPowers() {
  row_length_power.assign(n, 0);
  unknown_length_power.assign(n, 0);
  row_rescale.setOnes(n);
  unknown_rescale.setOnes(n);
  for (const UnknownBlock& block : system->unknownBlocks()) {
    const int o = block.offset;
    // Residual rows: a coupling's position gap (length) and rotation gap
    // (angle); a load's or a free object's force and moment balance.
    const bool gap_rows = block.kind == UnknownBlock::kCoupling;
    for (int k = 0; k < 3; ++k) {
      row_length_power[o + k] = gap_rows ? 1 : -2;
      row_length_power[o + 3 + k] = gap_rows ? 0 : -1;
    }
    // Unknowns: as stateToSolver scales them.
    const bool pose = block.kind == UnknownBlock::kObjectPose;
    for (int k = 0; k < 3; ++k) {
      unknown_length_power[o + k] = pose ? 1 : -2;
      unknown_length_power[o + 3 + k] = -1;
    }
    for (int k = 6 - angleEntries(block); k < 6; ++k) unknown_length_power[o + k] = 0;
  }
}

bool Workspace::Impl::adoptJacobian(const SolverState& warm) {
  if (warm.jacobian.rows() != n || warm.jacobian.cols() != n || !(warm.length_scale_mm > 0.0) ||
      warm.rigidity_scale_nmm2 != scales.rigidity_nmm2 || !warm.jacobian.allFinite())
    return false;
  J = warm.jacobian;
  if (warm.length_scale_mm != scales.length_mm) {
    // A unit that goes as L^p grows by lambda^p: J_new = diag(lambda^-p_row)
    // J diag(lambda^p_unknown), exact for the same physical derivative.
    const double lambda = scales.length_mm / warm.length_scale_mm;
    const double power[5] = {1.0 / (lambda * lambda), 1.0 / lambda, 1.0, lambda, lambda * lambda};
    for (int i = 0; i < n; ++i) {
      row_rescale(i) = power[2 - row_length_power[i]];
      unknown_rescale(i) = power[2 + unknown_length_power[i]];
    }
    J.array().colwise() *= row_rescale.array();
    J.array().rowwise() *= unknown_rescale.transpose().array();
  }
  jacobian_fresh = false;
  return true;
}

void Workspace::Impl::startFromInitialWrench(const SolveOptions& options) {
  const System& sys = *system;
  x.setZero();
  for (const UnknownBlock& block : sys.unknownBlocks()) {
    if (block.kind != UnknownBlock::kCoupling) continue;
    const InitialWrench& w = options.initial_wrench[block.index];
    x.segment<3>(block.offset) = w.force_n / scales.force_n();
    x.segment<3>(block.offset + 3) = w.moment_nmm / scales.moment_nmm();
    // An angle's guess is 0; a SPHERICAL joint's rotation follows below.
    for (int k = 6 - angleEntries(block); k < 6; ++k) x(block.offset + k) = 0.0;
  }
  // A guess so large that the rods cannot be integrated at this step (a
  // curvature of radians per step overflows the sweep) is pulled towards
  // zero until they can: LM cannot start from a non-finite residual.
  for (int halvings = 0; !evaluate(x, r) && halvings < 64; ++halvings) x *= 0.5;
  // A free object's pose: the best fit of the robots under the guess.
  fitObjectPoses();
  // A SPHERICAL joint's free rotation: the one the robots show under the guess.
  for (const UnknownBlock& block : sys.unknownBlocks()) {
    if (block.kind != UnknownBlock::kCoupling ||
        sys.couplings()[block.index].kind != CouplingKind::kSpherical)
      continue;
    const Coupling& cp = sys.couplings()[block.index];
    x.segment<3>(block.offset + 3) =
        so3Log(cp.R_rel.transpose() * pointPose(cp.a).R.transpose() * pointPose(cp.b).R);
  }
  for (const UnknownBlock& block : sys.unknownBlocks()) {
    if (block.kind != UnknownBlock::kWorldLoad) continue;
    const Load& load = sys.loads()[block.index];
    const Mat3& R = pointPose(load.at).R;
    x.segment<3>(block.offset) = R.transpose() * load.force_n / scales.force_n();
    x.segment<3>(block.offset + 3) = R.transpose() * load.worldMoment(R) / scales.moment_nmm();
  }
  evaluate(x, r);
}

void Workspace::Impl::finishSummary() {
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
  w.setupScales(options, q);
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
    result = w.coldChain(q, options);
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

PoseResult segmentEndPose(const System& system, const Workspace& ws, int robot, int segment) {
  const Workspace::Impl& w = ws.impl();
  if (w.system != &system)
    throw std::invalid_argument("ccr::segmentEndPose: the workspace was made for another System");
  if (robot < 0 || robot >= static_cast<int>(system.robots().size()))
    throw std::invalid_argument("ccr::segmentEndPose: no robot " + std::to_string(robot));
  if (segment < 0 || segment >= static_cast<int>(system.robots()[robot].segments.size()))
    throw std::invalid_argument("ccr::segmentEndPose: robot " + std::to_string(robot) + " has no segment " +
                                std::to_string(segment));
  const Transform& end = w.robots[robot].segmentEnd(segment);
  return {end.p * w.scales.length_mm, Quat(end.R)};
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
    // Elastic energy: 1/2 int (u - u0)^T K (u - u0) ds by Simpson per step,
    // plus 1/2 int (v - e3)^T K_se (v - e3) ds on extensible pieces.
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
        if (!piece.extensible) continue;
        const Vec3 K_se = piece.shear_compliance.cwiseInverse();
        const RodStrainStep& v = work.sweep.strains[work.sweep.pieces[p].first_step + k];
        auto e_se = [&](const Vec3& strain) {
          const Vec3 d = strain - Vec3::UnitZ();
          return d.dot(K_se.cwiseProduct(d));
        };
        energy += 0.5 * h / 6.0 * (e_se(v.v_lo) + 4.0 * e_se(v.v_mid) + e_se(v.v_hi));
      }
    }
    out.robots.push_back(std::move(robot));
  }
  out.summary.elastic_energy_nmm = energy * w.scales.rigidity_nmm2 / L;

  if (shape_points > 0) {
    // Re-sweep with pieces split at the sample points, same unknowns.
    std::vector<std::vector<double>> samples(system.robots().size());
    for (size_t i = 0; i < samples.size(); ++i) {
      double total = system.robots()[i].modelInsertion_mm(q[i].insertion_mm);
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
