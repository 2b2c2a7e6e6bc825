// cmc/problem.hpp: a factor-graph problem builder. Variables are blocks with compile-time sizes;
// factors are functors over a few blocks; cmc finds the constraint-connected components (each
// one a CMC) by itself and evaluates each component's rows and sparse Jacobian on its own.
//
//   struct Link {                                        // h = |a - b|^2 - 1 (two blocks)
//     static constexpr int kOutputSize = 1;
//     using Blocks = cmc::BlockSizes<3, 3>;
//     template <class T>
//     bool operator()(const cmc::Vector<3, T>& a, const cmc::Vector<3, T>& b,
//                     cmc::Vector<1, T>& h) const {
//       h[0] = (a - b).squaredNorm() - 1.0;
//       return true;
//     }
//   };
//
//   cmc::Problem problem;
//   auto p = problem.AddVariable<3>(cmc::Vector<3>(0, 0, 0));
//   auto q = problem.AddVariable<3>(cmc::Vector<3>(1, 0, 0));
//   problem.AddEquality(Link{}, p, q);                   // p, q: one component
//   problem.AddCost(Spring{}, 0.1, p, q);  // Spring: a (3, 3) residual; 0.5 |r / 0.1|^2
//   std::string why;
//   if (!problem.Finalize(&why)) { /* why says which Add went wrong */ }
//   cmc::ComponentEvaluation eval;                       // reused buffers, one per component
//   problem.EvaluateComponent(0, problem.initial_point(), &eval);  // eval.h, eval.J_h_x (sparse)
//
// Invariants:
//  1. AD runs over the sum of a factor's own block sizes (cmc::Jet<N0 + N1 + ...>), never over
//     the problem's size; a factor's Jacobian block k is columns [column_offsets[k], +N_k).
//  2. Components are the connected components of the graph whose edges are the equality and
//     inequality factors. They are numbered by their smallest variable id; within one, variables
//     are in increasing id (that is the component's local point) and factors in increasing id
//     (that is the order of its rows). Variables in no constraint are free. Cost factors join
//     nothing.
//  3. The flat point x stacks all variables in id order (variable_offset(v)).
//  4. All evaluation is const and touches only the evaluation object passed in: two threads may
//     evaluate (different or equal) components at once, each with its own object. The functors'
//     call operators must therefore not modify shared state.
//  5. Failures are statuses: a bad Add records a BuildStatus and a message (IsValid, errors());
//     a factor that returns false, writes NaN/Inf, leaves an output unwritten or changes its
//     run-time size gives an EvalStatus and the id of the failing factor. Nothing throws.
// Common mistakes: calling an Evaluate* that needs components before Finalize (kWrongSize);
// sharing one ComponentEvaluation between threads; reading a failed evaluation's values.
#pragma once

#include <algorithm>
#include <array>
#include <atomic>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <memory>
#include <string>
#include <type_traits>
#include <utility>
#include <vector>

#include <Eigen/Core>
#include <Eigen/SparseCore>

#include "cmc/functor.hpp"
#include "cmc/internal/disjoint_sets.hpp"
#include "cmc/internal/factor.hpp"
#include "cmc/internal/pose.hpp"
#include "cmc/sparse/parallel.hpp"
#include "cmc/types.hpp"

namespace cmc {

enum class FactorKind {
  kEquality,    // h(blocks) = 0
  kInequality,  // g(blocks) >= 0
  kCost,        // 0.5 |r(blocks) / sigma|^2
};

inline const char* ToString(FactorKind k) {
  switch (k) {
    case FactorKind::kEquality: return "equality";
    case FactorKind::kInequality: return "inequality";
    case FactorKind::kCost: return "cost";
  }
  return "unknown";
}

/// Outcome of one Add* call (the rejected factor or variable is not added).
enum class BuildStatus {
  kOk,
  kInvalidVariable,    // a handle is default-constructed (or came from a failed AddVariable)
  kForeignVariable,    // a handle was returned by another Problem
  kRepeatedVariable,   // one factor names the same variable in two blocks
  kBlockSizeMismatch,  // a block's run-time size (BlockSizes entry, block_size(k)) differs from
                       // the variable's size or is not positive, or the blocks' sum exceeds
                       // the factor's kMaxInputSize
  kBadOutputSize,      // output_size() < 0
  kBadSigma,           // a cost's sigma is not finite and positive
  kBadInitialValue,    // AddVariable: empty, not a column, wrong run-time size, or NaN/Inf
  kBadBounds,          // AddBounds: wrong size, NaN, or a lower bound above its upper bound
};

inline const char* ToString(BuildStatus s) {
  switch (s) {
    case BuildStatus::kOk: return "ok";
    case BuildStatus::kInvalidVariable: return "invalid variable handle";
    case BuildStatus::kForeignVariable: return "variable handle from another problem";
    case BuildStatus::kRepeatedVariable: return "factor reads the same variable twice";
    case BuildStatus::kBlockSizeMismatch: return "block size differs from the variable's size";
    case BuildStatus::kBadOutputSize: return "negative output size";
    case BuildStatus::kBadSigma: return "sigma is not finite and positive";
    case BuildStatus::kBadInitialValue: return "bad initial value";
    case BuildStatus::kBadBounds: return "bad bounds";
  }
  return "unknown";
}

class Problem;

/// A handle to a variable of a Problem: its id, and its size at compile time when fixed.
/// Cheap to copy. A default-constructed handle is invalid.
template <int N>
class Variable {
  static_assert(N == Dynamic || N > 0, "cmc: a variable's size must be positive or cmc::Dynamic");

 public:
  static constexpr int kSize = N;
  Variable() = default;
  int id() const { return id_; }
  int size() const { return size_; }
  bool valid() const { return id_ >= 0; }

