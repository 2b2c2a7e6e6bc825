// cmc/functor.hpp: what a constraint or cost functor looks like, and how cmc evaluates it
// (values in double, Jacobians by forward-mode automatic differentiation).
//
// A functor is a struct with its sizes on it and one templated call operator:
//
//   struct UnitSphere {                       // h(x) = |x|^2 - 1
//     static constexpr int kInputSize = 3;    // length of x (or cmc::Dynamic, see below)
//     static constexpr int kOutputSize = 1;   // length of the output
//     template <class T>
//     bool operator()(const cmc::Vector<3, T>& x, cmc::Vector<1, T>& out) const {
//       out[0] = x.squaredNorm() - 1.0;
//       return true;                          // false: "cannot evaluate here"
//     }
//   };
//
//   cmc::Vector<1> y;  cmc::Matrix<1, 3> J_y_x;
//   cmc::EvalStatus s = cmc::EvaluateJacobian(UnitSphere{}, x, &y, &J_y_x);
//
// Invariants:
//  1. The output is written in full; entries left unwritten are NaN and reported as kNonFinite.
//  2. A false return or a NaN/Inf anywhere in the output or the Jacobian becomes an EvalStatus,
//     never an exception or a silent value.
//  3. Jacobians are row-major in meaning: J(i, j) = d out_i / d x_j (Out x In).
// Run-time sizes: declare kInputSize and/or kOutputSize = cmc::Dynamic and add the member
// functions `int input_size() const` / `int output_size() const`; the call operator then takes
// cmc::Vector<cmc::Dynamic, T>. cmc::AsDynamic(f) turns any fixed-size functor into such a one.
// Optional: a member `bool Jacobian(const Vector<In>& x, Vector<Out>& y, Matrix<Out, In>& J)
// const` replaces AD by an analytic Jacobian, and `static constexpr int kMaxInputSize` bounds a
// run-time input size so that AD derivatives live on the stack.
// Common mistake: writing `std::sqrt(x[0])` inside the operator; that does not accept a Jet.
// Write `using std::sqrt; sqrt(x[0])` instead.
#pragma once

#include <cstdlib>
#include <limits>
#include <string>
#include <type_traits>
#include <typeinfo>
#include <utility>
#if defined(__GNUG__)
#include <cxxabi.h>
#endif

#include "cmc/autodiff.hpp"
#include "cmc/types.hpp"

