// bench/chain/factor_hessians.hpp: exact second derivatives of cmc::Problem factors, by
// forward-over-forward AD (a Jet whose value and derivatives are Jets), for a peer solver that
// needs the Hessian of the Lagrangian (IPOPT). Benchmark code, not library code, and free of
// IPOPT: the chain's tests use it too.
//
// Why a second registry beside the Problem: cmc::Problem type-erases its factors and exposes
// first derivatives only (EvaluateFactor, EvaluateComponent), so a Hessian needs the functor
// itself. AddEquality / AddInequality / AddCost below add the factor to the Problem and keep a
// copy of the functor here, under the id the Problem returned. For a factor that was added
// without it, DifferenceHessian gives central differences of the AD Jacobian instead.
//
//   cmc::Problem problem;
//   chain::FactorHessians hessians;
//   auto a = problem.AddVariable<3>(cmc::Vector<3>(1, 0, 0));
//   auto b = problem.AddVariable<3>(cmc::Vector<3>(0, 1, 0));
//   const cmc::FactorId id = chain::AddEquality(&problem, &hessians, Link{}, a, b);
//   double w[1] = {2.0}, out[1], J[6], H[36];       // H = w_0 * d2 h_0 / dx2 (6 x 6)
//   hessians.Evaluate(id.id, problem.initial_point().data(), offsets, w, out, J, H);
//
// Conventions: J is num_rows x num_columns and H is num_columns x num_columns, both row-major,
// columns in the factor's block order (cmc::FactorInfo::column_offsets). Outputs are raw: a
// cost's sigma is not applied here.
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <cstddef>
#include <limits>
#include <memory>
#include <tuple>
#include <utility>
#include <vector>

#include <Eigen/Core>

#include "cmc/autodiff.hpp"
#include "cmc/problem.hpp"

namespace chain {

/// One factor's second-order evaluation with its type erased.
class HessianBase {
 public:
  virtual ~HessianBase() = default;
  /// Blocks at base + offsets[k]. out: rows values; J: rows x cols; H: cols x cols, the
  /// weighted sum sum_i weights[i] * Hessian(out_i). Any of J and H may be nullptr.
  virtual cmc::EvalStatus Evaluate(const double* base, const int* offsets, const double* weights,
                                   double* out, double* J, double* H) const = 0;
  virtual int rows() const = 0;
  virtual int cols() const = 0;
};

template <class F>
class HessianModel final : public HessianBase {
  using Traits = cmc::FactorTraits<F>;
  using Blocks = typename Traits::Blocks;
  static constexpr int kCols = Traits::kJetSize;
  static constexpr int kRows = Traits::kOutputSize;
  static constexpr int kNumBlocks = Traits::kNumBlocks;
  // Only fixed sizes: the nested Jet lives on the stack ((kCols + 1)^2 doubles per scalar), and
  // every chain factor is fixed-size.
  static_assert(kCols != cmc::Dynamic && kRows != cmc::Dynamic,
                "chain::FactorHessians handles fixed-size factors only");

 public:
  using Inner = cmc::Jet<kCols>;
  using Outer = Eigen::AutoDiffScalar<Eigen::Matrix<Inner, kCols, 1>>;

  explicit HessianModel(F f) : f_(std::move(f)) {
    int c = 0;
    for (int k = 0; k < kNumBlocks; ++k) {
      columns_[static_cast<std::size_t>(k)] = c;
      c += Blocks::kSizes[static_cast<std::size_t>(k)];
    }
  }
  int rows() const override { return kRows; }
  int cols() const override { return kCols; }

  cmc::EvalStatus Evaluate(const double* base, const int* offsets, const double* weights,
                           double* out, double* J, double* H) const override {
    return Run(base, offsets, weights, out, J, H, std::make_index_sequence<kNumBlocks>{});
  }

 private:
  template <int N>
  void Seed(const double* values, int column, cmc::Vector<N, Outer>* x) const {
    for (int i = 0; i < N; ++i) {
      // value: an inner Jet seeded at this column; outer derivative: the unit vector, whose
      // entries are constants (their inner derivatives are zero).
      (*x)[i].value() = Inner(values[i], kCols, column + i);
      (*x)[i].derivatives().setZero();
      (*x)[i].derivatives()[column + i] = Inner(1.0);
    }
  }

  template <std::size_t... I>
  cmc::EvalStatus Run(const double* base, const int* offsets, const double* weights, double* out,
                      double* J, double* H, std::index_sequence<I...>) const {
    std::tuple<cmc::Vector<Blocks::kSizes[I], Outer>...> x;
    (Seed<Blocks::kSizes[I]>(base + offsets[I], columns_[I], &std::get<I>(x)), ...);
    cmc::Vector<kRows, Outer> y;
    for (int i = 0; i < kRows; ++i) y[i] = Outer(std::numeric_limits<double>::quiet_NaN());
    const bool ok = std::apply([&](const auto&... b) { return static_cast<bool>(f_(b..., y)); }, x);
    if (!ok) return cmc::EvalStatus::kFunctorFailed;
    bool finite = true;
    for (int i = 0; i < kRows; ++i) {
      out[i] = y[i].value().value();
      finite = finite && std::isfinite(out[i]);
      if (J != nullptr) {
        for (int j = 0; j < kCols; ++j) J[i * kCols + j] = y[i].value().derivatives()[j];
      }
    }
    if (H != nullptr) {
      std::fill(H, H + kCols * kCols, 0.0);
      for (int i = 0; i < kRows; ++i) {
        const double w = weights[i];
        if (w == 0.0) continue;
        for (int a = 0; a < kCols; ++a) {
          const auto& d = y[i].derivatives()[a].derivatives();
          for (int b = 0; b < kCols; ++b) H[a * kCols + b] += w * d[b];
        }
      }
      // Forward-over-forward is symmetric up to round-off; make it exact, IPOPT reads one
      // triangle and a test compares both.
      for (int a = 0; a < kCols; ++a) {
        for (int b = 0; b < a; ++b) {
          const double s = 0.5 * (H[a * kCols + b] + H[b * kCols + a]);
          H[a * kCols + b] = H[b * kCols + a] = s;
        }
      }
      for (int i = 0; i < kCols * kCols; ++i) finite = finite && std::isfinite(H[i]);
    }
    return finite ? cmc::EvalStatus::kOk : cmc::EvalStatus::kNonFinite;
  }