 private:
  friend class Problem;
  Variable(int id, int size, std::uint64_t owner) : id_(id), size_(size), owner_(owner) {}
  int id_ = -1;
  int size_ = N == Dynamic ? 0 : N;
  std::uint64_t owner_ = 0;
};

/// What an Add* call returns: the factor's id, or -1 with the reason.
struct FactorId {
  int id = -1;
  BuildStatus status = BuildStatus::kOk;
  bool ok() const { return status == BuildStatus::kOk; }
};

/// One factor as the problem stores it.
struct FactorInfo {
  FactorKind kind = FactorKind::kEquality;
  std::vector<int> variables;       // variable ids, in block order
  std::vector<int> block_sizes;     // run-time sizes, in block order
  std::vector<int> column_offsets;  // first column of each block in the factor's Jacobian
  int num_rows = 0;                 // output size
  int num_columns = 0;              // sum of block sizes = number of AD derivatives
  double sigma = 1.0;               // costs only
  int component = -1;   // constraints, after Finalize: the component; -1 for costs
  int row_offset = -1;  // constraints, after Finalize: first row in the component's h or g;
                        // costs: first row in CostEvaluation::residuals
  int cost_index = -1;  // costs: index into Problem::costs()
};

/// A constraint-connected component: one CMC. Its point is its variables stacked in id order.
struct Component {
  std::vector<int> variables;           // increasing ids
  std::vector<int> variable_offsets;    // offset of each variable in the component's point
  int ambient_size = 0;                 // sum of the variables' sizes
  int num_equalities = 0;               // rows of h
  int num_inequalities = 0;             // rows of g
  std::vector<int> equality_factors;    // increasing factor ids; their rows stacked in order
  std::vector<int> inequality_factors;  // likewise for g
  std::vector<int> costs;               // indices into Problem::costs() that touch it
  int num_nonzeros_h = 0;               // entries of J_h_x (dense blocks of the factors)
  int num_nonzeros_g = 0;
};

/// A cost factor and where it reaches.
struct CostFactor {
  int factor = -1;                  // factor id
  int row_offset = 0;               // first row in CostEvaluation::residuals
  int num_rows = 0;
  std::vector<int> components;      // after Finalize: components it touches, increasing
  std::vector<int> free_variables;  // after Finalize: free variables it reads, increasing
};

/// The rows of one component at a point, and their Jacobians with respect to the component's
/// own point (columns: Component::variable_offsets). Reused across calls: after the first
/// evaluation of a component, later ones write into the same storage and make no heap
/// allocation when the component's factors have fixed sizes. Keep one per component (and per
/// thread): switching it to another component rebuilds the sparsity pattern.
class ComponentEvaluation {
 public:
  Eigen::VectorXd h;                                     // equality rows, in factor order
  Eigen::VectorXd g;                                     // inequality rows, in factor order
  Eigen::SparseMatrix<double, Eigen::RowMajor> J_h_x;    // num_equalities x ambient_size
  Eigen::SparseMatrix<double, Eigen::RowMajor> J_g_x;    // num_inequalities x ambient_size
  EvalStatus status = EvalStatus::kOk;
  int failed_factor = -1;  // the factor behind a failure; -1 for a bad call (size, index)

  /// The component these buffers are laid out for (-1 before the first evaluation).
  int component() const { return component_; }

 private:
  friend class Problem;
  std::uint64_t owner_ = 0;
  std::uint64_t revision_ = 0;
  int component_ = -1;
  std::vector<double> scratch_;
};

/// Every cost factor at a point: whitened residuals r_k / sigma_k stacked in cost order, and
/// each cost's whitened Jacobian as one dense block per variable. Reused across calls like
/// ComponentEvaluation.
class CostEvaluation {
 public:
  using Block = Eigen::Map<const Eigen::Matrix<double, Dynamic, Dynamic, Eigen::RowMajor>, 0,
                           Eigen::OuterStride<>>;

  Eigen::VectorXd residuals;  // sum over costs of num_rows, whitened
  double cost = 0.0;          // 0.5 |residuals|^2
  EvalStatus status = EvalStatus::kOk;
  int failed_factor = -1;

  int num_costs() const { return static_cast<int>(rows_.size()); }
  /// Whitened residual of cost k (an index into Problem::costs()).
  auto Residual(int k) const { return residuals.segment(row_offset_[At(k)], rows_[At(k)]); }
  /// Whitened Jacobian of cost k with respect to all its blocks: num_rows x num_columns.
  Block Jacobian(int k) const {
    return Block(jacobians_.data() + jacobian_offset_[At(k)], rows_[At(k)], cols_[At(k)],
                 Eigen::OuterStride<>(cols_[At(k)]));
  }
  /// Whitened Jacobian of cost k with respect to its block b: num_rows x block_sizes[b].
  Block JacobianBlock(int k, int b) const {
    const std::size_t i = static_cast<std::size_t>(block_start_[At(k)] + b);
    return Block(jacobians_.data() + jacobian_offset_[At(k)] + block_column_[i], rows_[At(k)],
                 block_size_[i], Eigen::OuterStride<>(cols_[At(k)]));
  }

 private:
  friend class Problem;
  static std::size_t At(int k) { return static_cast<std::size_t>(k); }
  std::uint64_t owner_ = 0;
  std::uint64_t revision_ = 0;
  std::vector<double> jacobians_;
  std::vector<int> row_offset_, rows_, cols_, jacobian_offset_, block_start_;
  std::vector<int> block_column_, block_size_;
  // Problem::EvaluateCosts on several threads: each chunk's failing cost and its status.
  std::vector<int> chunk_failed_;
  std::vector<EvalStatus> chunk_status_;
};

namespace internal {

template <class V>
struct IsVariable : std::false_type {};
template <int N>
struct IsVariable<Variable<N>> : std::true_type {};

// Its template arguments name the block, so the compiler's "required from" line says which
// block and which sizes disagree.
template <int kBlock, int kFactorBlockSize, int kVariableSize>
struct BlockSizeCheck {
  static constexpr bool value = kFactorBlockSize == Dynamic || kVariableSize == Dynamic ||
                                kFactorBlockSize == kVariableSize;
  static_assert(value,
                "cmc: a variable's size differs from the size the factor's Blocks declare at the "
                "same position (this check's template arguments: block index, factor's block "
                "size, variable's size)");
};

template <class Blocks, class Seq, class... Vs>
struct BlocksMatch;
template <class Blocks, std::size_t... I, class... Vs>
struct BlocksMatch<Blocks, std::index_sequence<I...>, Vs...> {
  static constexpr bool value =
      (BlockSizeCheck<static_cast<int>(I), Blocks::kSizes[I], Vs::kSize>::value && ...);
};

struct HandleRef {
  int id;
  int size;
  std::uint64_t owner;
};

// The finite bounds of one variable as rows sign_r (x[index_r] - value_r) >= 0 (built by
// Problem::AddBounds). The analytic Jacobian makes the rows unit vectors without AD.
template <int N>
struct VariableBounds {
  static constexpr int kInputSize = N;
  static constexpr int kOutputSize = Dynamic;
  int size = N == Dynamic ? 0 : N;
  std::vector<int> index;
  std::vector<double> sign, value;

  void Add(int i, double s, double v) {
    index.push_back(i);
    sign.push_back(s);
    value.push_back(v);
  }
  int input_size() const { return size; }
  int output_size() const { return static_cast<int>(index.size()); }

  template <class T>
  bool operator()(const Vector<N, T>& x, Vector<Dynamic, T>& g) const {
    if (x.size() != size) return false;
    g.resize(output_size());
    for (std::size_t r = 0; r < index.size(); ++r)
      g[static_cast<Eigen::Index>(r)] = sign[r] * (x[index[r]] - value[r]);
    return true;
  }
  bool Jacobian(const Vector<N>& x, Vector<Dynamic>& g, Matrix<Dynamic, N>& J) const {
    if (!(*this)(x, g)) return false;
    J.setZero(output_size(), size);
    for (std::size_t r = 0; r < index.size(); ++r)
      J(static_cast<Eigen::Index>(r), index[r]) = sign[r];
    return true;
  }
};

// A constraint factor's rows as a least-squares residual (see Problem::Relaxed):
// r_i = scale c_i - shift_i, or, with hinge, min(scale c_i - shift_i, 0).
class RelaxedFactor final : public FactorBase {
 public:
  RelaxedFactor(std::shared_ptr<const FactorBase> inner, int rows, int cols, bool hinge,
                double scale, std::vector<double> shift)
      : inner_(std::move(inner)), rows_(rows), cols_(cols), hinge_(hinge), scale_(scale),
        shift_(std::move(shift)) {}

