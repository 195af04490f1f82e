// What the sweeps of one Kirchhoff rod (rod.hpp, rod_pair.hpp) work on: a
// rod's pieces, the buffers the sweeps fill, the local-frame balance laws
// their RK4 stages evaluate, and the lane-vector types their vector code
// shares. Quantities are in solver units (SND or unscaled; the equations
// keep their form, eqs. 13-18).
//
// A rod is a chain of pieces of uniform properties; point loads act at piece
// ends as jumps: n(s-) = n(s+) + F, m(s-) = m(s+) + L. No distributed loads.
//
// A piece is a Kirchhoff rod (inextensible, unshearable: v = e3, the paper's
// model) unless it is `extensible`: then it is a Cosserat rod that stretches
// and shears, v = K_se^-1 n + e3 with K_se = diag(GA, GA, EA) in the local
// frame, and the moment balance carries v x n instead of e3 x n. Kirchhoff
// pieces take the vectorised sweeps of rod_pair.hpp / rod_lanes.hpp and the
// Magnus steps of rod.hpp, unchanged; extensible ones take the code at the
// end of this file and rod_cosserat.hpp's, their Jacobian columns
// rod_cosserat_lanes.hpp's lanes.
#pragma once

#include <vector>

#include "ccr/math.hpp"

namespace ccr {

namespace detail {
/// K doubles as one vector (GCC/Clang vector extensions): `type` for loads
/// and stores over double arrays (it may alias them and assumes no more
/// than their alignment), `value` for values in registers (naturally
/// aligned, so that a reference to one is what it claims). A vector size
/// that depends on K directly is not taken by GCC where the type is compared.
template <int K>
struct LaneVector;
template <>
struct LaneVector<2> {
  typedef double type __attribute__((vector_size(16), may_alias, aligned(8)));
  typedef double value __attribute__((vector_size(16)));
};
template <>
struct LaneVector<4> {
  typedef double type __attribute__((vector_size(32), may_alias, aligned(8)));
  typedef double value __attribute__((vector_size(32)));
};
template <>
struct LaneVector<8> {
  typedef double type __attribute__((vector_size(64), may_alias, aligned(8)));
  typedef double value __attribute__((vector_size(64)));
};
}  // namespace detail

/// A stretch of rod with uniform properties, integrated in `steps` equal steps.
struct RodPiece {
  double length = 0.0;  ///< solver units
  int steps = 1;
  Vec3 compliance = Vec3::Zero();    ///< K^-1 = 1/(EI1, EI2, GJ), solver units
  Vec3 precurvature = Vec3::Zero();  ///< u0, solver units
  /// K_se^-1 = (1/GA, 1/GA, 1/EA), solver units (EI/L^2 per unit of force):
  /// the shear and extension compliance of an extensible piece, zero otherwise.
  Vec3 shear_compliance = Vec3::Zero();
  bool extensible = false;  ///< a Cosserat piece (shear_compliance is used)
};

/// Curvature samples of one integration step (proximal end, midpoint, distal
/// end), written by the backward sweep and read by the forward sweep.
struct RodStep {
  Vec3 u_lo, u_mid, u_hi;
};

/// Strain samples v = K_se^-1 n + e3 of one step of an extensible piece,
/// at the same points as RodStep's (written only for extensible pieces).
struct RodStrainStep {
  Vec3 v_lo, v_mid, v_hi;
};

/// exp of an unloaded piece, (length e3, length u0)^, and what it was made of.
struct ArcMotion {
  double length = -1.0;  ///< none yet
  Vec3 precurvature = Vec3::Zero();
  Transform motion;

