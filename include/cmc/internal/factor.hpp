// cmc/internal/factor.hpp: factors over several variable blocks (the pieces of a cmc::Problem),
// their compile-time checks, and their evaluation by forward-mode AD over the factor's own
// blocks only. Included by cmc/problem.hpp; see that header and docs/problem.md for the user
// view.
//
//   struct Spring {                                   // r = a - b, a and b in R^3
//     static constexpr int kOutputSize = 3;
//     using Blocks = cmc::BlockSizes<3, 3>;           // sizes of the variables, in call order
//     template <class T>
//     bool operator()(const cmc::Vector<3, T>& a, const cmc::Vector<3, T>& b,
//                     cmc::Vector<3, T>& out) const {
//       out = a - b;
//       return true;
//     }
//   };
//
// The Jacobian comes from one call with T = cmc::Jet<3 + 3>: AD carries sum(N_i) derivatives,
// whatever the size of the problem the factor belongs to. A one-block functor in the form of
// cmc/functor.hpp (kInputSize, no Blocks) is a factor too: its Blocks are BlockSizes<kInputSize>.
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <cstddef>
#include <limits>
#include <tuple>
#include <type_traits>
#include <utility>
#include <vector>

#include "cmc/autodiff.hpp"
#include "cmc/functor.hpp"
#include "cmc/types.hpp"

