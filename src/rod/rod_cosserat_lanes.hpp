// K copies of one rod with extensible (Cosserat) pieces that differ only in
// their point loads, swept together: the forward-difference Jacobian's
// columns, as rod_lanes.hpp sweeps them for Kirchhoff rods. The equations
// and the step sequence are rod_cosserat.hpp's (RK4 backward with the
// Hermite midpoint of (n, m), the Magnus steps of magnusStrainStep
// forward); only the layout differs: every quantity is an array over the
// lanes. A Kirchhoff piece of such a rod has K_se^-1 = 0 (v = e3 exactly),
// as in the scalar sweep.
#pragma once

#include <vector>

#include "rod/rod_lanes.hpp"

namespace ccr {
namespace rod {

/// Buffers of K lanes of one rod with an extensible piece; sized once, reused.
template <int K>
struct CosseratLaneSweep {
  struct Step {
    double u_lo[3][K], u_mid[3][K], u_hi[3][K];
    double v_lo[3][K], v_mid[3][K], v_hi[3][K];
  };
  typedef typename LaneSweep<K>::Pose Pose;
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

/// cosseratDerivative() for W lanes: u = K^-1 m + u0, v = K_se^-1 n + e3,
/// n' = n x u, m' = m x u + n x v (the same operations in the same order).
template <int W>
inline void cosseratDerivativeLanes(const double (&y)[6][W], const Vec3& c, const Vec3& u0, const Vec3& cs,
                                    double (&dy)[6][W], double (&u)[3][W], double (&v)[3][W]) {
  for (int l = 0; l < W; ++l) {
    const double n1 = y[0][l], n2 = y[1][l], n3 = y[2][l], m1 = y[3][l], m2 = y[4][l], m3 = y[5][l];
    const double u1 = c[0] * m1 + u0[0], u2 = c[1] * m2 + u0[1], u3 = c[2] * m3 + u0[2];
    const double v1 = cs[0] * n1 + 0.0, v2 = cs[1] * n2 + 0.0, v3 = cs[2] * n3 + 1.0;
    u[0][l] = u1;
    u[1][l] = u2;
    u[2][l] = u3;
    v[0][l] = v1;
    v[1][l] = v2;
    v[2][l] = v3;
    dy[0][l] = n2 * u3 - n3 * u2;
    dy[1][l] = n3 * u1 - n1 * u3;
    dy[2][l] = n1 * u2 - n2 * u1;
    dy[3][l] = (m2 * u3 - m3 * u2) + (n2 * v3 - n3 * v2);
    dy[4][l] = (m3 * u1 - m1 * u3) + (n3 * v1 - n1 * v3);
    dy[5][l] = (m1 * u2 - m2 * u1) + (n1 * v2 - n2 * v1);
  }
}

/// The RK4 steps of one loaded piece for W lanes (cosseratPieceBackward's,
/// RK4 branch): y holds every lane's (n, m) at the piece's distal end on
/// entry and at its proximal end on return; store(k, samples) receives step
/// k's samples (k counting down), samples[6][3][W] = u_lo, u_mid, u_hi,
/// v_lo, v_mid, v_hi.
template <int W, class Store>
inline void cosseratRk4Lanes(const RodPiece& piece, double (&y)[6][W], Store&& store) {
  const Vec3 c = piece.compliance;  // copies: the step stores cannot alias them
  const Vec3 u0 = piece.precurvature;
  const Vec3 cs = piece.shear_compliance;
  const double h = piece.length / piece.steps;
  const double h2 = 0.5 * h, h6 = h / 6.0, h8 = 0.125 * h;
  double f_hi[6][W], u_hi[3][W], v_hi[3][W];
  cosseratDerivativeLanes<W>(y, c, u0, cs, f_hi, u_hi, v_hi);
  for (int k = piece.steps - 1; k >= 0; --k) {
    double y0[6][W], k2[6][W], k3[6][W], k4[6][W], tmp[6][W], f_lo[6][W], u[3][W], v[3][W];
    for (int i = 0; i < 6; ++i)
      for (int l = 0; l < W; ++l) {
        y0[i][l] = y[i][l];
        tmp[i][l] = y0[i][l] - h2 * f_hi[i][l];
      }
    cosseratDerivativeLanes<W>(tmp, c, u0, cs, k2, u, v);
    for (int i = 0; i < 6; ++i)
      for (int l = 0; l < W; ++l) tmp[i][l] = y0[i][l] - h2 * k2[i][l];
    cosseratDerivativeLanes<W>(tmp, c, u0, cs, k3, u, v);
    for (int i = 0; i < 6; ++i)
      for (int l = 0; l < W; ++l) tmp[i][l] = y0[i][l] - h * k3[i][l];
    cosseratDerivativeLanes<W>(tmp, c, u0, cs, k4, u, v);
    for (int i = 0; i < 6; ++i)
      for (int l = 0; l < W; ++l)
        y[i][l] = y0[i][l] - h6 * (f_hi[i][l] + 2.0 * (k2[i][l] + k3[i][l]) + k4[i][l]);
    cosseratDerivativeLanes<W>(y, c, u0, cs, f_lo, u, v);
    double samples[6][3][W];
    for (int i = 0; i < 3; ++i)
      for (int l = 0; l < W; ++l) {
        samples[0][i][l] = u[i][l];
        samples[2][i][l] = u_hi[i][l];
        samples[3][i][l] = v[i][l];
        samples[5][i][l] = v_hi[i][l];
        // Hermite midpoint: the mean plus h/8 (y'_lo - y'_hi).
        const double n_mid = 0.5 * (y[i][l] + y0[i][l]) + h8 * (f_lo[i][l] - f_hi[i][l]);
        const double m_mid = 0.5 * (y[3 + i][l] + y0[3 + i][l]) + h8 * (f_lo[3 + i][l] - f_hi[3 + i][l]);
        samples[1][i][l] = c[i] * m_mid + u0[i];
        samples[4][i][l] = cs[i] * n_mid + (i == 2 ? 1.0 : 0.0);
        u_hi[i][l] = u[i][l];
        v_hi[i][l] = v[i][l];
      }
    store(k, samples);
    for (int i = 0; i < 6; ++i)
      for (int l = 0; l < W; ++l) f_hi[i][l] = f_lo[i][l];
  }
}

/// cosseratRk4Lanes for lanes [offset, offset + W) of K, into the lanes' steps.
template <int W, int K>
inline void integrateCosseratLaneBlock(const RodPiece& piece, int offset, double (&y_all)[6][K],
                                       typename CosseratLaneSweep<K>::Step* steps) {
  double y[6][W];
  for (int i = 0; i < 6; ++i)
    for (int l = 0; l < W; ++l) y[i][l] = y_all[i][offset + l];
  cosseratRk4Lanes<W>(piece, y, [&](int k, const double(&samples)[6][3][W]) {
    typename CosseratLaneSweep<K>::Step& step = steps[k];
    for (int i = 0; i < 3; ++i)
      for (int l = 0; l < W; ++l) {
        step.u_lo[i][offset + l] = samples[0][i][l];
        step.u_mid[i][offset + l] = samples[1][i][l];
        step.u_hi[i][offset + l] = samples[2][i][l];
        step.v_lo[i][offset + l] = samples[3][i][l];
        step.v_mid[i][offset + l] = samples[4][i][l];
        step.v_hi[i][offset + l] = samples[5][i][l];
      }
  });
  for (int i = 0; i < 6; ++i)
    for (int l = 0; l < W; ++l) y_all[i][offset + l] = y[i][l];
}
/// sweepBackwardExtensible (RK4, the Magnus integrator's) for K lanes, in
/// blocks of W lanes along each piece.
template <int K, int W = kLaneBlock<K>>
inline void sweepBackwardCosseratLanes(const RodPiece* pieces, int count, const LaneJump<K>* jumps,
                                       CosseratLaneSweep<K>& sweep) {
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
    if (zero) continue;  // n = 0, v = e3: the forward sweep takes the exact arc
    typename CosseratLaneSweep<K>::Step* steps = sweep.steps.data() + sweep.first_step[j];
    for (int offset = 0; offset < K; offset += W)
      integrateCosseratLaneBlock<W, K>(pieces[j], offset, y, steps);
  }
}

/// magnusStrainStep() for K lanes (samples' components `Stride` doubles
/// apart, as magnusLanes): the motions D (column-major R, p) per lane, by
/// se3Exp's formulas; a lane that turns by more than half a radian takes
/// se3Exp itself.
template <int K, int Stride = K>
inline void magnusStrainLanes(double h, const double* u_lo, const double* u_mid, const double* u_hi,
                              const double* v_lo, const double* v_mid, const double* v_hi, double (&dR)[9][K],
                              double (&dp)[3][K]) {
  typedef typename detail::LaneVector<K>::type Stored;
  typedef typename detail::LaneVector<K>::value V;
  const auto row = [](const double* u, int i) -> const Stored& {
    return *reinterpret_cast<const Stored*>(u + i * Stride);
  };
  Stored* R = reinterpret_cast<Stored*>(dR[0]);
  Stored* p = reinterpret_cast<Stored*>(dp[0]);
  const double h6 = h / 6.0, ch = h * h / 12.0;
  const V a0 = row(u_lo, 0), a1 = row(u_lo, 1), a2 = row(u_lo, 2);
  const V b0 = row(u_hi, 0), b1 = row(u_hi, 1), b2 = row(u_hi, 2);
  const V c0 = row(v_lo, 0), c1 = row(v_lo, 1), c2 = row(v_lo, 2);
  const V d0 = row(v_hi, 0), d1 = row(v_hi, 1), d2 = row(v_hi, 2);
  // w = h/6 (u_lo + 4 u_mid + u_hi) + h^2/12 u_lo x u_hi
  const V wx = h6 * (a0 + 4.0 * row(u_mid, 0) + b0) + ch * (a1 * b2 - a2 * b1);
  const V wy = h6 * (a1 + 4.0 * row(u_mid, 1) + b1) + ch * (a2 * b0 - a0 * b2);
  const V wz = h6 * (a2 + 4.0 * row(u_mid, 2) + b2) + ch * (a0 * b1 - a1 * b0);
  // t = h/6 (v_lo + 4 v_mid + v_hi) + h^2/12 (u_lo x v_hi - u_hi x v_lo)
  const V vx = h6 * (c0 + 4.0 * row(v_mid, 0) + d0) + ch * ((a1 * d2 - a2 * d1) - (b1 * c2 - b2 * c1));
  const V vy = h6 * (c1 + 4.0 * row(v_mid, 1) + d1) + ch * ((a2 * d0 - a0 * d2) - (b2 * c0 - b0 * c2));
  const V vz = h6 * (c2 + 4.0 * row(v_mid, 2) + d2) + ch * ((a0 * d1 - a1 * d0) - (b0 * c1 - b1 * c0));
  const V t2 = wx * wx + wy * wy + wz * wz;
  const auto small_lanes = t2 < kSe3SeriesLimit;
  const auto tiny_lanes = t2 < kSe3ShortSeriesLimit;
  bool small = true, tiny = true;
  for (int l = 0; l < K; ++l) {
    small &= small_lanes[l] != 0;
    tiny &= tiny_lanes[l] != 0;
  }
  if (!small) {
    for (int l = 0; l < K; ++l) {
      const Transform d = se3Exp(Vec3(vx[l], vy[l], vz[l]), Vec3(wx[l], wy[l], wz[l]));
      for (int i = 0; i < 9; ++i) dR[i][l] = d.R.data()[i];
      for (int i = 0; i < 3; ++i) dp[i][l] = d.p[i];
    }
    return;
  }
  V A, B, C;
  if (tiny) {
    ccr::detail::evenSeriesInto<4, 1>(t2, A);
    ccr::detail::evenSeriesInto<4, 2>(t2, B);
    ccr::detail::evenSeriesInto<4, 3>(t2, C);
  } else {
    ccr::detail::evenSeriesInto<7, 1>(t2, A);
    ccr::detail::evenSeriesInto<8, 2>(t2, B);
    ccr::detail::evenSeriesInto<8, 3>(t2, C);
  }
  const V xx = wx * wx, yy = wy * wy, zz = wz * wz, xy = wx * wy, xz = wx * wz, yz = wy * wz;
  R[0] = 1.0 - B * (yy + zz);
  R[1] = B * xy + A * wz;
  R[2] = B * xz - A * wy;
  R[3] = B * xy - A * wz;
  R[4] = 1.0 - B * (xx + zz);
  R[5] = B * yz + A * wx;
  R[6] = B * xz + A * wy;
  R[7] = B * yz - A * wx;
  R[8] = 1.0 - B * (xx + yy);
  // p = v + b w x v + c w x (w x v)
  const V ex = wy * vz - wz * vy, ey = wz * vx - wx * vz, ez = wx * vy - wy * vx;
  const V fx = wy * ez - wz * ey, fy = wz * ex - wx * ez, fz = wx * ey - wy * ex;
  p[0] = vx + B * ex + C * fx;
  p[1] = vy + B * ey + C * fy;
  p[2] = vz + B * ez + C * fz;
}

/// sweepForwardCosseratLanes for lanes [offset, offset + W) of K.
template <int W, int K>
inline void forwardCosseratLaneBlock(const RodPiece* pieces, int count, const Transform& base, int offset,
                                     CosseratLaneSweep<K>& sweep) {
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
      const typename CosseratLaneSweep<K>::Step* steps = sweep.steps.data() + sweep.first_step[j];
      for (int k = 0; k < piece.steps; ++k) {
        const typename CosseratLaneSweep<K>::Step& s = steps[k];
        magnusStrainLanes<W, K>(h, s.u_lo[0] + offset, s.u_mid[0] + offset, s.u_hi[0] + offset,
                                s.v_lo[0] + offset, s.v_mid[0] + offset, s.v_hi[0] + offset, dR, dp);
        composeLanes<W>(gR, gp, dR, dp);
      }
    }
    typename CosseratLaneSweep<K>::Pose& end = sweep.ends[j];
    for (int i = 0; i < 9; ++i)
      for (int l = 0; l < W; ++l) end.R[i][offset + l] = gR[i][l];
    for (int i = 0; i < 3; ++i)
      for (int l = 0; l < W; ++l) end.p[i][offset + l] = gp[i][l];
  }
}

