// cmc/bounds.hpp: lower and upper bounds on the variables, as inequality functors whose rows
// are unit vectors (values and Jacobian written directly, no AD).
//
//   cmc::Vector<3> lower(-1, -1, 0), upper(1, 1, 0.5);
//   const cmc::Cmc capped_sphere{cmc::Equalities{UnitSphere{}},
//                                cmc::Inequalities{cmc::Bounds<3>{lower, upper}}};
//   // rows: x - lower >= 0 (3), then upper - x >= 0 (3)
//
//   cmc::LowerBounds<3>{lower}   // x - lower >= 0 only
//   cmc::UpperBounds<3>{upper}   // upper - x >= 0 only
//
// A Cmc's row count is a compile-time constant, so every bound of these functors must be
// finite: an infinite entry evaluates to Inf and the solve reports the functor as producing
// NaN or Inf (EvalStatus::kNonFinite). Bound only some entries with a LowerBounds or
// UpperBounds on a smaller block, or, in the factor-graph builder, with
// Problem::AddBounds(v, lower, upper), which takes +-infinity for "no bound" (cmc/problem.hpp).
// lower > upper makes the set empty: the projection reports it (kInfeasibleStart).
// N may be cmc::Dynamic: the sizes then come from the vectors.
#pragma once

#include <utility>

#include "cmc/types.hpp"

namespace cmc {
/// g(x) = [x - lower; upper - x] >= 0 (2N rows).
template <int N>
struct Bounds {
  static constexpr int kInputSize = N;
  static constexpr int kOutputSize = N == Dynamic ? Dynamic : 2 * N;

  Vector<N> lower, upper;

  Bounds() = default;
  Bounds(Vector<N> lower_bounds, Vector<N> upper_bounds)
      : lower(std::move(lower_bounds)), upper(std::move(upper_bounds)) {}

  int input_size() const { return static_cast<int>(lower.size()); }
  int output_size() const { return 2 * static_cast<int>(lower.size()); }

  template <class T>
  bool operator()(const Vector<N, T>& x, Vector<kOutputSize, T>& g) const {
    const int n = input_size();
    if (x.size() != n || upper.size() != n) return false;
    for (int i = 0; i < n; ++i) {
      g[i] = x[i] - lower[i];
      g[n + i] = upper[i] - x[i];
    }
    return true;
  }

  // The rows are +-e_i: no AD needed.
  bool Jacobian(const Vector<N>& x, Vector<kOutputSize>& g, Matrix<kOutputSize, N>& J) const {
    if (!(*this)(x, g)) return false;
    const int n = input_size();
    J.setZero(2 * n, n);
    for (int i = 0; i < n; ++i) {
      J(i, i) = 1.0;
      J(n + i, i) = -1.0;
    }
    return true;
  }
};

template <int N>
Bounds(Vector<N>, Vector<N>) -> Bounds<N>;

namespace internal {

// One side of a box: g(x) = sign (x - bound) >= 0, sign = +1 (lower) or -1 (upper).
template <int N, int Sign>
struct OneSidedBounds {
  static constexpr int kInputSize = N;
  static constexpr int kOutputSize = N;

  Vector<N> bound;

  OneSidedBounds() = default;
  explicit OneSidedBounds(Vector<N> b) : bound(std::move(b)) {}

  int input_size() const { return static_cast<int>(bound.size()); }
  int output_size() const { return static_cast<int>(bound.size()); }

  template <class T>
  bool operator()(const Vector<N, T>& x, Vector<N, T>& g) const {
    if (x.size() != bound.size()) return false;
    for (int i = 0; i < input_size(); ++i) g[i] = Sign > 0 ? x[i] - bound[i] : bound[i] - x[i];
    return true;
  }

  bool Jacobian(const Vector<N>& x, Vector<N>& g, Matrix<N, N>& J) const {
    if (!(*this)(x, g)) return false;
    J.setZero(input_size(), input_size());
    J.diagonal().setConstant(static_cast<double>(Sign));
    return true;
  }
};

}  // namespace internal

/// g(x) = x - lower >= 0 (N rows).
template <int N>
struct LowerBounds : internal::OneSidedBounds<N, 1> {
  using internal::OneSidedBounds<N, 1>::OneSidedBounds;
};
/// g(x) = upper - x >= 0 (N rows).
template <int N>
struct UpperBounds : internal::OneSidedBounds<N, -1> {
  using internal::OneSidedBounds<N, -1>::OneSidedBounds;
};

template <int N>
LowerBounds(Vector<N>) -> LowerBounds<N>;
template <int N>
UpperBounds(Vector<N>) -> UpperBounds<N>;

}  // namespace cmc
