// Small fixed-size geometry used by every layer of ccr: SO(3)/SE(3) maps and
// the conventions for quaternions ([w, x, y, z] at every boundary).
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <cmath>

namespace ccr {

using Vec3 = Eigen::Vector3d;
using Mat3 = Eigen::Matrix3d;
using Vec6 = Eigen::Matrix<double, 6, 1>;
using Mat6 = Eigen::Matrix<double, 6, 6>;
using Quat = Eigen::Quaterniond;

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

/// Rotation vector of R (inverse of so3Exp), angle in [0, pi]. Uses the
/// quaternion route, which stays accurate near both 0 and pi.
inline Vec3 so3Log(const Mat3& R) {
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

/// a = sin(t)/t, b = (1 - cos t)/t^2, c = (t - sin t)/t^3 as functions of
/// q = t^2 < kSe3SeriesLimit: series to q^7, truncation below 1e-19 there.
/// Multiplications by reciprocals: a chain of divisions would cost more.
inline void se3ExpSeries(double q, double& a, double& b, double& c) {
  // Nested products: factor (2n)(2n+1) for a, (2n+1)(2n+2) for b, (2n+2)(2n+3) for c.
  constexpr double i6 = 1.0 / 6.0, i12 = 1.0 / 12.0, i20 = 1.0 / 20.0, i30 = 1.0 / 30.0, i42 = 1.0 / 42.0;
  constexpr double i56 = 1.0 / 56.0, i72 = 1.0 / 72.0, i90 = 1.0 / 90.0, i110 = 1.0 / 110.0;
  constexpr double i132 = 1.0 / 132.0, i156 = 1.0 / 156.0, i182 = 1.0 / 182.0, i210 = 1.0 / 210.0;
  constexpr double i240 = 1.0 / 240.0, i272 = 1.0 / 272.0;
  a = 1.0 -
      q * i6 *
          (1.0 -
           q * i20 *
               (1.0 - q * i42 * (1.0 - q * i72 * (1.0 - q * i110 * (1.0 - q * i156 * (1.0 - q * i210))))));
  b = 0.5 *
      (1.0 -
       q * i12 *
           (1.0 -
            q * i30 *
                (1.0 - q * i56 * (1.0 - q * i90 * (1.0 - q * i132 * (1.0 - q * i182 * (1.0 - q * i240)))))));
  c = i6 *
      (1.0 -
       q * i20 *
           (1.0 -
            q * i42 *
                (1.0 - q * i72 * (1.0 - q * i110 * (1.0 - q * i156 * (1.0 - q * i210 * (1.0 - q * i272)))))));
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
