// cmc/internal/kkt.hpp: the certificate behind QpStatus::kSolved, and the polish that earns it
// when a dual solution falls short. Shared by ProjectOntoCone, SolveLeastDistance and
// SolveConvexQp, which are all  min 0.5 x^T H x + c^T x  s.t.  A x >= b  (H = I, c = -d, b = 0
// for the cone; H = I, c = 0 for the LDP).
//
//   const auto qp = internal::MakeQpView(internal::IdentityHessianFor<AMat>{}, c, A, b);
//   QpStatus s = internal::Certify(qp, dual_status, &working, &x, &lambda);
//
// Why a certificate: the dual (NNLS) answers are exact only up to a cancellation that grows with
// the size of the solution (x = L^-T (u - L^-1 c), theta = d + K^T mu); a check of the problem as
// asked, in its own units, is the only way to know that the answer is right.
#pragma once

#include <algorithm>
#include <cmath>
#include <utility>

#include <Eigen/Core>

#include "cmc/internal/small_dense.hpp"
#include "cmc/qp_status.hpp"
#include "cmc/types.hpp"

namespace cmc::internal {

// Relative tolerance of every KKT test below: a kSolved point never violates a row by more than
// 1e-10 of |a_i| |x| + |b_i|. Hundreds of round-offs of the largest term, so that the polished
// answer of any problem the duals can represent passes.
inline constexpr double kKktTolerance = 1e-10;

// H of the QP: I (projections, least-distance programs: H == nullptr) or H = L L^T with a
// Cholesky factor the caller already has. One type for both, so that a program's cone
// projections and step QPs share one instantiation of every routine below.
template <int N, int MaxN = N>
struct QpHessian {
  const MatrixMax<N, N, MaxN, MaxN>* H = nullptr;  // nullptr: H = I
  const Cholesky<N, MaxN>* llt = nullptr;
  double norm = 1.0;  // the scale of H x in the stationarity test: |H|_F, or 1 for I

  template <class V>
  V Apply(const V& x) const { return H == nullptr ? x : V(internal::Mul(*H, x)); }
  template <class V>
  V SolveL(V v) const { return llt == nullptr ? v : llt->SolveL(std::move(v)); }
  template <class V>
  V SolveLt(V v) const { return llt == nullptr ? v : llt->SolveLt(std::move(v)); }
  double Norm() const { return norm; }
};

// H = I for a problem in the columns of A.
template <class AMat>
using IdentityHessianFor = QpHessian<AMat::ColsAtCompileTime, AMat::MaxColsAtCompileTime>;

// min 0.5 x^T H x + c^T x s.t. A x >= b as the certificate and the polish see it: the data as
// given (references, and H's pointers: all must outlive the view) and the row norms |a_i|,
// computed once.
template <class Hess, class CVec, class AMat, class BVec>
struct QpView {
  static constexpr int kMaxRows = AMat::MaxRowsAtCompileTime;
  Hess H;  // a QpHessian: two pointers and a number
  const CVec& c;
  const AMat& A;
  const BVec& b;
  BoundedVector<kMaxRows> row_norm;
  double c_norm;