namespace cmc {

namespace internal {

template <int... Ns>
constexpr int SumBlockSizes() {
  int total = 0;
  bool dynamic = false;
  ((Ns == Dynamic ? (dynamic = true) : (total += Ns, false)), ...);
  return dynamic ? Dynamic : total;
}

}  // namespace internal

/// The sizes of the variable blocks a factor reads, in the order of its call operator's
/// arguments: `using Blocks = cmc::BlockSizes<3, 6>;`. An entry may be cmc::Dynamic; the
/// factor then declares `int block_size(int k) const`.
template <int... Ns>
struct BlockSizes {
  static constexpr int kCount = static_cast<int>(sizeof...(Ns));
  static constexpr std::array<int, sizeof...(Ns)> kSizes{{Ns...}};
  /// Sum of the sizes (the AD derivative count), Dynamic if any block is.
  static constexpr int kTotal = internal::SumBlockSizes<Ns...>();
};

namespace internal {

template <class B>
struct IsBlockSizes : std::false_type {};
template <int... Ns>
struct IsBlockSizes<BlockSizes<Ns...>> : std::true_type {};

template <class F, class = void>
struct HasBlocksMember : std::false_type {};
template <class F>
struct HasBlocksMember<F, std::void_t<typename F::Blocks>> : std::true_type {};

template <class F, class = void>
struct HasBlockSizeFn : std::false_type {};
template <class F>
struct HasBlockSizeFn<F, std::void_t<decltype(std::declval<const F&>().block_size(0))>>
    : std::is_convertible<decltype(std::declval<const F&>().block_size(0)), int> {};

template <class F, class = void>
struct HasInputSizeFn : std::false_type {};
template <class F>
struct HasInputSizeFn<F, std::void_t<decltype(std::declval<const F&>().input_size())>>
    : std::is_convertible<decltype(std::declval<const F&>().input_size()), int> {};

template <class F, class = void>
struct HasOutputSizeFn : std::false_type {};
template <class F>
struct HasOutputSizeFn<F, std::void_t<decltype(std::declval<const F&>().output_size())>>
    : std::is_convertible<decltype(std::declval<const F&>().output_size()), int> {};

// The block list of F: F::Blocks, else BlockSizes<F::kInputSize> for a one-block functor, else
// a placeholder so that only the first missing-member message is printed.
template <class F, bool kHasBlocks = HasBlocksMember<F>::value,
          bool kHasInput = HasInputSize<F>::value>
struct BlocksOf {
  using type = BlockSizes<1>;
};
template <class F, bool kHasInput>
struct BlocksOf<F, true, kHasInput> {
  using type = typename F::Blocks;
};
template <class F>
struct BlocksOf<F, false, true> {
  using type = BlockSizes<F::kInputSize>;
};

template <class F, bool = HasOutputSize<F>::value>
struct OutputSizeOf {
  static constexpr int value = 1;  // placeholder after the missing-member message
};
template <class F>
struct OutputSizeOf<F, true> {
  static constexpr int value = F::kOutputSize;
};

template <class F, int kTotal, class = void>
struct MaxJetSizeOf {
  static constexpr int value = kTotal;
};
template <class F, int kTotal>
struct MaxJetSizeOf<F, kTotal, std::void_t<decltype(F::kMaxInputSize)>> {
  static constexpr int value = kTotal == Dynamic ? F::kMaxInputSize : kTotal;
};

template <class B>
struct BlockSizesValid;
template <int... Ns>
struct BlockSizesValid<BlockSizes<Ns...>> {
  static constexpr bool value = ((Ns == Dynamic || Ns > 0) && ...);
};
template <class B>
struct HasDynamicBlock;
template <int... Ns>
struct HasDynamicBlock<BlockSizes<Ns...>> {
  static constexpr bool value = ((Ns == Dynamic) || ...);
};

template <class F, class T, class B, int Out, class = void>
struct IsFactorCallable : std::false_type {};
template <class F, class T, int... Ns, int Out>
struct IsFactorCallable<F, T, BlockSizes<Ns...>, Out,
                        std::void_t<decltype(std::declval<const F&>()(
                            std::declval<const Vector<Ns, T>&>()...,
                            std::declval<Vector<Out, T>&>()))>>
    : std::is_convertible<decltype(std::declval<const F&>()(
                              std::declval<const Vector<Ns, T>&>()...,
                              std::declval<Vector<Out, T>&>())),
                          bool> {};

/// The AD scalar of a factor whose blocks sum to S (at most MaxS when S is Dynamic). With S
/// fixed this is exactly cmc::Jet<S>.
template <int S, int MaxS>
using FactorJet =
    Eigen::AutoDiffScalar<Eigen::Matrix<double, S, 1, Eigen::ColMajor, NonZeroBound(S, MaxS), 1>>;

}  // namespace internal

/// Compile-time facts about a factor type, with the checks that give `cmc:` messages. Each
/// check is guarded by the ones before it, so a broken factor prints one message, not a cascade.
template <class F>
struct FactorTraits {
 private:
  static constexpr bool kHasShape =
      internal::HasBlocksMember<F>::value || internal::HasInputSize<F>::value;
  static constexpr bool kHasOutput = internal::HasOutputSize<F>::value;
  using RawBlocks = typename internal::BlocksOf<F>::type;
  static constexpr bool kBlocksType = internal::IsBlockSizes<RawBlocks>::value;

 public:
  static_assert(kHasShape,
                "cmc: a factor must declare `using Blocks = cmc::BlockSizes<N0, N1, ...>;` (the "
                "size of each variable it reads, in call order), or `static constexpr int "
                "kInputSize = N;` when it reads one variable");
  static_assert(kHasOutput,
                "cmc: a factor must declare `static constexpr int kOutputSize = <rows>;` (or "
                "cmc::Dynamic plus `int output_size() const`)");
  static_assert(kBlocksType,
                "cmc: a factor's `Blocks` must be cmc::BlockSizes<N0, N1, ...>, one size per "
                "variable block");

  using Blocks = std::conditional_t<kBlocksType, RawBlocks, BlockSizes<1>>;
  static constexpr int kNumBlocks = Blocks::kCount;
  static constexpr int kOutputSize = internal::OutputSizeOf<F>::value;

  static_assert(kNumBlocks > 0,
                "cmc: a factor must read at least one variable: its cmc::BlockSizes<> is empty");
  static_assert(internal::BlockSizesValid<Blocks>::value,
                "cmc: every entry of a factor's cmc::BlockSizes must be positive or cmc::Dynamic");
  static_assert(kOutputSize == Dynamic || kOutputSize >= 0,
                "cmc: a factor's kOutputSize must be non-negative or cmc::Dynamic");

