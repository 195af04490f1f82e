// One Kirchhoff rod in its local (material) frame, model.md Sec. 2-3: the
// backward sweep of internal force/moment from the tip (no pose needed when
// every load is known in the local frame) and the forward sweep of the pose
// from the base. Quantities are in solver units (SND or unscaled; the
// equations keep their form, eqs. 13-18), so this file never sees a scale.
//
// A rod is a chain of pieces of uniform properties; point loads act at piece
// ends as jumps: n(s-) = n(s+) + F, m(s-) = m(s+) + L. No distributed loads.
#pragma once

#include <vector>

#include "ccr/math.hpp"
#include "ccr/options.hpp"

namespace ccr {

/// A stretch of rod with uniform properties, integrated in `steps` equal steps.
struct RodPiece {
  double length = 0.0;  ///< solver units
  int steps = 1;
  Vec3 compliance = Vec3::Zero();    ///< K^-1 = 1/(EI1, EI2, GJ), solver units
  Vec3 precurvature = Vec3::Zero();  ///< u0, solver units
};

/// Curvature samples of one integration step (proximal end, midpoint, distal
/// end), written by the backward sweep and read by the forward sweep.
struct RodStep {
  Vec3 u_lo, u_mid, u_hi;
};

/// What the sweeps know about one piece.
struct RodPieceState {
  Vec6 y_start;  ///< (n, m) at the piece's proximal end, inside the piece
  Vec6 y_end;    ///< (n, m) at the distal end, inside the piece (tip side jump applied)
  Transform pose_start;
  Transform pose_end;
  int first_step = 0;     ///< index into RodSweep::steps
  bool unloaded = false;  ///< n = m = 0 all along: an exact arc of u0
};

/// Buffers of one rod's sweeps; sized once, reused by every sweep.
struct RodSweep {
  std::vector<RodStep> steps;
  std::vector<RodPieceState> pieces;