  F f_;
  std::array<int, kNumBlocks> columns_{};
};

/// Second-order models of a Problem's factors, indexed by factor id.
class FactorHessians {
 public:
  template <class F>
  void Register(int id, F f) {
    if (id < 0) return;
    if (static_cast<int>(models_.size()) <= id) models_.resize(static_cast<std::size_t>(id) + 1);
    models_[static_cast<std::size_t>(id)] = std::make_shared<const HessianModel<F>>(std::move(f));
  }
  bool Has(int id) const {
    return id >= 0 && id < static_cast<int>(models_.size()) &&
           models_[static_cast<std::size_t>(id)] != nullptr;
  }
  /// See HessianBase::Evaluate. kWrongSize when the factor has no model.
  cmc::EvalStatus Evaluate(int id, const double* base, const int* offsets, const double* weights,
                           double* out, double* J, double* H) const {
    if (!Has(id)) return cmc::EvalStatus::kWrongSize;
    return models_[static_cast<std::size_t>(id)]->Evaluate(base, offsets, weights, out, J, H);
  }

 private:
  // shared_ptr: the registry is movable and copyable together with the chain it describes.
  std::vector<std::shared_ptr<const HessianBase>> models_;
};

template <class F, class... Vs>
cmc::FactorId AddEquality(cmc::Problem* p, FactorHessians* h, F f, const Vs&... v) {
  const cmc::FactorId id = p->AddEquality(f, v...);
  if (id.ok() && h != nullptr) h->Register(id.id, std::move(f));
  return id;
}
template <class F, class... Vs>
cmc::FactorId AddInequality(cmc::Problem* p, FactorHessians* h, F f, const Vs&... v) {
  const cmc::FactorId id = p->AddInequality(f, v...);
  if (id.ok() && h != nullptr) h->Register(id.id, std::move(f));
  return id;
}
template <class F, class... Vs>
cmc::FactorId AddCost(cmc::Problem* p, FactorHessians* h, F f, double sigma, const Vs&... v) {
  const cmc::FactorId id = p->AddCost(f, sigma, v...);
  if (id.ok() && h != nullptr) h->Register(id.id, std::move(f));
  return id;
}

/// Global columns of factor `id` in the flat point, in the factor's column order.
inline std::vector<int> FactorColumns(const cmc::Problem& p, int id) {
  const cmc::FactorInfo& f = p.factor(id);
  std::vector<int> cols;
  for (std::size_t k = 0; k < f.variables.size(); ++k) {
    for (int j = 0; j < f.block_sizes[k]; ++j) cols.push_back(p.variable_offset(f.variables[k]) + j);
  }
  return cols;
}

/// The fallback for a factor without a model: H = sum_i w_i Hessian(out_i) by central
/// differences of the AD Jacobian (Problem::EvaluateFactor), step 6e-6 (1 + |x_j|), about
/// eps^(1/3), which balances truncation against round-off in the Jacobian. x is perturbed in
/// place and restored. Row-major cols x cols, symmetrized. Returns false if an evaluation fails.
inline bool DifferenceHessian(const cmc::Problem& p, int id, Eigen::VectorXd* x,
                              const double* weights, double* H) {
  const std::vector<int> cols = FactorColumns(p, id);
  const int n = static_cast<int>(cols.size());
  const int rows = p.factor(id).num_rows;
  const Eigen::Map<const Eigen::VectorXd> w(weights, rows);
  Eigen::VectorXd out;
  Eigen::MatrixXd Jp, Jm;
  Eigen::MatrixXd Hm(n, n);
  for (int c = 0; c < n; ++c) {
    double& xc = (*x)[cols[static_cast<std::size_t>(c)]];
    const double x0 = xc;
    const double step = 6e-6 * (1.0 + std::abs(x0));
    xc = x0 + step;
    const cmc::EvalStatus sp = p.EvaluateFactor(id, *x, &out, &Jp);
    xc = x0 - step;
    const cmc::EvalStatus sm = p.EvaluateFactor(id, *x, &out, &Jm);
    xc = x0;
    if (sp != cmc::EvalStatus::kOk || sm != cmc::EvalStatus::kOk) return false;
    Hm.col(c) = (Jp - Jm).transpose() * w / (2.0 * step);
  }
  const Eigen::MatrixXd Hs = 0.5 * (Hm + Hm.transpose());
  Eigen::Map<Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(H, n, n) = Hs;
  return true;
}

}  // namespace chain
