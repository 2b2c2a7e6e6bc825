// cmc/nnls.hpp: non-negative least squares, u = argmin |E u - f| s.t. u >= 0, the kernel every
// other QP of cmc reduces to (cone_projection.hpp, least_distance.hpp, qp.hpp). Sizes may be
// fixed, bounded or Dynamic; with fixed or bounded sizes nothing touches the heap.
//
//   cmc::Vector<2> u;
//   cmc::FlagList<2> passive;                      // warm start in, positive set out
//   cmc::QpInfo info = cmc::Nnls(E, f, &u, &passive);
//
// Method (Lawson & Hanson, "Solving Least Squares Problems", 1974, ch. 23): an active-set method
// whose objective strictly decreases at each outer step (so no active set repeats), on the
// normal equations while the passive columns are well apart and by Householder/Givens updates
// of a QR otherwise (no step refactors from scratch). What round-off needs on top of the book:
//  - the entry test is relative: column j enters when w_j = E_j^T (f - E u) exceeds `tolerance`
//    times a bound on the round-off of w_j itself (NnlsQr::Gradient, NnlsGram::Gradient), so the
//    answer does not depend on the scale of E, f or of any one column;
//  - the entry that blocks a step is set to exactly 0 and leaves (round-off would leave it at
//    ~1e-17 and stall the inner loop);
//  - a column that cannot enter (dependent on the passive ones, or whose least-squares value is
//    not positive) is skipped until the next successful entry, as in the book's w_j = 0;
//  - every loop has a bound: the inner loop drops a column per pass, the outer loop counts
//    entries against the cap, skips are at most one per column between entries.
// A warm start (any subset) only changes the path: its non-positive entries are dropped first,
// and the loop then proceeds from a feasible point exactly as from a cold start.
#pragma once

#include <algorithm>
#include <cmath>
#include <limits>

#include <Eigen/Core>

#include "cmc/internal/small_dense.hpp"
#include "cmc/qp_status.hpp"
#include "cmc/types.hpp"

namespace cmc {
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
    f_norm_ = internal::Norm(f);
    order_.resize(A_.cols());
    col_norm_.resize(A_.cols());
    for (int j = 0; j < A_.cols(); ++j) col_norm_[j] = internal::ColNorm(A_, j);
  }

  int size() const { return k_; }
  int column(int p) const { return order_[p]; }
  double column_norm(int j) const { return col_norm_[j]; }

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

  /// w = E^T (f - E u) at the least-squares solution u on the passive set, from the factored
  /// form (Lawson & Hanson's way): w_j = (Q^T E_j)_{k:} . (Q^T f)_{k:}. Both factors are
  /// accurate to eps |E_j| and eps |f|, so *err_j = |E_j| |r| + |f| |(Q^T E_j)_{k:}| bounds its
  /// round-off; that is what lets a column nearly parallel to a passive one (angle 1e-8, where
  /// E^T (f - E u) would be noise of size eps |E_j| |f|) enter when it should.
  template <class EMat, class FVec, class UVec, class WVec>
  void Gradient(const EMat&, const FVec&, const UVec&, WVec* w, WVec* err) const {
    const int rows = static_cast<int>(A_.rows());
    double rr = 0.0;
    for (int i = k_; i < rows; ++i) rr += b_[i] * b_[i];
    const double r_norm = std::sqrt(rr);
    for (int j = 0; j < A_.cols(); ++j) {
      double s = 0.0, aa = 0.0;
      for (int i = k_; i < rows; ++i) {
        s += A_(i, j) * b_[i];
        aa += A_(i, j) * A_(i, j);
      }
      (*w)[j] = s;
      (*err)[j] = col_norm_[j] * r_norm + f_norm_ * std::sqrt(aa);
    }
  }

  /// z = argmin |E_P z_P - f| on the passive columns, zero elsewhere.
  template <class ZVec>
  void Solve(ZVec* z) const {
    internal::SetZero(z, A_.cols());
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
  double f_norm_ = 0.0;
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
    q_ = internal::Mul(E.transpose(), f);
    col_norm_.resize(m);
    for (int j = 0; j < m; ++j) col_norm_[j] = std::sqrt(G_(j, j));
    f_norm_ = internal::Norm(f);
    L_.resize(m, m);
    order_.resize(m);
    k_ = 0;
  }

  int size() const { return k_; }
  int column(int p) const { return order_[p]; }
  double column_norm(int j) const { return col_norm_[j]; }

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

  /// w = E^T f - E^T E u (the Gram entries are exact dot products up to rounding); *err_j =
  /// |E_j| (|f| + sum_k |E_k| u_k) bounds its round-off.
  template <class EMat, class FVec, class UVec, class WVec>
  void Gradient(const EMat&, const FVec&, const UVec& u, WVec* w, WVec* err) const {
    w->noalias() = q_ - internal::Mul(G_, u);
    *err = (f_norm_ + internal::Dot(col_norm_, u)) * col_norm_;
  }

  template <class ZVec>
  void Solve(ZVec* z) const {
    internal::SetZero(z, G_.cols());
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
  BoundedVector<MaxC> col_norm_;
  IndexList<MaxC> order_;
  double f_norm_ = 0.0;
  int k_ = 0;
};

