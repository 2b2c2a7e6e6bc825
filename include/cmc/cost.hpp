// cmc/cost.hpp: objectives. A cost is a functor of the same form as a constraint (see
// cmc/functor.hpp) over the whole (product) point, differentiated by the same forward-mode AD.
//
//   struct Energy {                                   // a scalar cost: kOutputSize = 1
//     static constexpr int kInputSize = 3, kOutputSize = 1;
//     template <class T>
//     bool operator()(const cmc::Vector<3, T>& x, cmc::Vector<1, T>& f) const {
//       f[0] = 9.81 * x[2];
//       return true;
//     }
//   };
//   auto ls = cmc::SumOfSquares{Residuals{}};        // f(x) = 0.5 |r(x)|^2
//
// The drivers take either; Levenberg-Marquardt needs SumOfSquares (it uses the residual
// Jacobian). EvaluateCost / EvaluateCostGradient give f and grad f (an N-vector).
#pragma once

#include <type_traits>

#include "cmc/functor.hpp"
#include "cmc/types.hpp"

namespace cmc {

/// f(x) = 0.5 |r(x)|^2 for a residual functor r.
template <class F>
struct SumOfSquares {
  static constexpr int kInputSize = FunctorTraits<F>::kInputSize;
  static constexpr int kNumResiduals = FunctorTraits<F>::kOutputSize;
  F residual;
};
template <class F>
SumOfSquares(F) -> SumOfSquares<F>;

namespace internal {
template <class C>
struct IsSumOfSquares : std::false_type {};
template <class F>
struct IsSumOfSquares<SumOfSquares<F>> : std::true_type {};

template <class C>
constexpr int CostInputSize() {
  if constexpr (IsSumOfSquares<C>::value) {
    return C::kInputSize;
  } else {
    static_assert(FunctorTraits<C>::kOutputSize == 1,
                  "cmc: a cost functor returns one value (kOutputSize = 1); wrap a residual "
                  "functor as cmc::SumOfSquares{r} for f = 0.5 |r|^2");
    return FunctorTraits<C>::kInputSize;
  }
}
}  // namespace internal

template <class C>
inline constexpr int kCostInputSize = internal::CostInputSize<C>();

/// f(x) in double.
template <class C>
EvalStatus EvaluateCost(const C& cost, const Vector<kCostInputSize<C>>& x, double* f) {
  if constexpr (internal::IsSumOfSquares<C>::value) {
    Vector<SumOfSquares<decltype(cost.residual)>::kNumResiduals> r;
    const EvalStatus s = Evaluate(cost.residual, x, &r);
    if (s == EvalStatus::kOk) *f = 0.5 * internal::SquaredNorm(r);
    return s;
  } else {
    Vector<1> v;
    const EvalStatus s = Evaluate(cost, x, &v);
    if (s == EvalStatus::kOk) *f = v[0];
    return s;
  }
}

/// f(x) and grad f(x) by AD.
template <class C>
EvalStatus EvaluateCostGradient(const C& cost, const Vector<kCostInputSize<C>>& x, double* f,
                                Vector<kCostInputSize<C>>* grad) {
  constexpr int N = kCostInputSize<C>;
  if constexpr (internal::IsSumOfSquares<C>::value) {
    using F = decltype(cost.residual);
    constexpr int R = FunctorTraits<F>::kOutputSize;
    Vector<R> r;
    Matrix<R, N> J;
    const EvalStatus s = EvaluateJacobian(cost.residual, x, &r, &J);
    if (s != EvalStatus::kOk) return s;
    *f = 0.5 * internal::SquaredNorm(r);
    *grad = internal::Mul(J.transpose(), r);
    return internal::AllFinite(*grad) && std::isfinite(*f) ? EvalStatus::kOk
                                                           : EvalStatus::kNonFinite;
  } else {
    Vector<1> v;
    Matrix<1, N> J;
    const EvalStatus s = EvaluateJacobian(cost, x, &v, &J);
    if (s != EvalStatus::kOk) return s;
    *f = v[0];
    *grad = J.transpose();
    return EvalStatus::kOk;
  }
}

}  // namespace cmc
