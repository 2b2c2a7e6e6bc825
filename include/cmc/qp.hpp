// cmc/qp.hpp: the small dense quadratic programs cmc solves exactly: non-negative least squares
// (NNLS), projection onto a polyhedral cone (eq. 10 of the paper), least-distance programming
// (LDP) and strictly convex inequality QPs. All sizes may be fixed, bounded or Dynamic.
//
//   // theta* = argmin |theta - d|^2  s.t.  K theta >= 0      (K: rows = active constraints)
//   cmc::QpInfo info = cmc::ProjectOntoCone(K, d, &theta);
//
// Method (Lawson & Hanson, "Solving Least Squares Problems", 1974, ch. 23): every problem is
// reduced to an NNLS min |E u - f|, u >= 0, solved by an active-set method whose objective
// strictly decreases at each outer step (so no active set repeats), on the normal equations
// while the passive columns are well apart and by Householder/Givens updates of a QR otherwise
// (no step refactors from scratch). Guards on top of the book:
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

// What Add reports: the column entered, it is dependent on the passive ones (it can never
// enter), or the factorization cannot tell accurately (NnlsGram only: solve again by QR).
enum class AddResult { kAdded, kDependent, kIllConditioned };

// Q^T [E f] for the NNLS, kept triangular on the passive columns while they enter and leave
// (Lawson & Hanson ch. 23-24): a column enters with one Householder reflection and leaves with
// Givens rotations, O(rows * cols) each, instead of a fresh QR of the passive columns (O(rows *
// k^2)) at every step. Every transformation is applied to all columns, so A_ = Q^T E holds for
// the passive and the other columns alike.
template <int R, int MaxC>
class NnlsQr {
 public:
  template <class EMat, class FVec>
  void Reset(const EMat& E, const FVec& f) {
    A_ = E;
    b_ = f;
    k_ = 0;
    order_.resize(A_.cols());
    col_norm_.resize(A_.cols());
    for (int j = 0; j < A_.cols(); ++j) col_norm_[j] = A_.col(j).norm();
  }

  int size() const { return k_; }
  int column(int p) const { return order_[p]; }

  /// Makes column j the next passive one, unless its part orthogonal to the passive columns is
  /// negligible against |E_j| or every row is taken.
  AddResult Add(int j) {
    const int rows = static_cast<int>(A_.rows());
    const int k = k_;
    if (k >= rows) return AddResult::kDependent;
    // Plain loops: GCC 12 warns (-Warray-bounds) on Eigen's tail() of small fixed vectors.
    double sq = 0.0;
    for (int i = k; i < rows; ++i) sq += A_(i, j) * A_(i, j);
    const double norm = std::sqrt(sq);
    if (!(norm > 1e-13 * col_norm_[j])) return AddResult::kDependent;
    const double x0 = A_(k, j);
    const double alpha = x0 > 0.0 ? -norm : norm;
    // H = I - beta v v^T with v = x - alpha e_k maps x = A(k:, j) to alpha e_k.
    Vector<R> v(rows);
    for (int i = k; i < rows; ++i) v[i] = A_(i, j);
    v[k] -= alpha;
    const double beta = 1.0 / (alpha * (alpha - x0));  // = 2 / |v|^2 over rows >= k
    for (int c = 0; c < A_.cols(); ++c) {
      if (c == j) continue;
      double s = 0.0;
      for (int i = k; i < rows; ++i) s += v[i] * A_(i, c);
      s *= beta;
      for (int i = k; i < rows; ++i) A_(i, c) -= s * v[i];
    }
    double s = 0.0;
    for (int i = k; i < rows; ++i) s += v[i] * b_[i];
    s *= beta;
    for (int i = k; i < rows; ++i) b_[i] -= s * v[i];
    for (int i = k + 1; i < rows; ++i) A_(i, j) = 0.0;
    A_(k, j) = alpha;
    order_[k_++] = j;
    return AddResult::kAdded;
  }

