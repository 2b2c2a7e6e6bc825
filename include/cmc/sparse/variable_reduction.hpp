// cmc/sparse/variable_reduction.hpp: the basic/non-basic split of a sparse equality Jacobian
// J (m x n, m <= n), by a sparse LU with threshold partial pivoting of J^T, and what it gives:
// the null-space matrix Z = P^T [-J_B^-1 J_N; I], solves with the basic block J_B, and a rank
// test. It is the linear algebra under cmc/sparse/component_frame.hpp (the tangent basis of one
// constraint-connected component) and cmc/sparse/component_projection.hpp (its retraction).
//
//   cmc::sparse::VariableReduction red;
//   if (red.Compute(J_h, /*rank=*/1e-10) == cmc::sparse::ReductionStatus::kOk) {
//     Eigen::MatrixXd Z;
//     red.NullSpace(&Z);                    // n x (n - m), J_h Z = 0, Z(nonbasic, :) = I
//     Eigen::VectorXd d;
//     red.SolveBasic(rhs, &d);              // J_h d = rhs with d = 0 on the non-basic columns
//   }
//
// Why an LU of J^T and not a QR (measured at a 24-link planar knot, n = 421, m = 349, see
// docs/sparse.md): a dense Householder QR of J^T with its thin Q costs 8-10 ms, while this
// factorization runs in 0.23-0.35 ms, Z included in 0.3-0.45 ms. Its rows are the
// variables, so partial pivoting picks, for each constraint in turn, a variable to eliminate:
// the pivot rows are the basic variables, the rest are non-basic (the tangent coordinates).
// With P J^T = L U (L = [L1; L2], L1 the basic rows), J_B = U^T L1^T and J_N = U^T L2^T, so
//   J x = 0  <=>  L1^T x_B = -L2^T x_N,
// and Z needs only L: U serves the solves with J_B and the rank test.
//
// Pivoting. Among the entries of the eliminated column within `pivot_threshold` of its largest
// (threshold partial pivoting: |L| <= 1 / pivot_threshold, which bounds the growth and keeps
// J_B well conditioned), the variable that appears in the fewest constraints not yet
// eliminated wins (a Markowitz count on the original pattern): it spreads the least fill into
// later columns. Ties go to the larger entry, then to the lower index. With pivot classes
// (SetPivotClasses: a class per variable, e.g. by how much the costs weigh it), the lowest
// class among those entries is taken first, and the Markowitz rule decides within it.
//
// Refactorization. A matrix with the previous one's pattern is factored on the previous pivot
// sequence: its structure (fill included) is computed once per sequence, and the numeric pass
// is the same left-looking elimination without the pivot search, the heap and the sorts
// (0.10 ms at a 24-link chain knot, where the search took 0.23-0.35 ms on a loaded machine). It keeps a pivot as long as it stays within a tenth of the
// threshold (|L| <= 10 / pivot_threshold); at the first step where one does not, at a failed
// rank test or a non-finite entry, the full factorization runs and chooses anew. So the
// split (and, near a rank deficiency, the rank test's verdict) is a deterministic function of
// J and of the splits this object computed before
// (each component's frames own theirs, so a solve's iterates do not depend on the thread
// count), and a fresh object gives the search's split.
//
// Elimination order. The constraints are eliminated in a fill-reducing order: an approximate
// minimum degree ordering (Eigen's AMDOrdering) of the pattern of J J^T, whose Cholesky factor
// bounds the fill of this LU for every choice of pivots (George and Ng, SIAM J. Sci. Stat.
// Comput. 1987). It is computed once per sparsity pattern and reused while J's pattern stays
// the same (a driver's J keeps the pattern its problem fixed). On the quadruped jump
// (bench/quadruped: 75 components of 520-534 rows) it halved the whole solve
// (`quadruped_jump --solver cmc --threads 2`: 42.3 s -> 22.0 s, at commits 49cdfcb and 61dbb23);
// `l_nonzeros()` and `u_nonzeros()` give the fill.
//
// Rank test (eq. 5 of the paper, as the dense path's QR states it): after eliminating the
// earlier constraints, what is left of constraint k lives on the not-yet-pivoted variables,
// and its norm bounds from above the part of grad h_k orthogonal to the earlier gradients.
// When that norm is at most rank * |grad h_k|, grad h_k is dependent: kRankDeficient. (The
// converse bound holds up to the growth the threshold allows; the frame checks |J Z| too.)
// A rank-deficient result is confirmed in the rows' own order, so that the status and
// dependent_row() are those of "the first constraint whose gradient depends on the earlier
// ones", whatever the elimination order.
//
// Storage is reused across Compute calls: after the first factorization of a given pattern the
// vectors keep their capacity, and a refactorization allocates nothing unless its structure
// outgrows them.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <functional>
#include <vector>

