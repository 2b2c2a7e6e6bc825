// cmc/types.hpp: the size vocabulary shared by every cmc header.
//
// Sizes are compile-time constants when known (a 3-vector is Vector<3>) and cmc::Dynamic when
// known only at run time. Where a runtime count has a compile-time bound (the active set has at
// most as many entries as there are inequalities) cmc uses Eigen's max-size template arguments,
// so fixed-size problems never touch the heap.
//
//   cmc::Vector<3> x(0, 0, 1);                   // fixed
//   cmc::Vector<cmc::Dynamic> y(n);              // run-time size
//   cmc::BoundedVector<4> active;                // 0..4 entries, storage on the stack
#pragma once

#include <algorithm>
#include <cmath>
#include <type_traits>

#include <Eigen/Core>

namespace cmc {

/// The one run-time-size marker; equal to Eigen::Dynamic.
inline constexpr int Dynamic = Eigen::Dynamic;

namespace internal {

constexpr bool IsFixed(int n) { return n != Dynamic; }
constexpr int SizeAdd(int a, int b) { return (a == Dynamic || b == Dynamic) ? Dynamic : a + b; }
constexpr int SizeSub(int a, int b) { return (a == Dynamic || b == Dynamic) ? Dynamic : a - b; }
constexpr int SizeMul(int a, int b) { return (a == Dynamic || b == Dynamic) ? Dynamic : a * b; }
// A run-time dimension bounded by 0 gets a bound of 1 (see MatrixMax).
constexpr int NonZeroBound(int size, int max_size) {
  return size == Dynamic && max_size == 0 ? 1 : max_size;
}
// Every entry finite. One loop per matrix type: Eigen's allFinite() is an expression on
// (x - x) == (x - x), about 30 more function instantiations per type, which were a tenth of
// the functions of the README's first program.
template <class Derived>
bool AllFinite(const Eigen::DenseBase<Derived>& x) {
  const Derived& m = x.derived();
  for (Eigen::Index j = 0; j < m.cols(); ++j)
    for (Eigen::Index i = 0; i < m.rows(); ++i)
      if (!std::isfinite(m.coeff(i, j))) return false;
  return true;
}
// Norms and dot products as loops, for the same reason: one function per operand type
// instead of Eigen's reduction machinery per expression (and none for a row or column
// block). Summed in index order.
template <class A>
double SquaredNorm(const Eigen::DenseBase<A>& x) {
  const A& m = x.derived();
  double s = 0.0;
  for (Eigen::Index j = 0; j < m.cols(); ++j)
    for (Eigen::Index i = 0; i < m.rows(); ++i) s += m.coeff(i, j) * m.coeff(i, j);
  return s;
}
template <class A>
double Norm(const Eigen::DenseBase<A>& x) {
  return std::sqrt(SquaredNorm(x));
}
template <class A, class B>
double Dot(const Eigen::DenseBase<A>& a, const Eigen::DenseBase<B>& b) {
  const A& u = a.derived();
  const B& v = b.derived();
  double s = 0.0;
  for (Eigen::Index i = 0; i < u.size(); ++i) s += u.coeff(i) * v.coeff(i);
  return s;
}
// Row i / column j of M: its (squared) norm, and its dot product with v.
template <class Mat>
double RowSquaredNorm(const Eigen::DenseBase<Mat>& M, Eigen::Index i) {
  const Mat& m = M.derived();
  double s = 0.0;
  for (Eigen::Index j = 0; j < m.cols(); ++j) s += m.coeff(i, j) * m.coeff(i, j);
  return s;
}
template <class Mat>
double ColSquaredNorm(const Eigen::DenseBase<Mat>& M, Eigen::Index j) {
  const Mat& m = M.derived();
  double s = 0.0;
  for (Eigen::Index i = 0; i < m.rows(); ++i) s += m.coeff(i, j) * m.coeff(i, j);
  return s;
}
template <class Mat>
double RowNorm(const Eigen::DenseBase<Mat>& M, Eigen::Index i) {
  return std::sqrt(RowSquaredNorm(M, i));
}
template <class Mat>
double ColNorm(const Eigen::DenseBase<Mat>& M, Eigen::Index j) {
  return std::sqrt(ColSquaredNorm(M, j));
}
template <class Mat, class V>
double RowDot(const Eigen::DenseBase<Mat>& M, Eigen::Index i, const Eigen::DenseBase<V>& v) {
  const Mat& m = M.derived();
  const V& w = v.derived();
  double s = 0.0;
  for (Eigen::Index j = 0; j < m.cols(); ++j) s += m.coeff(i, j) * w.coeff(j);
  return s;
}
template <class Mat, class V>
double ColDot(const Eigen::DenseBase<Mat>& M, Eigen::Index j, const Eigen::DenseBase<V>& v) {
  const Mat& m = M.derived();
  const V& w = v.derived();
  double s = 0.0;
  for (Eigen::Index i = 0; i < m.rows(); ++i) s += m.coeff(i, j) * w.coeff(i);
  return s;
}
// Fill and resize-and-fill as loops, for the same reason (Eigen's setZero and setConstant are
// assignments of a constant expression, a set of functions per destination type).
template <class D, class S>
void Fill(D&& m, S value) {
  for (Eigen::Index j = 0; j < m.cols(); ++j)
    for (Eigen::Index i = 0; i < m.rows(); ++i) m.coeffRef(i, j) = value;
}
template <class D>
void SetZero(D&& m) {
  Fill(m, 0.0);
}
template <class D, class S>
void SetConstant(D* m, Eigen::Index n, S value) {
  m->resize(n);
  Fill(*m, value);
}
template <class D>
void SetZero(D* m, Eigen::Index n) {
  SetConstant(m, n, 0.0);
}
template <class D>
void SetZero(D* m, Eigen::Index rows, Eigen::Index cols) {
  m->resize(rows, cols);
  Fill(*m, 0.0);
}
// A plain object of type P, n (or rows x cols) zeros.
template <class P>
P Zeros(Eigen::Index n) {
  P m(n);
  Fill(m, 0.0);
  return m;
}
template <class P>
P Zeros(Eigen::Index rows, Eigen::Index cols) {
  P m(rows, cols);
  Fill(m, 0.0);
  return m;
}
// x + a y and (x - y) / d for vectors, as loops with a plain result of x's shape: each shape of
// Eigen expression is a set of instantiations per operand type. (x + 1 y and x + (-1) y round
// as x + y and x - y do.)
template <class X, class Y>
typename X::PlainObject AddScaled(const X& x, double a, const Y& y) {
  typename X::PlainObject r = x;
  for (Eigen::Index i = 0; i < r.size(); ++i) r.coeffRef(i) += a * y.coeff(i);
  return r;
}
template <class X, class Y>
typename X::PlainObject DividedDifference(const X& x, const Y& y, double d) {
  typename X::PlainObject r = x;
  for (Eigen::Index i = 0; i < r.size(); ++i) r.coeffRef(i) = (x.coeff(i) - y.coeff(i)) / d;
  return r;
}
// m = (m + m^T) / 2 for a square m.
template <class D>
void Symmetrize(D* m) {
  for (Eigen::Index j = 0; j < m->cols(); ++j)
    for (Eigen::Index i = 0; i < j; ++i)
      m->coeffRef(i, j) = m->coeffRef(j, i) = 0.5 * (m->coeff(i, j) + m->coeff(j, i));
}
// m = the n x n identity (resized).
template <class D>
void SetIdentity(D* m, Eigen::Index n) {
  SetZero(m, n, n);
  for (Eigen::Index i = 0; i < n; ++i) m->coeffRef(i, i) = 1.0;
}
// m(i, i) += value for every i.
template <class D>
void AddToDiagonal(D* m, double value) {
  for (Eigen::Index i = 0; i < std::min(m->rows(), m->cols()); ++i) m->coeffRef(i, i) += value;
}
// The block of dst at (row, col) with src's shape = src, entry by entry.
template <class D, class S>
void CopyInto(const S& src, Eigen::Index row, Eigen::Index col, D* dst) {
  for (Eigen::Index j = 0; j < src.cols(); ++j)
    for (Eigen::Index i = 0; i < src.rows(); ++i) dst->coeffRef(row + i, col + j) = src.coeff(i, j);
}
// Storage order Eigen accepts: a matrix whose (maximum) shape is a row vector must be
// row-major, one whose (maximum) shape is a column vector column-major.
constexpr int StorageFor(int max_rows, int max_cols) {
  return (max_rows == 1 && max_cols != 1) ? Eigen::RowMajor : Eigen::ColMajor;
}

}  // namespace internal

template <int N, class T = double>
using Vector = Eigen::Matrix<T, N, 1>;

template <int Rows, int Cols, class T = double>
using Matrix = Eigen::Matrix<T, Rows, Cols, internal::StorageFor(Rows, Cols)>;

/// Rows x Cols (either may be Dynamic) with storage bounded by MaxRows x MaxCols.
/// A run-time dimension bounded by 0 (say, the active set of a Cmc without inequalities) gets
/// a bound of 1: Eigen's debug assertions misfire on dynamic sizes with a maximum of 0.
template <int Rows, int Cols, int MaxRows, int MaxCols, class T = double>
using MatrixMax =
    Eigen::Matrix<T, Rows, Cols,
                  internal::StorageFor(internal::NonZeroBound(Rows, MaxRows),
                                       internal::NonZeroBound(Cols, MaxCols)),
                  internal::NonZeroBound(Rows, MaxRows), internal::NonZeroBound(Cols, MaxCols)>;

/// A vector of run-time length at most MaxN (MaxN may be Dynamic: then unbounded, heap).
template <int MaxN, class T = double>
using BoundedVector = MatrixMax<Dynamic, 1, MaxN, 1, T>;

/// A matrix with a run-time number of rows (at most MaxRows) and Cols columns.
template <int MaxRows, int Cols, class T = double>
using BoundedRowsMatrix = MatrixMax<Dynamic, Cols, MaxRows, Cols, T>;

/// A matrix with Rows rows and a run-time number of columns (at most MaxCols).
template <int Rows, int MaxCols, class T = double>
using BoundedColsMatrix = MatrixMax<Rows, Dynamic, Rows, MaxCols, T>;

/// A matrix whose both sizes are run-time but bounded.
template <int MaxRows, int MaxCols, class T = double>
using BoundedMatrix = MatrixMax<Dynamic, Dynamic, MaxRows, MaxCols, T>;

/// Index lists (active sets) bounded by a compile-time maximum.
template <int MaxN>
using IndexList = BoundedVector<MaxN, int>;

/// Flags over a bounded index range (QP working sets).
template <int MaxN>
using FlagList = BoundedVector<MaxN, bool>;

namespace internal {

// a * b as a plain matrix, by index loops. Used instead of Eigen's lazyProduct in the small
// kernels: a product expression instantiates Eigen's product evaluators per operand type,
// which made up a large share of the compile time of a small program; these loops instantiate
// one function per operand pair and are as fast at cmc's sizes (a few to tens of rows).
template <class A, class B>
auto Mul(const A& a, const B& b) {
  static_assert(std::is_same<typename A::Scalar, double>::value &&
                    std::is_same<typename B::Scalar, double>::value,
                "cmc: internal: Mul accumulates in double");
  using R = MatrixMax<A::RowsAtCompileTime, B::ColsAtCompileTime, A::MaxRowsAtCompileTime,
                      B::MaxColsAtCompileTime>;
  const Eigen::Index rows = a.rows(), cols = b.cols(), inner = a.cols();
  R out(rows, cols);
  for (Eigen::Index c = 0; c < cols; ++c) {
    for (Eigen::Index r = 0; r < rows; ++r) {
      double s = 0.0;
      for (Eigen::Index k = 0; k < inner; ++k) s += a.coeff(r, k) * b.coeff(k, c);
      out.coeffRef(r, c) = s;
    }
  }
  return out;
}

// The first n entries of a bounded list as a new list. (Eigen's head() asserts on lists whose
// maximum size is 0, e.g. the active set of a Cmc without inequalities, in debug builds.)
template <class V>
V Head(const V& v, int n) {
  V out(n);
  for (int i = 0; i < n; ++i) out[i] = v[i];
  return out;
}

}  // namespace internal
}  // namespace cmc
