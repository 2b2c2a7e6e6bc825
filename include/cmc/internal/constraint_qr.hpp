// cmc/internal/constraint_qr.hpp: one Householder QR of stacked constraint gradients
// A = [grad c_1, ..., grad c_k] (N x k), reused by the retraction policies and the multiplier
// estimates for null-space bases, min-norm corrections and least squares, so that each CMC
// type instantiates a single QR of that shape.
#pragma once

#include <cmath>

#include <Eigen/Core>

#include "cmc/internal/small_dense.hpp"
#include "cmc/types.hpp"

namespace cmc::internal {

template <int N, int MaxK>
class ConstraintQr {
 public:
  using Stack = MatrixMax<N, Dynamic, N, MaxK>;
  using Coeffs = BoundedVector<MaxK>;

  /// Factorizes A. Column j counts as dependent when its component orthogonal to the span of
  /// the columns before it is at most rank_tol * |A_j| (or j >= N).
  void Compute(const Stack& A, double rank_tol) {
    rows_ = static_cast<int>(A.rows());
    cols_ = static_cast<int>(A.cols());
    first_dependent_ = -1;
    if (cols_ == 0) return;
    qr_.Compute(A);
    for (int j = 0; j < cols_; ++j) {
      const double rjj = j < rows_ ? std::abs(qr_.R(j, j)) : 0.0;
      if (j >= rows_ || !(rjj > rank_tol * internal::ColNorm(A, j))) {
        first_dependent_ = j;
        break;
      }
    }
  }

  int cols() const { return cols_; }
  /// Index of the first dependent column, or -1 when A has full column rank.
  int first_dependent() const { return first_dependent_; }
  bool full_rank() const { return first_dependent_ < 0; }

  /// Orthonormal basis of the complement of the span of the first k <= cols() columns
  /// (N x (N - k)). Only the first k reflections act on it, so it does not depend on the later
  /// columns.
  template <int Cols>
  void NullSpace(int k, Matrix<N, Cols>* basis) const {
    const int n = rows_ - k;
    internal::SetZero(basis, rows_, n);
    for (int j = 0; j < n; ++j) (*basis)(k + j, j) = 1.0;
    if (cols_ > 0 && k > 0) qr_.ApplyQToColumns(basis, k);
  }

  /// v = Q^T v restricted to the first k <= cols() reflections (the last N - k entries are v's
  /// coordinates in the null-space basis of NullSpace(k)).
  template <class V>
  void ApplyQt(V* v, int k) const {
    if (cols_ > 0 && k > 0) qr_.ApplyQt(v, k);
  }

  /// d = argmin |d| s.t. A^T d = rhs, for A of full column rank (the min-norm Newton step).
  Vector<N> MinNormSolve(const Coeffs& rhs) const {
    Vector<N> d = internal::Zeros<Vector<N>>(rows_);
    if (cols_ == 0) return d;
    const auto t = qr_.SolveRt(rhs, cols_);
    for (int i = 0; i < cols_; ++i) d[i] = t[i];
    qr_.ApplyQ(&d);
    return d;
  }

  /// c = argmin |A c - s| (least-squares multipliers), for A of full column rank.
  Coeffs LeastSquares(const Vector<N>& s) const {
    if (cols_ == 0) return Coeffs(0);
    return qr_.LeastSquares(s);
  }

 private:
  HouseholderQr<N, MaxK> qr_;
  int rows_ = 0;
  int cols_ = 0;
  int first_dependent_ = -1;
};

}  // namespace cmc::internal
