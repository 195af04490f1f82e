// The RK4 backward sweep (Hermite midpoint curvature for the forward
// sweep's Magnus steps) of one rod or of two different rods side by side:
// the robots of a system are independent in their backward sweeps (each
// sees only its own point loads), and one sweep is a serial chain of RK4
// stages that keeps the arithmetic units half idle. Each rod's force and
// moment share a vector per component (Interleaved below), and two rods
// fill a 4-wide vector, so two sweeps cost about what one costs.
// sweepBackwardSingle is the 2-wide form for one rod. Tests:
// tests/unit/rod_pair_test.cpp.
//
// The rods may differ in every respect (pieces, steps, lengths, loads). They
// advance in lock-step runs over which both keep their piece; a rod that has
// reached its base idles with a zero step until the other one has too.
// Tip-side pieces that carry no load are unloaded arcs, as in sweepBackward,
// and take no steps.
#pragma once

#include <cstddef>

#include "rod/rod_state.hpp"

namespace ccr {
namespace rod {

namespace pair_detail {

/// Where one rod of the pair is: its current piece and the next step of it.
struct Cursor {
  const RodPiece* pieces = nullptr;
  const Vec6* jumps = nullptr;
  RodSweep* sweep = nullptr;  ///< null for a lane with no rod
  int piece = -1;             ///< current piece, -1 once the base is reached
  int step = -1;              ///< next step (counting down to 0) of the current piece
  Vec6 y = Vec6::Zero();

  bool active() const { return piece >= 0; }

  /// Enters pieces from `from` down to the base until one carries load: it
  /// applies the jumps on the way and lays unloaded pieces as exact arcs.
  /// Returns false when none is left.
  bool enter(int from) {
    for (int j = from; j >= 0; --j) {
      RodPieceState& state = sweep->pieces[j];
      y += jumps[j];
      state.y_end = y;
      state.unloaded = (y.array() == 0.0).all();
      if (state.unloaded) {
        const Vec3 u0 = pieces[j].precurvature;
        RodStep* steps = sweep->steps.data() + state.first_step;
        for (int k = 0; k < pieces[j].steps; ++k) steps[k] = {u0, u0, u0};
        state.y_start = y;
        continue;
      }
      piece = j;
      step = pieces[j].steps - 1;
      return true;
    }
    piece = -1;
    return false;
  }
};

/// One rod's two lanes (n_i, m_i).
typedef detail::LaneVector<2>::value Lanes2;

/// The RK4 sweep of `Rods` (1 or 2) rods, each rod's force and moment
/// interleaved in one vector per component: Y[i] = (n_i, m_i) of rod 0,
/// then (n_i, m_i) of rod 1. The balance laws' cross products then take one
/// vector operation per component for n and m together (n x u and m x u
/// share u), with n x e3 added in the m lanes by a shuffle: 12 arithmetic
/// vector operations per RK4 stage instead of 21 with the six components
/// apart, and two rods fill a 4-wide vector where they filled a 2-wide one.
/// The curvature u, computed in the m lanes, is copied into the n lanes:
/// one shuffle on the stage's chain.
template <int Rods>
struct Interleaved {
  static constexpr int kWidth = 2 * Rods;
  typedef typename detail::LaneVector<kWidth>::value V;

  static V splat(double v) {
    V out;
    for (int i = 0; i < kWidth; ++i) out[i] = v;
    return out;
  }
  /// Rod l's two lanes.
  static Lanes2 half(V v, int l) {
    if constexpr (Rods == 1)
      return v;
    else
      return l == 0 ? __builtin_shufflevector(v, v, 0, 1) : __builtin_shufflevector(v, v, 2, 3);
  }
  // The shuffles are __builtin_shufflevector, which GCC (12 on) and Clang
  // both take; lane indices count through both operands.
  /// Each rod's m lane copied into its n lane.
  static V fromMLanes(V v) {
    if constexpr (Rods == 1)
      return __builtin_shufflevector(v, v, 1, 1);
    else
      return __builtin_shufflevector(v, v, 1, 1, 3, 3);
  }
  /// Each rod's n lane of v moved into its m lane, zero in the n lane.
  static V nIntoMLanes(V v) {
    const V zero = splat(0.0);
    if constexpr (Rods == 1)
      return __builtin_shufflevector(zero, v, 0, 2);
    else
      return __builtin_shufflevector(zero, v, 0, 4, 2, 6);
  }

