// K copies of one rod that differ only in their point loads, swept together
// ("lanes"): the columns of a forward-difference Jacobian. The equations and
// the step sequence are those of rod.hpp (RK4 backward with the Hermite
// midpoint, 4th-order Magnus forward); only the layout differs. Every
// quantity is an array over the lanes, so that each operation is one vector
// instruction across them: one sweep of a rod is a serial chain whose
// latency leaves the vector units idle, K independent sweeps fill them.
#pragma once

#include <algorithm>
#include <cmath>
#include <vector>

#include "ccr/rod.hpp"

namespace ccr {
namespace rod {

/// Buffers of K lanes of one rod; sized once, reused.
template <int K>
struct LaneSweep {
  struct Step {
    double u_lo[3][K], u_mid[3][K], u_hi[3][K];
  };
  struct Pose {
    double R[9][K];  ///< column-major, as Eigen's Mat3
    double p[3][K];
  };
  std::vector<Step> steps;
  std::vector<Pose> ends;  ///< pose at each piece's distal end
  std::vector<int> first_step;
  std::vector<char> unloaded;  ///< every lane has n = m = 0 along the piece

  void reserve(int piece_count, int step_count) {
    if (static_cast<int>(ends.size()) < piece_count) {
      ends.resize(piece_count);
      first_step.resize(piece_count);
      unloaded.resize(piece_count);
    }
    if (static_cast<int>(steps.size()) < step_count) steps.resize(step_count);
  }