  const Transform& of(const RodPiece& piece) {
    if (length != piece.length || precurvature != piece.precurvature) {
      length = piece.length;
      precurvature = piece.precurvature;
      motion = se3Exp(piece.length * Vec3(0.0, 0.0, 1.0), piece.length * piece.precurvature);
    }
    return motion;
  }
};

/// What the sweeps know about one piece.
struct RodPieceState {
  Vec6 y_start;  ///< (n, m) at the piece's proximal end, inside the piece
  Vec6 y_end;    ///< (n, m) at the distal end, inside the piece (tip side jump applied)
  Transform pose_start;
  Transform pose_end;
  int first_step = 0;     ///< index into RodSweep::steps
  bool unloaded = false;  ///< n = m = 0 all along: an exact arc of u0
  /// The unloaded arc's motion, kept for the piece (length, u0) it was made
  /// for: a piece beyond the last load stays so over a solve's sweeps, and
  /// its exp (with sin and cos for a long arc) need not be redone by each.
  ArcMotion arc;
};

/// Buffers of one rod's sweeps; sized once, reused by every sweep.
struct RodSweep {
  std::vector<RodStep> steps;
  std::vector<RodStrainStep> strains;  ///< per step, like steps; extensible pieces only
  std::vector<RodPieceState> pieces;

