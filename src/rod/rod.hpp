// One Kirchhoff rod in its local (material) frame, docs/model.md: the
// backward sweep of internal force/moment from the tip (no pose needed when
// every load is known in the local frame) and the forward sweep of the pose
// from the base. Quantities are in solver units (SND or unscaled; the
// equations keep their form, eqs. 13-18), so this file never sees a scale.
// The pieces, buffers and balance laws are in rod_state.hpp; the RK4
// backward sweep itself is rod_pair.hpp's.
#pragma once

#include <algorithm>
#include <cstddef>
#include <utility>
#include <vector>

#include "ccr/math.hpp"
#include "ccr/options.hpp"
#include "rod/rod_pair.hpp"
#include "rod/rod_state.hpp"

namespace ccr {
namespace rod {

/// The vector width in doubles of the machine the library is compiled for.
/// The lane sweeps (here and in rod_lanes.hpp) work on blocks of this many
/// lanes, whose state then stays in registers: 8 lanes of the backward RK4
/// fit AVX-512's 32 vector registers, but not AVX2's 16, where the compiler
/// would spill most of them to memory: a block is as wide as the registers
/// hold, so an AVX2 build sweeps 8 lanes as two blocks of 4.
#if defined(__AVX512F__)
constexpr int kVectorDoubles = 8;
#elif defined(__AVX__)
constexpr int kVectorDoubles = 4;
#else
constexpr int kVectorDoubles = 2;
#endif

/// Lanes (and chunks) of one rod's Magnus steps in magnusPiece: 8 with
/// AVX-512, else 4 (on AVX2, 4 instead of 8: one rod sweep 0.90 times as
/// long, the warm solve 0.92).
constexpr int kMagnusLanes = kVectorDoubles >= 8 ? 8 : 4;

/// Backward sweep from the tip: jumps[j] is the point wrench (local frame)
/// at the distal end of piece j; jumps[count-1] is the tip load. RK4 (every
/// integrator but the Euler preset) is rod_pair.hpp's one-rod form: the
/// rod's force and moment components side by side in 2-wide vectors
/// (faster than the scalar form).
inline void sweepBackward(const RodPiece* pieces, int count, const Vec6* jumps, Integrator integrator,
                          RodSweep& sweep) {
  if (integrator != Integrator::kEuler) {
    sweepBackwardSingle(pieces, count, jumps, sweep);
    return;
  }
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
    const Vec3 c = piece.compliance;
    const Vec3 u0 = piece.precurvature;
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
      // Explicit Euler towards the base; the forward sweep uses u_lo.
      RodStep& step = steps[k];
      step.u_hi = u_hi;
      y -= h * f_hi;
      f_hi = derivative(y, c, u0, u_hi);
      step.u_lo = u_hi;
      step.u_mid = 0.5 * (step.u_lo + step.u_hi);
    }
    state.y_start = y;
  }
}

