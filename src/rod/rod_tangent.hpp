// The variational (tangent) equations of one rod's discrete sweep: the
// directional derivatives of every piece-end pose with respect to K
// directions of the point loads, by differentiating each RK4 stage of the
// backward sweep and each Magnus step of the forward sweep (rod.hpp) exactly.
// The nominal sweep is carried along in the same loop (its stage values are
// what the linearisation needs); the K tangents are arrays over lanes, as in
// rod_lanes.hpp. Used for the residual Jacobian's variational variant, to
// compare with forward differences (SolveOptions::jacobian).
//
// Kirchhoff pieces only: an extensible (Cosserat) piece's strain v is not
// differentiated here (the solver's Jacobians are forward differences of
// the sweeps, which handle both; see rod_state.hpp).
#pragma once

#include <cmath>
#include <vector>

#include "rod/rod_lanes.hpp"

namespace ccr {
namespace rod {

template <int K>
struct TangentSweep {
  struct Step {
    double u_lo[3], u_mid[3], u_hi[3];           // nominal
    double d_lo[3][K], d_mid[3][K], d_hi[3][K];  // tangents
  };
  struct End {
    Transform g;                // nominal pose at the piece's distal end
    double dR[9][K], dp[3][K];  // its tangents, column-major dR
  };
  std::vector<Step> steps;
  std::vector<End> ends;
  std::vector<int> first_step;
  std::vector<char> idle;  // nominal and every tangent zero along the piece: exact arc, zero tangent