  /// Grows (never shrinks) the buffers; the only place a sweep allocates.
  void reserve(int piece_count, int step_count) {
    if (static_cast<int>(pieces.size()) < piece_count) pieces.resize(piece_count);
    if (static_cast<int>(steps.size()) < step_count) steps.resize(step_count);
  }
};

namespace rod {

/// Local-frame balance laws (eq. 13-14 with N = M = 0), d/ds of (n, m), with
/// the curvature u = K^-1 m + u0 (eq. 15) returned too.
inline Vec6 derivative(const Vec6& y, const Vec3& compliance, const Vec3& u0, Vec3& u) {
  // Written out in scalars: this is the innermost loop of every solve.
  const double n1 = y[0], n2 = y[1], n3 = y[2], m1 = y[3], m2 = y[4], m3 = y[5];
  const double u1 = compliance[0] * m1 + u0[0];
  const double u2 = compliance[1] * m2 + u0[1];
  const double u3 = compliance[2] * m3 + u0[2];
  u = Vec3(u1, u2, u3);
  Vec6 dy;
  dy[0] = u3 * n2 - u2 * n3;  // -u x n
  dy[1] = u1 * n3 - u3 * n1;
  dy[2] = u2 * n1 - u1 * n2;
  dy[3] = u3 * m2 - u2 * m3 + n2;  // -u x m - e3 x n, with -e3 x n = (n2, -n1, 0)
  dy[4] = u1 * m3 - u3 * m1 - n1;
  dy[5] = u2 * m1 - u1 * m2;
  return dy;
}

/// derivative() on raw arrays (the RK4 stages), same equations.
inline void derivativeRaw(const double* y, const Vec3& compliance, const Vec3& u0, double* dy, double* u) {
  const double n1 = y[0], n2 = y[1], n3 = y[2], m1 = y[3], m2 = y[4], m3 = y[5];
  const double u1 = compliance[0] * m1 + u0[0];
  const double u2 = compliance[1] * m2 + u0[1];
  const double u3 = compliance[2] * m3 + u0[2];
  u[0] = u1;
  u[1] = u2;
  u[2] = u3;
  dy[0] = u3 * n2 - u2 * n3;
  dy[1] = u1 * n3 - u3 * n1;
  dy[2] = u2 * n1 - u1 * n2;
  dy[3] = u3 * m2 - u2 * m3 + n2;
  dy[4] = u1 * m3 - u3 * m1 - n1;
  dy[5] = u2 * m1 - u1 * m2;
}

/// Backward sweep from the tip: jumps[j] is the point wrench (local frame)
/// at the distal end of piece j; jumps[count-1] is the tip load.
inline void sweepBackward(const RodPiece* pieces, int count, const Vec6* jumps, Integrator integrator,
                          RodSweep& sweep) {
  int step_index = 0;
  for (int j = 0; j < count; ++j) {
    sweep.pieces[j].first_step = step_index;
    step_index += pieces[j].steps;
  }
  Vec6 y = Vec6::Zero();
  for (int j = count - 1; j >= 0; --j) {
    const RodPiece& piece = pieces[j];
    RodPieceState& state = sweep.pieces[j];
    y += jumps[j];
    state.y_end = y;
    const Vec3& c = piece.compliance;
    const Vec3& u0 = piece.precurvature;
    RodStep* steps = sweep.steps.data() + state.first_step;
    state.unloaded = (y.array() == 0.0).all();
    if (state.unloaded) {
      for (int k = 0; k < piece.steps; ++k) steps[k] = {u0, u0, u0};
      state.y_start = y;
      continue;
    }
    const double h = piece.length / piece.steps;
    Vec3 u_hi;
    Vec6 f_hi = derivative(y, c, u0, u_hi);
    for (int k = piece.steps - 1; k >= 0; --k) {
      RodStep& step = steps[k];
      if (integrator == Integrator::kEuler) {
        // Explicit Euler towards the base; the forward sweep uses u_lo.
        step.u_hi = u_hi;
        y -= h * f_hi;
        f_hi = derivative(y, c, u0, u_hi);
        step.u_lo = u_hi;
        step.u_mid = 0.5 * (step.u_lo + step.u_hi);
        continue;
      }
      // Classic RK4 with step -h (s decreases towards the base), in plain
      // arrays so that the compiler keeps the stages in registers.
      double y0[6], k1[6], k2[6], k3[6], k4[6], tmp[6], u[3];
      for (int i = 0; i < 6; ++i) {
        y0[i] = y[i];
        k1[i] = f_hi[i];
        tmp[i] = y0[i] - 0.5 * h * k1[i];
      }
      derivativeRaw(tmp, c, u0, k2, u);
      for (int i = 0; i < 6; ++i) tmp[i] = y0[i] - 0.5 * h * k2[i];
      derivativeRaw(tmp, c, u0, k3, u);
      for (int i = 0; i < 6; ++i) tmp[i] = y0[i] - h * k3[i];
      derivativeRaw(tmp, c, u0, k4, u);
      const double h6 = h * (1.0 / 6.0);
      for (int i = 0; i < 6; ++i) {
        y[i] = y0[i] - h6 * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i]);
        tmp[i] = y[i];
      }
      double f_lo[6];
      derivativeRaw(tmp, c, u0, f_lo, u);
      // Cubic Hermite midpoint from node values and slopes: O(h^4), as RK4.
      const double h8 = h / 8.0;
      step.u_hi = u_hi;
      step.u_lo = Vec3(u[0], u[1], u[2]);
      for (int i = 0; i < 3; ++i) {
        const double m_mid = 0.5 * (y[3 + i] + y0[3 + i]) + h8 * (f_lo[3 + i] - k1[3 + i]);
        step.u_mid[i] = c[i] * m_mid + u0[i];
        f_hi[i] = f_lo[i];
        f_hi[3 + i] = f_lo[3 + i];
      }
      u_hi = step.u_lo;
    }
    state.y_start = y;
  }
}