  int rows() const { return static_cast<int>(A.rows()); }
};

// `norms` false: the caller fills row_norm (it has them already).
template <class Hess, class CVec, class AMat, class BVec>
QpView<Hess, CVec, AMat, BVec> MakeQpView(const Hess& H, const CVec& c, const AMat& A,
                                          const BVec& b, bool norms = true) {
  QpView<Hess, CVec, AMat, BVec> qp{H, c, A, b, {}, internal::Norm(c)};
  qp.row_norm.resize(A.rows());
  if (norms)
    for (int i = 0; i < A.rows(); ++i) qp.row_norm[i] = internal::RowNorm(A, i);
  return qp;
}

// The KKT conditions at (x, lambda), each relative to the sizes of its own terms (so scaling the
// problem, or any row, changes nothing):
//   feasibility     a_i x - b_i >= -tol (|a_i| |x| + |b_i|)          for every row
//   dual            lambda >= 0
//   stationarity    |H x + c - A^T lambda| <= tol (|H| |x| + |c| + sum_i lambda_i |a_i|)
//   complementarity sum_i lambda_i |a_i x - b_i| <= tol sum_i lambda_i (|a_i| |x| + |b_i|)
// *worst_row (optional) is the most violated row relative to its scale, or -1.
template <class Qp, class XVec, class LVec>
bool KktHolds(const Qp& qp, const XVec& x, const LVec& lambda, int* worst_row = nullptr) {
  constexpr double tol = kKktTolerance;
  if (worst_row != nullptr) *worst_row = -1;
  const double xn = internal::Norm(x);
  XVec g = qp.H.Apply(x);
  g += qp.c;
  double stat_scale = qp.H.Norm() * xn + qp.c_norm;
  double gap = 0.0, gap_scale = 0.0, worst = 0.0;
  bool ok = true;
  for (int i = 0; i < qp.rows(); ++i) {
    const double slack = internal::RowDot(qp.A, i, x) - qp.b[i];
    const double scale = qp.row_norm[i] * xn + std::abs(qp.b[i]);
    if (slack < -tol * scale) {
      ok = false;
      const double v = scale > 0.0 ? -slack / scale : 1.0;
      if (v > worst) {
        worst = v;
        if (worst_row != nullptr) *worst_row = i;
      }
    }
    if (lambda[i] < 0.0) ok = false;
    if (lambda[i] != 0.0) {
      g -= lambda[i] * qp.A.row(i).transpose();
      stat_scale += lambda[i] * qp.row_norm[i];
      gap += lambda[i] * std::abs(slack);
      gap_scale += lambda[i] * scale;
    }
  }
  // Finite |x| and stat_scale mean finite x and lambda (a NaN anywhere fails a test below).
  return ok && std::isfinite(xn) && std::isfinite(stat_scale) && internal::Norm(g) <= tol * stat_scale &&
         gap <= tol * gap_scale;
}

// The KKT system of the equality QP on the rows W flagged in `on`,
//   H dx - A_W^T dl = s,   A_W dx = r,
// factored once as M = L^-1 A_W^T = Q R (H = L L^T) and solved for any (s, r) as
//   dl = R^-1 (R^-T r - Q_1^T y),   dx = L^-T Q [R^-T r; (Q^T y)_{k:}],   y = L^-1 s.
// Factor is false when A_W has (numerically) dependent rows or more rows than columns.
template <int N, int MaxM>
class KktOnRows {
 public:
  template <class Qp, class Mask>
  bool Factor(const Qp& qp, const Mask& on) {
    n_ = static_cast<int>(qp.A.cols());
    rows_.resize(qp.rows());
    k_ = 0;
    for (int i = 0; i < qp.rows(); ++i)
      if (on[i]) rows_[k_++] = i;
    if (k_ > n_) return false;
    MatrixMax<N, Dynamic, N, MaxM> M(n_, k_);
    BoundedVector<MaxM> col_norm(k_);
    for (int j = 0; j < k_; ++j) {
      M.col(j) = qp.H.SolveL(Vector<N>(qp.A.row(rows_[j]).transpose()));
      col_norm[j] = internal::ColNorm(M, j);
    }
    if (k_ > 0) qr_.Compute(M);
    for (int j = 0; j < k_; ++j)
      if (!(std::abs(qr_.R(j, j)) > 1e-12 * col_norm[j])) return false;
    return true;
  }

  int size() const { return k_; }
  int row(int j) const { return rows_[j]; }

  // s = H x + c - A_W^T lambda_W and r = A_W x - b_W: the KKT residuals on W, from the data.
  template <class Qp, class XVec, class LVec>
  void Residuals(const Qp& qp, const XVec& x, const LVec& lambda, Vector<N>* s,
                 BoundedVector<MaxM>* r) const {
    *s = qp.H.Apply(x);
    *s += qp.c;
    r->resize(k_);
    for (int j = 0; j < k_; ++j) {
      const int i = rows_[j];
      *s -= lambda[i] * qp.A.row(i).transpose();
      (*r)[j] = internal::RowDot(qp.A, i, x) - qp.b[i];
    }
  }

  // r and dl have one entry per row of W (in increasing row order).
  template <class Hess>
  void Solve(const Hess& H, const Vector<N>& s, const BoundedVector<MaxM>& r, Vector<N>* dx,
             BoundedVector<MaxM>* dl) const {
    Vector<N> y = H.SolveL(s);
    qr_.ApplyQt(&y);
    const BoundedVector<MaxM> t = qr_.SolveRt(r, k_);
    BoundedVector<MaxM> d(k_);
    for (int j = 0; j < k_; ++j) {
      d[j] = t[j] - y[j];
      y[j] = t[j];
    }
    *dl = qr_.SolveR(d, k_);
    qr_.ApplyQ(&y);
    *dx = H.SolveLt(y);
  }