#include <Eigen/Core>
#include <Eigen/OrderingMethods>
#include <Eigen/SparseCore>

namespace cmc::sparse {

enum class ReductionStatus {
  kOk,
  kRankDeficient,  // a constraint gradient depends on the earlier ones (or m > n)
  kNonFinite,      // NaN or Inf in J
};

inline const char* ToString(ReductionStatus s) {
  switch (s) {
    case ReductionStatus::kOk: return "ok";
    case ReductionStatus::kRankDeficient: return "rank-deficient equality Jacobian";
    case ReductionStatus::kNonFinite: return "non-finite equality Jacobian";
  }
  return "unknown";
}

class VariableReduction {
 public:
  using SparseRows = Eigen::SparseMatrix<double, Eigen::RowMajor>;

  /// Factors J^T (J: m x n, rows = constraints). pivot_threshold in (0, 1].
  ReductionStatus Compute(const SparseRows& J, double rank_tol, double pivot_threshold = 0.1) {
    const bool same_pattern = UpdateOrder(J);
    if (same_pattern && replay_ready_ && pivot_threshold == replay_threshold_ &&
        Replay(J, rank_tol, pivot_threshold)) {
      ++refactorizations_;
      return status_;
    }
    replay_ready_ = false;
    natural_steps_ = false;
    ++factorizations_;
    const ReductionStatus s = Factor(J, rank_tol, pivot_threshold, order_);
    if (s == ReductionStatus::kOk) {
      // The structure of this pivot sequence, and the values again on it (the same numbers:
      // see the header), so that the next matrix with J's pattern takes the short path.
      Symbolic(J);
      replay_threshold_ = pivot_threshold;
      replay_ready_ = Replay(J, rank_tol, pivot_threshold);
      if (!replay_ready_) Factor(J, rank_tol, pivot_threshold, order_);  // (rank-test round-off)
      return status_;
    }
    if (s != ReductionStatus::kRankDeficient || m_ > n_ || identity_order_) return s;
    // Confirm in the rows' own order (see the header): that result is the one reported.
    natural_.resize(static_cast<std::size_t>(m_));
    for (int k = 0; k < m_; ++k) natural_[At(k)] = k;
    natural_steps_ = true;
    return Factor(J, rank_tol, pivot_threshold, natural_);
  }

  /// Pivot classes, one per variable (a column of J; empty, the default: all 0). Among the
  /// entries the threshold allows, a variable of a lower class becomes basic before any of a
  /// higher class; within a class the Markowitz rule decides as before. New classes make the
  /// next Compute search for pivots afresh.
  void SetPivotClasses(const std::vector<int>& classes) {
    if (classes == pivot_class_) return;
    pivot_class_ = classes;
    replay_ready_ = false;
  }
  const std::vector<int>& pivot_classes() const { return pivot_class_; }

  ReductionStatus status() const { return status_; }
  bool ok() const { return status_ == ReductionStatus::kOk; }
  /// The constraint found dependent (or non-finite), -1 when ok.
  int dependent_row() const { return dependent_; }
  int rows() const { return m_; }
  int cols() const { return n_; }
  int tangent_size() const { return n_ - m_; }
  /// The k-th pivot (a basic variable) and the constraint it eliminates, order()[k]; the
  /// non-basic variables, increasing.
  const std::vector<int>& basic() const { return pivot_row_; }
  const std::vector<int>& order() const { return natural_steps_ ? natural_ : order_; }
  const std::vector<int>& nonbasic() const { return nonbasic_; }
  /// Entries of L and U (fill included, and, once the structure of the pivot sequence is
  /// computed, its structural zeros), for the record.
  int l_nonzeros() const { return static_cast<int>(l_row_.size()); }
  int u_nonzeros() const { return static_cast<int>(u_step_.size()) + m_; }
  /// Compute calls that refactored on the previous pivot sequence (see the header), and those
  /// that searched for pivots.
  long refactorizations() const { return refactorizations_; }
  long factorizations() const { return factorizations_; }