// Lawson-Hanson's active-set loop over either factorization. Returns false (leaving *u and
// *passive undefined) only when the Gram factor gives up. On return *u is the least-squares
// solution on *passive, positive there and zero elsewhere.
template <class Factor, class EMat, class FVec, class UVec, class Mask>
bool NnlsActiveSet(Factor& fac, const EMat& E, const FVec& f, double tol, int max_iterations,
                   UVec* u, Mask* passive, QpInfo* info) {
  constexpr int MaxC = EMat::MaxColsAtCompileTime;
  using Vec = BoundedVector<MaxC>;
  const int m = static_cast<int>(E.cols());
  Mask skipped;  // cannot enter until the next successful entry
  internal::SetConstant(&skipped, m, false);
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
  const auto solve = [&]() {
    fac.Solve(&z);
    if (internal::AllFinite(z)) return true;
    info->status = QpStatus::kNumericalFailure;
    return false;
  };

  // Warm start: the given set minus its dependent columns, then minus the entries whose
  // least-squares value is not positive until all are (each pass drops one or more). What is
  // left is a feasible point that is optimal on its own support, where the book's loop starts.
  for (int j = 0; j < m; ++j) {
    if (!(*passive)[j]) continue;
    const AddResult a = fac.Add(j);
    if (a == AddResult::kIllConditioned) return false;
    if (a == AddResult::kDependent) (*passive)[j] = false;
  }
  for (bool dropped = true; dropped;) {
    if (!solve()) return true;
    dropped = false;
    for (int j = 0; j < m; ++j) {
      if ((*passive)[j] && !(z[j] > 0.0)) {
        drop(j);
        dropped = true;
      }
    }
    if (!consistent) return false;
  }
  for (int j = 0; j < m; ++j) (*u)[j] = (*passive)[j] ? z[j] : 0.0;

  Vec w(m), err(m);
  for (;;) {
    fac.Gradient(E, f, *u, &w, &err);
    // The steepest column by angle (w_j / |E_j|), so that column scaling changes nothing.
    int t = -1;
    double best = 0.0;
    for (int j = 0; j < m; ++j) {
      if ((*passive)[j] || skipped[j]) continue;
      const double norm = fac.column_norm(j);
      if (w[j] > tol * err[j] && w[j] > best * norm) {
        best = w[j] / norm;
        t = j;
      }
    }
    if (t < 0) return true;  // dual feasible to round-off: KKT holds
    if (info->iterations >= max_iterations) {
      info->status = QpStatus::kMaxIterations;
      return true;
    }
    // A column dependent on the passive ones, or whose value on the enlarged set is not
    // positive, only looked improving through round-off: skip it until the set changes.
    const AddResult a = fac.Add(t);
    if (a == AddResult::kIllConditioned) return false;
    if (a == AddResult::kDependent) {
      skipped[t] = true;
      continue;
    }
    if (!solve()) return true;
    if (!(z[t] > 0.0)) {
      drop(t);
      if (!consistent) return false;
      skipped[t] = true;
      continue;
    }
    ++info->iterations;
    internal::Fill(skipped, false);
    (*passive)[t] = true;
    // Move from u toward z until the first passive entry reaches zero; that entry (and any other
    // at zero) leaves. Each pass removes one column, so at most size() passes.
    for (;;) {
      double alpha = 1.0;
      int blocking = -1;
      for (int j = 0; j < m; ++j) {
        if (!(*passive)[j] || z[j] > 0.0) continue;
        const double uj = (*u)[j];
        const double step = uj > 0.0 ? uj / (uj - z[j]) : 0.0;
        if (blocking < 0 || step < alpha) {
          alpha = std::min(step, 1.0);
          blocking = j;
        }
      }
      if (blocking < 0) {
        *u = z;
        break;
      }
      *u += alpha * (z - *u);
      (*u)[blocking] = 0.0;  // exactly: round-off would leave it at ~1e-17
      for (int j = 0; j < m; ++j) {
        if ((*passive)[j] && !((*u)[j] > 0.0)) {
          drop(j);
          (*u)[j] = 0.0;
        }
      }
      if (!consistent) return false;
      if (!solve()) return true;
    }
  }
}

// The entry tolerance of the QPs' dual NNLS (relative, see Nnls): a few round-offs, so that what
// is left for their certificate is cancellation, not an early stop.
inline constexpr double kDualTolerance = 64 * std::numeric_limits<double>::epsilon();

