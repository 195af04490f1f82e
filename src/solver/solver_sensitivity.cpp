// Tip poses' derivatives in the system's own parameters
// (parameter_sensitivity.hpp), by the implicit function theorem.
#include <Eigen/LU>
#include <stdexcept>

#include "ccr/parameter_sensitivity.hpp"
#include "solver/solver_impl.hpp"

namespace ccr {
namespace {

bool sameLayout(const System& a, const System& b) {
  if (a.robots().size() != b.robots().size() || a.unknownCount() != b.unknownCount() ||
      a.couplings().size() != b.couplings().size() || a.loads().size() != b.loads().size())
    return false;
  for (size_t i = 0; i < a.robots().size(); ++i)
    if (a.robots()[i].segments.size() != b.robots()[i].segments.size()) return false;
  return true;
}

}  // namespace

ParameterSensitivity parameterSensitivity(const System& system, const std::vector<Actuation>& q,
                                          const SolveOptions& options, Workspace& ws,
                                          const std::vector<SystemVariation>& variations) {
  Workspace::Impl& w = ws.impl();
  if (w.system != &system)
    throw std::invalid_argument("ccr::parameterSensitivity: the workspace was made for another System");
  for (const SystemVariation& v : variations)
    if (!v.plus || !v.minus || !sameLayout(system, *v.plus) || !sameLayout(system, *v.minus) ||
        !(v.two_h > 0.0))
      throw std::invalid_argument(
          "ccr::parameterSensitivity: a variation is not a system of the same layout");
  const int sweeps_before = w.summary.sweeps;
  const double L = w.scales.length_mm;
  const int n = w.n;
  const int robots = static_cast<int>(system.robots().size());
  const int columns = static_cast<int>(variations.size());

  ParameterSensitivity out;
  out.converged = w.summary.converged;
  w.t = 1.0;
  w.setupRobots(q, options);
  w.evaluate(w.x, w.r);
  auto tip = [&](int i) -> const Transform& {
    const RobotWork& work = w.robots[i];
    return work.sweep.pieces[work.piece_count - 1].pose_end;
  };
  for (int i = 0; i < robots; ++i) out.tips.push_back({tip(i).p * L, Quat(tip(i).R)});

  // Every evaluation below sweeps every robot: a parameter of one robot
  // moves the others' poses only through the unknowns, but the residual
  // reads all poses, and a full sweep leaves nothing stale to restore.
  std::vector<Transform> plus(robots), minus(robots);
  auto tips = [&](std::vector<Transform>& to) {
    for (int i = 0; i < robots; ++i) to[i] = tip(i);
  };
  // Rows: robot i's six pose rates at 6 * i.
  auto poseRates = [&](Eigen::MatrixXd& P, int column, double two_h) {
    for (int i = 0; i < robots; ++i) {
      P.block<3, 1>(6 * i, column) = (plus[i].p - minus[i].p) * (L / two_h);
      P.block<3, 1>(6 * i + 3, column) = so3Log(plus[i].R * minus[i].R.transpose()) / two_h;
    }
  };
  Eigen::MatrixXd F_x(n, n), F_p(n, columns), P_x(6 * robots, n), P_p(6 * robots, columns);
  Eigen::VectorXd r_plus(n), r_minus(n), x = w.x;
  for (int j = 0; j < n; ++j) {
    const double h = 1e-5 * std::max(1.0, std::abs(x(j)));
    x(j) = w.x(j) + h;
    w.evaluate(x, r_plus);
    tips(plus);
    x(j) = w.x(j) - h;
    w.evaluate(x, r_minus);
    tips(minus);
    x(j) = w.x(j);
    F_x.col(j) = (r_plus - r_minus) / (2.0 * h);
    poseRates(P_x, j, 2.0 * h);
  }
  for (int k = 0; k < columns; ++k) {
    // The varied systems share the unknowns' layout and the solve's scales
    // (w.scales): the same x means the same wrenches in them.
    w.system = variations[k].plus;
    w.setupRobots(q, options);
    w.evaluate(w.x, r_plus);
    tips(plus);
    w.system = variations[k].minus;
    w.setupRobots(q, options);
    w.evaluate(w.x, r_minus);
    tips(minus);
    w.system = &system;
    F_p.col(k) = (r_plus - r_minus) / variations[k].two_h;
    poseRates(P_p, k, variations[k].two_h);
  }
  w.setupRobots(q, options);

  Eigen::MatrixXd total = P_p;
  if (n > 0 && columns > 0) total.noalias() -= P_x * F_x.partialPivLu().solve(F_p);
  for (int i = 0; i < robots; ++i) out.per_robot.push_back(total.middleRows<6>(6 * i));

  // Leave the workspace describing the solve.
  w.evaluate(w.x, w.r);
  out.sweeps = w.summary.sweeps - sweeps_before;
  w.summary.sweeps = sweeps_before;
  return out;
}

}  // namespace ccr