 private:
  // The factorization with the constraints taken in the order `order` (step k eliminates
  // constraint order[k]).
  ReductionStatus Factor(const SparseRows& J, double rank_tol, double pivot_threshold,
                         const std::vector<int>& order) {
    m_ = static_cast<int>(J.rows());
    n_ = static_cast<int>(J.cols());
    status_ = ReductionStatus::kOk;
    dependent_ = -1;
    l_start_.assign(1, 0);
    l_row_.clear();
    l_val_.clear();
    u_start_.assign(1, 0);
    u_step_.clear();
    u_val_.clear();
    u_diag_.clear();
    pivot_row_.clear();
    step_of_.assign(static_cast<std::size_t>(n_), -1);
    nonbasic_.clear();
    if (m_ > n_) return Fail(ReductionStatus::kRankDeficient, 0);
    const int* outer = J.outerIndexPtr();
    const int* inner = J.innerIndexPtr();
    const double* value = J.valuePtr();
    // (A compressed row-major matrix: rows [outer[i], outer[i + 1]).) Remaining counts: in how
    // many constraints not yet eliminated each variable appears.
    remaining_.assign(static_cast<std::size_t>(n_), 0);
    for (int k = 0; k < m_; ++k) {
      for (int p = outer[k]; p < End(J, k); ++p) {
        if (!std::isfinite(value[p])) return Fail(ReductionStatus::kNonFinite, k);
        ++remaining_[At(inner[p])];
      }
    }
    x_.assign(static_cast<std::size_t>(n_), 0.0);
    mark_.assign(static_cast<std::size_t>(n_), 0);
    for (int k = 0; k < m_; ++k) {
      // x = column k of J^T, then the left-looking update with every earlier L column whose
      // pivot entry is non-zero (in step order, so each pivot entry is final when used).
      pattern_.clear();
      double norm2 = 0.0;
      const int row = order[At(k)];
      for (int p = outer[row]; p < End(J, row); ++p) {
        const int i = inner[p];
        --remaining_[At(i)];
        if (value[p] == 0.0) continue;
        Touch(i);
        x_[At(i)] += value[p];
        norm2 += value[p] * value[p];
      }
      // Only the steps whose pivot row is in x's pattern act, smallest first: a min-heap of
      // those steps, fed as entries appear (an L column only reaches rows pivoted later, so a
      // step pushed while processing j is > j). This replaces a scan over all k earlier steps.
      heap_.clear();
      for (int i : pattern_) {
        if (step_of_[At(i)] >= 0) PushStep(step_of_[At(i)]);
      }
      while (!heap_.empty()) {
        std::pop_heap(heap_.begin(), heap_.end(), std::greater<int>());
        const int j = heap_.back();
        heap_.pop_back();
        const double v = x_[At(pivot_row_[At(j)])];
        if (v == 0.0) continue;
        u_step_.push_back(j);
        u_val_.push_back(v);
        for (int p = l_start_[At(j)]; p < l_start_[At(j) + 1]; ++p) {
          const int i = l_row_[At(p)];
          if (!mark_[At(i)] && step_of_[At(i)] >= 0) PushStep(step_of_[At(i)]);
          Touch(i);
          x_[At(i)] -= l_val_[At(p)] * v;
        }
      }
      u_start_.push_back(static_cast<int>(u_step_.size()));
      // Pivot among the variables not yet basic.
      double largest = 0.0, rest2 = 0.0;
      for (int i : pattern_) {
        if (step_of_[At(i)] >= 0) continue;
        const double a = std::abs(x_[At(i)]);
        largest = std::max(largest, a);
        rest2 += a * a;
      }
      if (!(std::sqrt(rest2) > rank_tol * std::sqrt(norm2)) || !std::isfinite(rest2)) {
        Clear();
        return Fail(std::isfinite(rest2) ? ReductionStatus::kRankDeficient
                                         : ReductionStatus::kNonFinite,
                    row);
      }
      int pivot = -1;
      for (int i : pattern_) {
        if (step_of_[At(i)] >= 0) continue;
        const double a = std::abs(x_[At(i)]);
        if (a < pivot_threshold * largest) continue;
        const int ci = Class(i), cp = pivot < 0 ? 0 : Class(pivot);
        if (pivot < 0 || ci < cp ||
            (ci == cp &&
             (remaining_[At(i)] < remaining_[At(pivot)] ||
              (remaining_[At(i)] == remaining_[At(pivot)] &&
               (a > std::abs(x_[At(pivot)]) || (a == std::abs(x_[At(pivot)]) && i < pivot)))))) {
          pivot = i;
        }
      }
      const double diag = x_[At(pivot)];
      pivot_row_.push_back(pivot);
      step_of_[At(pivot)] = k;
      u_diag_.push_back(diag);
      // L column k: the other not-yet-pivoted entries over the pivot, in increasing row (the
      // pattern's order depends on the update sequence only, but sorting makes the layout, and
      // so every later sum, independent of it).
      // Only the entries that enter L are sorted (the pattern also holds every pivoted row an
      // update reached: sorting all of it was a tenth of a quadruped solve's time).
      l_rows_.clear();
      for (int i : pattern_)
        if (step_of_[At(i)] < 0 && x_[At(i)] != 0.0) l_rows_.push_back(i);
      std::sort(l_rows_.begin(), l_rows_.end());
      for (int i : l_rows_) {
        l_row_.push_back(i);
        l_val_.push_back(x_[At(i)] / diag);
      }
      l_start_.push_back(static_cast<int>(l_row_.size()));
      Clear();
    }
    nonbasic_index_.assign(static_cast<std::size_t>(n_), -1);
    for (int i = 0; i < n_; ++i) {
      if (step_of_[At(i)] < 0) {
        nonbasic_index_[At(i)] = static_cast<int>(nonbasic_.size());
        nonbasic_.push_back(i);
      }
    }
    return status_;
  }

