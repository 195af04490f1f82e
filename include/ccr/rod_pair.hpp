// The RK4 backward sweep (Hermite midpoint curvature for the forward
// sweep's Magnus steps), two different rods side by side: the robots of a
// system are independent in their backward sweeps (each sees only its own
// point loads), and one sweep is a serial chain of RK4 stages that keeps the
// arithmetic units half idle. Here every operation is one 2-wide vector
// instruction across the two rods, so two sweeps cost about what one costs.
// rod::sweepBackward of one rod is this with the second lane idle
// (sweepBackwardSingle): written for 2-wide vectors, it is faster for one
// rod too than scalar code. Tests: tests/unit/rod_pair_test.cpp.
//
// The rods may differ in every respect (pieces, steps, lengths, loads). They
// advance in lock-step runs over which both keep their piece; a rod that has
// reached its base idles with a zero step until the other one has too.
// Tip-side pieces that carry no load are unloaded arcs, as in sweepBackward,
// and take no steps.
#pragma once

#include "ccr/rod_state.hpp"

namespace ccr {
namespace rod {

namespace pair_detail {

typedef double Pair __attribute__((vector_size(16)));

inline Pair splat(double v) { return Pair{v, v}; }

/// rod::balanceLaws() on pairs. The moment rows are grouped as
/// u_i y_j + (y_k - u_l y_m): two dependent multiply-adds after the stage's
/// inputs instead of a multiply, a multiply-add and an add, which shortens
/// every RK4 stage of the chain by an addition's latency (100-step sweep
/// 3.13 -> 2.97 us, 2026-12-16). The lanes' kernel is not latency-bound and
/// keeps the textbook order (grouped there, the cold solve measured slower).
inline void balanceLaws(const Pair* y, const Pair* u, Pair* dy) {
  dy[0] = u[2] * y[1] - u[1] * y[2];
  dy[1] = u[0] * y[2] - u[2] * y[0];
  dy[2] = u[1] * y[0] - u[0] * y[1];
  dy[3] = u[2] * y[4] + (y[1] - u[1] * y[5]);
  dy[4] = u[0] * y[5] - (y[0] + u[2] * y[3]);
  dy[5] = u[1] * y[3] - u[0] * y[4];
}

/// balanceLaws() at the point at = base - a k, which it also returns, with
/// U = compliance * m_base + u0 and a_compliance = a * compliance given:
/// u = U - a_compliance k_m then needs one multiply-add after k, not two in
/// a row, which shortens the RK4 chain.
inline void stageAt(const Pair* base, const Pair* U, const Pair* a_compliance, Pair a, const Pair* k,
                    Pair* dy, Pair* at, Pair* u) {
  for (int i = 0; i < 6; ++i) at[i] = base[i] - a * k[i];
  for (int i = 0; i < 3; ++i) u[i] = U[i] - a_compliance[i] * k[3 + i];
  balanceLaws(at, u, dy);
}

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

}  // namespace pair_detail

namespace pair_detail {

/// The sweeps of rods a and b; a rod of no pieces (sweep_b may then be
/// null) leaves its lane idle throughout.
inline void sweepBoth(const RodPiece* pieces_a, int count_a, const Vec6* jumps_a, RodSweep* sweep_a,
                      const RodPiece* pieces_b, int count_b, const Vec6* jumps_b, RodSweep* sweep_b) {
  pair_detail::Cursor lanes[2];
  lanes[0].pieces = pieces_a;
  lanes[0].jumps = jumps_a;
  lanes[0].sweep = sweep_a;
  lanes[1].pieces = pieces_b;
  lanes[1].jumps = jumps_b;
  lanes[1].sweep = sweep_b;
  const int counts[2] = {count_a, count_b};
  for (int l = 0; l < 2; ++l) {
    int step_index = 0;
    for (int j = 0; j < counts[l]; ++j) {
      lanes[l].sweep->pieces[j].first_step = step_index;
      step_index += lanes[l].pieces[j].steps;
    }
    lanes[l].enter(counts[l] - 1);
  }
  // Per-lane state as pairs; a lane's share of them is (re)loaded when it
  // enters a piece.
  Pair y[6], f_hi[6], u_hi[3];
  Pair c[3], u0[3], c_h2[3], c_h[3], c_h6[3], c_h8[3];
  Pair h = splat(0.0), h2 = h, h3 = h, h6 = h;
  RodStep idle_step;  // where an idle lane's steps go
  auto load = [&](int l) {
    const pair_detail::Cursor& lane = lanes[l];
    for (int i = 0; i < 6; ++i) y[i][l] = lane.y[i];
    if (!lane.active()) {
      // Idle: a zero step leaves y exactly as it is.
      h[l] = h2[l] = h3[l] = h6[l] = 0.0;
      for (int i = 0; i < 3; ++i) c_h2[i][l] = c_h[i][l] = c_h6[i][l] = c_h8[i][l] = 0.0;
      for (int i = 0; i < 6; ++i) f_hi[i][l] = 0.0;
      for (int i = 0; i < 3; ++i) u_hi[i][l] = c[i][l] = u0[i][l] = 0.0;
      return;
    }
    const RodPiece& piece = lane.pieces[lane.piece];
    const double hl = piece.length / piece.steps;
    h[l] = hl;
    h2[l] = 0.5 * hl;
    h6[l] = hl * (1.0 / 6.0);
    h3[l] = 2.0 * h6[l];
    Vec3 u;
    const Vec6 f = derivative(lane.y, piece.compliance, piece.precurvature, u);
    for (int i = 0; i < 3; ++i) {
      c[i][l] = piece.compliance[i];
      u0[i][l] = piece.precurvature[i];
      c_h2[i][l] = h2[l] * piece.compliance[i];
      c_h[i][l] = hl * piece.compliance[i];
      c_h6[i][l] = h6[l] * piece.compliance[i];
      c_h8[i][l] = (0.125 * hl) * piece.compliance[i];
      u_hi[i][l] = u[i];
    }
    for (int i = 0; i < 6; ++i) f_hi[i][l] = f[i];
  };
  load(0);
  load(1);
  while (lanes[0].active() || lanes[1].active()) {
    // A run over which neither active lane leaves its piece.
    int run = -1;
    for (const pair_detail::Cursor& lane : lanes)
      if (lane.active() && (run < 0 || lane.step + 1 < run)) run = lane.step + 1;
    for (int s = 0; s < run; ++s) {
      RodStep* out[2];
      for (int l = 0; l < 2; ++l)
        out[l] = lanes[l].active() ? lanes[l].sweep->steps.data() +
                                         lanes[l].sweep->pieces[lanes[l].piece].first_step + lanes[l].step - s
                                   : &idle_step;
      // The RK4 step of sweepBackward, on pairs.
      Pair y0[6], U0[3], k2[6], k3[6], k4[6], partial[6], Up[3], f_lo[6], tmp[6], u[3];
      for (int i = 0; i < 6; ++i) y0[i] = y[i];
      for (int i = 0; i < 3; ++i) U0[i] = c[i] * y0[3 + i] + u0[i];
      pair_detail::stageAt(y0, U0, c_h2, h2, f_hi, k2, tmp, u);
      for (int i = 0; i < 6; ++i) partial[i] = y0[i] - h6 * f_hi[i] - h3 * k2[i];
      pair_detail::stageAt(y0, U0, c_h2, h2, k2, k3, tmp, u);
      for (int i = 0; i < 6; ++i) partial[i] -= h3 * k3[i];
      for (int i = 0; i < 3; ++i) Up[i] = c[i] * partial[3 + i] + u0[i];
      pair_detail::stageAt(y0, U0, c_h, h, k3, k4, tmp, u);
      pair_detail::stageAt(partial, Up, c_h6, h6, k4, f_lo, y, u);
      for (int i = 0; i < 3; ++i) {
        const Pair mid = 0.5 * (u[i] + u_hi[i]) + c_h8[i] * (f_lo[3 + i] - f_hi[3 + i]);
        for (int l = 0; l < 2; ++l) {
          out[l]->u_hi[i] = u_hi[i][l];
          out[l]->u_lo[i] = u[i][l];
          out[l]->u_mid[i] = mid[l];
        }
        u_hi[i] = u[i];
      }
      for (int i = 0; i < 6; ++i) f_hi[i] = f_lo[i];
    }
    for (int l = 0; l < 2; ++l) {
      pair_detail::Cursor& lane = lanes[l];
      if (!lane.active()) continue;
      lane.step -= run;
      for (int i = 0; i < 6; ++i) lane.y[i] = y[i][l];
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
  pair_detail::sweepBoth(pieces_a, count_a, jumps_a, &sweep_a, pieces_b, count_b, jumps_b, &sweep_b);
}

/// rod::sweepBackward (any integrator but Euler) of one rod, the second lane idle.
inline void sweepBackwardSingle(const RodPiece* pieces, int count, const Vec6* jumps, RodSweep& sweep) {
  pair_detail::sweepBoth(pieces, count, jumps, &sweep, nullptr, 0, nullptr, nullptr);
}

}  // namespace rod
}  // namespace ccr