/// The Magnus steps of K lanes at once (as a 4th-order Magnus step of g' = g (e3, u)^ on SE(3) with u
/// sampled at the step's ends and midpoint, then se3Exp()): step
/// length h, curvature samples u_lo, u_mid, u_hi per lane -> the step's
/// motion D = (dR column-major, dp) per lane. The lanes may be K rods at one
/// step or K consecutive steps of one rod. A sample's three components are
/// rows `Stride` doubles apart (u_lo[i * Stride + l]): a block of K lanes of
/// wider lane arrays is read where it lies. Written on lane vectors: written
/// as loops over the lanes, GCC kept w and v on the stack, tested the
/// arrays for overlap at run time and compared the lanes' turns one by one.
template <int K, int Stride = K>
inline void magnusLanes(double h, const double* u_lo, const double* u_mid, const double* u_hi,
                        double (&dR)[9][K], double (&dp)[3][K]) {
  typedef typename detail::LaneVector<K>::type Stored;
  typedef typename detail::LaneVector<K>::value V;
  const auto row = [](const double* u, int i) -> const Stored& {
    return *reinterpret_cast<const Stored*>(u + i * Stride);
  };
  Stored* R = reinterpret_cast<Stored*>(dR[0]);
  Stored* p = reinterpret_cast<Stored*>(dp[0]);
  constexpr double i6 = 1.0 / 6.0, i12 = 1.0 / 12.0;
  const double ch = h * h * i12, h6 = h * i6;
  // Omega = h/6 (xi_a + 4 xi_m + xi_b) + h^2/12 [xi_a, xi_b],
  const V a0 = row(u_lo, 0), a1 = row(u_lo, 1), a2 = row(u_lo, 2);
  const V b0 = row(u_hi, 0), b1 = row(u_hi, 1), b2 = row(u_hi, 2);
  const V wx = h6 * (a0 + 4.0 * row(u_mid, 0) + b0) + ch * (a1 * b2 - a2 * b1);
  const V wy = h6 * (a1 + 4.0 * row(u_mid, 1) + b1) + ch * (a2 * b0 - a0 * b2);
  const V wz = h6 * (a2 + 4.0 * row(u_mid, 2) + b2) + ch * (a0 * b1 - a1 * b0);
  const V vx = ch * (a1 - b1), vy = -ch * (a0 - b0);  // vz = h
  const V t2 = wx * wx + wy * wy + wz * wz;
  const auto small_lanes = t2 < kSe3SeriesLimit;
  const auto tiny_lanes = t2 < kSe3ShortSeriesLimit;
  bool small = true, tiny = true;
  for (int l = 0; l < K; ++l) {
    small &= small_lanes[l] != 0;
    tiny &= tiny_lanes[l] != 0;
  }
  if (!small) {
    // A step that turns by more than half a radian somewhere: se3Exp lane by lane.
    for (int l = 0; l < K; ++l) {
      const Transform d = se3Exp(Vec3(vx[l], vy[l], h), Vec3(wx[l], wy[l], wz[l]));
      for (int i = 0; i < 9; ++i) dR[i][l] = d.R.data()[i];
      for (int i = 0; i < 3; ++i) dp[i][l] = d.p[i];
    }
    return;
  }
  // The common case is the short series (a third of this function's work
  // is the series).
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
  // se3Exp's formulas, written out.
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
  const V cx = wy * h - wz * vy, cy = wz * vx - wx * h, cz = wx * vy - wy * vx;
  const V ex = wy * cz - wz * cy, ey = wz * cx - wx * cz, ez = wx * cy - wy * cx;
  p[0] = vx + B * cx + C * ex;
  p[1] = vy + B * cy + C * ey;
  p[2] = h + B * cz + C * ez;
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

/// A pose held as four 4-wide vectors (the columns of R and p, last lane
/// unused) for the forward sweep's serial composition g <- g D: each column
/// of the product is then three vector multiply-adds instead of nine
/// scalar ones, which halves the forward sweep (the composition is bound by
/// arithmetic throughput, not by its latency). GCC/Clang vector extensions;
/// without AVX the compiler splits them into SSE pairs.
struct PoseColumns {
  typedef double Column __attribute__((vector_size(32)));
  Column c[4];  // R's columns 0..2, then p

  explicit PoseColumns(const Transform& g) {
    for (int j = 0; j < 3; ++j) c[j] = Column{g.R(0, j), g.R(1, j), g.R(2, j), 0.0};
    c[3] = Column{g.p[0], g.p[1], g.p[2], 0.0};
  }
  void store(Transform& g) const {
    for (int j = 0; j < 3; ++j)
      for (int i = 0; i < 3; ++i) g.R(i, j) = c[j][i];
    for (int i = 0; i < 3; ++i) g.p[i] = c[3][i];
  }
  /// g <- g D with D = (dR column-major, dp).
  void apply(const double* dR, const double* dp) {
    const Column r0 = c[0], r1 = c[1], r2 = c[2];
    c[0] = r0 * dR[0] + r1 * dR[1] + r2 * dR[2];
    c[1] = r0 * dR[3] + r1 * dR[4] + r2 * dR[5];
    c[2] = r0 * dR[6] + r1 * dR[7] + r2 * dR[8];
    c[3] += r0 * dp[0] + r1 * dp[1] + r2 * dp[2];
  }
};

/// The curvature samples of K steps (lane l: *at[l]) as lanes: u[0] u_lo,
/// u[1] u_mid, u[2] u_hi. Each lane vector is assembled in registers and
/// stored whole: magnusLanes' vector loads of eight scalar stores would
/// wait for those to retire (a third of the forward sweep's time was
/// that wait). The lane type may alias: the arrays are read as doubles.
template <int K, std::size_t... I>
inline void gatherCurvatures(const RodStep* const* at, double (&u)[3][3][K], std::index_sequence<I...>) {
  typedef typename detail::LaneVector<K>::type Lanes;
  for (int i = 0; i < 3; ++i) {
    *reinterpret_cast<Lanes*>(u[0][i]) = Lanes{at[I]->u_lo[i]...};
    *reinterpret_cast<Lanes*>(u[1][i]) = Lanes{at[I]->u_mid[i]...};
    *reinterpret_cast<Lanes*>(u[2][i]) = Lanes{at[I]->u_hi[i]...};
  }
}

/// g <- g * D for every lane, D given per lane (column-major R, p). Written
/// on lane vectors: the scalar loops GCC vectorised itself went through a
/// copy of R and cost 6% of the chunked forward sweep (magnusChunks). The
/// lane type may alias the double arrays and assumes no more than their
/// alignment.
template <int K>
inline void composeLanes(double (&gR)[9][K], double (&gp)[3][K], const double (&dR)[9][K],
                         const double (&dp)[3][K]) {
  typedef typename detail::LaneVector<K>::type Lanes;
  typename detail::LaneVector<K>::value g[9], d[9], t[3];
  for (int i = 0; i < 9; ++i) {
    g[i] = *reinterpret_cast<const Lanes*>(gR[i]);
    d[i] = *reinterpret_cast<const Lanes*>(dR[i]);
  }
  for (int i = 0; i < 3; ++i) t[i] = *reinterpret_cast<const Lanes*>(dp[i]);
  for (int col = 0; col < 3; ++col)
    for (int row = 0; row < 3; ++row)
      *reinterpret_cast<Lanes*>(gR[row + 3 * col]) =
          g[row] * d[3 * col] + g[row + 3] * d[1 + 3 * col] + g[row + 6] * d[2 + 3 * col];
  for (int row = 0; row < 3; ++row)
    *reinterpret_cast<Lanes*>(gp[row]) += g[row] * t[0] + g[row + 3] * t[1] + g[row + 6] * t[2];
}

/// pose <- pose D for lane l of K lanes' motions D (column-major R, p).
template <int K>
inline void applyLane(const double (&dR)[9][K], const double (&dp)[3][K], int l, PoseColumns& pose) {
  double dR_l[9], dp_l[3];
  for (int i = 0; i < 9; ++i) dR_l[i] = dR[i][l];
  for (int i = 0; i < 3; ++i) dp_l[i] = dp[i][l];
  pose.apply(dR_l, dp_l);
}

/// The Magnus steps of `batch` <= K consecutive steps composed onto pose,
/// their motions computed as K lanes (the last step repeated in the spare ones).
template <int K>
inline void magnusBatch(double h, const RodStep* steps, int batch, PoseColumns& pose) {
  const RodStep* at[K];
  for (int l = 0; l < K; ++l) at[l] = steps + std::min(l, batch - 1);
  alignas(8 * K) double u[3][3][K];
  gatherCurvatures<K>(at, u, std::make_index_sequence<K>());
  double dR[9][K], dp[3][K];
  magnusLanes<K>(h, u[0][0], u[1][0], u[2][0], dR, dp);
  for (int l = 0; l < batch; ++l) applyLane<K>(dR, dp, l, pose);
}

/// A piece of at least this many steps is composed as kMagnusLanes chunks
/// (magnusChunks), whose products then run side by side in the vector
/// lanes; on shorter pieces the chunks' set-up costs what they save.
constexpr int kChunkedMagnusSteps = 16;

/// The first K C steps of a piece (K = kMagnusLanes, C = count / K) composed
/// onto pose as K chunks of C consecutive steps: lane l multiplies out the
/// motions of chunk l, all K lanes at once, and only the K chunk motions are
/// composed in series. Composed step by step, the pose is a serial chain of
/// three dependent multiply-adds per step, which the steps' own arithmetic
/// cannot hide; here the chain is C steps long. Returns K C.
inline int magnusChunks(double h, const RodStep* steps, int count, PoseColumns& pose) {
  constexpr int K = kMagnusLanes;
  const int chunk = count / K;
  // Chunk l's motion so far (column-major R, p) and the step's motion.
  alignas(8 * K) double R[9][K], p[3][K], dR[9][K], dp[3][K];
  alignas(8 * K) double u[3][3][K];
  for (int s = 0; s < chunk; ++s) {
    const RodStep* at[K];
    for (int l = 0; l < K; ++l) at[l] = steps + l * chunk + s;
    gatherCurvatures<K>(at, u, std::make_index_sequence<K>());
    if (s == 0) {
      magnusLanes<K>(h, u[0][0], u[1][0], u[2][0], R, p);
      continue;
    }
    magnusLanes<K>(h, u[0][0], u[1][0], u[2][0], dR, dp);
    composeLanes<K>(R, p, dR, dp);
  }
  for (int l = 0; l < K; ++l) applyLane<K>(R, p, l, pose);
  return K * chunk;
}

/// g <- g D_0 ... D_{steps-1} for the Magnus steps of one loaded piece. The
/// steps' motions depend only on their own curvatures, so they are computed
/// kMagnusLanes at a time as lanes (vector instructions); only their composition
/// is serial, and a long piece shortens that chain (magnusChunks). A short
/// remainder (the coarse path grid's pieces have 1-10 steps) takes a
/// narrower batch instead of lanes of mostly repeats.
inline void magnusPiece(double h, const RodStep* steps, int count, Transform& g) {
  PoseColumns pose(g);
  int k0 = count >= kChunkedMagnusSteps ? magnusChunks(h, steps, count, pose) : 0;
  constexpr int K = kMagnusLanes;
  for (; count - k0 >= K; k0 += K) magnusBatch<K>(h, steps + k0, K, pose);
  const int rest = count - k0;
  if (rest > 4)  // only with 8 lanes: fewer than 4 are left otherwise
    magnusBatch<K>(h, steps + k0, rest, pose);
  else if (rest > 2)
    magnusBatch<4>(h, steps + k0, rest, pose);
  else if (rest > 0)
    magnusBatch<2>(h, steps + k0, rest, pose);
  pose.store(g);
}

/// Forward sweep from the base pose: poses at every piece's ends.
inline void sweepForward(const RodPiece* pieces, int count, const Transform& base, Integrator integrator,
                         RodSweep& sweep) {
  Transform g = base;
  for (int j = 0; j < count; ++j) {
    const RodPiece& piece = pieces[j];
    RodPieceState& state = sweep.pieces[j];
    state.pose_start = g;
    const RodStep* steps = sweep.steps.data() + state.first_step;
    const double h = piece.length / piece.steps;
    if (state.unloaded && integrator == Integrator::kMagnus) {
      g = g * state.arc.of(piece);
    } else if (integrator == Integrator::kMagnus) {
      magnusPiece(h, steps, piece.steps, g);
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
