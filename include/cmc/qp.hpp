// cmc/qp.hpp: the small dense quadratic programs cmc solves exactly: non-negative least squares
// (NNLS), projection onto a polyhedral cone (eq. 10 of the paper), least-distance programming
// (LDP) and strictly convex inequality QPs. All sizes may be fixed, bounded or Dynamic.
//
//   // theta* = argmin |theta - d|^2  s.t.  K theta >= 0      (K: rows = active constraints)
//   cmc::QpInfo info = cmc::ProjectOntoCone(K, d, &theta);
//
// Method (Lawson & Hanson, "Solving Least Squares Problems", 1974, ch. 23): every problem is
// reduced to an NNLS min |E u - f|, u >= 0, solved by an active-set method whose objective
// strictly decreases at each outer step (so no active set repeats). Guards on top of the book:
// an iteration cap, a ban on an index whose entry cannot be made positive (the only way the
// method can stall numerically), and warm starts from a previous active set.
//
// Why not a general QP package: Debian ships none small enough for 3x3 problems on the stack.
#pragma once

#include <algorithm>
#include <cmath>
#include <limits>

#include <Eigen/Core>

#include "cmc/internal/small_dense.hpp"
#include "cmc/types.hpp"

namespace cmc {

enum class QpStatus {
  kSolved,            // KKT conditions hold to the solver tolerance
  kInfeasible,        // the constraints have no common point (LDP residual is zero)
  kMaxIterations,     // iteration cap reached; the returned point is the last iterate
  kNumericalFailure,  // non-finite data, or a Hessian that is not positive definite
};

inline const char* ToString(QpStatus s) {
  switch (s) {
    case QpStatus::kSolved: return "solved";
    case QpStatus::kInfeasible: return "infeasible";
    case QpStatus::kMaxIterations: return "iteration cap reached";
    case QpStatus::kNumericalFailure: return "numerical failure";
  }
  return "unknown";
}

struct QpInfo {
  QpStatus status = QpStatus::kSolved;
  int iterations = 0;
};

namespace internal {

// Solves min |E_P z - f| over the columns flagged in `passive`; z is zero elsewhere.
template <class EMat, class FVec, class ZVec, class Mask>
void PassiveLeastSquares(const EMat& E, const FVec& f, const Mask& passive, ZVec* z) {
  constexpr int R = EMat::RowsAtCompileTime;
  constexpr int MaxR = EMat::MaxRowsAtCompileTime;
  constexpr int MaxC = EMat::MaxColsAtCompileTime;
  static_assert(R == MaxR, "cmc: internal: NNLS expects a fixed or unbounded row count");
  using Sub = MatrixMax<R, Dynamic, MaxR, MaxC>;
  const int m = static_cast<int>(E.cols());
  int np = 0;
  for (int j = 0; j < m; ++j) np += passive[j] ? 1 : 0;
  z->setZero(m);
  if (np == 0) return;
  Sub Ep(E.rows(), np);
  for (int j = 0, k = 0; j < m; ++j)
    if (passive[j]) Ep.col(k++) = E.col(j);
  HouseholderQr<R, MaxC> qr;
  qr.Compute(Ep);
  // More passive columns than rows cannot happen in exact arithmetic; SolveR zeroes the excess.
  Vector<R> qtf = f;
  qr.ApplyQt(&qtf);
  BoundedVector<MaxC> zp = BoundedVector<MaxC>::Zero(np);
  const int r = std::min(np, static_cast<int>(E.rows()));
  zp.head(r) = qr.SolveR(qtf, r);
  for (int j = 0, k = 0; j < m; ++j)
    if (passive[j]) (*z)[j] = zp[k++];
}

}  // namespace internal

/// Non-negative least squares: u = argmin |E u - f| s.t. u >= 0 (Lawson-Hanson).
/// `passive` (size cols(E)) is the warm start on entry (true = expected positive) and the final
/// positive set on exit. `tolerance` is relative to |E| |f|.
template <class EMat, class FVec, class UVec, class Mask>
QpInfo Nnls(const EMat& E, const FVec& f, UVec* u, Mask* passive, int max_iterations = -1,
            double tolerance = 1e-12) {
  constexpr int MaxC = EMat::MaxColsAtCompileTime;
  using Vec = BoundedVector<MaxC>;
  QpInfo info;
  const int m = static_cast<int>(E.cols());
  if (max_iterations < 0) max_iterations = 3 * m + 10;
  u->setZero(m);
  if (passive->size() != m) passive->setConstant(m, false);
  if (m == 0) return info;
  if (!E.allFinite() || !f.allFinite()) {
    info.status = QpStatus::kNumericalFailure;
    return info;
  }
  const double scale = std::max(E.cwiseAbs().maxCoeff(), 1e-300) * std::max(f.norm(), 1e-300);
  const double wtol = tolerance * scale * std::sqrt(static_cast<double>(E.rows() + 1));
  Mask banned;
  banned.setConstant(m, false);
  Vec z(m);

  // Warm start: keep the largest subset of the given passive set whose solution is positive.
  for (int guard = 0; guard <= m; ++guard) {
    internal::PassiveLeastSquares(E, f, *passive, &z);
    bool dropped = false;
    for (int j = 0; j < m; ++j) {
      if ((*passive)[j] && !(z[j] > 0.0)) {
        (*passive)[j] = false;
        dropped = true;
      }
    }
    if (!dropped) break;
  }
  internal::PassiveLeastSquares(E, f, *passive, &z);
  for (int j = 0; j < m; ++j) (*u)[j] = (*passive)[j] ? std::max(z[j], 0.0) : 0.0;

  for (;;) {
    const Vec w = E.transpose().lazyProduct(f - E.lazyProduct(*u));
    int t = -1;
    double best = wtol;
    for (int j = 0; j < m; ++j) {
      if (!(*passive)[j] && !banned[j] && w[j] > best) {
        best = w[j];
        t = j;
      }
    }
    if (t < 0) return info;  // dual feasible: KKT holds
    if (info.iterations >= max_iterations) {
      info.status = QpStatus::kMaxIterations;
      return info;
    }
    ++info.iterations;
    (*passive)[t] = true;
    for (int inner = 0;; ++inner) {
      internal::PassiveLeastSquares(E, f, *passive, &z);
      if (!z.allFinite()) {
        info.status = QpStatus::kNumericalFailure;
        return info;
      }
      double alpha = 1.0;
      int blocking = -1;
      for (int j = 0; j < m; ++j) {
        if ((*passive)[j] && z[j] <= 0.0) {
          const double a = (*u)[j] / ((*u)[j] - z[j]);
          if (a < alpha) {
            alpha = a;
            blocking = j;
          }
        }
      }
      if (blocking < 0) {
        *u = z;
        break;
      }
      // The entry just added cannot become positive: it only looked improving through
      // round-off. Ban it for the rest of the solve instead of cycling on it.
      if (inner == 0 && blocking == t && (*u)[t] == 0.0) {
        (*passive)[t] = false;
        banned[t] = true;
        break;
      }
      *u += alpha * (z - *u);
      for (int j = 0; j < m; ++j) {
        if ((*passive)[j] && (*u)[j] <= 1e-300) {
          (*passive)[j] = false;
          (*u)[j] = 0.0;
        }
      }
      if (inner > m + 1) {
        info.status = QpStatus::kNumericalFailure;
        return info;
      }
    }
  }
}

/// theta = argmin |theta - d|^2 s.t. K theta >= 0 (the projection of d onto the cone {K theta >=
/// 0}). Solved through its dual, an NNLS in the multipliers mu >= 0 with theta = d + K^T mu.
/// `active` (size rows(K)) is the warm start on entry and, on exit, the constraints with positive
/// multipliers. `multipliers` (optional) receives mu.
template <class KMat, class DVec, class TVec, class Mask, class MuVec = BoundedVector<Dynamic>>
QpInfo ProjectOntoCone(const KMat& K, const DVec& d, TVec* theta, Mask* active,
                       MuVec* multipliers = nullptr) {
  constexpr int MaxRows = KMat::MaxRowsAtCompileTime;
  BoundedVector<MaxRows> mu;
  const Vector<DVec::RowsAtCompileTime> f = -d;
  // Unit-norm rows (the same cone) so that the NNLS tolerance treats every constraint alike.
  const int m = static_cast<int>(K.rows());
  BoundedVector<MaxRows> scale(m);
  for (int i = 0; i < m; ++i) {
    const double norm = K.row(i).norm();
    scale[i] = norm > 0.0 ? 1.0 / norm : 1.0;
  }
  const MatrixMax<KMat::ColsAtCompileTime, Dynamic, KMat::MaxColsAtCompileTime, MaxRows>
      Et = K.transpose() * scale.asDiagonal();
  QpInfo info = Nnls(Et, f, &mu, active);
  *theta = d + Et.lazyProduct(mu);
  if (multipliers != nullptr) *multipliers = mu.cwiseProduct(scale);
  return info;
}

/// Least-distance program: u = argmin |u|^2 s.t. G u >= b. Returns kInfeasible when no u
/// satisfies the constraints. `lambda` (optional) receives the multipliers (>= 0).
template <class GMat, class BVec, class UVec, class Mask>
QpInfo SolveLeastDistance(const GMat& G, const BVec& b, UVec* u, Mask* active,
                          BoundedVector<GMat::MaxRowsAtCompileTime>* lambda = nullptr) {
  constexpr int P = GMat::ColsAtCompileTime;
  constexpr int MaxP = GMat::MaxColsAtCompileTime;
  constexpr int MaxM = GMat::MaxRowsAtCompileTime;
  const int p = static_cast<int>(G.cols());
  const int m = static_cast<int>(G.rows());
  using EMat = MatrixMax<internal::SizeAdd(P, 1), Dynamic, internal::SizeAdd(MaxP, 1), MaxM>;
  // Rows scaled to unit norm: the same feasible set, but a badly scaled constraint (gradient
  // 1e-4, say) is no longer below the NNLS tolerance set by the others.
  BoundedVector<MaxM> scale(m);
  for (int i = 0; i < m; ++i) {
    const double norm = G.row(i).norm();
    scale[i] = norm > 0.0 ? 1.0 / norm : 1.0;
  }
  EMat E(p + 1, m);
  E.topRows(p) = G.transpose() * scale.asDiagonal();
  E.row(p) = b.cwiseProduct(scale).transpose();
  Vector<internal::SizeAdd(P, 1)> f = Vector<internal::SizeAdd(P, 1)>::Zero(p + 1);
  f[p] = 1.0;
  BoundedVector<MaxM> mu;
  QpInfo info = Nnls(E, f, &mu, active);
  const Vector<internal::SizeAdd(P, 1)> r = E.lazyProduct(mu) - f;
  // r = 0 means e_{p+1} is in the cone spanned by [G^T; b^T]: the constraints are inconsistent.
  if (info.status == QpStatus::kSolved && !(-r[p] > 1e-12)) info.status = QpStatus::kInfeasible;
  if (info.status == QpStatus::kInfeasible || info.status == QpStatus::kNumericalFailure) {
    u->setZero(p);
    if (lambda != nullptr) lambda->setZero(m);
    return info;
  }
  *u = -r.head(p) / r[p];
  if (lambda != nullptr) *lambda = mu.cwiseProduct(scale) / (-r[p]);
  return info;
}

namespace internal {

// The rows W of A flagged in `on`, factored once (a QR of A_W^T) for any number of min-norm
// solves delta = argmin |delta| s.t. A_W delta = r_W. ok() is false when those rows are
// (nearly) dependent or more than the columns.
template <int N, int MaxM>
class MinNormOnRows {
 public:
  template <class AMat, class Mask>
  MinNormOnRows(const AMat& A, const Mask& on) : n_(static_cast<int>(A.cols())) {
    for (int i = 0; i < on.size(); ++i) k_ += on[i] ? 1 : 0;
    if (k_ > n_) return;
    rows_.resize(k_);
    MatrixMax<N, Dynamic, N, MaxM> At(n_, k_);
    for (int i = 0, j = 0; i < on.size(); ++i) {
      if (!on[i]) continue;
      rows_[j] = i;
      At.col(j++) = A.row(i).transpose();
    }
    if (k_ > 0) qr_.Compute(At);
    for (int j = 0; j < k_; ++j)
      if (!(std::abs(qr_.R(j, j)) > 1e-8 * At.col(j).norm())) return;
    ok_ = true;
  }

