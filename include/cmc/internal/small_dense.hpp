// cmc/internal/small_dense.hpp: unblocked Householder QR and Cholesky for the small matrices of
// cmc (tens of rows), written as plain loops over any Eigen matrix type (fixed, bounded or
// Dynamic).
//
// Why not Eigen's HouseholderQR / LLT: each distinct instantiation of HouseholderQR costs ~6 s
// of compile time on this machine (measured: tests/ would take minutes per file), and cmc
// instantiates several per CMC type. These loops compile in well under a second and are as fast
// for the sizes cmc uses. Checked against their defining properties in tests/qp_test.cpp.
#pragma once

#include <algorithm>
#include <cmath>

#include <Eigen/Core>

#include "cmc/types.hpp"

namespace cmc::internal {

/// A = Q R for an m x k matrix A. Q is stored as Householder vectors below the diagonal
/// (implicit leading 1) with coefficients tau; R is the upper triangle.
template <int Rows, int MaxCols>
class HouseholderQr {
 public:
  static constexpr int kMaxRows = Rows;
  using Mat = MatrixMax<Rows, Dynamic, Rows, MaxCols>;
  using ColVec = Vector<Rows>;
  using Coeffs = BoundedVector<MaxCols>;

  // The loops index coefficients directly rather than through Eigen block expressions: each
  // distinct block type (a tail of a column of a fixed-size matrix, its transpose, a lazy
  // product with it) is a separate instantiation, and these few loops accounted for ~5% of the
  // compile time of a small program.
  template <class A>
  void Compute(const A& a) {
    qr_ = a;
    const int m = rows(), k = cols();
    const int r = std::min(m, k);
    internal::SetZero(&tau_, r);
    for (int j = 0; j < r; ++j) {
      const double x0 = qr_(j, j);
      double tail = 0.0;
      for (int i = j + 1; i < m; ++i) tail += qr_(i, j) * qr_(i, j);
      const double norm = std::sqrt(x0 * x0 + tail);
      if (norm == 0.0) continue;  // zero column: H = I, R_jj = 0
      const double alpha = x0 > 0.0 ? -norm : norm;
      const double v0 = x0 - alpha;
      for (int i = j + 1; i < m; ++i) qr_(i, j) /= v0;
      tau_[j] = (alpha - x0) / alpha;
      qr_(j, j) = alpha;
      for (int c = j + 1; c < k; ++c) {
        double s = qr_(j, c);
        for (int i = j + 1; i < m; ++i) s += qr_(i, j) * qr_(i, c);
        s *= tau_[j];
        qr_(j, c) -= s;
        for (int i = j + 1; i < m; ++i) qr_(i, c) -= s * qr_(i, j);
      }
    }
  }

  int rows() const { return static_cast<int>(qr_.rows()); }
  int cols() const { return static_cast<int>(qr_.cols()); }
  double R(int i, int j) const { return qr_(i, j); }

  /// v <- H_j v for j = first, ..., last - 1 (ascending applies Q^T, descending applies Q).
  template <class V>
  void ApplyReflection(int j, V* v) const {
    const int m = rows();
    double s = (*v)[j];
    for (int i = j + 1; i < m; ++i) s += qr_(i, j) * (*v)[i];
    s *= tau_[j];
    (*v)[j] -= s;
    for (int i = j + 1; i < m; ++i) (*v)[i] -= s * qr_(i, j);
  }

  /// B <- Q_count B for a block of columns at once (Q_count = H_0 ... H_{count-1}).
  template <class B>
  void ApplyQToColumns(B* b, int count) const {
    const int m = rows();
    const int nc = static_cast<int>(b->cols());
    for (int j = count - 1; j >= 0; --j) {
      if (tau_[j] == 0.0) continue;
      for (int c = 0; c < nc; ++c) {
        double w = (*b)(j, c);  // w = tau v^T b_c with v = [1; stored tail]
        for (int i = j + 1; i < m; ++i) w += qr_(i, j) * (*b)(i, c);
        w *= tau_[j];
        (*b)(j, c) -= w;
        for (int i = j + 1; i < m; ++i) (*b)(i, c) -= w * qr_(i, j);
      }
    }
  }