  EvalStatus Evaluate(const double* base, const int* offsets, double* out,
                      double* J_out_x) const override {
    const EvalStatus s = inner_->Evaluate(base, offsets, out, J_out_x);
    if (s != EvalStatus::kOk) return s;
    for (int i = 0; i < rows_; ++i) {
      const double v = scale_ * out[i] - (shift_.empty() ? 0.0 : shift_[At(i)]);
      const bool off = hinge_ && v >= 0.0;  // a satisfied inequality adds nothing
      out[i] = off ? 0.0 : v;
      if (J_out_x == nullptr) continue;
      double* row = J_out_x + static_cast<std::ptrdiff_t>(i) * cols_;
      for (int j = 0; j < cols_; ++j) row[j] = off ? 0.0 : scale_ * row[j];
    }
    return EvalStatus::kOk;
  }
  double Violation(const double* base, const int* offsets, bool) const override {
    // A cost has no violation of its own; this is |r|_inf, for completeness.
    std::vector<double> out(At(rows_ > 0 ? rows_ : 1));
    if (Evaluate(base, offsets, out.data(), nullptr) != EvalStatus::kOk)
      return std::numeric_limits<double>::infinity();
    double v = 0.0;
    for (int i = 0; i < rows_; ++i) v = std::max(v, std::abs(out[At(i)]));
    return v;
  }

 private:
  static std::size_t At(int i) { return static_cast<std::size_t>(i); }
  std::shared_ptr<const FactorBase> inner_;
  int rows_, cols_;
  bool hinge_;
  double scale_;
  std::vector<double> shift_;
};

}  // namespace internal

/// One least-squares cost made of a constraint factor's rows c (Problem::Relaxed): the cost is
/// 0.5 |r / sigma|^2 with r_i = c_i / tolerance - shift_i, or, with hinge (for an inequality
/// c >= 0), r_i = min(c_i / tolerance - shift_i, 0).
struct PenaltyTerm {
  int factor = -1;            // a constraint factor of the source problem
  bool hinge = false;
  double tolerance = 1.0;     // c is measured in units of its tolerance
  double sigma = 1.0;         // 1 / sqrt(mu) for a penalty weight mu
  std::vector<double> shift;  // per row; empty: zero
};

class Problem {
 public:
  Problem() : serial_(NextSerial()) {}
  Problem(const Problem&) = delete;
  Problem& operator=(const Problem&) = delete;
  Problem(Problem&&) = default;
  Problem& operator=(Problem&&) = default;

  // ---------------------------------------------------------------- building

  /// A variable of N values (N fixed or cmc::Dynamic), starting at `initial`.
  template <int N, class Derived>
  Variable<N> AddVariable(const Eigen::MatrixBase<Derived>& initial) {
    static_assert(N == Dynamic || N > 0,
                  "cmc: AddVariable<N>: N must be positive or cmc::Dynamic");
    static_assert(Derived::ColsAtCompileTime == 1 || Derived::ColsAtCompileTime == Dynamic,
                  "cmc: a variable's initial value must be a column vector");
    static_assert(N == Dynamic || Derived::SizeAtCompileTime == Dynamic ||
                      Derived::SizeAtCompileTime == N,
                  "cmc: AddVariable<N>(initial): the initial value's compile-time size differs "
                  "from N");
    const int n = static_cast<int>(initial.size());
    std::string bad;
    if (initial.cols() != 1) {
      bad = "the initial value has " + std::to_string(initial.cols()) + " columns";
    } else if (n == 0) {
      bad = "the initial value is empty";
    } else if (N != Dynamic && n != N) {
      bad = "the initial value has " + std::to_string(n) + " entries, AddVariable<" +
            std::to_string(N) + "> needs " + std::to_string(N);
    } else if (!internal::AllFinite(initial)) {
      bad = "the initial value contains NaN or Inf";
    }
    if (!bad.empty()) {
      errors_.push_back("AddVariable (call #" + std::to_string(variable_calls_++) + "): " + bad);
      return Variable<N>();
    }
    ++variable_calls_;
    const int id = num_variables();
    var_sizes_.push_back(n);
    var_offsets_.push_back(ambient_size_);
    ambient_size_ += n;
    for (int i = 0; i < n; ++i) initial_.push_back(initial.coeff(i));
    Touch();
    return Variable<N>(id, n, serial_);
  }

  /// A variable whose size is that of `initial` (fixed when the vector type's size is).
  template <class Derived>
  Variable<Derived::SizeAtCompileTime> AddVariable(const Eigen::MatrixBase<Derived>& initial) {
    return AddVariable<Derived::SizeAtCompileTime>(initial);
  }

  /// A fixed-size variable starting at zero.
  template <int N>
  Variable<N> AddVariable() {
    static_assert(N != Dynamic,
                  "cmc: AddVariable<cmc::Dynamic>() needs an initial value, which gives its size: "
                  "AddVariable<cmc::Dynamic>(Eigen::VectorXd::Zero(n))");
    return AddVariable<N>(Vector<N>::Zero());
  }

  /// h(blocks) = 0. Pass one handle per entry of the factor's Blocks, in call order.
  template <class F, class... Vs>
  FactorId AddEquality(F f, const Vs&... variables) {
    return AddFactor(FactorKind::kEquality, std::move(f), 1.0, variables...);
  }

  /// g(blocks) >= 0.
  template <class F, class... Vs>
  FactorId AddInequality(F f, const Vs&... variables) {
    return AddFactor(FactorKind::kInequality, std::move(f), 1.0, variables...);
  }