/// One 4th-order Magnus step of g' = g (e3, u)^ on SE(3) with u sampled at the
/// step's ends and midpoint: Omega = h/6 (xi_a + 4 xi_m + xi_b) + h^2/12 [xi_a, xi_b].
inline Transform magnusStep(double h, const RodStep& s) {
  const Vec3 e3(0.0, 0.0, 1.0);
  // [xi_a, xi_b] for twists (v, w) with v = e3 on both: (w_a x e3 - w_b x e3, w_a x w_b)
  constexpr double i6 = 1.0 / 6.0, i12 = 1.0 / 12.0;
  const double c = h * h * i12;
  const Vec3 dw = s.u_lo - s.u_hi;
  const Vec3 w = (h * i6) * (s.u_lo + 4.0 * s.u_mid + s.u_hi) + c * s.u_lo.cross(s.u_hi);
  const Vec3 v = h * e3 + c * Vec3(dw.y(), -dw.x(), 0.0);
  return se3Exp(v, w);
}

/// g <- g * d, written out (the forward sweep's inner loop).
inline void applyStep(Transform& g, const Transform& d) {
  double R[9];
  for (int col = 0; col < 3; ++col)
    for (int row = 0; row < 3; ++row)
      R[row + 3 * col] = g.R(row, 0) * d.R(0, col) + g.R(row, 1) * d.R(1, col) + g.R(row, 2) * d.R(2, col);
  for (int row = 0; row < 3; ++row)
    g.p[row] += g.R(row, 0) * d.p[0] + g.R(row, 1) * d.p[1] + g.R(row, 2) * d.p[2];
  for (int i = 0; i < 9; ++i) g.R.data()[i] = R[i];
}

/// Forward sweep from the base pose: poses at every piece's ends.
inline void sweepForward(const RodPiece* pieces, int count, const Transform& base, Integrator integrator,
                         RodSweep& sweep) {
  Transform g = base;
  const Vec3 e3(0.0, 0.0, 1.0);
  for (int j = 0; j < count; ++j) {
    const RodPiece& piece = pieces[j];
    RodPieceState& state = sweep.pieces[j];
    state.pose_start = g;
    const RodStep* steps = sweep.steps.data() + state.first_step;
    const double h = piece.length / piece.steps;
    if (state.unloaded && integrator == Integrator::kMagnus) {
      g = g * se3Exp(piece.length * e3, piece.length * piece.precurvature);
    } else if (integrator == Integrator::kMagnus) {
      for (int k = 0; k < piece.steps; ++k) applyStep(g, magnusStep(h, steps[k]));
    } else if (integrator == Integrator::kEuler) {
      for (int k = 0; k < piece.steps; ++k) {
        g.p += h * g.R.col(2);
        g.R = g.R * so3Exp(h * steps[k].u_lo);
      }
    } else {
      // RK4 on (quaternion, position); q' = q (0, u) / 2, P' = R(q) e3.
      Quat q(g.R);
      Vec3 p = g.p;
      auto dq = [](const Quat& a, const Vec3& u) {
        Quat r = a * Quat(0.0, u.x(), u.y(), u.z());
        r.coeffs() *= 0.5;
        return r;
      };
      auto add = [](const Quat& a, const Quat& b, double s) {
        Quat r;
        r.coeffs() = a.coeffs() + s * b.coeffs();
        return r;
      };
      for (int k = 0; k < piece.steps; ++k) {
        const RodStep& s = steps[k];
        const Quat q1 = dq(q, s.u_lo);
        const Vec3 p1 = q.toRotationMatrix().col(2);
        const Quat qa = add(q, q1, 0.5 * h);
        const Quat q2 = dq(qa, s.u_mid);
        const Vec3 p2 = qa.normalized().toRotationMatrix().col(2);
        const Quat qb = add(q, q2, 0.5 * h);
        const Quat q3 = dq(qb, s.u_mid);
        const Vec3 p3 = qb.normalized().toRotationMatrix().col(2);
        const Quat qc = add(q, q3, h);
        const Quat q4 = dq(qc, s.u_hi);
        const Vec3 p4 = qc.normalized().toRotationMatrix().col(2);
        q.coeffs() += (h / 6.0) * (q1.coeffs() + 2.0 * q2.coeffs() + 2.0 * q3.coeffs() + q4.coeffs());
        q.normalize();
        p += (h / 6.0) * (p1 + 2.0 * p2 + 2.0 * p3 + p4);
      }
      g.R = q.toRotationMatrix();
      g.p = p;
    }
    state.pose_end = g;
  }
}

}  // namespace rod
}  // namespace ccr
