// The sweeps of a rod with an extensible (Cosserat) piece, one rod at a
// time. rod.hpp, rod_pair.hpp and rod_lanes.hpp sweep Kirchhoff rods only
// and are unchanged by this: the solver sends a system with a Cosserat
// segment here (Workspace::Impl::sweepRobots); its Jacobian columns are the
// lanes of rod_cosserat_lanes.hpp. The balance laws and the Magnus step with
// strain are rod_state.hpp's (cosseratPieceBackward, magnusStrainStep); the
// forward sweep computes the Magnus steps' motions as lanes
// (magnusStrainBatch) and composes them in series.
#pragma once

#include "ccr/options.hpp"
#include "rod/rod_cosserat_lanes.hpp"
#include "rod/rod_state.hpp"

namespace ccr {
namespace rod {

/// rod::sweepBackward() of a rod with an extensible (Cosserat) piece: every
/// piece by cosseratPieceBackward (a Kirchhoff piece has K_se^-1 = 0 there,
/// so v = e3), RK4 with the Hermite midpoint or, with `euler`, explicit
/// Euler; the strains go to sweep.strains (sized by RodSweep::reserve(...,
/// true)). Out of line, as the rest of this file.
[[gnu::noinline]] inline void sweepBackwardExtensible(const RodPiece* pieces, int count, const Vec6* jumps,
                                                      bool euler, RodSweep& sweep) {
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
    RodStep* steps = sweep.steps.data() + state.first_step;
    RodStrainStep* strains = sweep.strains.data() + state.first_step;
    state.unloaded = (y.array() == 0.0).all();
    if (state.unloaded) {
      // n = 0: v = e3, an exact arc of u0 for a Cosserat piece too.
      const Vec3 u0 = piece.precurvature, e3 = Vec3::UnitZ();
      for (int k = 0; k < piece.steps; ++k) {
        steps[k] = {u0, u0, u0};
        strains[k] = {e3, e3, e3};
      }
      state.y_start = y;
      continue;
    }
    cosseratPieceBackward(piece, euler, y, [&](int k, const RodStep& step, const RodStrainStep& strain) {
      steps[k] = step;
      strains[k] = strain;
    });
    state.y_start = y;
  }
}

/// The Magnus steps (magnusStrainStep) of `batch` <= K consecutive steps
/// composed onto pose, their motions computed as K lanes (the last step
/// repeated in the spare ones), as magnusBatch for Kirchhoff steps.
template <int K>
inline void magnusStrainBatch(double h, const RodStep* steps, const RodStrainStep* strains, int batch,
                              PoseColumns& pose) {
  alignas(8 * K) double u[6][3][K];  // u_lo, u_mid, u_hi, v_lo, v_mid, v_hi
  for (int l = 0; l < K; ++l) {
    const int k = l < batch ? l : batch - 1;
    const RodStep& s = steps[k];
    const RodStrainStep& v = strains[k];
    for (int i = 0; i < 3; ++i) {
      u[0][i][l] = s.u_lo[i];
      u[1][i][l] = s.u_mid[i];
      u[2][i][l] = s.u_hi[i];
      u[3][i][l] = v.v_lo[i];
      u[4][i][l] = v.v_mid[i];
      u[5][i][l] = v.v_hi[i];
    }
  }
  alignas(8 * K) double dR[9][K], dp[3][K];
  magnusStrainLanes<K>(h, u[0][0], u[1][0], u[2][0], u[3][0], u[4][0], u[5][0], dR, dp);
  for (int l = 0; l < batch; ++l) applyLane<K>(dR, dp, l, pose);
}

/// magnusChunks for Magnus strain steps: the first K C steps of a piece
/// (K = kMagnusLanes, C = count / K) composed onto pose as K chunks of C
/// consecutive steps, lane l multiplying out chunk l, so that the serial
/// chain of compositions is C steps long instead of K C. Returns K C.
inline int magnusStrainChunks(double h, const RodStep* steps, const RodStrainStep* strains, int count,
                              PoseColumns& pose) {
  constexpr int K = kMagnusLanes;
  const int chunk = count / K;
  alignas(8 * K) double R[9][K], p[3][K], dR[9][K], dp[3][K];
  alignas(8 * K) double u[6][3][K];  // u_lo, u_mid, u_hi, v_lo, v_mid, v_hi
  for (int s = 0; s < chunk; ++s) {
    for (int l = 0; l < K; ++l) {
      const RodStep& a = steps[l * chunk + s];
      const RodStrainStep& v = strains[l * chunk + s];
      for (int i = 0; i < 3; ++i) {
        u[0][i][l] = a.u_lo[i];
        u[1][i][l] = a.u_mid[i];
        u[2][i][l] = a.u_hi[i];
        u[3][i][l] = v.v_lo[i];
        u[4][i][l] = v.v_mid[i];
        u[5][i][l] = v.v_hi[i];
      }
    }
    if (s == 0) {
      magnusStrainLanes<K>(h, u[0][0], u[1][0], u[2][0], u[3][0], u[4][0], u[5][0], R, p);
      continue;
    }
    magnusStrainLanes<K>(h, u[0][0], u[1][0], u[2][0], u[3][0], u[4][0], u[5][0], dR, dp);
    composeLanes<K>(R, p, dR, dp);
  }
  for (int l = 0; l < K; ++l) applyLane<K>(R, p, l, pose);
  return K * chunk;
}

/// The motion of one loaded extensible piece (P' = R v with the strains
/// of the backward sweep) from the identity, by the integrator's own rule:
/// the Magnus steps of magnusStrainStep, explicit Euler, or RK4 on
/// (quaternion, position) as for a Kirchhoff piece with R e3 replaced by R v.
/// Out of line, returned by value like the unloaded arc's motion.
[[gnu::noinline]] inline Transform extensiblePieceMotion(double h, int count, const RodStep* steps,
                                                         const RodStrainStep* strains,
                                                         Integrator integrator) {
  Transform g;  // identity
  if (integrator == Integrator::kMagnus) {
    // The steps' motions depend only on their own samples: kMagnusLanes at
    // a time as lanes (magnusStrainLanes), a long piece in chunks
    // (magnusStrainChunks), as magnusPiece for Kirchhoff pieces.
    PoseColumns pose(g);
    int k0 = count >= kChunkedMagnusSteps ? magnusStrainChunks(h, steps, strains, count, pose) : 0;
    constexpr int K = kMagnusLanes;
    for (; count - k0 >= K; k0 += K) magnusStrainBatch<K>(h, steps + k0, strains + k0, K, pose);
    const int rest = count - k0;
    if (rest > 4)  // only with 8 lanes: fewer than 4 are left otherwise
      magnusStrainBatch<K>(h, steps + k0, strains + k0, rest, pose);
    else if (rest > 2)
      magnusStrainBatch<4>(h, steps + k0, strains + k0, rest, pose);
    else if (rest > 0)
      magnusStrainBatch<2>(h, steps + k0, strains + k0, rest, pose);
    pose.store(g);
    return g;
  }
  if (integrator == Integrator::kEuler) {
    for (int k = 0; k < count; ++k) {
      g.p += h * (g.R * strains[k].v_lo);
      g.R = g.R * so3Exp(h * steps[k].u_lo);
    }
    return g;
  }
  Quat q = Quat::Identity();
  Vec3 p = Vec3::Zero();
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
  for (int k = 0; k < count; ++k) {
    const RodStep& s = steps[k];
    const RodStrainStep& v = strains[k];
    const Quat q1 = dq(q, s.u_lo);
    const Vec3 p1 = q.toRotationMatrix() * v.v_lo;
    const Quat qa = add(q, q1, 0.5 * h);
    const Quat q2 = dq(qa, s.u_mid);
    const Vec3 p2 = qa.normalized().toRotationMatrix() * v.v_mid;
    const Quat qb = add(q, q2, 0.5 * h);
    const Quat q3 = dq(qb, s.u_mid);
    const Vec3 p3 = qb.normalized().toRotationMatrix() * v.v_mid;
    const Quat qc = add(q, q3, h);
    const Quat q4 = dq(qc, s.u_hi);
    const Vec3 p4 = qc.normalized().toRotationMatrix() * v.v_hi;
    q.coeffs() += (h / 6.0) * (q1.coeffs() + 2.0 * q2.coeffs() + 2.0 * q3.coeffs() + q4.coeffs());
    q.normalize();
    p += (h / 6.0) * (p1 + 2.0 * p2 + 2.0 * p3 + p4);
  }
  g.R = q.toRotationMatrix();
  g.p = p;
  return g;
}

/// sweepForward() of a rod with an extensible piece (after
/// sweepBackwardExtensible): unloaded pieces are exact arcs under the Magnus
/// integrator (n = 0 there, so v = e3 for a Cosserat piece too); every loaded
/// piece, Kirchhoff or not, takes extensiblePieceMotion (for a Kirchhoff
/// piece the strains are e3: the same step as the Kirchhoff forward sweep's).
[[gnu::noinline]] inline void sweepForwardExtensible(const RodPiece* pieces, int count, const Transform& base,
                                                     Integrator integrator, RodSweep& sweep) {
  Transform g = base;
  for (int j = 0; j < count; ++j) {
    const RodPiece& piece = pieces[j];
    RodPieceState& state = sweep.pieces[j];
    state.pose_start = g;
    if (state.unloaded && integrator == Integrator::kMagnus) {
      g = g * state.arc.of(piece);
    } else {
      g = g * extensiblePieceMotion(piece.length / piece.steps, piece.steps,
                                    sweep.steps.data() + state.first_step,
                                    sweep.strains.data() + state.first_step, integrator);
    }
    state.pose_end = g;
  }
}

}  // namespace rod
}  // namespace ccr