  /// lower <= v <= upper, entry by entry; -infinity / +infinity mean "no bound". One
  /// inequality factor whose rows (one per finite bound: x_i - lower_i, then upper_i - x_i)
  /// are unit vectors, evaluated without AD. Bounds with no finite entry add nothing (the
  /// returned id is -1, the status kOk); a wrong size, a NaN or lower_i >= upper_i is
  /// rejected with kBadBounds.
  template <int N, class L, class U>
  FactorId AddBounds(const Variable<N>& v, const Eigen::MatrixBase<L>& lower,
                     const Eigen::MatrixBase<U>& upper) {
    constexpr double kInf = std::numeric_limits<double>::infinity();
    const int call = factor_calls_;
    auto reject = [&](const std::string& message) {
      ++factor_calls_;
      errors_.push_back("AddBounds (factor call #" + std::to_string(call) + "): " + message);
      return FactorId{-1, BuildStatus::kBadBounds};
    };
    internal::VariableBounds<N> bounds;
    // An invalid handle is reported by AddFactor, as for any factor.
    if (!v.valid()) return AddFactor(FactorKind::kInequality, std::move(bounds), 1.0, v);
    const int n = v.size();
    if (lower.size() != n || upper.size() != n || lower.cols() != 1 || upper.cols() != 1) {
      return reject("the variable has " + std::to_string(n) + " entries, the bounds " +
                    std::to_string(lower.size()) + " and " + std::to_string(upper.size()));
    }
    bounds.size = n;
    for (int i = 0; i < n; ++i) {
      const double lo = static_cast<double>(lower.coeff(i));
      const double hi = static_cast<double>(upper.coeff(i));
      // lo >= hi covers lo = +inf and hi = -inf, and lo == hi: two opposite active rows have
      // dependent gradients (no strict interior); a fixed entry is an equality.
      if (std::isnan(lo) || std::isnan(hi) || lo >= hi) {
        return reject("entry " + std::to_string(i) + ": the bounds [" + std::to_string(lo) +
                      ", " + std::to_string(hi) +
                      "] are NaN, reversed or equal (fix an entry with an equality)");
      }
      if (lo > -kInf) bounds.Add(i, 1.0, lo);
    }
    for (int i = 0; i < n; ++i) {
      const double hi = static_cast<double>(upper.coeff(i));
      if (hi < kInf) bounds.Add(i, -1.0, hi);
    }
    if (bounds.output_size() == 0) {
      ++factor_calls_;
      return FactorId{-1, BuildStatus::kOk};
    }
    return AddFactor(FactorKind::kInequality, std::move(bounds), 1.0, v);
  }

  /// The cost 0.5 |r(blocks) / sigma|^2 (sigma: the residual's standard deviation).
  template <class F, class Sigma, class... Vs>
  FactorId AddCost(F f, Sigma sigma, const Vs&... variables) {
    static_assert(std::is_arithmetic<Sigma>::value,
                  "cmc: AddCost(f, sigma, variables...): the second argument is sigma, the "
                  "residual's standard deviation (the cost is 0.5 |r / sigma|^2); pass 1.0 for "
                  "an unweighted residual");
    if constexpr (std::is_arithmetic<Sigma>::value) {
      return AddFactor(FactorKind::kCost, std::move(f), static_cast<double>(sigma),
                       variables...);
    } else {
      return FactorId{};
    }
  }

  /// The problem over the same variables, starting at x, with the same costs, in which the
  /// constraint factors named by `terms` become those costs (several terms may name one
  /// factor) and every other constraint factor stays a constraint. The factors are shared,
  /// not copied. Finalized; empty and invalid (errors()) if a term is bad. How the penalty,
  /// augmented Lagrangian and CM-Opt baselines of cmc/sparse/baselines.hpp are built.
  Problem Relaxed(const Eigen::Ref<const Eigen::VectorXd>& x,
                  const std::vector<PenaltyTerm>& terms) const {
    Problem out;
    std::vector<char> relaxed(factors_.size(), 0);
    for (const PenaltyTerm& t : terms) {
      const bool known = t.factor >= 0 && t.factor < num_factors() &&
                         factors_[At(t.factor)].kind != FactorKind::kCost;
      if (!known || !(t.tolerance > 0.0) || !(t.sigma > 0.0) || !std::isfinite(t.sigma) ||
          (!t.shift.empty() &&
           static_cast<int>(t.shift.size()) != factors_[At(t.factor)].num_rows)) {
        out.errors_.push_back("Relaxed: term for factor " + std::to_string(t.factor) +
                              " is not a constraint factor, or has a bad tolerance, sigma or "
                              "shift size");
        return out;
      }
      relaxed[At(t.factor)] = 1;
    }
    if (x.size() != ambient_size_) {
      out.errors_.push_back("Relaxed: x has the wrong size");
      return out;
    }
    out.var_sizes_ = var_sizes_;
    out.var_offsets_ = var_offsets_;
    out.ambient_size_ = ambient_size_;
    out.initial_.assign(x.data(), x.data() + x.size());
    out.variable_calls_ = num_variables();
    for (std::size_t id = 0; id < factors_.size(); ++id) {
      const FactorInfo& f = factors_[id];
      if (relaxed[id]) continue;
      out.AddModel(f.kind, f.sigma, f.variables, f.block_sizes, f.num_rows, models_[id]);
    }
    for (const PenaltyTerm& t : terms) {
      const FactorInfo& f = factors_[At(t.factor)];
      out.AddModel(FactorKind::kCost, t.sigma, f.variables, f.block_sizes, f.num_rows,
                   std::make_shared<internal::RelaxedFactor>(models_[At(t.factor)], f.num_rows,
                                                             f.num_columns, t.hinge,
                                                             1.0 / t.tolerance, t.shift));
    }
    out.factor_calls_ = out.num_factors();
    out.Finalize();
    return out;
  }

  /// True when every Add* so far succeeded; otherwise `why` gets the first error.
  bool IsValid(std::string* why = nullptr) const {
    if (errors_.empty()) return true;
    if (why != nullptr) {
      *why = errors_.front();
      if (errors_.size() > 1) {
        *why += " (and " + std::to_string(errors_.size() - 1) + " more; see Problem::errors())";
      }
    }
    return false;
  }
  /// Every build error, in the order the calls were made.
  const std::vector<std::string>& errors() const { return errors_; }

  /// Checks the problem (IsValid) and finds its components, free variables and the costs'
  /// reach; builds each component's sparsity pattern. Needed before anything per component.
  /// An Add* afterwards undoes it (call Finalize again).
  bool Finalize(std::string* why = nullptr);
  bool finalized() const { return finalized_; }

  // ---------------------------------------------------------------- sizes and structure

  int num_variables() const { return static_cast<int>(var_sizes_.size()); }
  /// Length of the flat point x (all variables in id order).
  int ambient_size() const { return ambient_size_; }
  int variable_size(int v) const { return var_sizes_[At(v)]; }
  int variable_offset(int v) const { return var_offsets_[At(v)]; }
  /// The initial values, stacked as the flat point.
  Eigen::VectorXd initial_point() const {
    return Eigen::Map<const Eigen::VectorXd>(initial_.data(), ambient_size_);
  }

  int num_factors() const { return static_cast<int>(factors_.size()); }
  const FactorInfo& factor(int id) const { return factors_[At(id)]; }
  const std::vector<CostFactor>& costs() const { return costs_; }
  /// Rows of CostEvaluation::residuals.
  int num_cost_rows() const { return num_cost_rows_; }

  /// After Finalize:
  int num_components() const { return static_cast<int>(components_.size()); }
  const Component& component(int c) const { return components_[At(c)]; }
  /// The component of variable v, -1 when v is free.
  int component_of(int v) const { return component_of_[At(v)]; }
  /// Offset of variable v in its component's point (-1 when free).
  int local_offset(int v) const { return local_offset_[At(v)]; }
  /// Variables in no equality or inequality: Euclidean blocks, in increasing id.
  const std::vector<int>& free_variables() const { return free_variables_; }

  /// The component's point y from the flat point x (false on bad sizes or index).
  bool GatherComponent(int c, const Eigen::Ref<const Eigen::VectorXd>& x,
                       Eigen::VectorXd* y) const;
  /// Writes the component's point y into its blocks of the flat point x.
  bool ScatterComponent(int c, const Eigen::Ref<const Eigen::VectorXd>& y,
                        Eigen::VectorXd* x) const;

