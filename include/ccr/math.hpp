// Small fixed-size geometry used by every layer of ccr: SO(3)/SE(3) maps and
// the conventions for quaternions ([w, x, y, z] at every boundary).
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <cmath>

namespace ccr {

// Heap blocks of Eigen's dynamic matrices pass between the library and a
// program that uses it (a Solution's matrices, made in one, are freed in the
// other), so both must take them from plain malloc. Eigen does so unless it
// would align beyond what malloc guarantees (AVX enabled without
// EIGEN_DONT_VECTORIZE, or malloc not known to align): then it pads each
// block by hand, and one side would free the other's blocks wrongly.
#if EIGEN_DEFAULT_ALIGN_BYTES > 0 && !EIGEN_MALLOC_ALREADY_ALIGNED
#error \
    "ccr: Eigen pads heap blocks by hand here, unlike libccr: build without AVX or with EIGEN_DONT_VECTORIZE"
#endif

// Types of the public structs: one layout whatever a program's -march and
// Eigen configuration. Vec3 and Mat3 (24 and 72 bytes) are never aligned;
// the fixed-size types Eigen would align to 16, 32 or 64 bytes by the
// instruction set are DontAlign. libccr itself is compiled without Eigen's
// static alignment (EIGEN_DONT_VECTORIZE), so there they are the types they
// were.
using Vec3 = Eigen::Vector3d;
using Mat3 = Eigen::Matrix3d;
using Vec6 = Eigen::Matrix<double, 6, 1, Eigen::DontAlign>;
using Mat6 = Eigen::Matrix<double, 6, 6, Eigen::DontAlign>;
using Quat = Eigen::Quaternion<double, Eigen::DontAlign>;

/// Skew-symmetric matrix: skew(a) * b == a.cross(b).
inline Mat3 skew(const Vec3& a) {
  Mat3 s;
  s << 0.0, -a.z(), a.y(), a.z(), 0.0, -a.x(), -a.y(), a.x(), 0.0;
  return s;
}

/// Rodrigues' formula: exp(skew(w)), exact for any angle.
inline Mat3 so3Exp(const Vec3& w) {
  const double theta2 = w.squaredNorm();
  double a, b;  // R = I + a*W + b*W^2
  if (theta2 < 1e-8) {
    // Taylor terms to O(theta^6): error below 1e-17 in this range.
    a = 1.0 - theta2 / 6.0 * (1.0 - theta2 / 20.0);
    b = 0.5 - theta2 / 24.0 * (1.0 - theta2 / 30.0);
  } else {
    const double theta = std::sqrt(theta2);
    a = std::sin(theta) / theta;
    b = (1.0 - std::cos(theta)) / theta2;
  }
  const Mat3 W = skew(w);
  return Mat3::Identity() + a * W + b * (W * W);
}

namespace detail {
/// asin(x) / x as a series in x^2 (binom(2k, k) / (4^k (2k + 1)) x^2k),
/// terms to x^16: for x^2 < 0.01 the first left out is below 1e-20.
inline double asinOverX(double x2) {
  constexpr double c[9] = {1.0,           1.0 / 6.0,       3.0 / 40.0,      5.0 / 112.0,      35.0 / 1152.0,
                           63.0 / 2816.0, 231.0 / 13312.0, 143.0 / 10240.0, 6435.0 / 557056.0};
  double s = c[8];
  for (int k = 7; k >= 0; --k) s = s * x2 + c[k];
  return s;
}
}  // namespace detail

/// Rotation vector of R (inverse of so3Exp), angle in [0, pi]. Rotations of
/// less than 0.1 rad (every residual of a converging solve) come from R's
/// skew part, sin(angle) times the axis, and a series; larger ones by the
/// quaternion route, which stays accurate near both 0 and pi.
inline Vec3 so3Log(const Mat3& R) {
  const Vec3 sin_axis = 0.5 * Vec3(R(2, 1) - R(1, 2), R(0, 2) - R(2, 0), R(1, 0) - R(0, 1));
  const double sin2 = sin_axis.squaredNorm();
  if (sin2 < 0.01 && R.trace() > 1.0) return detail::asinOverX(sin2) * sin_axis;
  Quat q(R);
  if (q.w() < 0.0) q.coeffs() = -q.coeffs();
  const Vec3 v = q.vec();
  const double s = v.norm();
  if (s < 1e-12) return 2.0 * v;  // angle ~ 2*s, first order exact enough
  const double angle = 2.0 * std::atan2(s, q.w());
  return v * (angle / s);
}

/// A rigid transform: rotation R and translation p (x_world = R x + p).
struct Transform {
  Mat3 R = Mat3::Identity();
  Vec3 p = Vec3::Zero();

