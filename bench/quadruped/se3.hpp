// bench/quadruped/se3.hpp: SE(3) for the quadruped's factors, templated on the scalar so that
// cmc's forward-mode AD (cmc::Jet) runs through it: poses as cmc's 12 numbers (R column-major,
// then t; cmc/internal/pose.hpp), twists (omega; v) and wrenches (tau; f) in GTSAM's order.
//
//   const quadruped::Pose<T> T_pc = quadruped::Compose(M, quadruped::Exp<T>(S * q));
//   const quadruped::Vec6<T> r = quadruped::Log(quadruped::Between(T_c, T_p_times_pc));
//
// Forward-mode AD at the identity: every satisfied pose constraint evaluates Log(I) and every
// joint at q = 0 evaluates Exp(0), where theta = |omega| = sqrt(0) has no derivative. Each
// coefficient is therefore a function of theta^2 (Exp) or of the skew part's squared norm
// (Log) with a series branch near zero, so the value and every derivative are exact there.
// The inputs need not be exactly on SO(3): the retraction's Newton iterates leave it between
// steps, so the inverse is R^T and Log reads the trace and the skew part only.
#pragma once

#include <cmath>

#include <Eigen/Core>

#include <cmc/autodiff.hpp>
#include <cmc/problem.hpp>