  /// Removes the passive column at position p; the ones after it move up one place and Givens
  /// rotations restore the triangle.
  bool Remove(int p) {
    for (int q = p; q + 1 < k_; ++q) {
      order_[q] = order_[q + 1];
      const int c = order_[q];
      const double a = A_(q, c), b = A_(q + 1, c);
      const double r = std::hypot(a, b);
      if (r == 0.0) continue;
      const double cs = a / r, sn = b / r;
      for (int col = 0; col < A_.cols(); ++col) {
        const double x = A_(q, col), y = A_(q + 1, col);
        A_(q, col) = cs * x + sn * y;
        A_(q + 1, col) = -sn * x + cs * y;
      }
      A_(q + 1, c) = 0.0;
      const double x = b_[q], y = b_[q + 1];
      b_[q] = cs * x + sn * y;
      b_[q + 1] = -sn * x + cs * y;
    }
    --k_;
    return true;
  }

  /// w = E^T (f - E u), from E itself so that the stopping test never inherits the
  /// factorization's round-off.
  template <class EMat, class FVec, class UVec, class WVec>
  static void Gradient(const EMat& E, const FVec& f, const UVec& u, WVec* w) {
    Vector<R> residual = f;
    residual.noalias() -= E.lazyProduct(u);
    w->noalias() = E.transpose().lazyProduct(residual);
  }

  /// z = argmin |E_P z_P - f| on the passive columns, zero elsewhere.
  template <class ZVec>
  void Solve(ZVec* z) const {
    z->setZero(A_.cols());
    for (int i = k_ - 1; i >= 0; --i) {
      double s = b_[i];
      for (int q = i + 1; q < k_; ++q) s -= A_(i, order_[q]) * (*z)[order_[q]];
      (*z)[order_[i]] = s / A_(i, order_[i]);
    }
  }

 private:
  MatrixMax<R, Dynamic, R, MaxC> A_;
  Vector<R> b_;
  IndexList<MaxC> order_;
  BoundedVector<MaxC> col_norm_;
  int k_ = 0;
};

// The same NNLS on the normal equations (E^T E) z_P = E^T f ("fast NNLS", Bro & de Jong,
// J. Chemometrics 11, 1997): after one m x m Gram product every step costs O(k^2) instead of
// O(rows * m). It squares the condition number, so a column whose part orthogonal to the
// passive ones is below kMinSine * |E_j| is not decided here: Add says kIllConditioned and
// Nnls starts over with NnlsQr. Above it the multipliers lose at most ~1e-10 relative.
template <int MaxC>
class NnlsGram {
 public:
  static constexpr double kMinSine = 1e-3;

  template <class EMat, class FVec>
  void Reset(const EMat& E, const FVec& f) {
    const int m = static_cast<int>(E.cols());
    G_.resize(m, m);
    for (int i = 0; i < m; ++i)
      for (int j = 0; j <= i; ++j) G_(i, j) = G_(j, i) = E.col(i).dot(E.col(j));
    q_ = E.transpose().lazyProduct(f);
    L_.resize(m, m);
    order_.resize(m);
    k_ = 0;
  }

  int size() const { return k_; }
  int column(int p) const { return order_[p]; }

  /// Appends column j: one new row of the Cholesky factor of G_PP.
  AddResult Add(int j) {
    const int k = k_;
    double d = G_(j, j);
    for (int i = 0; i < k; ++i) {
      double s = G_(order_[i], j);
      for (int c = 0; c < i; ++c) s -= L_(i, c) * L_(k, c);
      L_(k, i) = s / L_(i, i);
      d -= L_(k, i) * L_(k, i);
    }
    if (!(d > kMinSine * kMinSine * G_(j, j))) return AddResult::kIllConditioned;
    L_(k, k) = std::sqrt(d);
    order_[k_++] = j;
    return AddResult::kAdded;
  }

  /// Removes position p and refactors the rows after it (k^3 at most; k is small here). In
  /// exact arithmetic the re-added pivots only grow; false if round-off says otherwise.
  bool Remove(int p) {
    const int k = k_;
    for (int q = p; q + 1 < k; ++q) order_[q] = order_[q + 1];
    k_ = p;
    for (int q = p; q + 1 < k; ++q)
      if (Add(order_[q]) != AddResult::kAdded) return false;
    return true;
  }