  /// Lane l's pose at the distal end of piece j.
  Transform end(int j, int l) const {
    Transform g;
    for (int i = 0; i < 9; ++i) g.R.data()[i] = ends[j].R[i][l];
    for (int i = 0; i < 3; ++i) g.p[i] = ends[j].p[i][l];
    return g;
  }
};

/// Point wrenches of K lanes at one piece end: jumps[i][l], i = (n, m).
template <int K>
struct LaneJump {
  double w[6][K];
};

template <int K>
inline void derivativeLanes(const double (&y)[6][K], const Vec3& c, const Vec3& u0, double (&dy)[6][K],
                            double (&u)[3][K]) {
  for (int l = 0; l < K; ++l) {
    const double n1 = y[0][l], n2 = y[1][l], n3 = y[2][l], m1 = y[3][l], m2 = y[4][l], m3 = y[5][l];
    const double u1 = c[0] * m1 + u0[0];
    const double u2 = c[1] * m2 + u0[1];
    const double u3 = c[2] * m3 + u0[2];
    u[0][l] = u1;
    u[1][l] = u2;
    u[2][l] = u3;
    dy[0][l] = u3 * n2 - u2 * n3;
    dy[1][l] = u1 * n3 - u3 * n1;
    dy[2][l] = u2 * n1 - u1 * n2;
    dy[3][l] = u3 * m2 - u2 * m3 + n2;
    dy[4][l] = u1 * m3 - u3 * m1 - n1;
    dy[5][l] = u2 * m1 - u1 * m2;
  }
}

/// sweepBackward (Magnus integrator) for K lanes.
template <int K>
inline void sweepBackwardLanes(const RodPiece* pieces, int count, const LaneJump<K>* jumps,
                               LaneSweep<K>& sweep) {
  int step_index = 0;
  for (int j = 0; j < count; ++j) {
    sweep.first_step[j] = step_index;
    step_index += pieces[j].steps;
  }
  double y[6][K] = {};
  for (int j = count - 1; j >= 0; --j) {
    const RodPiece& piece = pieces[j];
    bool zero = true;
    for (int i = 0; i < 6; ++i)
      for (int l = 0; l < K; ++l) {
        y[i][l] += jumps[j].w[i][l];
        zero &= y[i][l] == 0.0;
      }
    sweep.unloaded[j] = zero;
    if (zero) continue;  // the forward sweep takes the exact arc
    const Vec3& c = piece.compliance;
    const Vec3& u0 = piece.precurvature;
    typename LaneSweep<K>::Step* steps = sweep.steps.data() + sweep.first_step[j];
    const double h = piece.length / piece.steps;
    const double h2 = 0.5 * h, h6 = h * (1.0 / 6.0), h8 = h * 0.125;
    double f_hi[6][K], u_hi[3][K];
    derivativeLanes<K>(y, c, u0, f_hi, u_hi);
    for (int k = piece.steps - 1; k >= 0; --k) {
      double y0[6][K], k2[6][K], k3[6][K], k4[6][K], tmp[6][K], f_lo[6][K], u[3][K];
      for (int i = 0; i < 6; ++i)
        for (int l = 0; l < K; ++l) {
          y0[i][l] = y[i][l];
          tmp[i][l] = y0[i][l] - h2 * f_hi[i][l];
        }
      derivativeLanes<K>(tmp, c, u0, k2, u);
      for (int i = 0; i < 6; ++i)
        for (int l = 0; l < K; ++l) tmp[i][l] = y0[i][l] - h2 * k2[i][l];
      derivativeLanes<K>(tmp, c, u0, k3, u);
      for (int i = 0; i < 6; ++i)
        for (int l = 0; l < K; ++l) tmp[i][l] = y0[i][l] - h * k3[i][l];
      derivativeLanes<K>(tmp, c, u0, k4, u);
      for (int i = 0; i < 6; ++i)
        for (int l = 0; l < K; ++l)
          y[i][l] = y0[i][l] - h6 * (f_hi[i][l] + 2.0 * (k2[i][l] + k3[i][l]) + k4[i][l]);
      derivativeLanes<K>(y, c, u0, f_lo, u);
      typename LaneSweep<K>::Step& step = steps[k];
      for (int i = 0; i < 3; ++i)
        for (int l = 0; l < K; ++l) {
          step.u_hi[i][l] = u_hi[i][l];
          step.u_lo[i][l] = u[i][l];
          const double m_mid = 0.5 * (y[3 + i][l] + y0[3 + i][l]) + h8 * (f_lo[3 + i][l] - f_hi[3 + i][l]);
          step.u_mid[i][l] = c[i] * m_mid + u0[i];
          u_hi[i][l] = u[i][l];
        }
      for (int i = 0; i < 6; ++i)
        for (int l = 0; l < K; ++l) f_hi[i][l] = f_lo[i][l];
    }
  }
}

/// g <- g * D for every lane, D given per lane (column-major R, p).
template <int K>
inline void composeLanes(double (&gR)[9][K], double (&gp)[3][K], const double (&dR)[9][K],
                         const double (&dp)[3][K]) {
  double R[9][K];
  for (int col = 0; col < 3; ++col)
    for (int row = 0; row < 3; ++row)
      for (int l = 0; l < K; ++l)
        R[row + 3 * col][l] = gR[row][l] * dR[3 * col][l] + gR[row + 3][l] * dR[1 + 3 * col][l] +
                              gR[row + 6][l] * dR[2 + 3 * col][l];
  for (int row = 0; row < 3; ++row)
    for (int l = 0; l < K; ++l)
      gp[row][l] += gR[row][l] * dp[0][l] + gR[row + 3][l] * dp[1][l] + gR[row + 6][l] * dp[2][l];
  for (int i = 0; i < 9; ++i)
    for (int l = 0; l < K; ++l) gR[i][l] = R[i][l];
}

/// sweepForward (Magnus integrator) for K lanes from a common base pose.
template <int K>
inline void sweepForwardLanes(const RodPiece* pieces, int count, const Transform& base, LaneSweep<K>& sweep) {
  double gR[9][K], gp[3][K];
  for (int i = 0; i < 9; ++i)
    for (int l = 0; l < K; ++l) gR[i][l] = base.R.data()[i];
  for (int i = 0; i < 3; ++i)
    for (int l = 0; l < K; ++l) gp[i][l] = base.p[i];
  constexpr double i6 = 1.0 / 6.0, i12 = 1.0 / 12.0, i20 = 1.0 / 20.0, i30 = 1.0 / 30.0, i42 = 1.0 / 42.0;
  constexpr double i56 = 1.0 / 56.0, i72 = 1.0 / 72.0, i90 = 1.0 / 90.0, i110 = 1.0 / 110.0;
  constexpr double i132 = 1.0 / 132.0, i156 = 1.0 / 156.0;
  for (int j = 0; j < count; ++j) {
    const RodPiece& piece = pieces[j];
    double dR[9][K], dp[3][K];
    if (sweep.unloaded[j]) {
      const Transform d = se3Exp(piece.length * Vec3(0.0, 0.0, 1.0), piece.length * piece.precurvature);
      for (int i = 0; i < 9; ++i)
        for (int l = 0; l < K; ++l) dR[i][l] = d.R.data()[i];
      for (int i = 0; i < 3; ++i)
        for (int l = 0; l < K; ++l) dp[i][l] = d.p[i];
      composeLanes<K>(gR, gp, dR, dp);
    } else {
      const double h = piece.length / piece.steps;
      const double ch = h * h * i12, h6 = h * i6;
      const typename LaneSweep<K>::Step* steps = sweep.steps.data() + sweep.first_step[j];
      for (int k = 0; k < piece.steps; ++k) {
        const typename LaneSweep<K>::Step& s = steps[k];
        // Omega = h/6 (xi_a + 4 xi_m + xi_b) + h^2/12 [xi_a, xi_b], as magnusStep().
        double w[3][K], v[3][K], t2[K];
        for (int l = 0; l < K; ++l) {
          const double a0 = s.u_lo[0][l], a1 = s.u_lo[1][l], a2 = s.u_lo[2][l];
          const double b0 = s.u_hi[0][l], b1 = s.u_hi[1][l], b2 = s.u_hi[2][l];
          w[0][l] = h6 * (a0 + 4.0 * s.u_mid[0][l] + b0) + ch * (a1 * b2 - a2 * b1);
          w[1][l] = h6 * (a1 + 4.0 * s.u_mid[1][l] + b1) + ch * (a2 * b0 - a0 * b2);
          w[2][l] = h6 * (a2 + 4.0 * s.u_mid[2][l] + b2) + ch * (a0 * b1 - a1 * b0);
          v[0][l] = ch * (a1 - b1);
          v[1][l] = -ch * (a0 - b0);
          v[2][l] = h;
          t2[l] = w[0][l] * w[0][l] + w[1][l] * w[1][l] + w[2][l] * w[2][l];
        }
        double a[K], b[K], cc[K];
        bool small = true;
        for (int l = 0; l < K; ++l) small &= t2[l] < 0.01;
        if (small) {
          for (int l = 0; l < K; ++l) {
            const double q = t2[l];
            a[l] = 1.0 - q * i6 * (1.0 - q * i20 * (1.0 - q * i42 * (1.0 - q * i72 * (1.0 - q * i110))));
            b[l] = 0.5 *
                   (1.0 - q * i12 * (1.0 - q * i30 * (1.0 - q * i56 * (1.0 - q * i90 * (1.0 - q * i132)))));
            cc[l] = i6 *
                    (1.0 - q * i20 * (1.0 - q * i42 * (1.0 - q * i72 * (1.0 - q * i110 * (1.0 - q * i156)))));
          }
        } else {
          for (int l = 0; l < K; ++l) {
            // se3Exp's own coefficients, lane by lane.
            const Transform d = se3Exp(Vec3(v[0][l], v[1][l], v[2][l]), Vec3(w[0][l], w[1][l], w[2][l]));
            for (int i = 0; i < 9; ++i) dR[i][l] = d.R.data()[i];
            for (int i = 0; i < 3; ++i) dp[i][l] = d.p[i];
          }
        }
        if (small) {
          for (int l = 0; l < K; ++l) {
            const double wx = w[0][l], wy = w[1][l], wz = w[2][l];
            const double xx = wx * wx, yy = wy * wy, zz = wz * wz, xy = wx * wy, xz = wx * wz, yz = wy * wz;
            const double A = a[l], B = b[l];
            dR[0][l] = 1.0 - B * (yy + zz);
            dR[1][l] = B * xy + A * wz;
            dR[2][l] = B * xz - A * wy;
            dR[3][l] = B * xy - A * wz;
            dR[4][l] = 1.0 - B * (xx + zz);
            dR[5][l] = B * yz + A * wx;
            dR[6][l] = B * xz + A * wy;
            dR[7][l] = B * yz - A * wx;
            dR[8][l] = 1.0 - B * (xx + yy);
            // p = v + b w x v + c w x (w x v)
            const double vx = v[0][l], vy = v[1][l], vz = v[2][l];
            const double cx = wy * vz - wz * vy, cy = wz * vx - wx * vz, cz = wx * vy - wy * vx;
            const double ex = wy * cz - wz * cy, ey = wz * cx - wx * cz, ez = wx * cy - wy * cx;
            dp[0][l] = vx + B * cx + cc[l] * ex;
            dp[1][l] = vy + B * cy + cc[l] * ey;
            dp[2][l] = vz + B * cz + cc[l] * ez;
          }
        }
        composeLanes<K>(gR, gp, dR, dp);
      }
    }
    typename LaneSweep<K>::Pose& end = sweep.ends[j];
    for (int i = 0; i < 9; ++i)
      for (int l = 0; l < K; ++l) end.R[i][l] = gR[i][l];
    for (int i = 0; i < 3; ++i)
      for (int l = 0; l < K; ++l) end.p[i][l] = gp[i][l];
  }
}

}  // namespace rod
}  // namespace ccr