  /// The balance laws at = base - a k (also returned) with the curvature
  /// u = U - a_compliance k (m lanes; returned in both lanes of each rod).
  static void stage(const V* base, const V* U, const V* a_compliance, V a, const V* k, V* dy, V* at, V* u) {
    for (int i = 0; i < 3; ++i) at[i] = base[i] - a * k[i];
    for (int i = 0; i < 3; ++i) u[i] = fromMLanes(U[i] - a_compliance[i] * k[i]);
    // (n, m)' = (n x u, m x u + n x e3), n x e3 = (n_1, -n_0, 0).
    const V n1 = nIntoMLanes(at[1]), n0 = nIntoMLanes(at[0]);
    dy[0] = at[1] * u[2] + (n1 - at[2] * u[1]);
    dy[1] = at[2] * u[0] - (at[0] * u[2] + n0);
    dy[2] = at[0] * u[1] - at[1] * u[0];
  }
};

/// The sweeps of `Rods` rods (pieces[r], count[r], jumps[r], sweep[r]); a rod
/// of no pieces (its sweep may then be null) leaves its lanes idle.
template <int Rods>
inline void sweepRods(const RodPiece* const* pieces, const int* counts, const Vec6* const* jumps,
                      RodSweep* const* sweeps) {
  using K = Interleaved<Rods>;
  using V = typename K::V;
  pair_detail::Cursor lanes[Rods];
  for (int l = 0; l < Rods; ++l) {
    lanes[l].pieces = pieces[l];
    lanes[l].jumps = jumps[l];
    lanes[l].sweep = sweeps[l];
    int step_index = 0;
    for (int j = 0; j < counts[l]; ++j) {
      lanes[l].sweep->pieces[j].first_step = step_index;
      step_index += lanes[l].pieces[j].steps;
    }
    if (counts[l] > 0) lanes[l].enter(counts[l] - 1);
  }
  // Per-rod state in the rod's two lanes (n, m); (re)loaded when the rod
  // enters a piece. Compliances are zero in the n lanes.
  V y[3], f_hi[3], u_hi[3];
  V c[3], u0[3], c_h2[3], c_h[3], c_h6[3], c_h8[3];
  V h = K::splat(0.0), h2 = h, h3 = h, h6 = h;
  for (int i = 0; i < 3; ++i)
    y[i] = f_hi[i] = u_hi[i] = c[i] = u0[i] = c_h2[i] = c_h[i] = c_h6[i] = c_h8[i] = h;
  RodStep idle_step;  // where an idle rod's steps go
  auto load = [&](int l) {
    const pair_detail::Cursor& lane = lanes[l];
    const int n = 2 * l, m = n + 1;
    for (int i = 0; i < 3; ++i) {
      y[i][n] = lane.y[i];
      y[i][m] = lane.y[3 + i];
    }
    if (!lane.active()) {
      // Idle: a zero step leaves y exactly as it is.
      h[n] = h[m] = h2[n] = h2[m] = h3[n] = h3[m] = h6[n] = h6[m] = 0.0;
      for (int i = 0; i < 3; ++i) {
        f_hi[i][n] = f_hi[i][m] = u_hi[i][n] = u_hi[i][m] = 0.0;
        c[i][m] = u0[i][n] = u0[i][m] = c_h2[i][m] = c_h[i][m] = c_h6[i][m] = c_h8[i][m] = 0.0;
      }
      return;
    }
    const RodPiece& piece = lane.pieces[lane.piece];
    const double hl = piece.length / piece.steps;
    h[n] = h[m] = hl;
    h2[n] = h2[m] = 0.5 * hl;
    h6[n] = h6[m] = hl * (1.0 / 6.0);
    h3[n] = h3[m] = 2.0 * h6[n];
    Vec3 u;
    const Vec6 f = derivative(lane.y, piece.compliance, piece.precurvature, u);
    for (int i = 0; i < 3; ++i) {
      c[i][m] = piece.compliance[i];
      u0[i][n] = u0[i][m] = piece.precurvature[i];
      c_h2[i][m] = h2[m] * piece.compliance[i];
      c_h[i][m] = hl * piece.compliance[i];
      c_h6[i][m] = h6[m] * piece.compliance[i];
      c_h8[i][m] = (0.125 * hl) * piece.compliance[i];
      u_hi[i][n] = u_hi[i][m] = u[i];
      f_hi[i][n] = f[i];
      f_hi[i][m] = f[3 + i];
    }
  };
  for (int l = 0; l < Rods; ++l) load(l);
  auto anyActive = [&] {
    for (const pair_detail::Cursor& lane : lanes)
      if (lane.active()) return true;
    return false;
  };
  while (anyActive()) {
    // A run over which no active rod leaves its piece.
    int run = -1;
    for (const pair_detail::Cursor& lane : lanes)
      if (lane.active() && (run < 0 || lane.step + 1 < run)) run = lane.step + 1;
    // Where each rod's steps of the run go (an idle rod's to idle_step),
    // counting down; taken once per run, not reloaded after each step's stores.
    RodStep* top[Rods];
    std::ptrdiff_t stride[Rods];
    for (int l = 0; l < Rods; ++l) {
      const bool active = lanes[l].active();
      top[l] = active ? lanes[l].sweep->steps.data() + lanes[l].sweep->pieces[lanes[l].piece].first_step +
                            lanes[l].step
                      : &idle_step;
      stride[l] = active ? 1 : 0;
    }
    for (int s = 0; s < run; ++s) {
      RodStep* out[Rods];
      for (int l = 0; l < Rods; ++l) out[l] = top[l] - stride[l] * s;
      // The RK4 step of sweepBackward (towards the base), interleaved.
      V y0[3], U0[3], k2[3], k3[3], k4[3], partial[3], Up[3], f_lo[3], tmp[3], u[3];
      for (int i = 0; i < 3; ++i) y0[i] = y[i];
      for (int i = 0; i < 3; ++i) U0[i] = c[i] * y0[i] + u0[i];
      K::stage(y0, U0, c_h2, h2, f_hi, k2, tmp, u);
      for (int i = 0; i < 3; ++i) partial[i] = y0[i] - h6 * f_hi[i] - h3 * k2[i];
      K::stage(y0, U0, c_h2, h2, k2, k3, tmp, u);
      for (int i = 0; i < 3; ++i) partial[i] -= h3 * k3[i];
      for (int i = 0; i < 3; ++i) Up[i] = c[i] * partial[i] + u0[i];
      K::stage(y0, U0, c_h, h, k3, k4, tmp, u);
      K::stage(partial, Up, c_h6, h6, k4, f_lo, y, u);
      V mid[3];
      for (int i = 0; i < 3; ++i) {
        // Hermite midpoint (m lanes): the mean plus h/8 c (m'_lo - m'_hi).
        mid[i] = 0.5 * (u[i] + u_hi[i]) + c_h8[i] * (f_lo[i] - f_hi[i]);
      }
      for (int l = 0; l < Rods; ++l) {
        RodStep& o = *out[l];
        // The step's nine numbers (u_lo, u_mid, u_hi: contiguous) as four
        // 2-wide stores and one scalar one.
        typedef detail::LaneVector<2>::type Pair;
        const Lanes2 lo0 = K::half(u[0], l), lo1 = K::half(u[1], l), lo2 = K::half(u[2], l);
        const Lanes2 md0 = K::half(mid[0], l), md1 = K::half(mid[1], l), md2 = K::half(mid[2], l);
        const Lanes2 hi0 = K::half(u_hi[0], l), hi1 = K::half(u_hi[1], l), hi2 = K::half(u_hi[2], l);
        double* d = o.u_lo.data();
        static_assert(sizeof(RodStep) == 9 * sizeof(double), "RodStep is nine contiguous doubles");
        *reinterpret_cast<Pair*>(d) = __builtin_shufflevector(lo0, lo1, 0, 2);
        *reinterpret_cast<Pair*>(d + 2) = __builtin_shufflevector(lo2, md0, 0, 3);
        *reinterpret_cast<Pair*>(d + 4) = __builtin_shufflevector(md1, md2, 1, 3);
        *reinterpret_cast<Pair*>(d + 6) = __builtin_shufflevector(hi0, hi1, 0, 2);
        d[8] = hi2[0];
      }
      for (int i = 0; i < 3; ++i) {
        u_hi[i] = u[i];
        f_hi[i] = f_lo[i];
      }
    }
    for (int l = 0; l < Rods; ++l) {
      pair_detail::Cursor& lane = lanes[l];
      if (!lane.active()) continue;
      lane.step -= run;
      for (int i = 0; i < 3; ++i) {
        lane.y[i] = y[i][2 * l];
        lane.y[3 + i] = y[i][2 * l + 1];
      }
      if (lane.step >= 0) continue;
      lane.sweep->pieces[lane.piece].y_start = lane.y;
      lane.enter(lane.piece - 1);
      load(l);
    }
  }
}

}  // namespace pair_detail

/// rod::sweepBackward (any integrator but Euler) of rod a and rod b at once.
inline void sweepBackwardPair(const RodPiece* pieces_a, int count_a, const Vec6* jumps_a, RodSweep& sweep_a,
                              const RodPiece* pieces_b, int count_b, const Vec6* jumps_b, RodSweep& sweep_b) {
  const RodPiece* pieces[2] = {pieces_a, pieces_b};
  const int counts[2] = {count_a, count_b};
  const Vec6* jumps[2] = {jumps_a, jumps_b};
  RodSweep* sweeps[2] = {&sweep_a, &sweep_b};
  pair_detail::sweepRods<2>(pieces, counts, jumps, sweeps);
}

/// rod::sweepBackward (any integrator but Euler) of one rod, in 2-wide vectors.
inline void sweepBackwardSingle(const RodPiece* pieces, int count, const Vec6* jumps, RodSweep& sweep) {
  RodSweep* sweeps[1] = {&sweep};
  pair_detail::sweepRods<1>(&pieces, &count, &jumps, sweeps);
}

}  // namespace rod
}  // namespace ccr