namespace quadruped {

template <class T>
using Mat3 = Eigen::Matrix<T, 3, 3>;
template <class T>
using Vec3 = Eigen::Matrix<T, 3, 1>;
template <class T>
using Vec6 = Eigen::Matrix<T, 6, 1>;

/// A rigid transform p -> R p + t (R need not be exactly orthonormal, see the file comment).
template <class T>
struct Pose {
  Mat3<T> R;
  Vec3<T> t;
};

/// The pose held in a 12-number block.
template <class T>
Pose<T> Unpack(const cmc::Vector<cmc::kPoseSize, T>& x) {
  return {cmc::PoseRotation<cmc::kPoseSize, T>(x), cmc::PoseTranslation<T>(x)};
}

/// A double pose in the scalar T (constants of the model: rest transforms, targets).
template <class T>
Pose<T> Cast(const Pose<double>& p) {
  return {p.R.template cast<T>(), p.t.template cast<T>()};
}

template <class T>
Pose<T> Compose(const Pose<T>& a, const Pose<T>& b) {
  return {a.R * b.R, a.R * b.t + a.t};
}

/// (R^T, -R^T t): the inverse on SE(3), smooth off it.
template <class T>
Pose<T> Inverse(const Pose<T>& a) {
  const Mat3<T> Rt = a.R.transpose();
  return {Rt, -(Rt * a.t)};
}

/// a^-1 b.
template <class T>
Pose<T> Between(const Pose<T>& a, const Pose<T>& b) {
  const Mat3<T> Rt = a.R.transpose();
  return {Rt * b.R, Rt * (b.t - a.t)};
}

template <class T>
Mat3<T> Hat(const Vec3<T>& w) {
  Mat3<T> W;
  W << T(0.0), -w.z(), w.y(), w.z(), T(0.0), -w.x(), -w.y(), w.x(), T(0.0);
  return W;
}

namespace internal {

// Below theta^2 = 1e-2 the series (to theta^8) is exact to double precision, and above it the
// closed forms lose at most eps / 1e-2 to cancellation.
inline constexpr double kSeriesBelow = 1e-2;

// sin(theta) / theta, (1 - cos(theta)) / theta^2 and (theta - sin(theta)) / theta^3 from
// theta^2.
template <class T>
void ExpCoefficients(const T& theta2, T* a, T* b, T* c) {
  using std::cos;
  using std::sin;
  using std::sqrt;
  const T& x = theta2;
  if (x < kSeriesBelow) {
    *a = 1.0 - x / 6.0 * (1.0 - x / 20.0 * (1.0 - x / 42.0 * (1.0 - x / 72.0)));
    *b = 0.5 - x / 24.0 * (1.0 - x / 30.0 * (1.0 - x / 56.0 * (1.0 - x / 90.0)));
    *c = 1.0 / 6.0 - x / 120.0 * (1.0 - x / 42.0 * (1.0 - x / 72.0 * (1.0 - x / 110.0)));
    return;
  }
  const T theta = sqrt(x);
  const T s = sin(theta), h = sin(0.5 * theta);
  *a = s / theta;
  *b = 2.0 * h * h / x;  // (1 - cos) without its cancellation
  *c = (theta - s) / (x * theta);
}

}  // namespace internal

/// Exp of a rotation vector.
template <class T>
Mat3<T> ExpRotation(const Vec3<T>& w) {
  T a, b, c;
  internal::ExpCoefficients<T>(w.squaredNorm(), &a, &b, &c);
  const Mat3<T> W = Hat<T>(w);
  return Mat3<T>::Identity() + a * W + b * (W * W);
}

/// Exp of a twist xi = (omega; v): (Exp(omega), V(omega) v).
template <class T>
Pose<T> Exp(const Vec6<T>& xi) {
  const Vec3<T> w = xi.template head<3>(), v = xi.template tail<3>();
  T a, b, c;
  internal::ExpCoefficients<T>(w.squaredNorm(), &a, &b, &c);
  const Mat3<T> W = Hat<T>(w), W2 = W * W;
  return {Mat3<T>::Identity() + a * W + b * W2, (Mat3<T>::Identity() + b * W + c * W2) * v};
}

/// Log of a rotation (the rotation vector, angle in [0, pi]), read from the skew part
/// s = vee(R - R^T) / 2 = sin(theta) n and the trace, cos(theta) = (tr R - 1) / 2.
template <class T>
Vec3<T> LogRotation(const Mat3<T>& R) {
  using std::atan2;
  using std::sqrt;
  const Vec3<T> s(0.5 * (R(2, 1) - R(1, 2)), 0.5 * (R(0, 2) - R(2, 0)), 0.5 * (R(1, 0) - R(0, 1)));
  const T c = 0.5 * (R.trace() - 1.0);
  const T s2 = s.squaredNorm();
  if (c > 0.0 && s2 < internal::kSeriesBelow * 0.1 * c * c) {
    // theta / |s| = atan(u) / (u c) with u = |s| / c, as a series in u^2 (to u^8).
    const T u2 = s2 / (c * c);
    const T k = (1.0 - u2 * (1.0 / 3.0 - u2 * (1.0 / 5.0 - u2 * (1.0 / 7.0 - u2 / 9.0)))) / c;
    return k * s;
  }
  if (c < 0.0 && s2 < internal::kSeriesBelow) {
    // theta near pi (above about 174 degrees), where s = sin(theta) n loses its direction to
    // round-off (an error of eps / |s|): the axis from the symmetric part,
    // (R + R^T) / 2 - c I = (1 - c) n n^T, signed to agree with s.
    const Mat3<T> B = 0.5 * (R + R.transpose()) - c * Mat3<T>::Identity();
    int i = 0;
    if (B(1, 1) > B(i, i)) i = 1;
    if (B(2, 2) > B(i, i)) i = 2;
    Vec3<T> n = B.col(i) / sqrt(B(i, i) * (1.0 - c));
    if (n.dot(s) < 0.0) n = -n;
    return atan2(sqrt(s2), c) * n;
  }
  const T norm = sqrt(s2);
  return (atan2(norm, c) / norm) * s;
}

/// Log of a pose: (omega; V(omega)^-1 t), V^-1 = I - W / 2 + d W^2 with
/// d = (1 - (theta / 2) cot(theta / 2)) / theta^2.
template <class T>
Vec6<T> Log(const Pose<T>& p) {
  using std::cos;
  using std::sin;
  using std::sqrt;
  const Vec3<T> w = LogRotation<T>(p.R);
  const T x = w.squaredNorm();
  T d;
  if (x < internal::kSeriesBelow) {
    d = 1.0 / 12.0 + x * (1.0 / 720.0 + x * (1.0 / 30240.0 + x * (1.0 / 1209600.0)));
  } else {
    const T half = 0.5 * sqrt(x);
    d = (1.0 - half * cos(half) / sin(half)) / x;
  }
  const Mat3<T> W = Hat<T>(w);
  Vec6<T> out;
  out.template head<3>() = w;
  out.template tail<3>() = p.t - 0.5 * (W * p.t) + d * (W * (W * p.t));
  return out;
}

/// Ad_T xi = (R omega; t x (R omega) + R v): a twist of the frame T's child, in T's parent.
template <class T>
Vec6<T> Adjoint(const Pose<T>& p, const Vec6<T>& xi) {
  const Vec3<T> w = p.R * xi.template head<3>();
  Vec6<T> out;
  out.template head<3>() = w;
  out.template tail<3>() = p.t.cross(w) + p.R * xi.template tail<3>();
  return out;
}

/// Ad_T^T F = (R^T (tau - t x f); R^T f): a wrench (tau; f) in T's parent, in its child.
template <class T>
Vec6<T> AdjointTranspose(const Pose<T>& p, const Vec6<T>& F) {
  const Vec3<T> f = F.template tail<3>();
  Vec6<T> out;
  out.template head<3>() = p.R.transpose() * (F.template head<3>() - p.t.cross(f));
  out.template tail<3>() = p.R.transpose() * f;
  return out;
}

/// ad_V xi = (omega x omega_xi; v x omega_xi + omega x v_xi), the Lie bracket [V, xi].
template <class T>
Vec6<T> LieBracket(const Vec6<T>& V, const Vec6<T>& xi) {
  const Vec3<T> w = V.template head<3>(), v = V.template tail<3>();
  const Vec3<T> wx = xi.template head<3>(), vx = xi.template tail<3>();
  Vec6<T> out;
  out.template head<3>() = w.cross(wx);
  out.template tail<3>() = v.cross(wx) + w.cross(vx);
  return out;
}

/// ad_V^T F = (-omega x tau - v x f; -omega x f).
template <class T>
Vec6<T> LieBracketTranspose(const Vec6<T>& V, const Vec6<T>& F) {
  const Vec3<T> w = V.template head<3>(), v = V.template tail<3>();
  const Vec3<T> tau = F.template head<3>(), f = F.template tail<3>();
  Vec6<T> out;
  out.template head<3>() = -(w.cross(tau) + v.cross(f));
  out.template tail<3>() = -w.cross(f);
  return out;
}

}  // namespace quadruped