  Transform operator*(const Transform& o) const { return {R * o.R, R * o.p + p}; }
  Transform inverse() const { return {R.transpose(), -(R.transpose() * p)}; }
};

/// Below this squared angle se3Exp's coefficients come from their Taylor
/// series (se3ExpSeries): a rod step turns by well under half a radian, and
/// sin/cos on every step would cost more than the whole series.
constexpr double kSe3SeriesLimit = 0.25;

namespace detail {
/// 1 / k!, for the series' coefficients.
constexpr double inverseFactorial(int k) {
  double f = 1.0;
  for (int i = 2; i <= k; ++i) f *= i;
  return 1.0 / f;
}
/// The n-th coefficient (-1)^n / (2n + First)! of a series in q = t^2.
template <int N, int First>
constexpr double kSeriesCoefficient = (N % 2 == 0 ? 1.0 : -1.0) * inverseFactorial(2 * N + First);
/// acc <- sum_{n = 0 .. Degree} kSeriesCoefficient<n, First> q^n by Horner's
/// rule: one multiply-add per term, coefficients fixed at compile time. T is
/// double or a vector of doubles (GCC/Clang vector extensions: the lanes'
/// Magnus steps), by reference: vectors passed by value would change the ABI
/// with the instruction set (GCC warns).
template <int Degree, int First, class T, int N = Degree>
inline void evenSeriesInto(const T& q, T& acc) {
  if constexpr (N == Degree)
    acc = T{} + kSeriesCoefficient<N, First>;
  else
    acc = acc * q + kSeriesCoefficient<N, First>;
  if constexpr (N > 0) evenSeriesInto<Degree, First, T, N - 1>(q, acc);
}
/// The series of a scalar q.
template <int Degree, int First>
inline double evenSeries(double q) {
  double acc;
  evenSeriesInto<Degree, First>(q, acc);
  return acc;
}
}  // namespace detail

/// a = sin(t)/t, b = (1 - cos t)/t^2, c = (t - sin t)/t^3 as functions of
/// q = t^2 < kSe3SeriesLimit: series to q^7 (a) and q^8 (b, c); the first
/// term left out is below 1e-19 there.
inline void se3ExpSeries(double q, double& a, double& b, double& c) {
  a = detail::evenSeries<7, 1>(q);
  b = detail::evenSeries<8, 2>(q);
  c = detail::evenSeries<8, 3>(q);
}

/// Below this q = t^2 (a step turning by less than 0.1 rad, as nearly every
/// rod step does) se3ExpSeriesShort's terms to q^4 suffice: the first left
/// out is below 3e-18.
constexpr double kSe3ShortSeriesLimit = 0.01;

/// se3ExpSeries() for q < kSe3ShortSeriesLimit, with half the terms.
inline void se3ExpSeriesShort(double q, double& a, double& b, double& c) {
  a = detail::evenSeries<4, 1>(q);
  b = detail::evenSeries<4, 2>(q);
  c = detail::evenSeries<4, 3>(q);
}

/// exp of the se(3) twist (v, w) (body velocity v, angular velocity w over a
/// unit parameter), exact; used by the Magnus rod step, which is then exact on
/// arcs of constant curvature.
inline Transform se3Exp(const Vec3& v, const Vec3& w) {
  const double theta2 = w.squaredNorm();
  double a, b, c;  // R = I + a W + b W^2,  V = I + b W + c W^2
  if (theta2 < kSe3SeriesLimit) {
    se3ExpSeries(theta2, a, b, c);
  } else {
    const double theta = std::sqrt(theta2);
    const double st = std::sin(theta), ct = std::cos(theta);
    a = st / theta;
    b = (1.0 - ct) / theta2;
    c = (theta - st) / (theta2 * theta);
  }
  // W v = w x v and W^2 v = w x (w x v): no 3x3 products for the translation.
  const Vec3 wv = w.cross(v);
  Transform g;
  const double wx = w.x(), wy = w.y(), wz = w.z();
  const double xx = wx * wx, yy = wy * wy, zz = wz * wz, xy = wx * wy, xz = wx * wz, yz = wy * wz;
  // R = I + a W + b (w w^T - theta^2 I)
  g.R << 1.0 - b * (yy + zz), b * xy - a * wz, b * xz + a * wy,  //
      b * xy + a * wz, 1.0 - b * (xx + zz), b * yz - a * wx,     //
      b * xz - a * wy, b * yz + a * wx, 1.0 - b * (xx + yy);
  g.p = v + b * wv + c * w.cross(wv);
  return g;
}

/// Quaternion from [w, x, y, z] values (not normalised here).
inline Quat quatFromWxyz(double w, double x, double y, double z) { return Quat(w, x, y, z); }

/// Rotation about the local z axis (d3) by angle.
inline Mat3 rotZ(double angle) {
  const double c = std::cos(angle), s = std::sin(angle);
  Mat3 R;
  R << c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0;
  return R;
}

}  // namespace ccr
