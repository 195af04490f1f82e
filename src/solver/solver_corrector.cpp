// The corrector: Levenberg-Marquardt on the coupling unknowns at a fixed
// path parameter (paper Algorithm 2), with Broyden updates between
// forward-difference Jacobians.
#include "solver/solver_impl.hpp"

#include "numerics/normal_equations.hpp"

namespace ccr {

Workspace::Impl::LmResult Workspace::Impl::lm(double tolerance, int max_iterations, double lambda0,
                                              bool jacobian_valid) {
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

template <int N>
Workspace::Impl::LmResult Workspace::Impl::lmSized(double tolerance, int max_iterations, double lambda0,
                                                   bool jacobian_valid) {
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

}  // namespace ccr