  // The structure of L and U for the pivot sequence of the last Factor, with no entry dropped
  // for being numerically zero: what any matrix of J's pattern fills in on these pivots.
  // Column k of L: the rows of the pattern not pivoted by step k, increasing; column k of U:
  // the earlier steps that reach it, increasing (the order Factor applies them in). It
  // replaces Factor's own lists in l_start_, l_row_, u_start_ and u_step_ (whose values Replay
  // then recomputes).
  void Symbolic(const SparseRows& J) {
    const int* outer = J.outerIndexPtr();
    const int* inner = J.innerIndexPtr();
    sl_start_.assign(1, 0);
    sl_row_.clear();
    su_start_.assign(1, 0);
    su_step_.clear();
    for (int k = 0; k < m_; ++k) {
      const int row = order_[At(k)];
      heap_.clear();
      for (int p = outer[row]; p < End(J, row); ++p) {
        const int i = inner[p];
        if (mark_[At(i)]) continue;
        Touch(i);
        if (step_of_[At(i)] >= 0 && step_of_[At(i)] < k) PushStep(step_of_[At(i)]);
      }
      while (!heap_.empty()) {
        std::pop_heap(heap_.begin(), heap_.end(), std::greater<int>());
        const int j = heap_.back();
        heap_.pop_back();
        su_step_.push_back(j);
        for (int p = sl_start_[At(j)]; p < sl_start_[At(j) + 1]; ++p) {
          const int i = sl_row_[At(p)];
          if (mark_[At(i)]) continue;
          Touch(i);
          if (step_of_[At(i)] >= 0 && step_of_[At(i)] < k) PushStep(step_of_[At(i)]);
        }
      }
      su_start_.push_back(static_cast<int>(su_step_.size()));
      l_rows_.clear();
      for (int i : pattern_)
        if (step_of_[At(i)] < 0 || step_of_[At(i)] > k) l_rows_.push_back(i);
      std::sort(l_rows_.begin(), l_rows_.end());
      sl_row_.insert(sl_row_.end(), l_rows_.begin(), l_rows_.end());
      sl_start_.push_back(static_cast<int>(sl_row_.size()));
      for (int i : pattern_) mark_[At(i)] = 0;
      pattern_.clear();
    }
    l_start_.swap(sl_start_);
    l_row_.swap(sl_row_);
    u_start_.swap(su_start_);
    u_step_.swap(su_step_);
  }