  /// w = E^T f - E^T E u (the Gram entries are exact dot products up to rounding).
  template <class EMat, class FVec, class UVec, class WVec>
  void Gradient(const EMat&, const FVec&, const UVec& u, WVec* w) const {
    w->noalias() = q_ - G_.lazyProduct(u);
  }

  template <class ZVec>
  void Solve(ZVec* z) const {
    z->setZero(G_.cols());
    BoundedVector<MaxC> y(k_);
    for (int i = 0; i < k_; ++i) {
      double s = q_[order_[i]];
      for (int c = 0; c < i; ++c) s -= L_(i, c) * y[c];
      y[i] = s / L_(i, i);
    }
    for (int i = k_ - 1; i >= 0; --i) {
      double s = y[i];
      for (int c = i + 1; c < k_; ++c) s -= L_(c, i) * (*z)[order_[c]];
      (*z)[order_[i]] = s / L_(i, i);
    }
  }

 private:
  MatrixMax<Dynamic, Dynamic, MaxC, MaxC> G_, L_;
  BoundedVector<MaxC> q_;
  IndexList<MaxC> order_;
  int k_ = 0;
};

// Lawson-Hanson's active-set loop over either factorization. Returns false (leaving *u and
// *passive undefined) only when the Gram factor gives up.
template <class Factor, class EMat, class FVec, class UVec, class Mask>
bool NnlsActiveSet(Factor& fac, const EMat& E, const FVec& f, double wtol, int max_iterations,
                   UVec* u, Mask* passive, QpInfo* info) {
  constexpr int MaxC = EMat::MaxColsAtCompileTime;
  using Vec = BoundedVector<MaxC>;
  const int m = static_cast<int>(E.cols());
  Mask banned;
  banned.setConstant(m, false);
  Vec z(m);
  fac.Reset(E, f);
  bool consistent = true;  // false once a Gram refactorization fails: start over by QR
  const auto drop = [&](int j) {
    for (int p = 0; p < fac.size(); ++p) {
      if (fac.column(p) == j) {
        consistent = fac.Remove(p) && consistent;
        break;
      }
    }
    (*passive)[j] = false;
  };

  // Warm start: keep the largest subset of the given passive set whose solution is positive.
  for (int j = 0; j < m; ++j) {
    if (!(*passive)[j]) continue;
    const AddResult a = fac.Add(j);
    if (a == AddResult::kIllConditioned) return false;
    if (a == AddResult::kDependent) (*passive)[j] = false;
  }
  // Each pass drops at least one column or ends with z solved on the final passive set.
  for (bool dropped = true; dropped;) {
    fac.Solve(&z);
    dropped = false;
    for (int j = 0; j < m; ++j) {
      if ((*passive)[j] && !(z[j] > 0.0)) {
        drop(j);
        dropped = true;
      }
    }
    if (!consistent) return false;
  }
  for (int j = 0; j < m; ++j) (*u)[j] = (*passive)[j] ? std::max(z[j], 0.0) : 0.0;

  Vec w(m);
  for (;;) {
    fac.Gradient(E, f, *u, &w);
    int t = -1;
    double best = wtol;
    for (int j = 0; j < m; ++j) {
      if (!(*passive)[j] && !banned[j] && w[j] > best) {
        best = w[j];
        t = j;
      }
    }
    if (t < 0) return true;  // dual feasible: KKT holds
    if (info->iterations >= max_iterations) {
      info->status = QpStatus::kMaxIterations;
      return true;
    }
    ++info->iterations;
    // A column dependent on the passive ones cannot enter: w_t > 0 came from round-off.
    const AddResult a = fac.Add(t);
    if (a == AddResult::kIllConditioned) return false;
    if (a == AddResult::kDependent) {
      banned[t] = true;
      continue;
    }
    (*passive)[t] = true;
    for (int inner = 0;; ++inner) {
      fac.Solve(&z);
      if (!z.allFinite()) {
        info->status = QpStatus::kNumericalFailure;
        return true;
      }
      double alpha = 1.0;
      int blocking = -1;
      for (int j = 0; j < m; ++j) {
        if ((*passive)[j] && z[j] <= 0.0) {
          const double step = (*u)[j] / ((*u)[j] - z[j]);
          if (step < alpha) {
            alpha = step;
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
        drop(t);
        if (!consistent) return false;
        banned[t] = true;
        break;
      }
      *u += alpha * (z - *u);
      for (int j = 0; j < m; ++j) {
        if ((*passive)[j] && (*u)[j] <= 1e-300) {
          drop(j);
          (*u)[j] = 0.0;
        }
      }
      if (!consistent) return false;
      if (inner > m + 1) {
        info->status = QpStatus::kNumericalFailure;
        return true;
      }
    }
  }
}

}  // namespace internal

/// Non-negative least squares: u = argmin |E u - f| s.t. u >= 0 (Lawson-Hanson).
/// `passive` (size cols(E)) is the warm start on entry (true = expected positive) and the final
/// positive set on exit. `tolerance` is relative to |E| |f|. Runs on the normal equations while
/// the passive columns are well apart (the common case: few, distinct constraints) and by
/// Householder QR updates otherwise; both give the same active set and KKT accuracy.
template <class EMat, class FVec, class UVec, class Mask>
QpInfo Nnls(const EMat& E, const FVec& f, UVec* u, Mask* passive, int max_iterations = -1,
            double tolerance = 1e-12) {
  constexpr int R = EMat::RowsAtCompileTime;
  constexpr int MaxC = EMat::MaxColsAtCompileTime;
  static_assert(R == EMat::MaxRowsAtCompileTime,
                "cmc: internal: NNLS expects a fixed or unbounded row count");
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
  // One column (one active constraint: the most common corner) in closed form, with the same
  // threshold, result and iteration count as the loop below.
  if (m == 1) {
    const double ef = E.col(0).dot(f);  // w at u = 0
    const double ee = E.col(0).squaredNorm();
    const bool warm = (*passive)[0];
    (*passive)[0] = ee > 0.0 && (warm ? ef > 0.0 : ef > wtol);
    if ((*passive)[0]) {
      (*u)[0] = ef / ee;
      info.iterations = warm ? 0 : 1;
    }
    return info;
  }
  // The Gram path pays m^2 rows once; worth it while m is at most the row count.
  if (m <= E.rows()) {
    const Mask warm = *passive;
    internal::NnlsGram<MaxC> gram;
    if (internal::NnlsActiveSet(gram, E, f, wtol, max_iterations, u, passive, &info)) return info;
    *passive = warm;
    u->setZero(m);
    info = QpInfo{};
  }
  internal::NnlsQr<R, MaxC> qr;
  internal::NnlsActiveSet(qr, E, f, wtol, max_iterations, u, passive, &info);
  return info;
}

/// theta = argmin |theta - d|^2 s.t. K theta >= 0 (the projection of d onto the cone {K theta >=
/// 0}). Solved through its dual, an NNLS in the multipliers mu >= 0 with theta = d + K^T mu.
/// `active` (size rows(K)) is the warm start on entry and, on exit, the constraints with positive
/// multipliers. `multipliers` (optional) receives mu.
template <class KMat, class DVec, class TVec, class Mask, class MuVec = BoundedVector<Dynamic>>
QpInfo ProjectOntoCone(const KMat& K, const DVec& d, TVec* theta, Mask* active,
                       MuVec* multipliers = nullptr) {
  constexpr int MaxRows = KMat::MaxRowsAtCompileTime;
  const int m = static_cast<int>(K.rows());
  BoundedVector<MaxRows> mu;
  const Vector<DVec::RowsAtCompileTime> f = -d;
  // Unit-norm rows (the same cone) so that the NNLS tolerance treats every constraint alike.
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