  // ---------------------------------------------------------------- evaluation

  /// One factor's own output at the flat point x (costs: before the division by sigma) and,
  /// when J_out_x is given, its num_rows x num_columns Jacobian. Works before Finalize.
  EvalStatus EvaluateFactor(int id, const Eigen::Ref<const Eigen::VectorXd>& x,
                            Eigen::VectorXd* out, Eigen::MatrixXd* J_out_x = nullptr) const;

  /// A constraint factor at its component's own point y (after Finalize): its num_rows values
  /// into out and, when J_out_x is not null, its Jacobian into J_out_x (num_rows x num_columns,
  /// row-major, block k in columns [column_offsets[k], column_offsets[k] + block_sizes[k])).
  /// For per-factor work inside a component (cmc/sparse/constraint_curvature.hpp).
  EvalStatus EvaluateFactorLocal(int id, const Eigen::Ref<const Eigen::VectorXd>& y, double* out,
                                 double* J_out_x = nullptr) const {
    if (!finalized_ || id < 0 || id >= num_factors() || factors_[At(id)].component < 0 ||
        y.size() != components_[At(factors_[At(id)].component)].ambient_size)
      return EvalStatus::kWrongSize;
    return models_[At(id)]->Evaluate(y.data(), layouts_[At(id)].local_offsets.data(), out,
                                     J_out_x);
  }

  /// h, g of component c at the flat point x, and (when `jacobians`) J_h_x, J_g_x with respect
  /// to the component's point. Sets and returns eval->status.
  EvalStatus EvaluateComponent(int c, const Eigen::Ref<const Eigen::VectorXd>& x,
                               ComponentEvaluation* eval, bool jacobians = true) const {
    if (x.size() != ambient_size_) return Fail(eval, EvalStatus::kWrongSize);
    return EvaluateComponentImpl(c, x.data(), false, eval, jacobians);
  }
  /// The same at the component's own point y (size Component::ambient_size), as a retraction
  /// of this component alone needs.
  EvalStatus EvaluateComponentLocal(int c, const Eigen::Ref<const Eigen::VectorXd>& y,
                                    ComponentEvaluation* eval, bool jacobians = true) const {
    if (!finalized_ || c < 0 || c >= num_components() ||
        y.size() != components_[At(c)].ambient_size) {
      return Fail(eval, EvalStatus::kWrongSize);
    }
    return EvaluateComponentImpl(c, y.data(), true, eval, jacobians);
  }

  /// Every cost at the flat point x. Works before Finalize. With num_threads > 1 the costs are
  /// evaluated in parallel (each writes only its own rows), with the same result bitwise and
  /// the same failing factor (the first in cost order) as on one thread; a functor that
  /// throws gets its exception to the caller on any number of threads.
  EvalStatus EvaluateCosts(const Eigen::Ref<const Eigen::VectorXd>& x, CostEvaluation* eval,
                           bool jacobians = true, int num_threads = 1) const;

  /// max(|h|_inf, max(-g, 0)) over component c at the flat point x; +inf when a factor cannot
  /// be evaluated or the call is bad. No heap use for fixed-size factors.
  double MaxViolation(int c, const Eigen::Ref<const Eigen::VectorXd>& x) const {
    if (!finalized_ || c < 0 || c >= num_components() || x.size() != ambient_size_) {
      return std::numeric_limits<double>::infinity();
    }
    return ComponentViolation(c, x.data(), false);
  }
  /// The same at the component's own point y.
  double MaxViolationLocal(int c, const Eigen::Ref<const Eigen::VectorXd>& y) const {
    if (!finalized_ || c < 0 || c >= num_components() ||
        y.size() != components_[At(c)].ambient_size) {
      return std::numeric_limits<double>::infinity();
    }
    return ComponentViolation(c, y.data(), true);
  }
  /// Over every constraint of the problem (works before Finalize).
  double MaxViolation(const Eigen::Ref<const Eigen::VectorXd>& x) const {
    if (x.size() != ambient_size_) return std::numeric_limits<double>::infinity();
    double v = 0.0;
    for (std::size_t id = 0; id < factors_.size(); ++id) {
      if (factors_[id].kind == FactorKind::kCost) continue;
      v = std::max(v, models_[id]->Violation(x.data(), layouts_[id].global_offsets.data(),
                                             factors_[id].kind == FactorKind::kInequality));
    }
    return v;
  }

 private:
  struct Layout {
    std::vector<int> global_offsets;  // of each block in the flat point
    std::vector<int> local_offsets;   // of each block in its component's point (Finalize)
    std::vector<int> row_positions;   // of each block's first entry within a CSR row (Finalize)
    int jacobian_offset = 0;          // costs: start in CostEvaluation's Jacobian storage
  };
  struct Pattern {  // CSR index arrays of a component's J_h_x and J_g_x
    std::vector<int> h_outer, h_inner, g_outer, g_inner;
    std::size_t scratch = 0;  // largest num_rows * num_columns of its factors
  };

  static std::uint64_t NextSerial() {
    static std::atomic<std::uint64_t> counter{0};
    return ++counter;  // 0 marks "no problem" in handles and evaluation objects
  }
  static std::size_t At(int i) { return static_cast<std::size_t>(i); }

  // The layout changed: component structure and cached patterns are stale.
  void Touch() {
    ++revision_;
    finalized_ = false;
    components_.clear();
    patterns_.clear();
    component_of_.clear();
    local_offset_.clear();
    free_variables_.clear();
  }

  template <class F, class... Vs>
  FactorId AddFactor(FactorKind kind, F f, double sigma, const Vs&... variables) {
    using Traits = FactorTraits<F>;
    constexpr bool kHandles = (internal::IsVariable<Vs>::value && ...);
    static_assert(kHandles,
                  "cmc: after the factor (and sigma, for AddCost) pass the cmc::Variable handles "
                  "that Problem::AddVariable returned, one per block");
    constexpr bool kCount = static_cast<int>(sizeof...(Vs)) == Traits::kNumBlocks;
    static_assert(!Traits::kValid || !kHandles || kCount,
                  "cmc: pass one variable handle per entry of the factor's Blocks "
                  "(cmc::BlockSizes<...>), in the order of its call operator's arguments");
    if constexpr (Traits::kValid && kHandles && kCount) {
      constexpr bool kSizes = internal::BlocksMatch<typename Traits::Blocks,
                                                    std::index_sequence_for<Vs...>, Vs...>::value;
      if constexpr (kSizes) {
        const std::array<internal::HandleRef, sizeof...(Vs)> refs{
            {internal::HandleRef{variables.id_, variables.size_, variables.owner_}...}};
        return AddChecked(kind, std::move(f), sigma, refs);
      }
    }
    return FactorId{};
  }

