// cmc/tangent_space.hpp: a CMC at a point (paper section III, eq. 3-10): the active set, the
// orthonormal basis B of the equality tangent space, the cone Omega and the gradient QP.
//
//   cmc::TangentSpace<decltype(half_sphere)> ts;
//   cmc::FrameStatus s = half_sphere.Linearize(x, cmc::Tolerances{}, &ts);
//   // ts.basis: N x n, orthonormal, ts.basis^T grad h = 0      (eq. 7)
//   // ts.cone:  K = (grad g_active)^T B, Omega = {K theta >= 0} (eq. 8)
//   cmc::Vector<2> theta;
//   half_sphere.ProjectOntoCone(&ts, -half_sphere.ToTangent(ts, grad_f), &theta);   // eq. 10
//
// How B is built: a Householder QR of grad h (N x nh); B is Q's last N - nh columns, an
// orthonormal basis of the null space of dh that does not depend on the active set (B = I
// without equalities). The cone rows come out of the same reflections (K^T = last rows of
// Q^T grad g_active), and eq. 5 is checked on the diagonals of R and of a QR of K^T: a gradient
// is dependent when its part orthogonal to the ones before it is below Tolerances::rank.
#pragma once

#include <cmath>

#include <Eigen/Core>

#include "cmc/functor.hpp"
#include "cmc/internal/constraint_qr.hpp"
#include "cmc/qp.hpp"
#include "cmc/tolerances.hpp"
#include "cmc/types.hpp"

namespace cmc {

enum class FrameStatus {
  kOk,                     // basis and cone are valid
  kActiveRankDeficient,    // basis valid; active inequality gradients are dependent on the
                           // rest (eq. 5 fails): the cone is still exact, multipliers are not unique
  kEqualityRankDeficient,  // grad h is rank-deficient (eq. 5 fails): no basis
  kEvaluationFailed,       // a functor returned false or NaN/Inf
};

inline const char* ToString(FrameStatus s) {
  switch (s) {
    case FrameStatus::kOk: return "ok";
    case FrameStatus::kActiveRankDeficient: return "active constraint gradients are dependent";
    case FrameStatus::kEqualityRankDeficient: return "equality Jacobian is rank-deficient";
    case FrameStatus::kEvaluationFailed: return "constraint evaluation failed";
  }
  return "unknown";
}

inline bool IsUsable(FrameStatus s) {
  return s == FrameStatus::kOk || s == FrameStatus::kActiveRankDeficient;
}

/// Everything cmc knows about a single CMC at a point x. Sizes follow M (fixed or Dynamic).
template <class M>
struct TangentSpace {
  static constexpr int N = M::kAmbientSize;
  static constexpr int NH = M::kNumEqualities;
  static constexpr int NG = M::kNumInequalities;
  static constexpr int n = M::kTangentSize;

