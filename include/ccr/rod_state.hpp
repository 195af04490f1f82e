// What the sweeps of one Kirchhoff rod (rod.hpp, rod_pair.hpp) work on: a
// rod's pieces, the buffers the sweeps fill, the local-frame balance laws
// their RK4 stages evaluate, and the lane-vector types their vector code
// shares. Quantities are in solver units (SND or unscaled; the equations
// keep their form, eqs. 13-18).
//
// A rod is a chain of pieces of uniform properties; point loads act at piece
// ends as jumps: n(s-) = n(s+) + F, m(s-) = m(s+) + L. No distributed loads.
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
};

/// Curvature samples of one integration step (proximal end, midpoint, distal
/// end), written by the backward sweep and read by the forward sweep.
struct RodStep {
  Vec3 u_lo, u_mid, u_hi;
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
  std::vector<RodPieceState> pieces;

  /// Grows (never shrinks) the buffers; the only place a sweep allocates.
  void reserve(int piece_count, int step_count) {
    if (static_cast<int>(pieces.size()) < piece_count) pieces.resize(piece_count);
    if (static_cast<int>(steps.size()) < step_count) steps.resize(step_count);
  }
};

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

}  // namespace rod
}  // namespace ccr