  template <class F, std::size_t K>
  FactorId AddChecked(FactorKind kind, F f, double sigma,
                      const std::array<internal::HandleRef, K>& refs) {
    using Traits = FactorTraits<F>;
    const int call = factor_calls_++;
    const char* what = kind == FactorKind::kEquality     ? "AddEquality"
                       : kind == FactorKind::kInequality ? "AddInequality"
                                                         : "AddCost";
    auto reject = [&](BuildStatus s, const std::string& message) {
      errors_.push_back(std::string(what) + " (factor call #" + std::to_string(call) +
                        "): " + message);
      return FactorId{-1, s};
    };
    std::array<int, K> sizes{};
    int total = 0;
    for (std::size_t k = 0; k < K; ++k) {
      const internal::HandleRef& r = refs[k];
      const std::string block = "block " + std::to_string(k);
      if (r.id < 0) {
        return reject(BuildStatus::kInvalidVariable,
                      block + ": the variable handle is invalid (default-constructed, or from "
                              "an AddVariable that failed)");
      }
      if (r.owner != serial_) {
        return reject(BuildStatus::kForeignVariable,
                      block + ": the variable handle belongs to another Problem");
      }
      if (r.id >= num_variables()) {
        return reject(BuildStatus::kInvalidVariable,
                      block + ": variable " + std::to_string(r.id) + " does not exist");
      }
      for (std::size_t j = 0; j < k; ++j) {
        if (refs[j].id == r.id) {
          return reject(BuildStatus::kRepeatedVariable,
                        block + " reads variable " + std::to_string(r.id) + ", as block " +
                            std::to_string(j) +
                            " does; a factor reads each variable once (merge the two blocks)");
        }
      }
      const int size = FactorBlockSize(f, static_cast<int>(k));
      if (size <= 0 || size != var_sizes_[At(r.id)]) {
        return reject(BuildStatus::kBlockSizeMismatch,
                      block + ": the factor expects " + std::to_string(size) +
                          " values, variable " + std::to_string(r.id) + " has " +
                          std::to_string(var_sizes_[At(r.id)]));
      }
      sizes[k] = size;
      total += size;
    }
    if (Traits::kMaxJetSize != Dynamic && total > Traits::kMaxJetSize) {
      return reject(BuildStatus::kBlockSizeMismatch,
                    "the blocks hold " + std::to_string(total) +
                        " values, more than the factor's kMaxInputSize = " +
                        std::to_string(Traits::kMaxJetSize));
    }
    const int rows = FactorOutputSize(f);
    if (rows < 0) {
      return reject(BuildStatus::kBadOutputSize,
                    "output_size() is " + std::to_string(rows) + ", must be >= 0");
    }
    if (kind == FactorKind::kCost && !(std::isfinite(sigma) && sigma > 0.0)) {
      return reject(BuildStatus::kBadSigma,
                    "sigma is " + std::to_string(sigma) + ", must be finite and positive");
    }

    std::vector<int> ids;
    for (std::size_t k = 0; k < K; ++k) ids.push_back(refs[k].id);
    return AddModel(kind, sigma, ids, std::vector<int>(sizes.begin(), sizes.end()), rows,
                    std::make_shared<internal::FactorModel<F>>(std::move(f), sizes, rows));
  }

  // Records a checked factor: its blocks are the variables `ids` of sizes `sizes`.
  FactorId AddModel(FactorKind kind, double sigma, const std::vector<int>& ids,
                    const std::vector<int>& sizes, int rows,
                    std::shared_ptr<const internal::FactorBase> model) {
    const int id = num_factors();
    FactorInfo info;
    Layout layout;
    info.kind = kind;
    info.num_rows = rows;
    info.sigma = sigma;
    int column = 0;
    for (std::size_t k = 0; k < ids.size(); ++k) {
      info.variables.push_back(ids[k]);
      info.block_sizes.push_back(sizes[k]);
      info.column_offsets.push_back(column);
      layout.global_offsets.push_back(var_offsets_[At(ids[k])]);
      column += sizes[k];
    }
    info.num_columns = column;
    const int total = column;
    if (kind == FactorKind::kCost) {
      info.row_offset = num_cost_rows_;
      info.cost_index = static_cast<int>(costs_.size());
      layout.jacobian_offset = cost_jacobian_size_;
      CostFactor cost;
      cost.factor = id;
      cost.row_offset = num_cost_rows_;
      cost.num_rows = rows;
      costs_.push_back(cost);
      num_cost_rows_ += rows;
      cost_jacobian_size_ += rows * total;
    }
    factors_.push_back(std::move(info));
    layouts_.push_back(std::move(layout));
    models_.push_back(std::move(model));
    Touch();
    return FactorId{id, BuildStatus::kOk};
  }

  static EvalStatus Fail(ComponentEvaluation* eval, EvalStatus s, int factor = -1) {
    eval->status = s;
    eval->failed_factor = factor;
    return s;
  }

  EvalStatus EvaluateComponentImpl(int c, const double* base, bool local,
                                   ComponentEvaluation* eval, bool jacobians) const;
  double ComponentViolation(int c, const double* base, bool local) const;
  void PrepareComponent(int c, ComponentEvaluation* eval) const;
  void PrepareCosts(CostEvaluation* eval) const;

  std::uint64_t serial_;
  std::uint64_t revision_ = 0;
  int variable_calls_ = 0;
  int factor_calls_ = 0;
  std::vector<std::string> errors_;

  std::vector<int> var_sizes_, var_offsets_;
  std::vector<double> initial_;
  int ambient_size_ = 0;

  std::vector<FactorInfo> factors_;
  std::vector<Layout> layouts_;
  // Immutable once added; shared with the problems Relaxed() makes.
  std::vector<std::shared_ptr<const internal::FactorBase>> models_;
  std::vector<CostFactor> costs_;
  int num_cost_rows_ = 0;
  int cost_jacobian_size_ = 0;

