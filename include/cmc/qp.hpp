// cmc/qp.hpp: the small dense quadratic programs cmc solves exactly, and the one header to include
// for all of them: non-negative least squares (nnls.hpp), projection onto a polyhedral cone
// (cone_projection.hpp, eq. 10 of the paper), least-distance programming (least_distance.hpp)
// and, here, strictly convex inequality QPs. All sizes may be fixed, bounded or Dynamic; with
// fixed or bounded sizes nothing touches the heap.
//
//   // x = argmin 0.5 x^T H x + c^T x  s.t.  A x >= b     (H positive definite)
//   cmc::FlagList<4> working;                           // warm start in, active rows out
//   cmc::QpInfo info = cmc::SolveConvexQp(H, c, A, b, &x, &working);
//
// Every status is a statement about the problem as asked: kSolved means its KKT conditions were
// checked (internal/kkt.hpp), kInfeasible that the rows are inconsistent to round-off,
// kIndefinite that H has no Cholesky factor.
//
// Why not a general QP package: Debian ships none small enough for 3x3 problems on the stack.
#pragma once

#include <type_traits>

#include <Eigen/Core>

#include "cmc/cone_projection.hpp"
#include "cmc/internal/kkt.hpp"
#include "cmc/internal/small_dense.hpp"
#include "cmc/least_distance.hpp"
#include "cmc/nnls.hpp"
#include "cmc/qp_status.hpp"
#include "cmc/types.hpp"

namespace cmc {

/// Strictly convex QP: x = argmin 0.5 x^T H x + c^T x s.t. A x >= b (H symmetric positive
/// definite), reduced to an LDP with the Cholesky factor of H (Lawson & Hanson ch. 23) and then
/// refined on the active rows in the original variables: x = L^-T (u - L^-1 c) cancels |u| ~
/// |L^-1 c| down to |x|, which a large gradient or a small H would otherwise leave in the answer.
/// When even that fails its certificate (|L^-1 c| so large against the feasible polytope that
/// the LDP cannot resolve it), the primal active-set method finishes in x (internal/kkt.hpp).
/// `active` (size rows(A)) is the warm start on entry and the active rows on exit; `lambda`
/// (optional) receives the multipliers (H x + c = A^T lambda, lambda >= 0). kSolved certifies
/// the KKT conditions on (H, c, A, b) as given, each to 1e-10 of the sizes of its terms;
/// kIndefinite: H is not positive definite; kInfeasible: no x satisfies A x >= b.
template <class HMat, class CVec, class AMat, class BVec, class XVec, class Mask>
QpInfo SolveConvexQp(const HMat& H, const CVec& c, const AMat& A, const BVec& b, XVec* x,
                     Mask* active, BoundedVector<AMat::MaxRowsAtCompileTime>* lambda = nullptr) {
  constexpr int N = HMat::RowsAtCompileTime;
  constexpr int MaxN = HMat::MaxRowsAtCompileTime;
  constexpr int MaxM = AMat::MaxRowsAtCompileTime;
  const int n = static_cast<int>(H.rows());
  const int m = static_cast<int>(A.rows());
  QpInfo info;
  BoundedVector<MaxM> lam = internal::Zeros<BoundedVector<MaxM>>(m);
  Vector<N> xv = internal::Zeros<Vector<N>>(n);
  const auto finish = [&]() {
    *x = xv;
    if (lambda != nullptr) *lambda = lam;
    return info;
  };
  if (active->size() != m) internal::SetConstant(active, m, false);
  internal::Cholesky<N, MaxN> llt;
  if (!internal::AllFinite(H) || !internal::AllFinite(c) || !internal::AllFinite(A) ||
      !internal::AllFinite(b)) {
    info.status = QpStatus::kNumericalFailure;
    return finish();
  }
  if (!llt.Compute(H)) {
    info.status = QpStatus::kIndefinite;
    return finish();
  }
  // With H = L L^T and u = L^T x + L^-1 c:  0.5 x^T H x + c^T x = 0.5 |u|^2 - const.
  const Vector<N> cv = c;
  const Vector<N> Linv_c = llt.SolveL(cv);
  // G = A L^-T, stored as a bounded-rows matrix: the type of A in the drivers, so that this LDP
  // and the primal fallback's share one instantiation.
  using GtMat = MatrixMax<N, Dynamic, MaxN, MaxM>;
  const MatrixMax<Dynamic, N, MaxM, MaxN> G = llt.SolveL(GtMat(A.transpose())).transpose();
  const BoundedVector<MaxM> bb = b + internal::Mul(G, Linv_c);
  Vector<N> u;
  info = internal::LeastDistanceDual(G, bb, &u, active, &lam);
  // H in the certificate's own type (a copy only when the caller's has another).
  using HessMat = MatrixMax<N, N, MaxN, MaxN>;
  HessMat H_copy;
  const HessMat* H_ptr = &H_copy;
  if constexpr (std::is_same_v<HMat, HessMat>) H_ptr = &H;
  else H_copy = H;
  const internal::QpHessian<N, MaxN> hess{H_ptr, &llt, internal::Norm(*H_ptr)};
  const auto qp = internal::MakeQpView(hess, cv, A, b);
  if (info.status == QpStatus::kSolved || info.status == QpStatus::kMaxIterations) {
    xv = llt.SolveLt(Vector<N>(u - Linv_c));
    // Put x back exactly on the active rows: without it a model change of |lambda| eps |c|
    // could exceed a tiny model decrease (a trust-region solve's last step).
    bool any = false;
    for (int i = 0; i < m; ++i) any = any || (*active)[i];
    if (any) {
      Vector<N> xr = xv;
      BoundedVector<MaxM> lr = lam;
      if (internal::RefineOnRows(qp, *active, &xr, &lr)) {
        xv = xr;
        lam = lr;
      }
    }
    info.status = internal::Certify(qp, info.status, active, &xv, &lam);
    if (info.status == QpStatus::kSolved) return finish();
  } else {
    internal::SetZero(&xv, n);
    internal::SetZero(&lam, m);
  }
  // The dual in u is ill-conditioned when |L^-1 c| dwarfs the polytope (a large gradient, a small
  // H): redo it in x, where the iterates keep the size of the answer. This also decides
  // infeasibility on A x >= b itself rather than on its image under L^-T.
  // If it fails too, the dual's kInfeasible, kMaxIterations (last iterate) or kNumericalFailure.
  const QpStatus fallback = internal::PrimalFallback(qp, active, &xv, &lam);
  if (fallback != QpStatus::kNumericalFailure) info.status = fallback;
  if (info.status == QpStatus::kInfeasible) {
    internal::SetZero(&xv, n);
    internal::SetZero(&lam, m);
  }
  return finish();
}

}  // namespace cmc