  Vector<N> x;
  Vector<NH> h;
  Vector<NG> g;
  Matrix<NH, N> J_h_x;
  Matrix<NG, N> J_g_x;
  Matrix<N, n> basis;                 // B, orthonormal, columns span null(J_h_x)
  IndexList<NG> active;               // indices i with g_i active, increasing
  BoundedRowsMatrix<NG, n> cone;      // K = J_g_x(active, :) * B
  // Warm start of the cone QP: which of `active` had a positive multiplier last time.
  FlagList<NG> cone_working_set;
  // Multipliers of the last cone projection (one per entry of `active`, >= 0) and the
  // least-squares equality multipliers that go with them (EstimateEqualityMultipliers):
  // grad f ~ J_h^T nu + J_g(active)^T mu. The Newton driver's Lagrangian uses them.
  BoundedVector<NG> cone_multipliers;
  Vector<NH> equality_multipliers;
  FrameStatus status = FrameStatus::kEvaluationFailed;
};

namespace internal {

template <class M>
using ConstraintQrFor =
    ConstraintQr<M::kAmbientSize, SizeAdd(M::kNumEqualities, M::kNumInequalities)>;

// Stacks [grad h, grad g_rows] as columns of an N x (nh + k) matrix.
template <class M, class Rows>
typename ConstraintQrFor<M>::Stack StackGradients(const typename M::EqualityJacobian& J_h_x,
                                                  const typename M::InequalityJacobian& J_g_x,
                                                  const Rows& rows) {
  const int nh = static_cast<int>(J_h_x.rows());
  const int k = static_cast<int>(rows.size());
  typename ConstraintQrFor<M>::Stack A(J_h_x.cols(), nh + k);
  A.leftCols(nh) = J_h_x.transpose();
  // (Fixed zero-row matrices make Eigen reject row access at compile time, hence the guard.)
  if constexpr (M::kNumInequalities != 0) {
    for (int j = 0; j < k; ++j) A.col(nh + j) = J_g_x.row(rows[j]).transpose();
  }
  return A;
}

}  // namespace internal

/// Fills *ts at x: constraint values and Jacobians (AD), active set, basis, cone.
template <class M>
FrameStatus ComputeTangentSpace(const M& cmc, const typename M::Point& x, const Tolerances& tol,
                                TangentSpace<M>* ts) {
  ts->x = x;
  if (cmc.EvaluateJacobians(x, &ts->h, &ts->g, &ts->J_h_x, &ts->J_g_x) != EvalStatus::kOk) {
    ts->active.resize(0);
    ts->status = FrameStatus::kEvaluationFailed;
    return ts->status;
  }
  const int ng = static_cast<int>(ts->g.size());
  int na = 0;
  IndexList<M::kNumInequalities> active(ng);
  if constexpr (M::kNumInequalities != 0) {
    for (int i = 0; i < ng; ++i) {
      const double scale = std::max(1.0, ts->J_g_x.row(i).norm());
      if (ts->g[i] <= tol.active * scale) active[na++] = i;
    }
  }
  // Carry the cone warm start over by constraint index.
  FlagList<M::kNumInequalities> warm(na);
  for (int k = 0; k < na; ++k) {
    warm[k] = false;
    for (int j = 0; j < ts->active.size() && j < ts->cone_working_set.size(); ++j)
      if (ts->active[j] == active[k] && ts->cone_working_set[j]) warm[k] = true;
  }
  ts->active = internal::Head(active, na);
  ts->cone_working_set = warm;
  const int nh = static_cast<int>(ts->h.size());
  const int N = static_cast<int>(x.size());
  if (nh > N) return ts->status = FrameStatus::kEqualityRankDeficient;
  const int n = N - nh;
  // 1. Q R = grad h. B is Q's last n columns; eq. 5 for the equalities is the diagonal of R.
  internal::HouseholderQr<M::kAmbientSize, M::kNumEqualities> eq;
  constexpr bool kHasEqualities = M::kNumEqualities != 0;
  if constexpr (kHasEqualities) {
    eq.Compute(ts->J_h_x.transpose());
    for (int j = 0; j < nh; ++j)
      if (!(std::abs(eq.R(j, j)) > tol.rank * ts->J_h_x.row(j).norm()))
        return ts->status = FrameStatus::kEqualityRankDeficient;
  }
  ts->basis.setZero(N, n);
  ts->basis.bottomRows(n).setIdentity();
  if constexpr (kHasEqualities) eq.ApplyQToColumns(&ts->basis, nh);
  // 2. The cone rows K_k = grad g_k^T B are the last n entries of Q^T grad g_k, since B^T is
  // the last n rows of Q^T: nh reflections per row instead of an N x n product.
  ts->cone.resize(na, n);
  if constexpr (M::kNumInequalities != 0) {
    for (int k = 0; k < na; ++k) {
      Vector<M::kAmbientSize> c = ts->J_g_x.row(ts->active[k]).transpose();
      if constexpr (kHasEqualities) eq.ApplyQt(&c, nh);
      for (int i = 0; i < n; ++i) ts->cone(k, i) = c[nh + i];
    }
  }
  // 3. eq. 5 for the active rows: the part of grad g_k orthogonal to grad h and to the active
  // rows before it is the k-th diagonal entry of a QR of K^T.
  ts->status = FrameStatus::kOk;
  if constexpr (M::kNumInequalities != 0) {
    if (na > n) {
      ts->status = FrameStatus::kActiveRankDeficient;
    } else if (na > 0) {
      internal::HouseholderQr<M::kTangentSize, M::kNumInequalities> act;
      act.Compute(ts->cone.transpose());
      for (int k = 0; k < na; ++k)
        if (!(std::abs(act.R(k, k)) > tol.rank * ts->J_g_x.row(ts->active[k]).norm()))
          ts->status = FrameStatus::kActiveRankDeficient;
    }
  }
  return ts->status;
}

}  // namespace cmc