  void reserve(int piece_count, int step_count) {
    if (static_cast<int>(ends.size()) < piece_count) {
      ends.resize(piece_count);
      first_step.resize(piece_count);
      idle.resize(piece_count);
    }
    if (static_cast<int>(steps.size()) < step_count) steps.resize(step_count);
  }
};

namespace tangent_detail {

/// f(y) and its linearisation at y applied to K directions dy.
template <int K>
inline void derivativeAndTangent(const double (&y)[6], const double (&dy)[6][K], const Vec3& c,
                                 const Vec3& u0, double (&f)[6], double (&df)[6][K], double (&u)[3],
                                 double (&du)[3][K]) {
  derivativeRaw(y, c, u0, f, u);
  const double n1 = y[0], n2 = y[1], n3 = y[2], m1 = y[3], m2 = y[4], m3 = y[5];
  const double u1 = u[0], u2 = u[1], u3 = u[2];
  for (int l = 0; l < K; ++l) {
    const double dn1 = dy[0][l], dn2 = dy[1][l], dn3 = dy[2][l], dm1 = dy[3][l], dm2 = dy[4][l],
                 dm3 = dy[5][l];
    const double du1 = c[0] * dm1, du2 = c[1] * dm2, du3 = c[2] * dm3;
    du[0][l] = du1;
    du[1][l] = du2;
    du[2][l] = du3;
    df[0][l] = du3 * n2 + u3 * dn2 - du2 * n3 - u2 * dn3;
    df[1][l] = du1 * n3 + u1 * dn3 - du3 * n1 - u3 * dn1;
    df[2][l] = du2 * n1 + u2 * dn1 - du1 * n2 - u1 * dn2;
    df[3][l] = du3 * m2 + u3 * dm2 - du2 * m3 - u2 * dm3 + dn2;
    df[4][l] = du1 * m3 + u1 * dm3 - du3 * m1 - u3 * dm1 - dn1;
    df[5][l] = du2 * m1 + u2 * dm1 - du1 * m2 - u1 * dm2;
  }
}

/// se3Exp's coefficients A, B, C (R = I + A W + B (w w^T - q I), p = v + B w x v
/// + C w x (w x v), q = |w|^2) and their derivatives in q.
inline void expCoefficients(double q, double& A, double& B, double& C, double& dA, double& dB, double& dC) {
  if (q < kSe3SeriesLimit) {
    // Series: A = sum (-q)^n/(2n+1)!, B = sum (-q)^n/(2n+2)!, C = sum (-q)^n/(2n+3)!,
    // eight terms (the ninth is below 1e-19 for q < 0.25); derivatives term by term.
    static constexpr double fact[20] = {1.0,
                                        1.0,
                                        2.0,
                                        6.0,
                                        24.0,
                                        120.0,
                                        720.0,
                                        5040.0,
                                        40320.0,
                                        362880.0,
                                        3628800.0,
                                        39916800.0,
                                        479001600.0,
                                        6227020800.0,
                                        87178291200.0,
                                        1307674368000.0,
                                        20922789888000.0,
                                        355687428096000.0,
                                        6402373705728000.0,
                                        121645100408832000.0};
    A = B = C = dA = dB = dC = 0.0;
    double power = 1.0;       // (-q)^n
    double power_prev = 0.0;  // n (-q)^(n-1) * (-1) = d/dq (-q)^n
    for (int n = 0; n < 8; ++n) {
      A += power / fact[2 * n + 1];
      B += power / fact[2 * n + 2];
      C += power / fact[2 * n + 3];
      dA += power_prev / fact[2 * n + 1];
      dB += power_prev / fact[2 * n + 2];
      dC += power_prev / fact[2 * n + 3];
      power_prev = -(n + 1) * power;
      power *= -q;
    }
    return;
  }
  const double th = std::sqrt(q), s = std::sin(th), co = std::cos(th);
  A = s / th;
  B = (1.0 - co) / q;
  C = (th - s) / (q * th);
  // d/dq = (1 / 2 theta) d/dtheta
  dA = (th * co - s) / (2.0 * q * th);
  dB = (th * s - 2.0 * (1.0 - co)) / (2.0 * q * q);
  dC = ((1.0 - co) * th - 3.0 * (th - s)) / (2.0 * q * q * th);
}

// sweepTangent's pieces, one job each. Forced inline: the kernel must stay
// the one loop nest it compiles to (the lane loops vectorised across the
// helpers' bounds, nothing spilled to a call), and its multiply-adds fuse
// as they did before it was split.

/// Adds the jump at a piece's distal end to the chain y and its tangents
/// dy. Returns whether the chain and every tangent are then zero (an idle
/// piece: an exact arc of u0, zero tangent).
template <int K>
[[gnu::always_inline]] inline bool addJump(const Vec6& jump, const LaneJump<K>& djump, double (&y)[6],
                                           double (&dy)[6][K]) {
  bool zero = true;
  for (int i = 0; i < 6; ++i) {
    y[i] += jump[i];
    zero &= y[i] == 0.0;
    for (int l = 0; l < K; ++l) {
      dy[i][l] += djump.w[i][l];
      zero &= dy[i][l] == 0.0;
    }
  }
  return zero;
}

/// The input of an RK4 stage, ys = y0 - a k, and its tangents.
template <int K>
[[gnu::always_inline]] inline void stageInput(const double (&y0)[6], const double (&dy0)[6][K], double a,
                                              const double (&k)[6], const double (&dk)[6][K], double (&ys)[6],
                                              double (&dys)[6][K]) {
  for (int i = 0; i < 6; ++i) {
    ys[i] = y0[i] - a * k[i];
    for (int l = 0; l < K; ++l) dys[i][l] = dy0[i][l] - a * dk[i][l];
  }
}

/// One backward RK4 step of length h from (y, dy), with f = f(y) and its
/// tangents df, to (y, dy) at the step's proximal end; the step's distal
/// end to (y0, dy0).
template <int K>
[[gnu::always_inline]] inline void rk4Step(const Vec3& c, const Vec3& u0, double h, double h2, double h6,
                                           const double (&f)[6], const double (&df)[6][K], double (&y)[6],
                                           double (&dy)[6][K], double (&y0)[6], double (&dy0)[6][K]) {
  double ys[6], dys[6][K], k2[6], dk2[6][K], k3[6], dk3[6][K], k4[6], dk4[6][K];
  double us[3], dus[3][K];
  // The copy and the first stage's input in one loop, not stageInput: GCC
  // fuses the multiply-adds of the two loops apart differently, and the
  // sweep's last bits would move.
  for (int i = 0; i < 6; ++i) {
    y0[i] = y[i];
    ys[i] = y0[i] - h2 * f[i];
    for (int l = 0; l < K; ++l) {
      dy0[i][l] = dy[i][l];
      dys[i][l] = dy0[i][l] - h2 * df[i][l];
    }
  }
  derivativeAndTangent<K>(ys, dys, c, u0, k2, dk2, us, dus);
  stageInput<K>(y0, dy0, h2, k2, dk2, ys, dys);
  derivativeAndTangent<K>(ys, dys, c, u0, k3, dk3, us, dus);
  stageInput<K>(y0, dy0, h, k3, dk3, ys, dys);
  derivativeAndTangent<K>(ys, dys, c, u0, k4, dk4, us, dus);
  for (int i = 0; i < 6; ++i) {
    y[i] = y0[i] - h6 * (f[i] + 2.0 * (k2[i] + k3[i]) + k4[i]);
    for (int l = 0; l < K; ++l)
      dy[i][l] = dy0[i][l] - h6 * (df[i][l] + 2.0 * (dk2[i][l] + dk3[i][l]) + dk4[i][l]);
  }
}

/// A step's proximal curvature u (at y, f_lo = f(y)) and its Hermite
/// midpoint from both ends' moments and their derivatives, with tangents.
template <int K>
[[gnu::always_inline]] inline void storeLowAndMid(const Vec3& c, const Vec3& u0, double h8,
                                                  const double (&y0)[6], const double (&dy0)[6][K],
                                                  const double (&f)[6], const double (&df)[6][K],
                                                  const double (&y)[6], const double (&dy)[6][K],
                                                  const double (&f_lo)[6], const double (&df_lo)[6][K],
                                                  const double (&u)[3], const double (&du)[3][K],
                                                  typename TangentSweep<K>::Step& step) {
  for (int i = 0; i < 3; ++i) {
    step.u_lo[i] = u[i];
    const double m_mid = 0.5 * (y[3 + i] + y0[3 + i]) + h8 * (f_lo[3 + i] - f[3 + i]);
    step.u_mid[i] = c[i] * m_mid + u0[i];
    for (int l = 0; l < K; ++l) {
      step.d_lo[i][l] = du[i][l];
      const double dm_mid = 0.5 * (dy[3 + i][l] + dy0[3 + i][l]) + h8 * (df_lo[3 + i][l] - df[3 + i][l]);
      step.d_mid[i][l] = c[i] * dm_mid;
    }
  }
}

/// The backward sweep of one loaded piece: from (y, dy) at its distal end
/// to its proximal end, every step's curvature samples and their tangents
/// to steps[0, piece.steps).
template <int K>
[[gnu::always_inline]] inline void sweepPieceBackward(const RodPiece& piece, double (&y)[6],
                                                      double (&dy)[6][K],
                                                      typename TangentSweep<K>::Step* steps) {
  const Vec3 c = piece.compliance;  // copies: the step stores below cannot alias them
  const Vec3 u0 = piece.precurvature;
  const double h = piece.length / piece.steps, h2 = 0.5 * h, h6 = h / 6.0, h8 = h / 8.0;
  double f[6], df[6][K], u[3], du[3][K];
  derivativeAndTangent<K>(y, dy, c, u0, f, df, u, du);
  for (int k = piece.steps - 1; k >= 0; --k) {
    typename TangentSweep<K>::Step& step = steps[k];
    for (int i = 0; i < 3; ++i) {
      step.u_hi[i] = u[i];
      for (int l = 0; l < K; ++l) step.d_hi[i][l] = du[i][l];
    }
    double y0[6], dy0[6][K];
    rk4Step<K>(c, u0, h, h2, h6, f, df, y, dy, y0, dy0);
    double f_lo[6], df_lo[6][K];
    derivativeAndTangent<K>(y, dy, c, u0, f_lo, df_lo, u, du);
    storeLowAndMid<K>(c, u0, h8, y0, dy0, f, df, y, dy, f_lo, df_lo, u, du, step);
    for (int i = 0; i < 6; ++i) {
      f[i] = f_lo[i];
      for (int l = 0; l < K; ++l) df[i][l] = df_lo[i][l];
    }
  }
}

/// An idle piece, an exact arc of u0: g <- g D and dg <- dg D.
template <int K>
[[gnu::always_inline]] inline void chainArc(const RodPiece& piece, Transform& g, double (&gR)[9][K],
                                            double (&gp)[3][K]) {
  const Vec3 e3(0.0, 0.0, 1.0);
  const Transform D = se3Exp(piece.length * e3, piece.length * piece.precurvature);
  double DR[9][K], Dp[3][K];
  for (int i = 0; i < 9; ++i)
    for (int l = 0; l < K; ++l) DR[i][l] = D.R.data()[i];
  for (int i = 0; i < 3; ++i)
    for (int l = 0; l < K; ++l) Dp[i][l] = D.p[i];
  double tR[9][K], tp[3][K];
  for (int col = 0; col < 3; ++col)
    for (int row = 0; row < 3; ++row)
      for (int l = 0; l < K; ++l)
        tR[row + 3 * col][l] = gR[row][l] * DR[3 * col][l] + gR[row + 3][l] * DR[1 + 3 * col][l] +
                               gR[row + 6][l] * DR[2 + 3 * col][l];
  for (int row = 0; row < 3; ++row)
    for (int l = 0; l < K; ++l)
      tp[row][l] = gp[row][l] + gR[row][l] * Dp[0][l] + gR[row + 3][l] * Dp[1][l] + gR[row + 6][l] * Dp[2][l];
  for (int i = 0; i < 9; ++i)
    for (int l = 0; l < K; ++l) gR[i][l] = tR[i][l];
  for (int i = 0; i < 3; ++i)
    for (int l = 0; l < K; ++l) gp[i][l] = tp[i][l];
  g = g * D;
}

/// A Magnus step's Omega = (v, w) from its curvature samples: what the
/// forward sweep exponentiates (rod.hpp's fourth-order Magnus step).
struct MagnusOmega {
  double w[3], v[3], q;  // q = |w|^2
};
template <class Step>
[[gnu::always_inline]] inline MagnusOmega magnusOmega(const Step& s, double h, double ch, double h6) {
  const double a0 = s.u_lo[0], a1 = s.u_lo[1], a2 = s.u_lo[2];
  const double b0 = s.u_hi[0], b1 = s.u_hi[1], b2 = s.u_hi[2];
  MagnusOmega o{{h6 * (a0 + 4.0 * s.u_mid[0] + b0) + ch * (a1 * b2 - a2 * b1),
                 h6 * (a1 + 4.0 * s.u_mid[1] + b1) + ch * (a2 * b0 - a0 * b2),
                 h6 * (a2 + 4.0 * s.u_mid[2] + b2) + ch * (a0 * b1 - a1 * b0)},
                {ch * (a1 - b1), -ch * (a0 - b0), h},
                0.0};
  o.q = o.w[0] * o.w[0] + o.w[1] * o.w[1] + o.w[2] * o.w[2];
  return o;
}

/// se3Exp(Omega)'s coefficients and the cross products of its translation,
/// shared by every lane's tangent.
struct ExpTerms {
  double A, B, C, dA, dB, dC;
  double wv[3], wwv[3];  // w x v, w x (w x v)
};
[[gnu::always_inline]] inline ExpTerms expTerms(const MagnusOmega& o) {
  ExpTerms e;
  expCoefficients(o.q, e.A, e.B, e.C, e.dA, e.dB, e.dC);
  const double* w = o.w;
  const double* v = o.v;
  e.wv[0] = w[1] * v[2] - w[2] * v[1];
  e.wv[1] = w[2] * v[0] - w[0] * v[2];
  e.wv[2] = w[0] * v[1] - w[1] * v[0];
  e.wwv[0] = w[1] * e.wv[2] - w[2] * e.wv[1];
  e.wwv[1] = w[2] * e.wv[0] - w[0] * e.wv[2];
  e.wwv[2] = w[0] * e.wv[1] - w[1] * e.wv[0];
  return e;
}

/// Lane l's tangent of the step's D = se3Exp(Omega): dDR (column-major)
/// and dDp, from the samples' tangents in s.
template <int K, class Step>
[[gnu::always_inline]] inline void expTangentLane(const Step& s, int l, double h6, double ch,
                                                  const MagnusOmega& o, const ExpTerms& e,
                                                  double (&dDR)[9][K], double (&dDp)[3][K]) {
  const double* w = o.w;
  const double* v = o.v;
  const double a0 = s.u_lo[0], a1 = s.u_lo[1], a2 = s.u_lo[2];
  const double b0 = s.u_hi[0], b1 = s.u_hi[1], b2 = s.u_hi[2];
  const double da0 = s.d_lo[0][l], da1 = s.d_lo[1][l], da2 = s.d_lo[2][l];
  const double db0 = s.d_hi[0][l], db1 = s.d_hi[1][l], db2 = s.d_hi[2][l];
  const double dw0 =
      h6 * (da0 + 4.0 * s.d_mid[0][l] + db0) + ch * (da1 * b2 + a1 * db2 - da2 * b1 - a2 * db1);
  const double dw1 =
      h6 * (da1 + 4.0 * s.d_mid[1][l] + db1) + ch * (da2 * b0 + a2 * db0 - da0 * b2 - a0 * db2);
  const double dw2 =
      h6 * (da2 + 4.0 * s.d_mid[2][l] + db2) + ch * (da0 * b1 + a0 * db1 - da1 * b0 - a1 * db0);
  const double dv0 = ch * (da1 - db1), dv1 = -ch * (da0 - db0), dv2 = 0.0;
  const double dq = 2.0 * (w[0] * dw0 + w[1] * dw1 + w[2] * dw2);
  const double dAq = e.dA * dq, dBq = e.dB * dq, dCq = e.dC * dq;
  // R = I + A W + B (w w^T - q I): dR = dA W + A dW + dB (w w^T - q I) + B (dw w^T + w dw^T - dq I)
  const double dwv[3] = {dw0, dw1, dw2};
  for (int col = 0; col < 3; ++col)
    for (int row = 0; row < 3; ++row) {
      // W(row, col) = -eps(row, col, k) w_k
      double Wrc = 0.0, dWrc = 0.0;
      if (row == 0 && col == 1) Wrc = -w[2], dWrc = -dwv[2];
      if (row == 0 && col == 2) Wrc = w[1], dWrc = dwv[1];
      if (row == 1 && col == 0) Wrc = w[2], dWrc = dwv[2];
      if (row == 1 && col == 2) Wrc = -w[0], dWrc = -dwv[0];
      if (row == 2 && col == 0) Wrc = -w[1], dWrc = -dwv[1];
      if (row == 2 && col == 1) Wrc = w[0], dWrc = dwv[0];
      const double S = w[row] * w[col] - (row == col ? o.q : 0.0);
      const double dS = dwv[row] * w[col] + w[row] * dwv[col] - (row == col ? dq : 0.0);
      dDR[row + 3 * col][l] = dAq * Wrc + e.A * dWrc + dBq * S + e.B * dS;
    }
  // p = v + B w x v + C w x (w x v)
  const double dvv[3] = {dv0, dv1, dv2};
  double dwxv[3], d_wwv[3];
  for (int i = 0; i < 3; ++i) {
    const int i1 = (i + 1) % 3, i2 = (i + 2) % 3;
    dwxv[i] = dwv[i1] * v[i2] - dwv[i2] * v[i1] + w[i1] * dvv[i2] - w[i2] * dvv[i1];
  }
  for (int i = 0; i < 3; ++i) {
    const int i1 = (i + 1) % 3, i2 = (i + 2) % 3;
    d_wwv[i] = dwv[i1] * e.wv[i2] - dwv[i2] * e.wv[i1] + w[i1] * dwxv[i2] - w[i2] * dwxv[i1];
  }
  for (int i = 0; i < 3; ++i)
    dDp[i][l] = dvv[i] + dBq * e.wv[i] + e.B * dwxv[i] + dCq * e.wwv[i] + e.C * d_wwv[i];
}

/// dg <- dg D + g dD (g itself is stepped by the caller).
template <int K>
[[gnu::always_inline]] inline void chainStepTangent(const Transform& g, const Transform& D,
                                                    const double (&dDR)[9][K], const double (&dDp)[3][K],
                                                    double (&gR)[9][K], double (&gp)[3][K]) {
  double tR[9][K], tp[3][K];
  for (int col = 0; col < 3; ++col)
    for (int row = 0; row < 3; ++row)
      for (int l = 0; l < K; ++l)
        tR[row + 3 * col][l] = gR[row][l] * D.R(0, col) + gR[row + 3][l] * D.R(1, col) +
                               gR[row + 6][l] * D.R(2, col) + g.R(row, 0) * dDR[3 * col][l] +
                               g.R(row, 1) * dDR[1 + 3 * col][l] + g.R(row, 2) * dDR[2 + 3 * col][l];
  for (int row = 0; row < 3; ++row)
    for (int l = 0; l < K; ++l)
      tp[row][l] = gp[row][l] + gR[row][l] * D.p[0] + gR[row + 3][l] * D.p[1] + gR[row + 6][l] * D.p[2] +
                   g.R(row, 0) * dDp[0][l] + g.R(row, 1) * dDp[1][l] + g.R(row, 2) * dDp[2][l];
  for (int i = 0; i < 9; ++i)
    for (int l = 0; l < K; ++l) gR[i][l] = tR[i][l];
  for (int i = 0; i < 3; ++i)
    for (int l = 0; l < K; ++l) gp[i][l] = tp[i][l];
}

/// The forward sweep of one loaded piece: its Magnus steps from g and its
/// tangents (gR, gp) at the proximal end to the distal end.
template <int K>
[[gnu::always_inline]] inline void sweepPieceForward(const RodPiece& piece,
                                                     const typename TangentSweep<K>::Step* steps,
                                                     Transform& g, double (&gR)[9][K], double (&gp)[3][K]) {
  const double h = piece.length / piece.steps;
  const double ch = h * h / 12.0, h6 = h / 6.0;
  for (int k = 0; k < piece.steps; ++k) {
    const typename TangentSweep<K>::Step& s = steps[k];
    const MagnusOmega o = magnusOmega(s, h, ch, h6);
    const ExpTerms e = expTerms(o);
    const Transform D = se3Exp(Vec3(o.v[0], o.v[1], o.v[2]), Vec3(o.w[0], o.w[1], o.w[2]));
    double dDR[9][K], dDp[3][K];
    for (int l = 0; l < K; ++l) expTangentLane<K>(s, l, h6, ch, o, e, dDR, dDp);
    chainStepTangent<K>(g, D, dDR, dDp, gR, gp);
    applyStep(g, D);
  }
}

}  // namespace tangent_detail

/// Nominal sweep from jumps[j] (as sweepBackward + sweepForward, Magnus) and
/// its tangents from djumps[j] (K directions per piece end). Every piece end's
/// pose and its K tangents go to sweep.ends.
template <int K>
inline void sweepTangent(const RodPiece* pieces, int count, const Vec6* jumps, const LaneJump<K>* djumps,
                         const Transform& base, TangentSweep<K>& sweep) {
  using namespace tangent_detail;
  int step_index = 0;
  for (int j = 0; j < count; ++j) {
    sweep.first_step[j] = step_index;
    step_index += pieces[j].steps;
  }
  // Backward: nominal chain and tangents, RK4 and its Hermite midpoint.
  double y[6] = {}, dy[6][K] = {};
  for (int j = count - 1; j >= 0; --j) {
    const bool zero = addJump<K>(jumps[j], djumps[j], y, dy);
    sweep.idle[j] = zero;
    if (zero) continue;
    sweepPieceBackward<K>(pieces[j], y, dy, sweep.steps.data() + sweep.first_step[j]);
  }

  // Forward: g_{k+1} = g_k D_k, dg_{k+1} = dg_k D_k + g_k dD_k.
  Transform g = base;
  double gR[9][K] = {}, gp[3][K] = {};  // tangents of g (column-major dR, dp)
  for (int j = 0; j < count; ++j) {
    if (sweep.idle[j])
      chainArc<K>(pieces[j], g, gR, gp);
    else
      sweepPieceForward<K>(pieces[j], sweep.steps.data() + sweep.first_step[j], g, gR, gp);
    typename TangentSweep<K>::End& end = sweep.ends[j];
    end.g = g;
    for (int i = 0; i < 9; ++i)
      for (int l = 0; l < K; ++l) end.dR[i][l] = gR[i][l];
    for (int i = 0; i < 3; ++i)
      for (int l = 0; l < K; ++l) end.dp[i][l] = gp[i][l];
  }
}

}  // namespace rod
}  // namespace ccr