/// sweepForwardExtensible (Magnus integrator) for K lanes from a common base
/// pose, in blocks of W lanes as sweepBackwardCosseratLanes.
template <int K, int W = kLaneBlock<K>>
inline void sweepForwardCosseratLanes(const RodPiece* pieces, int count, const Transform& base,
                                      CosseratLaneSweep<K>& sweep) {
  static_assert(K % W == 0, "lanes come in whole blocks");
  for (int offset = 0; offset < K; offset += W)
    forwardCosseratLaneBlock<W, K>(pieces, count, base, offset, sweep);
}

/// cosseratDerivativeLanes() with every lane's own piece (compliances and
/// precurvature per lane): W different rods side by side.
template <int W>
inline void cosseratDerivativeRods(const double (&y)[6][W], const double (&c)[3][W], const double (&u0)[3][W],
                                   const double (&cs)[3][W], double (&dy)[6][W], double (&u)[3][W],
                                   double (&v)[3][W]) {
  for (int l = 0; l < W; ++l) {
    const double n1 = y[0][l], n2 = y[1][l], n3 = y[2][l], m1 = y[3][l], m2 = y[4][l], m3 = y[5][l];
    const double u1 = c[0][l] * m1 + u0[0][l], u2 = c[1][l] * m2 + u0[1][l], u3 = c[2][l] * m3 + u0[2][l];
    const double v1 = cs[0][l] * n1 + 0.0, v2 = cs[1][l] * n2 + 0.0, v3 = cs[2][l] * n3 + 1.0;
    u[0][l] = u1;
    u[1][l] = u2;
    u[2][l] = u3;
    v[0][l] = v1;
    v[1][l] = v2;
    v[2][l] = v3;
    dy[0][l] = n2 * u3 - n3 * u2;
    dy[1][l] = n3 * u1 - n1 * u3;
    dy[2][l] = n1 * u2 - n2 * u1;
    dy[3][l] = (m2 * u3 - m3 * u2) + (n2 * v3 - n3 * v2);
    dy[4][l] = (m3 * u1 - m1 * u3) + (n3 * v1 - n1 * v3);
    dy[5][l] = (m1 * u2 - m2 * u1) + (n1 * v2 - n2 * v1);
  }
}