 private:
  HouseholderQr<N, MaxM> qr_;
  IndexList<MaxM> rows_;
  int n_ = 0;
  int k_ = 0;
};

// Two steps of iterative refinement of the KKT system of the equality QP on W (x on the rows of
// W, stationary with multipliers lambda_W), with residuals from the data as given, so that the
// result does not inherit the dual's cancellation. lambda's entries off W are left alone (the
// callers keep them at 0). False when A_W is rank-deficient.
template <class Qp, class Mask, class XVec, class LVec>
bool RefineOnRows(const Qp& qp, const Mask& on, XVec* x, LVec* lambda) {
  constexpr int N = XVec::RowsAtCompileTime;
  constexpr int MaxM = LVec::MaxRowsAtCompileTime;
  KktOnRows<N, MaxM> kkt;
  if (!kkt.Factor(qp, on)) return false;
  Vector<N> s, dx;
  BoundedVector<MaxM> r, dl;
  for (int step = 0; step < 2; ++step) {
    kkt.Residuals(qp, *x, *lambda, &s, &r);
    kkt.Solve(qp.H, s, r, &dx, &dl);
    *x -= dx;
    for (int j = 0; j < kkt.size(); ++j) (*lambda)[kkt.row(j)] -= dl[j];
  }
  return internal::AllFinite(*x) && internal::AllFinite(*lambda);
}

// Corrects a working set W that the dual left slightly wrong: refine on W; a negative multiplier
// leaves W, else the most violated row enters; at most rows + 2 rounds of O(n^2 + n |W|).
// Round-off negatives (that the check accepts once clamped to 0) stay. True once a round passes
// KktHolds.
template <class Qp, class Mask, class XVec, class LVec>
bool PolishActiveSet(const Qp& qp, Mask* working, XVec* x, LVec* lambda) {
  const int m = qp.rows();
  for (int i = 0; i < m; ++i)
    if (!(*working)[i]) (*lambda)[i] = 0.0;
  for (int round = 0; round < m + 2; ++round) {
    if (!RefineOnRows(qp, *working, x, lambda)) return false;
    int negative = -1;
    double most = 0.0;
    LVec clamped = *lambda;
    for (int i = 0; i < m; ++i) {
      if ((*lambda)[i] >= 0.0) continue;
      clamped[i] = 0.0;
      const double v = (*lambda)[i] * qp.row_norm[i];  // lambda_i |a_i|: row-scale invariant
      if (v < most) {
        most = v;
        negative = i;
      }
    }
    int worst = -1;
    if (KktHolds(qp, *x, clamped, &worst)) {
      *lambda = clamped;
      return true;
    }
    if (negative >= 0) {
      (*working)[negative] = false;
      (*lambda)[negative] = 0.0;
    } else if (worst >= 0 && !(*working)[worst]) {
      (*working)[worst] = true;
    } else {
      return false;
    }
  }
  return false;
}

// The primal active-set method (Nocedal & Wright, "Numerical Optimization", 2nd ed., 2006,
// alg. 16.3) from a feasible x: each step solves the equality QP on W in the original variables
// and stops at the first row it would cross, which enters W; at a minimizer on W, the most
// negative multiplier leaves. Its iterates stay feasible and of the size of the answer, so unlike
// the dual it loses nothing to a gradient that is large against H (whose LDP polytope is tiny
// and far from the origin). "A minimizer on W" is decided by the certificate's stationarity test
// at a tenth of its tolerance: a step computed there is round-off amplified by 1 / lambda_min(H).
// W starts as the rows of *working tight at x (an independent subset). At most 3 (rows + cols)
// + 10 steps; false when they run out or W loses rank.
template <class Qp, class Mask, class XVec, class LVec>
bool PrimalActiveSet(const Qp& qp, Mask* working, XVec* x, LVec* lambda) {
  constexpr int N = XVec::RowsAtCompileTime;
  constexpr int MaxM = LVec::MaxRowsAtCompileTime;
  const int m = qp.rows();
  const int n = static_cast<int>(x->size());
  KktOnRows<N, MaxM> kkt;
  Vector<N> s, dx;
  BoundedVector<MaxM> r, dl;
  internal::SetZero(lambda, m);
  // Start from the rows of W that are tight at x, one at a time while they stay independent.
  const Mask given = *working;
  const double xn = x->norm();
  internal::SetConstant(working, m, false);
  for (int i = 0; i < m; ++i) {
    const double slack = internal::RowDot(qp.A, i, *x) - qp.b[i];
    if (!given[i] || std::abs(slack) > kKktTolerance * (qp.row_norm[i] * xn + std::abs(qp.b[i])))
      continue;
    (*working)[i] = true;
    if (!kkt.Factor(qp, *working)) (*working)[i] = false;
  }
  for (int iteration = 0; iteration < 3 * (m + n) + 10; ++iteration) {
    if (!kkt.Factor(qp, *working)) return false;
    // The minimizer on W and its multipliers: one Newton step from lambda = 0 (the system is
    // linear), x - dx and -dl.
    kkt.Residuals(qp, *x, *lambda, &s, &r);
    kkt.Solve(qp.H, s, r, &dx, &dl);
    Vector<N> g = s;  // H x + c - A_W^T (-dl): stationarity at x with those multipliers
    double scale = qp.H.Norm() * x->norm() + qp.c_norm;
    for (int j = 0; j < kkt.size(); ++j) {
      const int i = kkt.row(j);
      g += dl[j] * qp.A.row(i).transpose();
      scale += std::abs(dl[j]) * qp.row_norm[i];
    }
    const double tol = 0.1 * kKktTolerance * scale;
    double rr = 0.0;  // |r|^2 by a plain loop: GCC 12 warns (-Warray-bounds) on Eigen's at size 1
    for (int j = 0; j < kkt.size(); ++j) rr += r[j] * r[j];
    if (internal::Norm(g) <= tol && rr <= tol * tol) {
      int negative = -1;
      double most = 0.0;
      for (int j = 0; j < kkt.size(); ++j) {
        const int i = kkt.row(j);
        (*lambda)[i] = -dl[j];
        const double v = (*lambda)[i] * qp.row_norm[i];
        if (v < most) {
          most = v;
          negative = i;
        }
      }
      if (negative < 0) return true;
      (*working)[negative] = false;
      internal::SetZero(lambda, m);
      continue;
    }
    // Step p = -dx toward it, as far as every row off W allows.
    double alpha = 1.0;
    int blocking = -1;
    for (int i = 0; i < m; ++i) {
      if ((*working)[i]) continue;
      const double ap = -internal::RowDot(qp.A, i, dx);
      if (!(ap < 0.0)) continue;
      const double slack = std::max(internal::RowDot(qp.A, i, *x) - qp.b[i], 0.0);
      if (slack < -alpha * ap) {
        alpha = slack / -ap;
        blocking = i;
      }
    }
    *x -= alpha * dx;
    if (blocking >= 0) (*working)[blocking] = true;
    if (!internal::AllFinite(*x)) return false;
  }
  return false;
}

// The status a solve ends with: kSolved when (x, lambda) passes KktHolds as it is, with x = 0,
// or after PolishActiveSet (which then replaces x, lambda and the working set); otherwise
// `status` if that is kMaxIterations (the last iterate) and kNumericalFailure if not, with the
// arguments left as they were.
template <class Qp, class Mask, class XVec, class LVec>
QpStatus Certify(const Qp& qp, QpStatus status, Mask* working, XVec* x, LVec* lambda) {
  if (KktHolds(qp, *x, *lambda)) return QpStatus::kSolved;
  // The answer may be zero (a projection onto a cone at a KKT point of the outer problem):
  // computed by cancellation it is then noise, which no test relative to |x| can accept.
  XVec xp = internal::Zeros<XVec>(x->size());
  LVec lp = lambda->cwiseMax(0.0);
  if (KktHolds(qp, xp, lp)) {
    *x = xp;
    *lambda = lp;
    return QpStatus::kSolved;
  }
  xp = *x;
  lp = *lambda;
  Mask wp = *working;
  if (PolishActiveSet(qp, &wp, &xp, &lp)) {
    *x = xp;
    *lambda = lp;
    *working = wp;
    return QpStatus::kSolved;
  }
  return status == QpStatus::kMaxIterations ? status : QpStatus::kNumericalFailure;
}

}  // namespace cmc::internal