  bool finalized_ = false;
  std::vector<Component> components_;
  std::vector<Pattern> patterns_;
  std::vector<int> component_of_, local_offset_, free_variables_;
};

// ------------------------------------------------------------------ out-of-class definitions

inline bool Problem::Finalize(std::string* why) {
  if (!IsValid(why)) return false;
  Touch();
  const int n = num_variables();
  internal::DisjointSets sets(n);
  std::vector<char> constrained(At(n), 0);
  for (const FactorInfo& f : factors_) {
    if (f.kind == FactorKind::kCost) continue;
    for (int v : f.variables) {
      constrained[At(v)] = 1;
      sets.Union(f.variables.front(), v);
    }
  }
  // Labels in increasing variable id: component c is the one whose smallest variable is the
  // c-th smallest, whatever roots the union-find picked.
  component_of_.assign(At(n), -1);
  local_offset_.assign(At(n), -1);
  std::vector<int> label(At(n), -1);
  for (int v = 0; v < n; ++v) {
    if (!constrained[At(v)]) {
      free_variables_.push_back(v);
      continue;
    }
    const int root = sets.Find(v);
    if (label[At(root)] < 0) {
      label[At(root)] = num_components();
      components_.emplace_back();
    }
    const int c = label[At(root)];
    Component& comp = components_[At(c)];
    component_of_[At(v)] = c;
    local_offset_[At(v)] = comp.ambient_size;
    comp.variables.push_back(v);
    comp.variable_offsets.push_back(comp.ambient_size);
    comp.ambient_size += var_sizes_[At(v)];
  }
  for (int id = 0; id < num_factors(); ++id) {
    FactorInfo& f = factors_[At(id)];
    if (f.kind == FactorKind::kCost) {
      CostFactor& cost = costs_[At(f.cost_index)];
      cost.components.clear();
      cost.free_variables.clear();
      for (int v : f.variables) {
        if (component_of_[At(v)] >= 0) {
          cost.components.push_back(component_of_[At(v)]);
        } else {
          cost.free_variables.push_back(v);
        }
      }
      std::sort(cost.components.begin(), cost.components.end());
      cost.components.erase(std::unique(cost.components.begin(), cost.components.end()),
                            cost.components.end());
      std::sort(cost.free_variables.begin(), cost.free_variables.end());
      for (int c : cost.components) components_[At(c)].costs.push_back(f.cost_index);
      continue;
    }
    f.component = component_of_[At(f.variables.front())];
    Component& comp = components_[At(f.component)];
    (f.kind == FactorKind::kEquality ? comp.equality_factors : comp.inequality_factors)
        .push_back(id);
  }

  // CSR patterns. Each factor gives a dense num_rows x num_columns block; its rows list the
  // blocks' columns in increasing local offset, so a row's entries are sorted and distinct (a
  // factor reads each variable once, and rows belong to one factor).
  patterns_.resize(components_.size());
  for (std::size_t c = 0; c < components_.size(); ++c) {
    Component& comp = components_[c];
    Pattern& pattern = patterns_[c];
    auto build = [&](const std::vector<int>& ids, std::vector<int>* outer,
                     std::vector<int>* inner) {
      outer->assign(1, 0);
      int rows = 0;
      for (int id : ids) {
        FactorInfo& f = factors_[At(id)];
        Layout& layout = layouts_[At(id)];
        const std::size_t K = f.variables.size();
        f.row_offset = rows;
        layout.local_offsets.resize(K);
        layout.row_positions.resize(K);
        std::vector<std::size_t> order(K);
        for (std::size_t k = 0; k < K; ++k) {
          layout.local_offsets[k] = local_offset_[At(f.variables[k])];
          order[k] = k;
        }
        std::sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) {
          return layout.local_offsets[a] < layout.local_offsets[b];
        });
        int position = 0;
        for (std::size_t k : order) {
          layout.row_positions[k] = position;
          position += f.block_sizes[k];
        }
        for (int i = 0; i < f.num_rows; ++i) {
          for (std::size_t k : order) {
            for (int j = 0; j < f.block_sizes[k]; ++j) {
              inner->push_back(layout.local_offsets[k] + j);
            }
          }
          outer->push_back(static_cast<int>(inner->size()));
        }
        rows += f.num_rows;
        pattern.scratch = std::max(pattern.scratch, At(f.num_rows) * At(f.num_columns));
      }
      return rows;
    };
    comp.num_equalities = build(comp.equality_factors, &pattern.h_outer, &pattern.h_inner);
    comp.num_inequalities = build(comp.inequality_factors, &pattern.g_outer, &pattern.g_inner);
    comp.num_nonzeros_h = static_cast<int>(pattern.h_inner.size());
    comp.num_nonzeros_g = static_cast<int>(pattern.g_inner.size());
  }
  finalized_ = true;
  return true;
}

inline bool Problem::GatherComponent(int c, const Eigen::Ref<const Eigen::VectorXd>& x,
                                     Eigen::VectorXd* y) const {
  if (!finalized_ || c < 0 || c >= num_components() || x.size() != ambient_size_) return false;
  const Component& comp = components_[At(c)];
  y->resize(comp.ambient_size);
  for (std::size_t i = 0; i < comp.variables.size(); ++i) {
    const int v = comp.variables[i];
    y->segment(comp.variable_offsets[i], var_sizes_[At(v)]) =
        x.segment(var_offsets_[At(v)], var_sizes_[At(v)]);
  }
  return true;
}

inline bool Problem::ScatterComponent(int c, const Eigen::Ref<const Eigen::VectorXd>& y,
                                      Eigen::VectorXd* x) const {
  if (!finalized_ || c < 0 || c >= num_components() || x->size() != ambient_size_ ||
      y.size() != components_[At(c)].ambient_size) {
    return false;
  }
  const Component& comp = components_[At(c)];
  for (std::size_t i = 0; i < comp.variables.size(); ++i) {
    const int v = comp.variables[i];
    x->segment(var_offsets_[At(v)], var_sizes_[At(v)]) =
        y.segment(comp.variable_offsets[i], var_sizes_[At(v)]);
  }
  return true;
}

inline EvalStatus Problem::EvaluateFactor(int id, const Eigen::Ref<const Eigen::VectorXd>& x,
                                          Eigen::VectorXd* out,
                                          Eigen::MatrixXd* J_out_x) const {
  if (id < 0 || id >= num_factors() || x.size() != ambient_size_) return EvalStatus::kWrongSize;
  const FactorInfo& f = factors_[At(id)];
  out->resize(f.num_rows);
  const int* offsets = layouts_[At(id)].global_offsets.data();
  if (J_out_x == nullptr) return models_[At(id)]->Evaluate(x.data(), offsets, out->data(), nullptr);
  // Row-major from the model; this by-hand entry point copies it into a plain matrix.
  Eigen::Matrix<double, Dynamic, Dynamic, Eigen::RowMajor> J(f.num_rows, f.num_columns);
  const EvalStatus s = models_[At(id)]->Evaluate(x.data(), offsets, out->data(), J.data());
  *J_out_x = J;
  return s;
}

inline void Problem::PrepareComponent(int c, ComponentEvaluation* eval) const {
  if (eval->owner_ == serial_ && eval->revision_ == revision_ && eval->component_ == c) return;
  const Component& comp = components_[At(c)];
  const Pattern& pattern = patterns_[At(c)];
  auto build = [&](int rows, const std::vector<int>& outer, const std::vector<int>& inner,
                   Eigen::SparseMatrix<double, Eigen::RowMajor>* J) {
    // The pattern is fixed, so it is written once and later evaluations only overwrite values
    // (no setFromTriplets sort and no allocation per evaluation).
    J->resize(rows, comp.ambient_size);
    J->resizeNonZeros(static_cast<Eigen::Index>(inner.size()));
    std::copy(outer.begin(), outer.end(), J->outerIndexPtr());
    std::copy(inner.begin(), inner.end(), J->innerIndexPtr());
    std::fill(J->valuePtr(), J->valuePtr() + inner.size(), 0.0);
  };
  build(comp.num_equalities, pattern.h_outer, pattern.h_inner, &eval->J_h_x);
  build(comp.num_inequalities, pattern.g_outer, pattern.g_inner, &eval->J_g_x);
  eval->h.setZero(comp.num_equalities);
  eval->g.setZero(comp.num_inequalities);
  eval->scratch_.assign(std::max<std::size_t>(pattern.scratch, 1), 0.0);
  eval->owner_ = serial_;
  eval->revision_ = revision_;
  eval->component_ = c;
}