// 1 / |row|, or 0 for a zero row (or one whose reciprocal norm is not representable): the
// QPs normalize their rows with it. The plain norm squares the entries; outside 1e+-150 it would
// under- or overflow.
// The rare path scales by the largest entry by hand: Eigen's stableNorm would instantiate its
// blocked kernel (a 4096-entry buffer type) per row type, ~3% of a small program's compile time.
template <class Row>
double InverseRowNorm(const Row& row) {
  const double norm = internal::Norm(row);
  if (norm > 1e-150 && norm < 1e150) return 1.0 / norm;
  double big = 0.0;
  for (Eigen::Index i = 0; i < row.size(); ++i) big = std::max(big, std::abs(row.coeff(i)));
  if (!(big > 0.0) || !std::isfinite(big)) return 0.0;
  double sum = 0.0;
  for (Eigen::Index i = 0; i < row.size(); ++i) {
    const double t = row.coeff(i) / big;
    sum += t * t;
  }
  const double inv = 1.0 / (big * std::sqrt(sum));
  return std::isfinite(inv) ? inv : 0.0;
}

}  // namespace internal

namespace internal {

// Nnls, optionally on the QR path alone (whose gradient resolves nearly parallel columns that
// the normal equations cannot: see NnlsQr::Gradient).
template <class EMat, class FVec, class UVec, class Mask>
QpInfo NnlsSolve(const EMat& E, const FVec& f, UVec* u, Mask* passive, int max_iterations,
                 double tolerance, bool normal_equations) {
  constexpr int R = EMat::RowsAtCompileTime;
  constexpr int MaxC = EMat::MaxColsAtCompileTime;
  static_assert(R == EMat::MaxRowsAtCompileTime,
                "cmc: internal: NNLS expects a fixed or unbounded row count");
  QpInfo info;
  const int m = static_cast<int>(E.cols());
  if (max_iterations < 0) max_iterations = 3 * m + 10;
  internal::SetZero(u, m);
  if (passive->size() != m) internal::SetConstant(passive, m, false);
  if (m == 0) return info;
  if (!internal::AllFinite(E) || !internal::AllFinite(f)) {
    info.status = QpStatus::kNumericalFailure;
    internal::SetConstant(passive, m, false);
    return info;
  }
  const double roundoff =
      4.0 * std::numeric_limits<double>::epsilon() * std::sqrt(static_cast<double>(E.rows() + 1));
  const double tol = std::max(tolerance, roundoff);
  // One column (one active constraint: the most common corner) in closed form, with the same
  // test, result and iteration count as the loop below.
  if (m == 1) {
    const double ef = internal::ColDot(E, 0, f);  // w at u = 0
    const double ee = internal::ColSquaredNorm(E, 0);
    const bool warm = (*passive)[0];
    (*passive)[0] = ee > 0.0 && (warm ? ef > 0.0 : ef > tol * std::sqrt(ee) * internal::Norm(f));
    if ((*passive)[0]) {
      (*u)[0] = ef / ee;
      info.iterations = warm ? 0 : 1;
    }
    return info;
  }
  // At most one column at compile time: the case above is all there is, and the loops below
  // are not instantiated (a problem with one inequality compiles no NNLS iteration).
  if constexpr (MaxC != 1) {
    // The Gram path pays m^2 rows once; worth it while m is at most the row count.
    if (normal_equations && m <= E.rows()) {
      const Mask warm = *passive;
      NnlsGram<MaxC> gram;
      if (NnlsActiveSet(gram, E, f, tol, max_iterations, u, passive, &info)) return info;
      *passive = warm;
      internal::SetZero(u, m);
      info = QpInfo{};
    }
    NnlsQr<R, MaxC> qr;
    NnlsActiveSet(qr, E, f, tol, max_iterations, u, passive, &info);
  }
  return info;
}

}  // namespace internal

/// Non-negative least squares: u = argmin |E u - f| s.t. u >= 0 (Lawson-Hanson).
/// `passive` (size cols(E)) is the warm start on entry (true = expected positive) and the final
/// positive set on exit; a wrong warm start costs iterations, never accuracy. A column enters
/// while w_j = E_j^T (f - E u) > tolerance times a bound on the round-off of w_j (about |E_j|
/// times the sizes of f and E u): relative, so scaling E, f or a column changes nothing
/// (tolerances below a few round-offs are raised to that). Runs on the normal equations while
/// the passive columns are well apart (the common case: few, distinct constraints) and by
/// Householder QR updates otherwise. `max_iterations` (default 3 cols + 10) caps the columns
/// entered; kMaxIterations then returns the last iterate.
template <class EMat, class FVec, class UVec, class Mask>
QpInfo Nnls(const EMat& E, const FVec& f, UVec* u, Mask* passive, int max_iterations = -1,
            double tolerance = 1e-12) {
  return internal::NnlsSolve(E, f, u, passive, max_iterations, tolerance, true);
}

}  // namespace cmc