  bool ok() const { return ok_; }

  // r has one entry per row of A; only the flagged ones are used.
  template <class RVec>
  Vector<N> Solve(const RVec& r) const {
    Vector<N> d = Vector<N>::Zero(n_);
    if (k_ == 0) return d;
    BoundedVector<MaxM> rw(k_);
    for (int j = 0; j < k_; ++j) rw[j] = r[rows_[j]];
    const BoundedVector<MaxM> y = qr_.SolveRt(rw, k_);
    for (int j = 0; j < k_; ++j) d[j] = y[j];  // (head(k) = y trips -Warray-bounds at N = 1)
    qr_.ApplyQ(&d);
    return d;
  }

 private:
  HouseholderQr<N, MaxM> qr_;
  IndexList<MaxM> rows_;
  int n_ = 0;
  int k_ = 0;
  bool ok_ = false;
};

}  // namespace internal

/// Strictly convex QP: x = argmin 0.5 x^T H x + c^T x s.t. A x >= b (H positive definite),
/// reduced to an LDP with the Cholesky factor of H.
template <class HMat, class CVec, class AMat, class BVec, class XVec, class Mask>
QpInfo SolveConvexQp(const HMat& H, const CVec& c, const AMat& A, const BVec& b, XVec* x,
                     Mask* active, BoundedVector<AMat::MaxRowsAtCompileTime>* lambda = nullptr) {
  constexpr int N = HMat::RowsAtCompileTime;
  constexpr int MaxN = HMat::MaxRowsAtCompileTime;
  internal::Cholesky<N, MaxN> llt;
  if (!H.allFinite() || !llt.Compute(H)) {
    QpInfo info;
    info.status = QpStatus::kNumericalFailure;
    return info;
  }
  // With H = L L^T and u = L^T x + L^-1 c:  0.5 x^T H x + c^T x = 0.5 |u|^2 - const.
  const Vector<N> Linv_c = llt.SolveL(Vector<N>(c));
  using GtMat = MatrixMax<N, Dynamic, MaxN, AMat::MaxRowsAtCompileTime>;
  const GtMat Gt = llt.SolveL(GtMat(A.transpose()));  // G = A L^-T
  const BoundedVector<AMat::MaxRowsAtCompileTime> bb = b + Gt.transpose().lazyProduct(Linv_c);
  Vector<N> u;
  QpInfo info = SolveLeastDistance(Gt.transpose(), bb, &u, active, lambda);
  if (info.status == QpStatus::kInfeasible || info.status == QpStatus::kNumericalFailure) {
    x->setZero(H.rows());
    return info;
  }
  // The LDP dual recovers u = -r / r_p from an NNLS residual whose last entry r_p shrinks like
  // 1 / |bb|^2: with a large gradient u is then only accurate to ~1e-10 relative. On the
  // active rows W it found, u is the min-norm solution of G_W u = bb_W; solve that directly.
  const internal::MinNormOnRows<N, AMat::MaxRowsAtCompileTime> on_active(Gt.transpose(),
                                                                         *active);
  if (on_active.ok()) u = on_active.Solve(bb);
  *x = llt.SolveLt(Vector<N>(u - Linv_c));
  // x = L^-T (u - L^-1 c) cancels |u| ~ |c| down to |x|: put x back exactly on the active rows
  // (a model change of |lambda| eps |c| could otherwise exceed a tiny model decrease). With
  // A = G L^T, dx = L^-T du and G_W du = r_W give A_W dx = r_W: the same factorization serves.
  if (on_active.ok()) {
    const BoundedVector<AMat::MaxRowsAtCompileTime> r = A.lazyProduct(*x) - b;
    const Vector<N> dx = llt.SolveLt(on_active.Solve(r));
    if (dx.norm() <= 1e-8 * (1.0 + x->norm())) *x -= dx;
  }
  return info;
}

}  // namespace cmc