  /// Q^T v using the first `count` reflections (all by default).
  template <class V>
  void ApplyQt(V* v, int count = -1) const {
    const int r = count < 0 ? static_cast<int>(tau_.size()) : count;
    for (int j = 0; j < r; ++j) ApplyReflection(j, v);
  }
  /// Q v using the first `count` reflections (all by default).
  template <class V>
  void ApplyQ(V* v, int count = -1) const {
    const int r = count < 0 ? static_cast<int>(tau_.size()) : count;
    for (int j = r - 1; j >= 0; --j) ApplyReflection(j, v);
  }

  /// x = R^-1 b (upper triangle, first n x n block); entries whose pivot is zero are set to 0.
  template <class B>
  Coeffs SolveR(const B& b, int n) const {
    Coeffs x(n);
    for (int i = n - 1; i >= 0; --i) {
      double s = b[i];
      for (int j = i + 1; j < n; ++j) s -= qr_(i, j) * x[j];
      x[i] = qr_(i, i) != 0.0 ? s / qr_(i, i) : 0.0;
    }
    return x;
  }
  /// x = R^-T b (first n x n block).
  template <class B>
  Coeffs SolveRt(const B& b, int n) const {
    Coeffs x(n);
    for (int i = 0; i < n; ++i) {
      double s = b[i];
      for (int j = 0; j < i; ++j) s -= qr_(j, i) * x[j];
      x[i] = qr_(i, i) != 0.0 ? s / qr_(i, i) : 0.0;
    }
    return x;
  }

  /// argmin |A z - f| for A of full column rank with cols <= rows.
  template <class F>
  Coeffs LeastSquares(const F& f) const {
    ColVec qtf = f;
    ApplyQt(&qtf);
    return SolveR(qtf, cols());
  }

 private:
  Mat qr_;
  Coeffs tau_;
};

/// Cholesky factor L of a symmetric positive definite matrix (lower triangle used).
template <int N, int MaxN = N>
class Cholesky {
 public:
  using Mat = MatrixMax<N, N, MaxN, MaxN>;
  using Vec = MatrixMax<N, 1, MaxN, 1>;

  /// False when the matrix is not numerically positive definite.
  template <class A>
  bool Compute(const A& a) {
    const int n = static_cast<int>(a.rows());
    internal::SetZero(&L_, n, n);
    for (int j = 0; j < n; ++j) {
      double d = a(j, j);
      for (int k = 0; k < j; ++k) d -= L_(j, k) * L_(j, k);
      if (!(d > 0.0)) return false;
      L_(j, j) = std::sqrt(d);
      for (int i = j + 1; i < n; ++i) {
        double s = a(i, j);
        for (int k = 0; k < j; ++k) s -= L_(i, k) * L_(j, k);
        L_(i, j) = s / L_(j, j);
      }
    }
    return true;
  }

  const Mat& L() const { return L_; }

  /// L^-1 b, column by column (b may have several columns).
  template <class B>
  B SolveL(B b) const {
    const int n = static_cast<int>(L_.rows());
    for (int c = 0; c < b.cols(); ++c)
      for (int i = 0; i < n; ++i) {
        double s = b(i, c);
        for (int k = 0; k < i; ++k) s -= L_(i, k) * b(k, c);
        b(i, c) = s / L_(i, i);
      }
    return b;
  }
  /// L^-T b.
  template <class B>
  B SolveLt(B b) const {
    const int n = static_cast<int>(L_.rows());
    for (int c = 0; c < b.cols(); ++c)
      for (int i = n - 1; i >= 0; --i) {
        double s = b(i, c);
        for (int k = i + 1; k < n; ++k) s -= L_(k, i) * b(k, c);
        b(i, c) = s / L_(i, i);
      }
    return b;
  }
  /// A^-1 b.
  template <class B>
  B Solve(const B& b) const {
    return SolveLt(SolveL(b));
  }

 private:
  Mat L_;
};

}  // namespace cmc::internal