inline EvalStatus Problem::EvaluateComponentImpl(int c, const double* base, bool local,
                                                 ComponentEvaluation* eval,
                                                 bool jacobians) const {
  if (!finalized_ || c < 0 || c >= num_components()) return Fail(eval, EvalStatus::kWrongSize);
  PrepareComponent(c, eval);
  const Component& comp = components_[At(c)];
  auto run = [&](const std::vector<int>& ids, Eigen::VectorXd* values,
                 Eigen::SparseMatrix<double, Eigen::RowMajor>* J) {
    double* scratch = jacobians ? eval->scratch_.data() : nullptr;
    for (int id : ids) {
      const FactorInfo& f = factors_[At(id)];
      const Layout& layout = layouts_[At(id)];
      const int* offsets = local ? layout.local_offsets.data() : layout.global_offsets.data();
      const EvalStatus s =
          models_[At(id)]->Evaluate(base, offsets, values->data() + f.row_offset, scratch);
      if (s != EvalStatus::kOk) return Fail(eval, s, id);
      if (!jacobians) continue;
      const int* outer = J->outerIndexPtr();
      double* v = J->valuePtr();
      const std::size_t K = f.variables.size();
      for (int i = 0; i < f.num_rows; ++i) {
        const double* src = scratch + static_cast<std::ptrdiff_t>(i) * f.num_columns;
        double* dst = v + outer[f.row_offset + i];
        for (std::size_t k = 0; k < K; ++k) {
          std::copy(src + f.column_offsets[k], src + f.column_offsets[k] + f.block_sizes[k],
                    dst + layout.row_positions[k]);
        }
      }
    }
    return EvalStatus::kOk;
  };
  EvalStatus s = run(comp.equality_factors, &eval->h, &eval->J_h_x);
  if (s == EvalStatus::kOk) s = run(comp.inequality_factors, &eval->g, &eval->J_g_x);
  if (s == EvalStatus::kOk) Fail(eval, s);
  return s;
}

inline double Problem::ComponentViolation(int c, const double* base, bool local) const {
  const Component& comp = components_[At(c)];
  double v = 0.0;
  for (const std::vector<int>* ids : {&comp.equality_factors, &comp.inequality_factors}) {
    for (int id : *ids) {
      const Layout& layout = layouts_[At(id)];
      const int* offsets = local ? layout.local_offsets.data() : layout.global_offsets.data();
      v = std::max(v, models_[At(id)]->Violation(
                          base, offsets, factors_[At(id)].kind == FactorKind::kInequality));
    }
  }
  return v;
}

inline void Problem::PrepareCosts(CostEvaluation* eval) const {
  if (eval->owner_ == serial_ && eval->revision_ == revision_) return;
  const std::size_t n = costs_.size();
  eval->residuals.setZero(num_cost_rows_);
  eval->jacobians_.assign(std::max<std::size_t>(At(cost_jacobian_size_), 1), 0.0);
  eval->row_offset_.resize(n);
  eval->rows_.resize(n);
  eval->cols_.resize(n);
  eval->jacobian_offset_.resize(n);
  eval->block_start_.resize(n);
  eval->block_column_.clear();
  eval->block_size_.clear();
  for (std::size_t k = 0; k < n; ++k) {
    const FactorInfo& f = factors_[At(costs_[k].factor)];
    eval->row_offset_[k] = costs_[k].row_offset;
    eval->rows_[k] = f.num_rows;
    eval->cols_[k] = f.num_columns;
    eval->jacobian_offset_[k] = layouts_[At(costs_[k].factor)].jacobian_offset;
    eval->block_start_[k] = static_cast<int>(eval->block_column_.size());
    for (std::size_t b = 0; b < f.variables.size(); ++b) {
      eval->block_column_.push_back(f.column_offsets[b]);
      eval->block_size_.push_back(f.block_sizes[b]);
    }
  }
  eval->owner_ = serial_;
  eval->revision_ = revision_;
}

inline EvalStatus Problem::EvaluateCosts(const Eigen::Ref<const Eigen::VectorXd>& x,
                                         CostEvaluation* eval, bool jacobians,
                                         int num_threads) const {
  eval->failed_factor = -1;
  if (x.size() != ambient_size_) return eval->status = EvalStatus::kWrongSize;
  PrepareCosts(eval);
  // Costs in chunks of kChunk, each stopping at its first failure; the first failing chunk's
  // is the one a serial loop reports. One thread: no scratch, no heap.
  constexpr int kChunk = 32;
  const int n = static_cast<int>(costs_.size());
  const int chunks = (n + kChunk - 1) / kChunk;
  const auto run = [&](int chunk, EvalStatus* status) {  // the failing cost, or -1
    for (int k = chunk * kChunk; k < std::min(n, (chunk + 1) * kChunk); ++k) {
      const CostFactor& cost = costs_[At(k)];
      const FactorInfo& f = factors_[At(cost.factor)];
      const Layout& layout = layouts_[At(cost.factor)];
      double* r = eval->residuals.data() + cost.row_offset;
      double* J = jacobians ? eval->jacobians_.data() + layout.jacobian_offset : nullptr;
      *status = models_[At(cost.factor)]->Evaluate(x.data(), layout.global_offsets.data(), r, J);
      if (*status != EvalStatus::kOk) return k;
      // Whitening here keeps every consumer (LM, a merit, IPOPT) on the same scaled residual.
      const double w = 1.0 / f.sigma;
      for (int i = 0; i < f.num_rows; ++i) r[i] *= w;
      if (J != nullptr) {
        for (int i = 0; i < f.num_rows * f.num_columns; ++i) J[i] *= w;
      }
    }
    return -1;
  };
  const auto fail = [&](int k, EvalStatus s) {
    eval->failed_factor = costs_[At(k)].factor;
    return eval->status = s;
  };
  if (num_threads <= 1 || chunks <= 1) {
    EvalStatus s = EvalStatus::kOk;
    for (int chunk = 0; chunk < chunks; ++chunk) {
      const int k = run(chunk, &s);
      if (k >= 0) return fail(k, s);
    }
  } else {
    std::vector<int>& failed = eval->chunk_failed_;  // kept by eval: no heap after the first
    std::vector<EvalStatus>& status = eval->chunk_status_;
    failed.assign(At(chunks), -1);
    status.assign(At(chunks), EvalStatus::kOk);
    sparse::ParallelFor(chunks, num_threads,
                        [&](int chunk) { failed[At(chunk)] = run(chunk, &status[At(chunk)]); });
    for (int chunk = 0; chunk < chunks; ++chunk)
      if (failed[At(chunk)] >= 0) return fail(failed[At(chunk)], status[At(chunk)]);
  }
  eval->cost = 0.5 * internal::SquaredNorm(eval->residuals);
  return eval->status = EvalStatus::kOk;
}

}  // namespace cmc
