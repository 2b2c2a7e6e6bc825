// cmc/autodiff.hpp: the forward-mode AD scalar cmc differentiates functors with, plus the few
// elementary functions Eigen 3.4's AutoDiffScalar lacks.
//
// cmc evaluates a functor templated on T with T = double for values and with
// T = cmc::Jet<N> (Eigen::AutoDiffScalar with a fixed-size derivative vector of length N) for
// Jacobians; Jet<cmc::Dynamic> is the run-time-size fallback (measured ~4x slower).
//
//   cmc::Jet<2> a(1.5, 2, 0), b(0.5, 2, 1);    // value, number of derivatives, which one
//   auto c = atan(a * b);                       // c.derivatives() = d/d(a,b)
//
// Write functors with unqualified calls after `using std::sin;` etc., so that argument-dependent
// lookup finds these overloads for Jet and the std ones for double.
#pragma once

#include <cmath>

#include <Eigen/Core>
#include <unsupported/Eigen/AutoDiff>

#include "cmc/types.hpp"

namespace cmc {

template <int N>
using Jet = Eigen::AutoDiffScalar<Eigen::Matrix<double, N, 1>>;

}  // namespace cmc

// The overloads live in namespace Eigen so that argument-dependent lookup finds them next to
// Eigen's own sqrt/exp/log for AutoDiffScalar.
namespace Eigen {

template <class DerType>
inline AutoDiffScalar<typename internal::remove_all<DerType>::type::PlainObject> atan(
    const AutoDiffScalar<DerType>& x) {
  using std::atan;
  const double v = x.value();
  return AutoDiffScalar<typename internal::remove_all<DerType>::type::PlainObject>(
      atan(v), x.derivatives() * (1.0 / (1.0 + v * v)));
}

// pow(a, b) with both arguments differentiated; defined for a > 0.
template <class DerA, class DerB>
inline AutoDiffScalar<typename internal::remove_all<DerA>::type::PlainObject> pow(
    const AutoDiffScalar<DerA>& a, const AutoDiffScalar<DerB>& b) {
  using std::log;
  using std::pow;
  const double v = pow(a.value(), b.value());
  return AutoDiffScalar<typename internal::remove_all<DerA>::type::PlainObject>(
      v, a.derivatives() * (b.value() * pow(a.value(), b.value() - 1.0)) +
             b.derivatives() * (v * log(a.value())));
}

template <class DerA, class DerB>
inline AutoDiffScalar<typename internal::remove_all<DerA>::type::PlainObject> hypot(
    const AutoDiffScalar<DerA>& a, const AutoDiffScalar<DerB>& b) {
  using std::hypot;
  const double r = hypot(a.value(), b.value());
  // At r = 0 the function is not differentiable; return a zero derivative instead of NaN.
  const double inv = r > 0.0 ? 1.0 / r : 0.0;
  return AutoDiffScalar<typename internal::remove_all<DerA>::type::PlainObject>(
      r, a.derivatives() * (a.value() * inv) + b.derivatives() * (b.value() * inv));
}

}  // namespace Eigen
