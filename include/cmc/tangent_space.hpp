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
// without equalities). Every inequality row in tangent coordinates, T_i = grad g_i^T B, comes
// out of the same reflections; the active test, the cone rows (K = T_active) and the
// drivers' step rows all use T, so that they agree (cmc/tolerances.hpp states the tests).
// An active row with a tiny T_i (its boundary tangent to M) is "degenerate": it stays out of
// the cone. eq. 5 is checked on the diagonals of R and of a QR of K^T: a gradient is dependent
// when its part orthogonal to the ones before it is below Tolerances::rank.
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
                           // rest, or tangent to M (eq. 5 fails, LICQ does not hold): the cone
                           // of the non-degenerate rows is valid, multipliers are not unique
  kEqualityRankDeficient,  // grad h is rank-deficient (eq. 5 fails): no basis
  kEvaluationFailed,       // a functor returned false or NaN/Inf
};

inline const char* ToString(FrameStatus s) {
  switch (s) {
    case FrameStatus::kOk: return "ok";
    case FrameStatus::kActiveRankDeficient:
      return "active constraint gradients are dependent or tangent to M (LICQ fails)";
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
  Matrix<NG, n> tangent_rows;         // T = J_g_x * B: every inequality in tangent coordinates
  Vector<NG> gradient_norms;          // |grad g_i|
  IndexList<NG> active;               // active, non-degenerate inequalities, increasing: the cone
  IndexList<NG> degenerate;           // active inequalities tangent to M (Tolerances::degenerate)
  BoundedRowsMatrix<NG, n> cone;      // K = T(active, :)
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

// The step QP keeps an inactive inequality's linearization only when its boundary meets M at
// an angle whose sine is at least this; see Cmc::InequalityRows. Small on purpose: badly
// scaled variables give perfectly transversal rows sines of 0.01-0.1 (a torque limit whose
// torque the equalities tie to newton-sized wrenches), and a row left out of the step is
// violated at first order and put back by the retraction, which the model does not see. Near
// a true tangency the kept row caps a step at about half the distance to the touching point;
// the sine falls with that distance, so the cap is paid for only a few iterations.
inline constexpr double kMinStepRowSine = 1e-3;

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
  const int n = static_cast<int>(J_h_x.cols());
  for (int j = 0; j < nh; ++j)
    for (int i = 0; i < n; ++i) A(i, j) = J_h_x(j, i);
  // (Fixed zero-row matrices make Eigen reject row access at compile time, hence the guard.)
  if constexpr (M::kNumInequalities != 0) {
    for (int j = 0; j < k; ++j)
      for (int i = 0; i < n; ++i) A(i, nh + j) = J_g_x(rows[j], i);
  }
  return A;
}

}  // namespace internal

/// Fills *ts at x: constraint values and Jacobians (AD), basis, tangential inequality rows,
/// active set, cone.
template <class M>
FrameStatus ComputeTangentSpace(const M& cmc, const typename M::Point& x, const Tolerances& tol,
                                TangentSpace<M>* ts) {
  ts->x = x;
  if (cmc.EvaluateJacobians(x, &ts->h, &ts->g, &ts->J_h_x, &ts->J_g_x) != EvalStatus::kOk) {
    ts->active.resize(0);
    ts->degenerate.resize(0);
    ts->status = FrameStatus::kEvaluationFailed;
    return ts->status;
  }
  const int ng = static_cast<int>(ts->g.size());
  const int nh = static_cast<int>(ts->h.size());
  const int N = static_cast<int>(x.size());
  if (nh > N) {
    ts->active.resize(0);
    ts->degenerate.resize(0);
    return ts->status = FrameStatus::kEqualityRankDeficient;
  }
  const int n = N - nh;
  // 1. Q R = grad h. B is Q's last n columns; eq. 5 for the equalities is the diagonal of R.
  // (The retraction's QR type and stack: one instantiation of each per CMC type.)
  internal::ConstraintQrFor<M> eq;
  eq.Compute(internal::StackGradients<M>(ts->J_h_x, ts->J_g_x, IndexList<M::kNumInequalities>(0)),
             tol.rank);
  if (!eq.full_rank()) {
    ts->active.resize(0);
    ts->degenerate.resize(0);
    return ts->status = FrameStatus::kEqualityRankDeficient;
  }
  eq.NullSpace(nh, &ts->basis);
  // 2. Every inequality in tangent coordinates, T_i = grad g_i^T B: the last n entries of
  // Q^T grad g_i, since B^T is the last n rows of Q^T (nh reflections per row instead of an
  // N x n product). T_i is what the active test, the cone and the step's rows all use.
  ts->tangent_rows.resize(ng, n);
  ts->gradient_norms.resize(ng);
  if constexpr (M::kNumInequalities != 0) {
    for (int i = 0; i < ng; ++i) {
      Vector<M::kAmbientSize> c = ts->J_g_x.row(i).transpose();
      ts->gradient_norms[i] = internal::Norm(c);
      eq.ApplyQt(&c, nh);
      for (int j = 0; j < n; ++j) ts->tangent_rows(i, j) = c[nh + j];
    }
  }
  // 3. Active: the first-order distance along M to the boundary, g_i / |T_i|, is at most
  // tol.active (so multiplying g_i by a constant changes nothing). Degenerate: active with
  // |T_i| < tol.degenerate |grad g_i|: the boundary touches M tangentially, a cone row built
  // from T_i would be noise, and it would pin x where the true feasible set goes on (the unit
  // circle with y >= -1 at (0, -1)). Such rows stay out of the cone; the retraction enforces
  // them.
  int na = 0, nd = 0;
  IndexList<M::kNumInequalities> active(ng), degenerate(ng);
  if constexpr (M::kNumInequalities != 0) {
    for (int i = 0; i < ng; ++i) {
      const double tangential = internal::RowNorm(ts->tangent_rows, i);
      if (!(ts->g[i] <= tol.active * tangential) && ts->g[i] > 0.0) continue;
      if (tangential < tol.degenerate * ts->gradient_norms[i] || !(tangential > 0.0)) {
        degenerate[nd++] = i;
      } else {
        active[na++] = i;
      }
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
  ts->degenerate = internal::Head(degenerate, nd);
  ts->cone_working_set = warm;
  ts->cone.resize(na, n);
  if constexpr (M::kNumInequalities != 0) {
    for (int k = 0; k < na; ++k)
      for (int j = 0; j < n; ++j) ts->cone(k, j) = ts->tangent_rows(ts->active[k], j);
  }
  // 4. eq. 5 for the active rows: the part of grad g_k orthogonal to grad h and to the active
  // rows before it is the k-th diagonal entry of a QR of K^T. Degenerate rows fail it too.
  ts->status = nd > 0 ? FrameStatus::kActiveRankDeficient : FrameStatus::kOk;
  if constexpr (M::kNumInequalities != 0) {
    if (na > n) {
      ts->status = FrameStatus::kActiveRankDeficient;
    } else if (na > 0) {
      // K^T as the step QP's KKT factor stores its columns: one QR instantiation for both.
      internal::HouseholderQr<M::kTangentSize, M::kNumInequalities> act;
      act.Compute(MatrixMax<M::kTangentSize, Dynamic, M::kTangentSize, M::kNumInequalities>(
          ts->cone.transpose()));
      for (int k = 0; k < na; ++k)
        if (!(std::abs(act.R(k, k)) > tol.rank * ts->gradient_norms[ts->active[k]]))
          ts->status = FrameStatus::kActiveRankDeficient;
    }
  }
  return ts->status;
}

}  // namespace cmc