  // The numeric factorization on the recorded pivots and structure: Factor's arithmetic in
  // Factor's order, without its searches (no heap, no pattern bookkeeping, no pivot search, no
  // sort). It gives up (false; the factors are then undefined until Factor runs) at a step
  // where the recorded pivot is no longer within the threshold of its column's largest entry,
  // at a failed rank test and at a non-finite entry, so that its factors obey Factor's bounds
  // and every failure is reported by Factor.
  bool Replay(const SparseRows& J, double rank_tol, double pivot_threshold) {
    if (static_cast<int>(J.rows()) != m_ || static_cast<int>(J.cols()) != n_) return false;
    l_val_.resize(l_row_.size());
    u_val_.resize(u_step_.size());
    const int* outer = J.outerIndexPtr();
    const int* inner = J.innerIndexPtr();
    const double* value = J.valuePtr();
    for (int k = 0; k < m_; ++k) {
      const int row = order_[At(k)];
      const int pivot = pivot_row_[At(k)];
      double norm2 = 0.0;
      bool finite = true;
      for (int p = outer[row]; p < End(J, row); ++p) {
        finite = finite && std::isfinite(value[p]);
        x_[At(inner[p])] += value[p];
        norm2 += value[p] * value[p];
      }
      for (int q = u_start_[At(k)]; q < u_start_[At(k) + 1]; ++q) {
        const int j = u_step_[At(q)];
        const double v = x_[At(pivot_row_[At(j)])];
        u_val_[At(q)] = v;
        if (v == 0.0) continue;
        for (int p = l_start_[At(j)]; p < l_start_[At(j) + 1]; ++p)
          x_[At(l_row_[At(p)])] -= l_val_[At(p)] * v;
      }
      const int l0 = l_start_[At(k)], l1 = l_start_[At(k) + 1];
      double largest = std::abs(x_[At(pivot)]), rest2 = largest * largest;
      for (int p = l0; p < l1; ++p) {
        const double a = std::abs(x_[At(l_row_[At(p)])]);
        largest = std::max(largest, a);
        rest2 += a * a;
      }
      // Factor's rank test, and the recorded pivot within kKeepPivot times the threshold of
      // the largest candidate (|L| <= 1 / (kKeepPivot pivot_threshold)).
      const bool keep = finite && std::isfinite(rest2) &&
                        std::sqrt(rest2) > rank_tol * std::sqrt(norm2) &&
                        std::abs(x_[At(pivot)]) >= kKeepPivot * pivot_threshold * largest;
      if (!keep) {
        ClearStep(k);
        return false;
      }
      const double diag = x_[At(pivot)];
      u_diag_[At(k)] = diag;
      for (int p = l0; p < l1; ++p) l_val_[At(p)] = x_[At(l_row_[At(p)])] / diag;
      ClearStep(k);
    }
    status_ = ReductionStatus::kOk;
    dependent_ = -1;
    natural_steps_ = false;
    return true;
  }
  // x = 0 over step k's structure: its pivot, its L rows and the pivots of its U steps.
  void ClearStep(int k) {
    x_[At(pivot_row_[At(k)])] = 0.0;
    for (int p = l_start_[At(k)]; p < l_start_[At(k) + 1]; ++p) x_[At(l_row_[At(p)])] = 0.0;
    for (int q = u_start_[At(k)]; q < u_start_[At(k) + 1]; ++q)
      x_[At(pivot_row_[At(u_step_[At(q)])])] = 0.0;
  }

 public:
  using RowMatrix = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

  /// X = -J_B^-1 J_N, m x (n - m): row k belongs to the basic variable basic()[k], column t to
  /// the non-basic variable nonbasic()[t]. The null space's basis is Z = P^T [X; I]
  /// (NullSpace). Needs ok(). The reference stays valid until the next call.
  const RowMatrix& NullSpaceBlock() {
    const int d = n_ - m_;
    X_.setZero(m_, d);
    // Right-hand side -L2^T (row t of L2 is non-basic variable t), then back-substitution with
    // the unit upper triangle L1^T, k descending: row k depends on the rows of later pivots.
    for (int k = 0; k < m_; ++k) {
      for (int p = l_start_[At(k)]; p < l_start_[At(k) + 1]; ++p) {
        const int t = nonbasic_index_[At(l_row_[At(p)])];
        if (t >= 0) X_(k, t) = -l_val_[At(p)];
      }
    }
    for (int k = m_ - 1; k >= 0; --k) {
      for (int p = l_start_[At(k)]; p < l_start_[At(k) + 1]; ++p) {
        const int s = step_of_[At(l_row_[At(p)])];
        // (A refactorization's structure holds exact zeros: their row updates are no-ops.)
        if (s >= 0 && l_val_[At(p)] != 0.0) X_.row(k) -= l_val_[At(p)] * X_.row(s);
      }
    }
    return X_;
  }