namespace cmc {

/// Outcome of evaluating a functor.
enum class EvalStatus {
  kOk,             // the functor returned true and every output (and derivative) is finite
  kFunctorFailed,  // the functor returned false
  kNonFinite,      // some output or derivative is NaN or Inf
  kWrongSize,      // a run-time size (input_size(), output_size()) disagrees with the data
};

inline const char* ToString(EvalStatus s) {
  switch (s) {
    case EvalStatus::kOk: return "ok";
    case EvalStatus::kFunctorFailed: return "functor returned false";
    case EvalStatus::kNonFinite: return "functor produced NaN or Inf";
    case EvalStatus::kWrongSize: return "functor size does not match its input or output";
  }
  return "unknown";
}

namespace internal {

// A readable name of a type for messages (demangled where the compiler allows). Not a
// template: compiled once per program, not once per functor type.
inline std::string Demangle(const char* mangled) {
#if defined(__GNUG__)
  int status = 0;
  char* name = abi::__cxa_demangle(mangled, nullptr, nullptr, &status);
  std::string out = status == 0 && name != nullptr ? name : mangled;
  std::free(name);
  return out;
#else
  return mangled;
#endif
}
template <class F>
std::string TypeName() {
  return Demangle(typeid(F).name());
}

// "equality functor 2 of 3 (rows 4-6, type Foo): functor returned false": the message of
// Cmc::DescribeFailure, built outside the per-functor template for the same reason.
inline std::string FunctorFailure(const char* kind, int index, int count, int row, int rows,
                                  const char* type, EvalStatus status, bool nan_output) {
  std::string out = std::string(kind) + " functor " + std::to_string(index + 1) + " of " +
                    std::to_string(count) + " (rows " + std::to_string(row) + "-" +
                    std::to_string(row + rows - 1) + ", type " + Demangle(type) +
                    "): " + ToString(status);
  if (nan_output) out += " (an output that is NaN may have been left unwritten)";
  return out;
}

template <class F, class = void>
struct HasInputSize : std::false_type {};
template <class F>
struct HasInputSize<F, std::void_t<decltype(F::kInputSize)>> : std::true_type {};
template <class F, class = void>
struct HasOutputSize : std::false_type {};
template <class F>
struct HasOutputSize<F, std::void_t<decltype(F::kOutputSize)>> : std::true_type {};

// Optional analytic Jacobian: bool Jacobian(const Vector<In>& x, Vector<Out>& y,
// Matrix<Out, In>& J_y_x) const. When present cmc calls it instead of differentiating.
template <class F, int In, int Out, class = void>
struct HasAnalyticJacobian : std::false_type {};
template <class F, int In, int Out>
struct HasAnalyticJacobian<
    F, In, Out,
    std::void_t<decltype(std::declval<const F&>().Jacobian(
        std::declval<const Vector<In>&>(), std::declval<Vector<Out>&>(),
        std::declval<Matrix<Out, In>&>()))>> : std::true_type {};

// Optional bound on a run-time input size: `static constexpr int kMaxInputSize = 16;` makes the
// AD derivative vectors bounded (stack storage) instead of heap-allocated.
template <class F, class = void>
struct MaxInputSizeOf {
  static constexpr int value = F::kInputSize;
};
template <class F>
struct MaxInputSizeOf<F, std::void_t<decltype(F::kMaxInputSize)>> {
  static constexpr int value = F::kInputSize == Dynamic ? F::kMaxInputSize : F::kInputSize;
};

template <class F, class T, int In, int Out>
using CallResult = decltype(std::declval<const F&>()(std::declval<const Vector<In, T>&>(),
                                                      std::declval<Vector<Out, T>&>()));
template <class F, class T, int In, int Out, class = void>
struct IsCallableWith : std::false_type {};
template <class F, class T, int In, int Out>
struct IsCallableWith<F, T, In, Out, std::void_t<CallResult<F, T, In, Out>>>
    : std::is_convertible<CallResult<F, T, In, Out>, bool> {};

}  // namespace internal

/// Compile-time facts about a functor type, with the checks that give `cmc:` messages.
template <class F>
struct FunctorTraits {
  static_assert(internal::HasInputSize<F>::value,
                "cmc: a functor must declare `static constexpr int kInputSize = <length of x>;` "
                "(or cmc::Dynamic plus `int input_size() const`)");
  static_assert(internal::HasOutputSize<F>::value,
                "cmc: a functor must declare `static constexpr int kOutputSize = <length of its "
                "output>;` (or cmc::Dynamic plus `int output_size() const`)");
  static constexpr int kInputSize = F::kInputSize;
  static constexpr int kOutputSize = F::kOutputSize;
  static_assert(kInputSize == Dynamic || kInputSize > 0,
                "cmc: kInputSize must be positive or cmc::Dynamic");
  static_assert(kOutputSize == Dynamic || kOutputSize >= 0,
                "cmc: kOutputSize must be non-negative or cmc::Dynamic");
  static_assert(internal::IsCallableWith<F, double, kInputSize, kOutputSize>::value,
                "cmc: the functor needs `template <class T> bool operator()(const "
                "cmc::Vector<kInputSize, T>& x, cmc::Vector<kOutputSize, T>& out) const`; check "
                "the sizes in the signature, the const qualifier and the bool return type");
  static_assert(internal::IsCallableWith<F, Jet<kInputSize>, kInputSize, kOutputSize>::value,
                "cmc: the call operator must be a template on the scalar type T (cmc "
                "differentiates it with T = cmc::Jet<N>); use `using std::sin; sin(x)` rather "
                "than std::sin(x) inside it");
};

template <class F>
int InputSize(const F& f) {
  if constexpr (FunctorTraits<F>::kInputSize == Dynamic) {
    return f.input_size();
  } else {
    (void)f;
    return F::kInputSize;
  }
}

template <class F>
int OutputSize(const F& f) {
  if constexpr (FunctorTraits<F>::kOutputSize == Dynamic) {
    return f.output_size();
  } else {
    (void)f;
    return F::kOutputSize;
  }
}

/// y = f(x) in double.
template <class F>
EvalStatus Evaluate(const F& f, const Vector<FunctorTraits<F>::kInputSize>& x,
                    Vector<FunctorTraits<F>::kOutputSize>* y) {
  if (x.size() != InputSize(f)) return EvalStatus::kWrongSize;
  y->setConstant(OutputSize(f), std::numeric_limits<double>::quiet_NaN());
  if (!f(x, *y)) return EvalStatus::kFunctorFailed;
  if (y->size() != OutputSize(f)) return EvalStatus::kWrongSize;
  return internal::AllFinite(*y) ? EvalStatus::kOk : EvalStatus::kNonFinite;
}

/// y = f(x) and J_y_x = df/dx (Out x In) by forward-mode AD with In derivatives per scalar.
template <class F>
EvalStatus EvaluateJacobian(const F& f, const Vector<FunctorTraits<F>::kInputSize>& x,
                            Vector<FunctorTraits<F>::kOutputSize>* y,
                            Matrix<FunctorTraits<F>::kOutputSize, FunctorTraits<F>::kInputSize>*
                                J_y_x) {
  constexpr int In = FunctorTraits<F>::kInputSize;
  constexpr int Out = FunctorTraits<F>::kOutputSize;
  const int n = InputSize(f);
  const int m = OutputSize(f);
  if (x.size() != n) return EvalStatus::kWrongSize;
  if constexpr (internal::HasAnalyticJacobian<F, In, Out>::value) {
    y->setConstant(m, std::numeric_limits<double>::quiet_NaN());
    J_y_x->setConstant(m, n, std::numeric_limits<double>::quiet_NaN());
    if (!f.Jacobian(x, *y, *J_y_x)) return EvalStatus::kFunctorFailed;
    if (y->size() != m || J_y_x->rows() != m || J_y_x->cols() != n) return EvalStatus::kWrongSize;
    return internal::AllFinite(*y) && internal::AllFinite(*J_y_x) ? EvalStatus::kOk
                                                                  : EvalStatus::kNonFinite;
  }
  constexpr int MaxIn = internal::MaxInputSizeOf<F>::value;
  using J = Eigen::AutoDiffScalar<Eigen::Matrix<double, In, 1, Eigen::ColMajor, MaxIn, 1>>;
  Vector<In, J> xa(n);
  // Seeded in place: J(x_i, n, i) builds a temporary Jet and copies it (measured: 17% of the
  // instructions of a 12-variable Jacobian).
  for (int i = 0; i < n; ++i) {
    xa[i].value() = x[i];
    xa[i].derivatives().setZero(n);
    xa[i].derivatives()[i] = 1.0;
  }
  Vector<Out, J> ya(m);
  for (int i = 0; i < m; ++i) ya[i] = J(std::numeric_limits<double>::quiet_NaN());
  if (!f(xa, ya)) return EvalStatus::kFunctorFailed;
  if (ya.size() != m) return EvalStatus::kWrongSize;
  y->resize(m);
  J_y_x->resize(m, n);
  for (int i = 0; i < m; ++i) {
    (*y)[i] = ya[i].value();
    // A constant output carries an empty derivative vector under the Dynamic Jet.
    if (ya[i].derivatives().size() == n) {
      J_y_x->row(i) = ya[i].derivatives().transpose();
    } else if (ya[i].derivatives().size() == 0) {
      J_y_x->row(i).setZero();
    } else {
      return EvalStatus::kWrongSize;
    }
  }
  if (!internal::AllFinite(*y) || !internal::AllFinite(*J_y_x)) return EvalStatus::kNonFinite;
  return EvalStatus::kOk;
}

/// Wraps a fixed-size functor so that it presents run-time sizes (kInputSize = kOutputSize =
/// Dynamic). Used for Dynamic-size blocks and for the Dynamic twins in the benchmarks.
template <class F>
struct DynamicFunctor {
  static constexpr int kInputSize = Dynamic;
  static constexpr int kOutputSize = Dynamic;
  F functor;
  int input_size() const { return InputSize(functor); }
  int output_size() const { return OutputSize(functor); }
  template <class T>
  bool operator()(const Vector<Dynamic, T>& x, Vector<Dynamic, T>& out) const {
    constexpr int In = F::kInputSize;
    constexpr int Out = F::kOutputSize;
    if (x.size() != input_size()) return false;
    Vector<In, T> xf = x;
    Vector<Out, T> yf(output_size());
    const bool ok = functor(xf, yf);
    out = yf;
    return ok;
  }
};

template <class F>
DynamicFunctor<F> AsDynamic(F f) {
  return DynamicFunctor<F>{std::move(f)};
}

}  // namespace cmc
