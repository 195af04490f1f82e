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

#include "rod/rod.hpp"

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
  std::vector<char> unloaded;   ///< every lane has n = m = 0 along the piece
  std::vector<ArcMotion> arcs;  ///< unloaded pieces' motions, kept between sweeps

  void reserve(int piece_count, int step_count) {
    if (static_cast<int>(ends.size()) < piece_count) {
      ends.resize(piece_count);
      first_step.resize(piece_count);
      unloaded.resize(piece_count);
      arcs.resize(piece_count);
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

/// The RK4 steps of one loaded piece for lanes [offset, offset + W) of K:
/// y holds every lane's (n, m) at the piece's distal end on entry and at
/// its proximal end on return.
template <int W, int K>
inline void integrateLaneBlock(const RodPiece& piece, int offset, double (&y_all)[6][K],
                               typename LaneSweep<K>::Step* steps) {
  const Vec3 c = piece.compliance;  // copies: the step stores below cannot alias them
  const Vec3 u0 = piece.precurvature;
  const double h = piece.length / piece.steps;
  const double h2 = 0.5 * h, h6 = h * (1.0 / 6.0), h8 = h * 0.125;
  double y[6][W], f_hi[6][W], u_hi[3][W];
  for (int i = 0; i < 6; ++i)
    for (int l = 0; l < W; ++l) y[i][l] = y_all[i][offset + l];
  derivativeLanes<W>(y, c, u0, f_hi, u_hi);
  for (int k = piece.steps - 1; k >= 0; --k) {
    double y0[6][W], k2[6][W], k3[6][W], k4[6][W], tmp[6][W], f_lo[6][W], u[3][W];
    for (int i = 0; i < 6; ++i)
      for (int l = 0; l < W; ++l) {
        y0[i][l] = y[i][l];
        tmp[i][l] = y0[i][l] - h2 * f_hi[i][l];
      }
    derivativeLanes<W>(tmp, c, u0, k2, u);
    for (int i = 0; i < 6; ++i)
      for (int l = 0; l < W; ++l) tmp[i][l] = y0[i][l] - h2 * k2[i][l];
    derivativeLanes<W>(tmp, c, u0, k3, u);
    for (int i = 0; i < 6; ++i)
      for (int l = 0; l < W; ++l) tmp[i][l] = y0[i][l] - h * k3[i][l];
    derivativeLanes<W>(tmp, c, u0, k4, u);
    for (int i = 0; i < 6; ++i)
      for (int l = 0; l < W; ++l)
        y[i][l] = y0[i][l] - h6 * (f_hi[i][l] + 2.0 * (k2[i][l] + k3[i][l]) + k4[i][l]);
    derivativeLanes<W>(y, c, u0, f_lo, u);
    typename LaneSweep<K>::Step& step = steps[k];
    for (int i = 0; i < 3; ++i)
      for (int l = 0; l < W; ++l) {
        step.u_hi[i][offset + l] = u_hi[i][l];
        step.u_lo[i][offset + l] = u[i][l];
        const double m_mid = 0.5 * (y[3 + i][l] + y0[3 + i][l]) + h8 * (f_lo[3 + i][l] - f_hi[3 + i][l]);
        step.u_mid[i][offset + l] = c[i] * m_mid + u0[i];
        u_hi[i][l] = u[i][l];
      }
    for (int i = 0; i < 6; ++i)
      for (int l = 0; l < W; ++l) f_hi[i][l] = f_lo[i][l];
  }
  for (int i = 0; i < 6; ++i)
    for (int l = 0; l < W; ++l) y_all[i][offset + l] = y[i][l];
}

/// The lanes' block width: the machine's vector width, at most K.
template <int K>
constexpr int kLaneBlock = K < kVectorDoubles ? K : kVectorDoubles;

/// sweepBackward (Magnus integrator) for K lanes, integrated in blocks of W
/// lanes (one block after the other along each piece).
template <int K, int W = kLaneBlock<K>>
inline void sweepBackwardLanes(const RodPiece* pieces, int count, const LaneJump<K>* jumps,
                               LaneSweep<K>& sweep) {
  static_assert(K % W == 0, "lanes come in whole blocks");
  int step_index = 0;
  for (int j = 0; j < count; ++j) {
    sweep.first_step[j] = step_index;
    step_index += pieces[j].steps;
  }
  double y[6][K] = {};
  for (int j = count - 1; j >= 0; --j) {
    bool zero = true;
    for (int i = 0; i < 6; ++i)
      for (int l = 0; l < K; ++l) {
        y[i][l] += jumps[j].w[i][l];
        zero &= y[i][l] == 0.0;
      }
    sweep.unloaded[j] = zero;
    if (zero) continue;  // the forward sweep takes the exact arc
    typename LaneSweep<K>::Step* steps = sweep.steps.data() + sweep.first_step[j];
    for (int offset = 0; offset < K; offset += W) integrateLaneBlock<W, K>(pieces[j], offset, y, steps);
  }
}

/// An unloaded piece's motion (the same in every lane) as lanes. Kept out of
/// line: inlined, the arc's se3Exp makes GCC compile the loaded pieces'
/// Magnus loop beside it about twice as slow.
template <int K>
[[gnu::noinline]] void broadcastArc(ArcMotion& arc, const RodPiece& piece, double (&dR)[9][K],
                                    double (&dp)[3][K]) {
  const Transform& d = arc.of(piece);
  for (int i = 0; i < 9; ++i)
    for (int l = 0; l < K; ++l) dR[i][l] = d.R.data()[i];
  for (int i = 0; i < 3; ++i)
    for (int l = 0; l < K; ++l) dp[i][l] = d.p[i];
}

/// sweepForwardLanes for lanes [offset, offset + W) of K.
template <int W, int K>
inline void forwardLaneBlock(const RodPiece* pieces, int count, const Transform& base, int offset,
                             LaneSweep<K>& sweep) {
  double gR[9][W], gp[3][W];
  for (int i = 0; i < 9; ++i)
    for (int l = 0; l < W; ++l) gR[i][l] = base.R.data()[i];
  for (int i = 0; i < 3; ++i)
    for (int l = 0; l < W; ++l) gp[i][l] = base.p[i];
  for (int j = 0; j < count; ++j) {
    const RodPiece& piece = pieces[j];
    double dR[9][W], dp[3][W];
    if (sweep.unloaded[j]) {
      broadcastArc<W>(sweep.arcs[j], piece, dR, dp);
      composeLanes<W>(gR, gp, dR, dp);
    } else {
      const double h = piece.length / piece.steps;
      const typename LaneSweep<K>::Step* steps = sweep.steps.data() + sweep.first_step[j];
      for (int k = 0; k < piece.steps; ++k) {
        magnusLanes<W, K>(h, steps[k].u_lo[0] + offset, steps[k].u_mid[0] + offset, steps[k].u_hi[0] + offset,
                          dR, dp);
        composeLanes<W>(gR, gp, dR, dp);
      }
    }
    typename LaneSweep<K>::Pose& end = sweep.ends[j];
    for (int i = 0; i < 9; ++i)
      for (int l = 0; l < W; ++l) end.R[i][offset + l] = gR[i][l];
    for (int i = 0; i < 3; ++i)
      for (int l = 0; l < W; ++l) end.p[i][offset + l] = gp[i][l];
  }
}

/// sweepForward (Magnus integrator) for K lanes from a common base pose, in
/// blocks of W lanes as sweepBackwardLanes.
template <int K, int W = kLaneBlock<K>>
inline void sweepForwardLanes(const RodPiece* pieces, int count, const Transform& base, LaneSweep<K>& sweep) {
  static_assert(K % W == 0, "lanes come in whole blocks");
  for (int offset = 0; offset < K; offset += W) forwardLaneBlock<W, K>(pieces, count, base, offset, sweep);
}

}  // namespace rod
}  // namespace ccr
