// cmc/internal/pose.hpp: rigid poses as 12 numbers in a cmc::Problem, and the orthonormality
// factor that makes the rotation part a rotation. Included by cmc/problem.hpp.
//
//   cmc::Problem problem;
//   auto T = problem.AddVariable<cmc::kPoseSize>(cmc::PackPose(R0, t0));   // 12 numbers
//   problem.AddEquality(cmc::RotationOrthonormality{}, T);                 // R^T R = I: 6 rows
//
// Layout (stated once, here): x[0..8] is R in column-major order (column i of R is
// x[3i .. 3i+2]) and x[9..11] is t; the pose maps a point p to R p + t. Why poses are 12
// numbers with equalities rather than a chart: docs/problem.md, "Poses".
//
// Common mistake: a factor that reads a pose must be a smooth function of all 12 numbers near
// SO(3), not only on it. The retraction's iterates leave SO(3) between its Newton steps, so
// write R^T for the inverse (not a normalization) and a Log from the trace and the skew part.
#pragma once

#include <Eigen/Core>

#include "cmc/internal/factor.hpp"
#include "cmc/types.hpp"

namespace cmc {

/// Number of values of a pose variable: R (9, column-major) then t (3).
inline constexpr int kPoseSize = 12;

/// R from the first 9 entries of a pose (or rotation) block.
template <int N, class T>
Eigen::Matrix<T, 3, 3> PoseRotation(const Vector<N, T>& x) {
  static_assert(N == Dynamic || N >= 9, "cmc: PoseRotation reads 9 entries: the block is shorter");
  Eigen::Matrix<T, 3, 3> R;
  for (int c = 0; c < 3; ++c) {
    for (int r = 0; r < 3; ++r) R(r, c) = x[3 * c + r];
  }
  return R;
}

/// t from entries 9..11 of a pose block.
template <class T>
Vector<3, T> PoseTranslation(const Vector<kPoseSize, T>& x) {
  return x.template segment<3>(9);
}

/// The 12 numbers of the pose (R, t).
inline Vector<kPoseSize> PackPose(const Eigen::Matrix3d& R, const Eigen::Vector3d& t) {
  Vector<kPoseSize> x;
  for (int c = 0; c < 3; ++c) {
    for (int r = 0; r < 3; ++r) x[3 * c + r] = R(r, c);
  }
  x.segment<3>(9) = t;
  return x;
}

/// h = upper triangle of R^T R - I, row by row: (0,0), (0,1), (0,2), (1,1), (1,2), (2,2).
/// R is read from the first 9 entries of an N-entry block (N = 12: a pose; N = 9: a rotation
/// alone). Entry (i, j) is c_i . c_j - delta_ij for the columns c_i of R.
///
/// The 6 rows are independent at every orthonormal R (their gradients with respect to the
/// columns are orthogonal, with squared norms 4 on the diagonal rows and 2 off it), so LICQ
/// holds on SO(3) and the manifold has dimension N - 6. det R = +1 is not a row: it holds by
/// continuity along any path of orthonormal matrices that starts in SO(3).
template <int N = kPoseSize>
struct RotationOrthonormality {
  static_assert(N >= 9,
                "cmc: RotationOrthonormality<N> reads R from the first 9 entries of its block, so "
                "N must be at least 9");
  static constexpr int kOutputSize = 6;
  using Blocks = BlockSizes<N>;

  template <class T>
  bool operator()(const Vector<N, T>& x, Vector<6, T>& h) const {
    int row = 0;
    for (int i = 0; i < 3; ++i) {
      for (int j = i; j < 3; ++j) {
        T d = x[3 * i] * x[3 * j] + x[3 * i + 1] * x[3 * j + 1] + x[3 * i + 2] * x[3 * j + 2];
        h[row++] = i == j ? T(d - 1.0) : d;
      }
    }
    return true;
  }
};

}  // namespace cmc