  /// Z = P^T [-J_B^-1 J_N; I]: n x (n - m), J Z = 0, Z(nonbasic[t], t) = 1 and the other
  /// non-basic rows zero. Needs ok(). (Not const: it uses the object's row-major scratch.)
  void NullSpace(Eigen::MatrixXd* Z) {
    const int d = n_ - m_;
    NullSpaceBlock();
    Z->setZero(n_, d);
    for (int k = 0; k < m_; ++k) Z->row(pivot_row_[At(k)]) = X_.row(k);
    for (int t = 0; t < d; ++t) (*Z)(nonbasic_[At(t)], t) = 1.0;
  }

  /// d with J d = rhs and d = 0 on the non-basic variables (J_B d_B = rhs). Needs ok(). rhs
  /// and d must not alias.
  void SolveBasic(const Eigen::Ref<const Eigen::VectorXd>& rhs, Eigen::VectorXd* d) const {
    // J_B = U^T L1^T: forward with U^T (column k of U is row k of U^T), back with L1^T. The
    // unknown of step k lives at d[basic[k]]; the non-basic entries of d stay zero, so the
    // L1^T sums may run over every row of an L column.
    d->setZero(n_);
    double* out = d->data();
    for (int k = 0; k < m_; ++k) {
      double s = rhs[order()[At(k)]];
      for (int p = u_start_[At(k)]; p < u_start_[At(k) + 1]; ++p)
        s -= u_val_[At(p)] * out[pivot_row_[At(u_step_[At(p)])]];
      out[pivot_row_[At(k)]] = s / u_diag_[At(k)];
    }
    for (int k = m_ - 1; k >= 0; --k) {
      double s = out[pivot_row_[At(k)]];
      for (int p = l_start_[At(k)]; p < l_start_[At(k) + 1]; ++p)
        s -= l_val_[At(p)] * out[l_row_[At(p)]];
      out[pivot_row_[At(k)]] = s;
    }
  }

  /// nu with J_B^T nu = q_B (q: n-vector; only its basic entries are read). When q lies in the
  /// row space of J this is the exact solution of J^T nu = q. Needs ok().
  void SolveTransposeBasic(const Eigen::Ref<const Eigen::VectorXd>& q,
                           Eigen::VectorXd* nu) const {
    // J_B^T = L1 U: forward with L1, back with U, both column-oriented and in place. The
    // unknown of step k is the multiplier of constraint order()[k] and lives there in nu.
    nu->resize(m_);
    double* t = nu->data();
    const std::vector<int>& row = order();
    for (int k = 0; k < m_; ++k) t[row[At(k)]] = q[pivot_row_[At(k)]];
    for (int k = 0; k < m_; ++k) {
      const double v = t[row[At(k)]];
      if (v == 0.0) continue;
      for (int p = l_start_[At(k)]; p < l_start_[At(k) + 1]; ++p) {
        const int j = step_of_[At(l_row_[At(p)])];
        if (j >= 0) t[row[At(j)]] -= l_val_[At(p)] * v;
      }
    }
    for (int k = m_ - 1; k >= 0; --k) {
      const double v = t[row[At(k)]] / u_diag_[At(k)];
      t[row[At(k)]] = v;
      for (int p = u_start_[At(k)]; p < u_start_[At(k) + 1]; ++p)
        t[row[At(u_step_[At(p)])]] -= u_val_[At(p)] * v;
    }
  }