  static constexpr bool kHasDynamicBlock = internal::HasDynamicBlock<Blocks>::value;
  static constexpr bool kBlockSizesKnown =
      !kHasDynamicBlock || internal::HasBlockSizeFn<F>::value ||
      (!internal::HasBlocksMember<F>::value && internal::HasInputSizeFn<F>::value);
  static_assert(kBlockSizesKnown,
                "cmc: a factor with a cmc::Dynamic block must declare `int block_size(int k) "
                "const` (the run-time size of block k; a one-block functor may declare `int "
                "input_size() const` instead)");
  static_assert(kOutputSize != Dynamic || internal::HasOutputSizeFn<F>::value,
                "cmc: a factor with kOutputSize = cmc::Dynamic must declare `int output_size() "
                "const`");

  /// Number of AD derivatives: the sum of the factor's own block sizes.
  static constexpr int kJetSize = Blocks::kTotal;
  /// Bound on kJetSize when it is Dynamic (`static constexpr int kMaxInputSize` on the factor);
  /// Dynamic when unbounded (the derivative vectors are then on the heap).
  static constexpr int kMaxJetSize = internal::MaxJetSizeOf<F, kJetSize>::value;
  using Jet = internal::FactorJet<kJetSize, kMaxJetSize>;

 private:
  static constexpr bool kShapeOk =
      kHasShape && kHasOutput && kBlocksType && kNumBlocks > 0 &&
      internal::BlockSizesValid<Blocks>::value && (kOutputSize == Dynamic || kOutputSize >= 0) &&
      kBlockSizesKnown && (kOutputSize != Dynamic || internal::HasOutputSizeFn<F>::value);
  static constexpr bool kCallableDouble =
      std::conjunction<std::bool_constant<kShapeOk>,
                       internal::IsFactorCallable<F, double, Blocks, kOutputSize>>::value;
  static constexpr bool kCallableJet =
      std::conjunction<std::bool_constant<kCallableDouble>,
                       internal::IsFactorCallable<F, Jet, Blocks, kOutputSize>>::value;

 public:
  static_assert(!kShapeOk || kCallableDouble,
                "cmc: the factor needs `template <class T> bool operator()(const cmc::Vector<N0, "
                "T>& b0, const cmc::Vector<N1, T>& b1, ..., cmc::Vector<kOutputSize, T>& out) "
                "const`: one const block per entry of Blocks, in order, then the output; check "
                "the sizes in the signature, the const qualifier and the bool return type");
  static_assert(!kCallableDouble || kCallableJet,
                "cmc: the factor's call operator must be a template on the scalar type T (cmc "
                "differentiates it with T = a Jet over the factor's own blocks); use `using "
                "std::sin; sin(x)` rather than std::sin(x) inside it");