  /// Grows (never shrinks) the buffers; the only place a sweep allocates.
  /// `extensible`: the rod has an extensible piece, whose strains need room.
  void reserve(int piece_count, int step_count, bool extensible = false) {
    if (static_cast<int>(pieces.size()) < piece_count) pieces.resize(piece_count);
    if (static_cast<int>(steps.size()) < step_count) steps.resize(step_count);
    if (extensible && static_cast<int>(strains.size()) < step_count) strains.resize(step_count);
  }
};

/// Whether any of the pieces is extensible (a Cosserat piece).
inline bool anyExtensible(const RodPiece* pieces, int count) {
  for (int j = 0; j < count; ++j)
    if (pieces[j].extensible) return true;
  return false;
}

namespace rod {

/// Local-frame balance laws (eq. 13-14 with N = M = 0): d/ds of y = (n, m)
/// given the curvature u. Written out in scalars: this is the innermost loop
/// of every solve.
inline void balanceLaws(const double* y, const double* u, double* dy) {
  const double n1 = y[0], n2 = y[1], n3 = y[2], m1 = y[3], m2 = y[4], m3 = y[5];
  const double u1 = u[0], u2 = u[1], u3 = u[2];
  dy[0] = u3 * n2 - u2 * n3;  // -u x n
  dy[1] = u1 * n3 - u3 * n1;
  dy[2] = u2 * n1 - u1 * n2;
  dy[3] = u3 * m2 - u2 * m3 + n2;  // -u x m - e3 x n, with -e3 x n = (n2, -n1, 0)
  dy[4] = u1 * m3 - u3 * m1 - n1;
  dy[5] = u2 * m1 - u1 * m2;
}

/// balanceLaws() at y with the curvature u = K^-1 m + u0 (eq. 15), which it
/// also returns.
inline void derivativeRaw(const double* y, const Vec3& compliance, const Vec3& u0, double* dy, double* u) {
  for (int i = 0; i < 3; ++i) u[i] = compliance[i] * y[3 + i] + u0[i];
  balanceLaws(y, u, dy);
}

/// derivativeRaw() for Eigen vectors.
inline Vec6 derivative(const Vec6& y, const Vec3& compliance, const Vec3& u0, Vec3& u) {
  Vec6 dy;
  derivativeRaw(y.data(), compliance, u0, dy.data(), u.data());
  return dy;
}

// ---- extensible (Cosserat) pieces: scalar code ------------------------------

/// The Cosserat balance laws of an extensible piece: u = K^-1 m + u0,
/// v = K_se^-1 n + e3 (both returned), n' = -u x n, m' = -u x m - v x n.
/// With K_se^-1 = 0 this is balanceLaws() (v = e3 exactly).
[[gnu::always_inline]] inline Vec6 cosseratDerivative(const Vec6& y, const RodPiece& piece, Vec3& u,
                                                      Vec3& v) {
  const Vec3 n = y.head<3>(), m = y.tail<3>();
  u = piece.compliance.cwiseProduct(m) + piece.precurvature;
  v = piece.shear_compliance.cwiseProduct(n) + Vec3::UnitZ();
  Vec6 dy;
  dy.head<3>() = n.cross(u);
  dy.tail<3>() = m.cross(u) + n.cross(v);
  return dy;
}

/// The backward steps of one loaded piece (any piece; used for extensible
/// ones) from y at its distal end to its proximal end (y on return): RK4
/// with the Hermite midpoint of (n, m), as the Kirchhoff sweeps, or
/// explicit Euler (the Euler preset). store(k, RodStep, RodStrainStep)
/// receives step k's samples (k counting down from steps - 1).
template <class Store>
inline void cosseratPieceBackward(const RodPiece& piece, bool euler, Vec6& y, Store&& store) {
  const double h = piece.length / piece.steps;
  Vec3 u_hi, v_hi;
  Vec6 f_hi = cosseratDerivative(y, piece, u_hi, v_hi);
  for (int k = piece.steps - 1; k >= 0; --k) {
    Vec3 u_lo, v_lo;
    RodStep step;
    RodStrainStep strain;
    if (euler) {
      y -= h * f_hi;
      const Vec6 f_lo = cosseratDerivative(y, piece, u_lo, v_lo);
      step = {u_lo, 0.5 * (u_lo + u_hi), u_hi};
      strain = {v_lo, 0.5 * (v_lo + v_hi), v_hi};
      f_hi = f_lo;
    } else {
      const Vec6 y0 = y;
      Vec3 u, v;
      const Vec6 k2 = cosseratDerivative(y0 - 0.5 * h * f_hi, piece, u, v);
      const Vec6 k3 = cosseratDerivative(y0 - 0.5 * h * k2, piece, u, v);
      const Vec6 k4 = cosseratDerivative(y0 - h * k3, piece, u, v);
      y = y0 - (h / 6.0) * (f_hi + 2.0 * (k2 + k3) + k4);
      const Vec6 f_lo = cosseratDerivative(y, piece, u_lo, v_lo);
      // Hermite midpoint: the mean plus h/8 (y'_lo - y'_hi).
      const Vec6 mid = 0.5 * (y + y0) + (0.125 * h) * (f_lo - f_hi);
      step = {u_lo, Vec3(piece.compliance.cwiseProduct(mid.tail<3>()) + piece.precurvature), u_hi};
      strain = {v_lo, Vec3(piece.shear_compliance.cwiseProduct(mid.head<3>()) + Vec3::UnitZ()), v_hi};
      f_hi = f_lo;
    }
    store(k, step, strain);
    u_hi = u_lo;
    v_hi = v_lo;
  }
}

/// The motion of one 4th-order Magnus step of g' = g (v, u)^ with both v
/// and u sampled at the step's ends and midpoint: Omega = h/6 (xi_lo + 4
/// xi_mid + xi_hi) + h^2/12 [xi_lo, xi_hi], [(v_a, u_a), (v_b, u_b)] =
/// (u_a x v_b - u_b x v_a, u_a x u_b). With v = e3 it is magnusLanes'
/// step; exact for constant (u, v).
inline Transform magnusStrainStep(double h, const RodStep& u, const RodStrainStep& v) {
  const double h6 = h / 6.0, ch = h * h / 12.0;
  const Vec3 w = h6 * (u.u_lo + 4.0 * u.u_mid + u.u_hi) + ch * u.u_lo.cross(u.u_hi);
  const Vec3 t = h6 * (v.v_lo + 4.0 * v.v_mid + v.v_hi) + ch * (u.u_lo.cross(v.v_hi) - u.u_hi.cross(v.v_lo));
  return se3Exp(t, w);
}

}  // namespace rod
}  // namespace ccr