 private:
  static std::size_t At(int i) { return static_cast<std::size_t>(i); }
  // A refactorization keeps a pivot down to this fraction of the threshold a search applies
  // (hysteresis): at the search's own threshold, 1,933 of 5,414 refactorizations of a
  // quadruped solve gave up and a linearization took 57 ms, against 55 ms without
  // refactorization; at a tenth, 656 of 9,821 gave up and it took 45 ms
  // (`quadruped_jump --solver cmc --stop reference --threads 2`).
  static constexpr double kKeepPivot = 0.1;
  // order_ = the AMD order of J J^T's pattern, recomputed only when J's pattern changes.
  // True when J's pattern is the one of the previous call.
  bool UpdateOrder(const SparseRows& J) {
    const int m = static_cast<int>(J.rows());
    const int* outer = J.outerIndexPtr();
    const int* inner = J.innerIndexPtr();
    bool same = J.cols() == order_cols_ && static_cast<int>(order_.size()) == m &&
                static_cast<int>(order_outer_.size()) == m + 1;
    for (int k = 0; same && k < m; ++k) {
      const int b = outer[k], e = End(J, k);
      same = e - b == order_outer_[At(k + 1)] - order_outer_[At(k)] &&
             std::equal(inner + b, inner + e, order_inner_.begin() + order_outer_[At(k)]);
    }
    if (same) return true;
    order_cols_ = static_cast<int>(J.cols());
    order_outer_.assign(1, 0);
    order_inner_.clear();
    std::vector<Eigen::Triplet<double, int>> ones;
    for (int k = 0; k < m; ++k) {
      for (int p = outer[k]; p < End(J, k); ++p) {
        order_inner_.push_back(inner[p]);
        ones.emplace_back(k, inner[p], 1.0);
      }
      order_outer_.push_back(static_cast<int>(order_inner_.size()));
    }
    order_.resize(At(m));
    identity_order_ = true;
    if (m > 1) {
      // The pattern of J J^T (ones, so that no entry cancels), then AMD on it.
      Eigen::SparseMatrix<double, Eigen::ColMajor, int> P(m, J.cols());
      P.setFromTriplets(ones.begin(), ones.end());
      const Eigen::SparseMatrix<double, Eigen::ColMajor, int> PPt = P * P.transpose();
      Eigen::PermutationMatrix<Eigen::Dynamic, Eigen::Dynamic, int> perm;
      Eigen::AMDOrdering<int>()(PPt, perm);
      // (CSparse's convention, which Eigen's AMD keeps: entry k is the k-th row eliminated.)
      for (int k = 0; k < m; ++k) order_[At(k)] = perm.indices()[k];
    } else {
      for (int k = 0; k < m; ++k) order_[At(k)] = k;
    }
    for (int k = 0; k < m; ++k) identity_order_ = identity_order_ && order_[At(k)] == k;
    return false;
  }
  static int End(const SparseRows& J, int k) {
    return J.isCompressed() ? J.outerIndexPtr()[k + 1]
                            : J.outerIndexPtr()[k] + J.innerNonZeroPtr()[k];
  }
  void PushStep(int j) {
    heap_.push_back(j);
    std::push_heap(heap_.begin(), heap_.end(), std::greater<int>());
  }
  void Touch(int i) {
    if (!mark_[At(i)]) {
      mark_[At(i)] = 1;
      pattern_.push_back(i);
    }
  }
  void Clear() {
    for (int i : pattern_) {
      x_[At(i)] = 0.0;
      mark_[At(i)] = 0;
    }
    pattern_.clear();
  }
  ReductionStatus Fail(ReductionStatus s, int row) {
    status_ = s;
    dependent_ = row;
    return s;
  }

  int m_ = 0, n_ = 0;
  ReductionStatus status_ = ReductionStatus::kRankDeficient;
  int dependent_ = -1;
  // L (unit lower, column k: rows and multipliers below the pivot), U (column k: earlier steps
  // and their entries; diagonal apart).
  std::vector<int> l_start_, l_row_, u_start_, u_step_;
  std::vector<double> l_val_, u_val_, u_diag_;
  std::vector<int> pivot_row_, step_of_, nonbasic_, nonbasic_index_, remaining_;
  std::vector<int> pivot_class_;  // SetPivotClasses; empty: all 0
  int Class(int i) const {
    return static_cast<std::size_t>(i) < pivot_class_.size() ? pivot_class_[At(i)] : 0;
  }
  // Workspace: one dense column with its non-zero pattern.
  std::vector<double> x_;
  std::vector<char> mark_;
  std::vector<int> pattern_, heap_, l_rows_;
  // The elimination order (UpdateOrder) and the pattern it was computed for; the last
  // factorization used natural_ (the rows' own order) when it confirmed a rank deficiency.
  std::vector<int> order_, natural_, order_outer_, order_inner_;
  int order_cols_ = -1;
  bool identity_order_ = true, natural_steps_ = false;
  // Symbolic's scratch (it builds the structure here, then swaps it into l_* and u_*). While
  // replay_ready_, l_* and u_* hold the structure of the last successful search's pivots.
  std::vector<int> sl_start_, sl_row_, su_start_, su_step_;
  bool replay_ready_ = false;
  double replay_threshold_ = 0.0;
  long refactorizations_ = 0, factorizations_ = 0;
  RowMatrix X_;
};

}  // namespace cmc::sparse