  /// True when every check above passed (used to stop further instantiation).
  static constexpr bool kValid = kCallableJet;
};

/// Run-time size of block k of f (its BlockSizes entry, or block_size(k) / input_size() for a
/// Dynamic entry).
template <class F>
int FactorBlockSize(const F& f, int k) {
  using Blocks = typename FactorTraits<F>::Blocks;
  const int size = Blocks::kSizes[static_cast<std::size_t>(k)];
  if (size != Dynamic) return size;
  if constexpr (internal::HasBlockSizeFn<F>::value) {
    return f.block_size(k);
  } else if constexpr (internal::HasInputSizeFn<F>::value) {
    return f.input_size();
  } else {
    (void)f;
    return -1;
  }
}

/// Run-time output size of f.
template <class F>
int FactorOutputSize(const F& f) {
  if constexpr (FactorTraits<F>::kOutputSize == Dynamic) {
    return f.output_size();
  } else {
    (void)f;
    return FactorTraits<F>::kOutputSize;
  }
}

namespace internal {

/// A factor with its type erased, so that one Problem holds factors of many types. Blocks are
/// found at base + offsets[k]: the same object evaluates on the flat point of the whole problem
/// (global offsets) and on one component's point (local offsets). The factor and this object
/// are immutable: concurrent calls are safe.
class FactorBase {
 public:
  virtual ~FactorBase() = default;
  /// out: num_rows values. J_out_x: nullptr for values only, else num_rows x num_columns,
  /// row-major (block k in columns [column_offset_k, column_offset_k + size_k)).
  virtual EvalStatus Evaluate(const double* base, const int* offsets, double* out,
                              double* J_out_x) const = 0;
  /// |out|_inf for an equality, max(max(-out), 0) for an inequality; +inf when the factor
  /// cannot be evaluated. No heap use for a fixed output size.
  virtual double Violation(const double* base, const int* offsets, bool inequality) const = 0;
};

template <class V>
void SeedJets(const double* values, int n, int column, int total, V* jets) {
  jets->resize(n);
  // Seeded in place rather than from a temporary Jet (cmc/functor.hpp measured the copies).
  for (int i = 0; i < n; ++i) {
    (*jets)[i].value() = values[i];
    (*jets)[i].derivatives().setZero(total);
    (*jets)[i].derivatives()[column + i] = 1.0;
  }
}

inline bool AllFinite(const double* v, int n) {
  for (int i = 0; i < n; ++i) {
    if (!std::isfinite(v[i])) return false;
  }
  return true;
}

template <class F>
class FactorModel final : public FactorBase {
 public:
  using Traits = FactorTraits<F>;
  using Blocks = typename Traits::Blocks;
  static constexpr int kNumBlocks = Traits::kNumBlocks;
  static constexpr int kOut = Traits::kOutputSize;
  // The hand-written Jacobian of a one-block functor in the form of cmc/functor.hpp
  // (kInputSize) replaces AD here too, evaluated as cmc::EvaluateJacobian evaluates it.
  static constexpr bool kAnalytic = kNumBlocks == 1 && HasInputSize<F>::value &&
                                    HasAnalyticJacobian<F, Blocks::kSizes[0], kOut>::value;

  /// sizes: the run-time block sizes, already checked against the variables by the Problem.
  FactorModel(F f, const std::array<int, kNumBlocks>& sizes, int rows)
      : f_(std::move(f)), sizes_(sizes), rows_(rows) {
    int column = 0;
    for (int k = 0; k < kNumBlocks; ++k) {
      columns_[static_cast<std::size_t>(k)] = column;
      column += sizes_[static_cast<std::size_t>(k)];
    }
    cols_ = column;
  }

  EvalStatus Evaluate(const double* base, const int* offsets, double* out,
                      double* J_out_x) const override {
    // A functor's run-time sizes could have changed since it was added (a size read through a
    // pointer); the layout of the problem could not, so the two must still agree.
    if (FactorOutputSize(f_) != rows_) return EvalStatus::kWrongSize;
    for (int k = 0; k < kNumBlocks; ++k) {
      if (FactorBlockSize(f_, k) != sizes_[static_cast<std::size_t>(k)]) {
        return EvalStatus::kWrongSize;
      }
    }
    if (J_out_x == nullptr) {
      return Values(base, offsets, out, std::make_index_sequence<kNumBlocks>{});
    }
    if constexpr (kAnalytic) {
      return AnalyticJacobian(base, offsets, out, J_out_x);
    } else {
      return Jacobian(base, offsets, out, J_out_x, std::make_index_sequence<kNumBlocks>{});
    }
  }