/// sweepBackwardExtensible (RK4: every integrator but the Euler preset's) of
/// `rods` <= W different rods side by side, rod r in lane r, each into its
/// own sweep (sweeps[r], sized by RodSweep::reserve(..., true)): one rod's
/// backward sweep is a serial chain of RK4 stages that leaves the vector
/// units idle; W of them fill the vectors. The rods may differ in every
/// respect; they advance in lock-step runs over which every rod keeps its
/// piece, and a rod that has reached its base idles (a zero step) until all
/// have. As rod_pair.hpp does for Kirchhoff rods; each rod's numbers are
/// those of its own sweep.
template <int W>
[[gnu::noinline]] inline void sweepBackwardExtensibleRods(const RodPiece* const* pieces, const int* counts,
                                                          const Vec6* const* jumps, RodSweep* const* sweeps,
                                                          int rods) {
  double y[6][W] = {}, c[3][W] = {}, u0[3][W] = {}, cs[3][W] = {}, h[W] = {};
  int piece[W], step[W];  // current piece (-1: at the base) and its next step
  for (int r = 0; r < W; ++r) piece[r] = step[r] = -1;
  // Enters rod r's pieces from `from` towards the base until one carries a
  // load (unloaded ones are exact arcs of u0, v = e3, as in the single sweep).
  auto enter = [&](int r, int from) {
    RodSweep& sweep = *sweeps[r];
    for (int j = from; j >= 0; --j) {
      RodPieceState& state = sweep.pieces[j];
      bool zero = true;
      for (int i = 0; i < 6; ++i) {
        y[i][r] += jumps[r][j][i];
        zero &= y[i][r] == 0.0;
      }
      for (int i = 0; i < 6; ++i) state.y_end[i] = y[i][r];
      state.unloaded = zero;
      if (zero) {
        const Vec3 arc_u0 = pieces[r][j].precurvature, e3 = Vec3::UnitZ();
        RodStep* steps = sweep.steps.data() + state.first_step;
        RodStrainStep* strains = sweep.strains.data() + state.first_step;
        for (int k = 0; k < pieces[r][j].steps; ++k) {
          steps[k] = {arc_u0, arc_u0, arc_u0};
          strains[k] = {e3, e3, e3};
        }
        state.y_start = state.y_end;
        continue;
      }
      const RodPiece& p = pieces[r][j];
      for (int i = 0; i < 3; ++i) {
        c[i][r] = p.compliance[i];
        u0[i][r] = p.precurvature[i];
        cs[i][r] = p.shear_compliance[i];
      }
      h[r] = p.length / p.steps;
      piece[r] = j;
      step[r] = p.steps - 1;
      return;
    }
    piece[r] = -1;
    h[r] = 0.0;  // idles
  };
  for (int r = 0; r < rods; ++r) {
    int step_index = 0;
    for (int j = 0; j < counts[r]; ++j) {
      sweeps[r]->pieces[j].first_step = step_index;
      step_index += pieces[r][j].steps;
    }
    enter(r, counts[r] - 1);
  }
  double f_hi[6][W], u_hi[3][W], v_hi[3][W];
  for (;;) {
    int run = -1;  // lock-step steps before some rod leaves its piece
    for (int r = 0; r < rods; ++r)
      if (piece[r] >= 0 && (run < 0 || step[r] + 1 < run)) run = step[r] + 1;
    if (run < 0) break;
    // f at every rod's distal end of the run: the carried f_lo of its last
    // step, or its new piece's first (the same numbers either way).
    cosseratDerivativeRods<W>(y, c, u0, cs, f_hi, u_hi, v_hi);
    double h2[W], h6[W], h8[W];
    for (int l = 0; l < W; ++l) {
      h2[l] = 0.5 * h[l];
      h6[l] = h[l] / 6.0;
      h8[l] = 0.125 * h[l];
    }
    for (int s = 0; s < run; ++s) {
      double y0[6][W], k2[6][W], k3[6][W], k4[6][W], tmp[6][W], f_lo[6][W], u[3][W], v[3][W];
      for (int i = 0; i < 6; ++i)
        for (int l = 0; l < W; ++l) {
          y0[i][l] = y[i][l];
          tmp[i][l] = y0[i][l] - h2[l] * f_hi[i][l];
        }
      cosseratDerivativeRods<W>(tmp, c, u0, cs, k2, u, v);
      for (int i = 0; i < 6; ++i)
        for (int l = 0; l < W; ++l) tmp[i][l] = y0[i][l] - h2[l] * k2[i][l];
      cosseratDerivativeRods<W>(tmp, c, u0, cs, k3, u, v);
      for (int i = 0; i < 6; ++i)
        for (int l = 0; l < W; ++l) tmp[i][l] = y0[i][l] - h[l] * k3[i][l];
      cosseratDerivativeRods<W>(tmp, c, u0, cs, k4, u, v);
      for (int i = 0; i < 6; ++i)
        for (int l = 0; l < W; ++l)
          y[i][l] = y0[i][l] - h6[l] * (f_hi[i][l] + 2.0 * (k2[i][l] + k3[i][l]) + k4[i][l]);
      cosseratDerivativeRods<W>(y, c, u0, cs, f_lo, u, v);
      double mid[6][W];
      for (int i = 0; i < 6; ++i)
        for (int l = 0; l < W; ++l)  // Hermite midpoint: the mean plus h/8 (y'_lo - y'_hi)
          mid[i][l] = 0.5 * (y[i][l] + y0[i][l]) + h8[l] * (f_lo[i][l] - f_hi[i][l]);
      for (int r = 0; r < rods; ++r) {
        if (piece[r] < 0) continue;
        RodSweep& sweep = *sweeps[r];
        const int k = sweep.pieces[piece[r]].first_step + step[r] - s;
        RodStep& st = sweep.steps[k];
        RodStrainStep& sv = sweep.strains[k];
        for (int i = 0; i < 3; ++i) {
          st.u_lo[i] = u[i][r];
          st.u_mid[i] = c[i][r] * mid[3 + i][r] + u0[i][r];
          st.u_hi[i] = u_hi[i][r];
          sv.v_lo[i] = v[i][r];
          sv.v_mid[i] = cs[i][r] * mid[i][r] + (i == 2 ? 1.0 : 0.0);
          sv.v_hi[i] = v_hi[i][r];
        }
      }
      for (int i = 0; i < 3; ++i)
        for (int l = 0; l < W; ++l) {
          u_hi[i][l] = u[i][l];
          v_hi[i][l] = v[i][l];
        }
      for (int i = 0; i < 6; ++i)
        for (int l = 0; l < W; ++l) f_hi[i][l] = f_lo[i][l];
    }
    for (int r = 0; r < rods; ++r) {
      if (piece[r] < 0) continue;
      step[r] -= run;
      if (step[r] >= 0) continue;
      RodPieceState& state = sweeps[r]->pieces[piece[r]];
      for (int i = 0; i < 6; ++i) state.y_start[i] = y[i][r];
      enter(r, piece[r] - 1);
    }
  }
}

}  // namespace rod
}  // namespace ccr