  double Violation(const double* base, const int* offsets, bool inequality) const override {
    std::array<double, (kOut == Dynamic || kOut <= 0) ? 1 : kOut> fixed{};
    std::vector<double> dynamic;
    double* out = fixed.data();
    if constexpr (kOut == Dynamic) {
      dynamic.resize(static_cast<std::size_t>(rows_ > 0 ? rows_ : 1));
      out = dynamic.data();
    }
    if (Evaluate(base, offsets, out, nullptr) != EvalStatus::kOk) {
      return std::numeric_limits<double>::infinity();
    }
    double v = 0.0;
    for (int i = 0; i < rows_; ++i) {
      v = std::max(v, inequality ? -out[i] : std::abs(out[i]));
    }
    return v;
  }

  const F& functor() const { return f_; }

 private:
  template <std::size_t... I>
  EvalStatus Values(const double* base, const int* offsets, double* out,
                    std::index_sequence<I...>) const {
    std::tuple<Vector<Blocks::kSizes[I]>...> x(
        Eigen::Map<const Vector<Blocks::kSizes[I]>>(base + offsets[I], sizes_[I])...);
    Vector<kOut> y;
    y.setConstant(rows_, std::numeric_limits<double>::quiet_NaN());
    const bool ok = std::apply(
        [&](const auto&... blocks) { return static_cast<bool>(f_(blocks..., y)); }, x);
    if (!ok) return EvalStatus::kFunctorFailed;
    if (y.size() != rows_) return EvalStatus::kWrongSize;
    for (int i = 0; i < rows_; ++i) out[i] = y[i];
    return AllFinite(out, rows_) ? EvalStatus::kOk : EvalStatus::kNonFinite;
  }

  template <std::size_t... I>
  EvalStatus Jacobian(const double* base, const int* offsets, double* out, double* J,
                      std::index_sequence<I...>) const {
    using Jt = typename Traits::Jet;
    std::tuple<Vector<Blocks::kSizes[I], Jt>...> x;
    (SeedJets(base + offsets[I], sizes_[I], columns_[I], cols_, &std::get<I>(x)), ...);
    Vector<kOut, Jt> y;
    y.resize(rows_);
    for (int i = 0; i < rows_; ++i) y[i] = Jt(std::numeric_limits<double>::quiet_NaN());
    const bool ok = std::apply(
        [&](const auto&... blocks) { return static_cast<bool>(f_(blocks..., y)); }, x);
    if (!ok) return EvalStatus::kFunctorFailed;
    if (y.size() != rows_) return EvalStatus::kWrongSize;
    for (int i = 0; i < rows_; ++i) {
      out[i] = y[i].value();
      const auto& d = y[i].derivatives();
      double* row = J + static_cast<std::ptrdiff_t>(i) * cols_;
      if (d.size() == cols_) {
        for (int j = 0; j < cols_; ++j) row[j] = d[j];
      } else if (d.size() == 0) {
        // A constant output carries an empty derivative vector under a Dynamic Jet.
        for (int j = 0; j < cols_; ++j) row[j] = 0.0;
      } else {
        return EvalStatus::kWrongSize;
      }
    }
    if (!AllFinite(out, rows_) || !AllFinite(J, rows_ * cols_)) return EvalStatus::kNonFinite;
    return EvalStatus::kOk;
  }

  EvalStatus AnalyticJacobian(const double* base, const int* offsets, double* out,
                              double* J) const {
    constexpr int In = Blocks::kSizes[0];
    const Vector<In> x = Eigen::Map<const Vector<In>>(base + offsets[0], sizes_[0]);
    Vector<kOut> y;
    Matrix<kOut, In> J_y_x;
    const EvalStatus s = cmc::EvaluateJacobian(f_, x, &y, &J_y_x);
    if (s != EvalStatus::kOk) return s;
    for (int i = 0; i < rows_; ++i) {
      out[i] = y[i];
      for (int j = 0; j < cols_; ++j) J[static_cast<std::ptrdiff_t>(i) * cols_ + j] = J_y_x(i, j);
    }
    return EvalStatus::kOk;
  }

  F f_;
  std::array<int, kNumBlocks> sizes_;
  std::array<int, kNumBlocks> columns_{};
  int rows_ = 0;
  int cols_ = 0;
};

}  // namespace internal
}  // namespace cmc
