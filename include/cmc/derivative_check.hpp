// cmc/derivative_check.hpp: compares every Jacobian cmc uses (AD, or a functor's analytic
// Jacobian hook) with central differences at one point, and reports the worst entry of each
// functor, as Ceres' check_gradients and IPOPT's derivative_test do. A wrong hand-written
// Jacobian is otherwise accepted silently and yields a wrong answer.
//
//   const cmc::Cmc half_sphere{cmc::Equalities{UnitSphere{}}, cmc::Inequalities{UpperHalf{}}};
//   const cmc::DerivativeCheckReport r = cmc::CheckDerivatives(half_sphere, Height{}, x);
//   if (!r.passed()) std::printf("%s", r.Report().c_str());
//   // FAILED  inequality functor 1 of 1 (rows 0-0, type UpperHalf, analytic Jacobian):
//   //         worst entry (0, 2): library 2, central difference 1, abs error 1, rel error 0.5
//
// What is compared, per functor output i and input j:
//   J_ij  the Jacobian the library computes (EvaluateJacobian: the hook when present, else AD),
//   D_ij  = (y_i(x + h_j e_j) - y_i(x - h_j e_j)) / (2 h_j), h_j = relative_step * max(1, |x_j|)
//         (relative_step = cbrt(eps) balances the h^2 truncation against the eps / h rounding).
// An entry passes when |J_ij - D_ij| <= relative_tolerance * max(|J_ij|, |D_ij|) + noise_ij,
// where noise_ij = 10 eps s_i / h_j is the rounding error D_ij may carry, with s_i the magnitude
// of output i's terms (max of |y_i| and of |J_i.| * max(1, |x|_inf)). The noise term lets an
// entry that is zero in J and round-off in D pass without an absolute tolerance in the user's
// units: multiplying a functor by a constant changes no verdict.
// If the functor cannot be evaluated on one side (false or NaN), that column falls back to a
// one-sided difference with h = sqrt(eps) max(1, |x_j|); if neither side works, the column is
// reported as not differenced (status kIncomplete), never as a crash or a silent pass.
// A Cmc's functors are evaluated as the manifold stacks them (Cmc::Evaluate), so a failure at a
// perturbed point leaves that column unchecked for all functors of that Cmc; the message names
// the functor that failed (Cmc::DescribeFailure).
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <functional>
#include <limits>
#include <string>
#include <tuple>
#include <type_traits>
#include <utility>
#include <vector>

#include "cmc/cost.hpp"
#include "cmc/functor.hpp"
#include "cmc/manifold.hpp"
#include "cmc/product.hpp"
#include "cmc/solver_summary.hpp"
#include "cmc/types.hpp"

namespace cmc {

struct DerivativeCheckOptions {
  // |J - D| above this fraction of max(|J|, |D|) (plus the rounding noise) fails an entry.
  // Central differences are good to ~1e-10 on well-scaled functions; a wrong sign, factor or
  // index is an O(1) error, so 1e-6 separates the two with room on either side.
  double relative_tolerance = 1e-6;
  // h_j = relative_step * max(1, |x_j|); the default cbrt(eps) minimizes the central
  // difference's total error for a function whose derivatives are of order one.
  double relative_step = 6.0554544523933395e-06;  // cbrt(2^-52)

  bool IsValid(std::string* why = nullptr) const {
    if (relative_tolerance > 0.0 && relative_step > 0.0 && relative_step < 1.0) return true;
    if (why != nullptr) *why = "cmc: derivative check needs relative_tolerance > 0, 0 < relative_step < 1";
    return false;
  }
};

enum class DerivativeCheckStatus {
  kPassed,        // every entry within tolerance
  kFailed,        // some entry differs from central differences beyond tolerance
  kIncomplete,    // the entries checked passed, but some columns could not be differenced
  kNotEvaluated,  // the functor (value or Jacobian) cannot be evaluated at x itself
};

inline const char* ToString(DerivativeCheckStatus s) {
  switch (s) {
    case DerivativeCheckStatus::kPassed: return "ok";
    case DerivativeCheckStatus::kFailed: return "FAILED";
    case DerivativeCheckStatus::kIncomplete: return "INCOMPLETE";
    case DerivativeCheckStatus::kNotEvaluated: return "NOT EVALUATED";
  }
  return "unknown";
}

/// The verdict on one functor (or, for a Cmc with several run-time-size functors in one group,
/// on that group), with its worst entry.
struct FunctorDerivativeCheck {
  std::string name;    // as DescribeFailure says it: "factor 1: equality functor 2 of 3 (...)"
  std::string kind;    // "equality", "inequality", "cost", "residual" or "functor"
  int index = 0;       // 0-based position among the functors of that kind in its Cmc
  bool analytic = false;  // the Jacobian came from the functor's Jacobian hook, not AD
  int rows = 0, cols = 0;
  int offset = 0;      // where the functor's input starts in the whole (product) point
  DerivativeCheckStatus status = DerivativeCheckStatus::kPassed;
  // The worst entry: the one whose error exceeds its allowance the most (ratio > 1 fails).
  int row = -1, col = -1;  // in the functor's own output and input (col + offset: whole point)
  double library = 0.0, central = 0.0;  // J(row, col) and D(row, col)
  double abs_error = 0.0, rel_error = 0.0;
  double allowance = 0.0;  // the abs error allowed there: tolerance * max(|J|, |D|) + noise
  double ratio = 0.0;      // abs_error / allowance
  double step = 0.0;                    // h of that column
  int one_sided_columns = 0;            // differenced on one side only (the other failed)
  int unchecked_columns = 0;            // not differenced at all
  std::string message;                  // why columns were one-sided / unchecked / not evaluated

  bool passed() const {
    return status == DerivativeCheckStatus::kPassed || status == DerivativeCheckStatus::kIncomplete;
  }
};

struct DerivativeCheckReport {
  DerivativeCheckOptions options;
  int num_variables = 0;
  std::vector<FunctorDerivativeCheck> functors;

  /// No entry beyond tolerance and every functor evaluated at x. Columns that could not be
  /// differenced (kIncomplete) do not fail the check: they are listed in Report().
  bool passed() const {
    return std::all_of(functors.begin(), functors.end(),
                       [](const FunctorDerivativeCheck& f) { return f.passed(); });
  }
  int num_failed() const {
    return static_cast<int>(std::count_if(functors.begin(), functors.end(),
                                          [](const FunctorDerivativeCheck& f) { return !f.passed(); }));
  }
  const FunctorDerivativeCheck* worst() const {
    const FunctorDerivativeCheck* w = nullptr;
    for (const auto& f : functors)
      if (w == nullptr || f.ratio > w->ratio) w = &f;
    return w;
  }

  /// One line per functor, failures first in importance (FAILED, NOT EVALUATED, INCOMPLETE, ok).
  std::string Report() const {
    auto num = [](double v) {
      char b[32];
      std::snprintf(b, sizeof(b), "%.6g", v);
      return std::string(b);
    };
    std::string out = "derivative check (" + std::to_string(num_variables) + " variables, " +
                      std::to_string(functors.size()) + " functors, relative tolerance " +
                      num(options.relative_tolerance) + "): " +
                      (passed() ? "passed" : std::to_string(num_failed()) + " FAILED") + "\n";
    for (const auto& f : functors) {
      out += "  " + std::string(ToString(f.status)) + "  " + f.name + "\n";
      if (f.status != DerivativeCheckStatus::kNotEvaluated && f.row >= 0) {
        out += "        worst entry (" + std::to_string(f.row) + ", " + std::to_string(f.col) +
               ") [x[" + std::to_string(f.offset + f.col) + "]]: library " + num(f.library) +
               ", central difference " + num(f.central) + ", abs error " + num(f.abs_error) +
               ", rel error " + num(f.rel_error) + " (allowed abs error " + num(f.allowance) +
               "), h " + num(f.step) + "\n";
      }
      if (!f.message.empty()) out += "        " + f.message + "\n";
    }
    return out;
  }
};

namespace internal {

// One functor's (or group's) rows in a stacked output.
struct CheckBlock {
  std::string name, kind;
  int index = 0, first_row = 0, rows = 0;
  bool analytic = false;
};

using CheckValues = std::function<EvalStatus(const Eigen::VectorXd&, Eigen::VectorXd*)>;
using CheckDescribe = std::function<std::string(const Eigen::VectorXd&)>;

// The report entry of one block, before anything is compared.
inline FunctorDerivativeCheck EntryFor(const CheckBlock& b, int n, int offset) {
  FunctorDerivativeCheck c;
  c.name = b.name;
  c.kind = b.kind;
  c.index = b.index;
  c.analytic = b.analytic;
  c.rows = b.rows;
  c.cols = n;
  c.offset = offset;
  return c;
}

inline std::string DescribeColumn(int j, const char* side) {
  return "x[" + std::to_string(j) + "] " + side;
}

// The one non-template engine (it keeps the per-manifold code a thin wrapper, so the checker
// adds few instantiations to a solve): differences the stacked values column by column and
// judges each block's rows. y0 and J are the library's values and Jacobian at x.
inline void CompareWithDifferences(const Eigen::VectorXd& x, const Eigen::VectorXd& y0,
                                   const Eigen::MatrixXd& J, const CheckValues& values,
                                   const CheckDescribe& describe,
                                   const std::vector<CheckBlock>& blocks, int offset,
                                   const DerivativeCheckOptions& opt,
                                   std::vector<FunctorDerivativeCheck>* out) {
  const double eps = std::numeric_limits<double>::epsilon();
  const int n = static_cast<int>(x.size());
  const int m = static_cast<int>(y0.size());
  const double xscale = std::max(1.0, n > 0 ? x.cwiseAbs().maxCoeff() : 0.0);
  Eigen::MatrixXd D = Eigen::MatrixXd::Zero(m, n);
  Eigen::VectorXd steps = Eigen::VectorXd::Zero(n);
  // Largest |y_i| among the points used, per row: the values' own rounding scale.
  Eigen::VectorXd ymag = y0.cwiseAbs();
  std::vector<int> kind(n, 0);  // 0 central, 1 one-sided, 2 unchecked
  std::string one_sided_why, unchecked_why;
  Eigen::VectorXd yp, ym;
  for (int j = 0; j < n; ++j) {
    const double h = opt.relative_step * std::max(1.0, std::abs(x[j]));
    Eigen::VectorXd xp = x, xm = x;
    xp[j] = x[j] + h;
    xm[j] = x[j] - h;
    // The steps actually taken (x_j + h is rounded), so that D divides by the true distance.
    const double hp = xp[j] - x[j], hm = x[j] - xm[j];
    const bool okp = values(xp, &yp) == EvalStatus::kOk && yp.size() == m;
    const bool okm = values(xm, &ym) == EvalStatus::kOk && ym.size() == m;
    if (okp && okm) {
      D.col(j) = (yp - ym) / (hp + hm);
      steps[j] = h;
      ymag = ymag.cwiseMax(yp.cwiseAbs()).cwiseMax(ym.cwiseAbs());
      continue;
    }
    // One side failed (a domain boundary): a one-sided difference, whose error is O(h), needs
    // the larger step sqrt(eps) to stay far below the tolerance.
    const std::string failed_side = DescribeColumn(j, okp ? "- h" : "+ h");
    const std::string why = describe(okp ? xm : xp);
    if (!okp && !okm) {
      kind[j] = 2;
      if (unchecked_why.empty())
        unchecked_why = "not differenced at " + DescribeColumn(j, "+/- h") + ": " + why;
      continue;
    }
    const double h1 = std::sqrt(eps) * std::max(1.0, std::abs(x[j]));
    Eigen::VectorXd x1 = x;
    x1[j] = okp ? x[j] + h1 : x[j] - h1;
    Eigen::VectorXd y1;
    if (values(x1, &y1) != EvalStatus::kOk || y1.size() != m) {
      kind[j] = 2;
      if (unchecked_why.empty())
        unchecked_why = "not differenced at " + failed_side + " (and one-sided failed): " + why;
      continue;
    }
    D.col(j) = okp ? Eigen::VectorXd((y1 - y0) / (x1[j] - x[j]))
                   : Eigen::VectorXd((y0 - y1) / (x[j] - x1[j]));
    steps[j] = h1;
    ymag = ymag.cwiseMax(y1.cwiseAbs());
    kind[j] = 1;
    if (one_sided_why.empty()) one_sided_why = "one-sided at " + failed_side + ": " + why;
  }

  for (const CheckBlock& b : blocks) {
    FunctorDerivativeCheck c = EntryFor(b, n, offset);
    bool failed = false;
    for (int i = b.first_row; i < b.first_row + b.rows; ++i) {
      // s_i: the size of the terms output i is made of, so that the rounding of y at x +/- h
      // (eps s_i, not eps |y_i|: y_i may be a small difference of large terms) is allowed for.
      const double s = std::max(ymag[i], J.row(i).cwiseAbs().maxCoeff() * xscale);
      for (int j = 0; j < n; ++j) {
        if (kind[j] == 2) continue;
        const double a = J(i, j), d = D(i, j);
        const double err = std::abs(a - d);
        const double big = std::max(std::abs(a), std::abs(d));
        // (A one-sided column's O(h) truncation error, ~1e-8 relative with h = sqrt(eps),
        // fits inside the relative tolerance.)
        const double noise = 10.0 * eps * s / steps[j];
        const double allowance = opt.relative_tolerance * big + noise;
        const double ratio = err == 0.0 ? 0.0 : (allowance > 0.0 ? err / allowance
                                                                 : std::numeric_limits<double>::infinity());
        if (!(ratio <= 1.0)) failed = true;  // NaN fails too
        if (c.row < 0 || ratio > c.ratio || std::isnan(ratio)) {
          c.row = i - b.first_row;
          c.col = j;
          c.library = a;
          c.central = d;
          c.abs_error = err;
          c.rel_error = big > 0.0 ? err / big : 0.0;
          c.ratio = ratio;
          c.allowance = allowance;
          c.step = steps[j];
        }
      }
    }
    for (int j = 0; j < n; ++j) {
      c.one_sided_columns += kind[j] == 1;
      c.unchecked_columns += kind[j] == 2;
    }
    std::string msg;
    if (c.unchecked_columns > 0)
      msg = std::to_string(c.unchecked_columns) + " of " + std::to_string(n) + " columns " +
            unchecked_why;
    if (c.one_sided_columns > 0)
      msg += (msg.empty() ? "" : "; ") + std::to_string(c.one_sided_columns) + " of " +
             std::to_string(n) + " columns " + one_sided_why;
    c.message = msg;
    c.status = failed ? DerivativeCheckStatus::kFailed
                      : (c.unchecked_columns > 0 ? DerivativeCheckStatus::kIncomplete
                                                 : DerivativeCheckStatus::kPassed);
    out->push_back(std::move(c));
  }
}

inline void ReportNotEvaluated(const std::vector<CheckBlock>& blocks, int n, int offset,
                               const std::string& why, std::vector<FunctorDerivativeCheck>* out) {
  for (const CheckBlock& b : blocks) {
    FunctorDerivativeCheck c = EntryFor(b, n, offset);
    c.status = DerivativeCheckStatus::kNotEvaluated;
    c.ratio = std::numeric_limits<double>::infinity();
    c.message = "cannot be evaluated at x: " + why;
    out->push_back(std::move(c));
  }
}

template <class F>
constexpr bool UsesAnalyticJacobian() {
  return HasAnalyticJacobian<F, FunctorTraits<F>::kInputSize, FunctorTraits<F>::kOutputSize>::value;
}

inline std::string RowsText(int first, int rows) {
  return "rows " + std::to_string(first) + "-" + std::to_string(first + rows - 1);
}

// The blocks of one kind of a Cmc (its equalities or its inequalities), named as
// Cmc::DescribeFailure names them. Run-time output sizes are known only in total: one such
// functor in a group is sized by difference; with two or more the group is one block.
template <class... Fs>
void AppendCmcBlocks(const char* kind, int first_row, int total_rows, const std::string& prefix,
                     std::vector<CheckBlock>* blocks) {
  constexpr int count = static_cast<int>(sizeof...(Fs));
  if constexpr (count > 0) {
    const int sizes[] = {FunctorTraits<Fs>::kOutputSize...};
    const std::string names[] = {TypeName<Fs>()...};
    const bool analytic[] = {UsesAnalyticJacobian<Fs>()...};
    int dynamic = 0, fixed = 0;
    for (int s : sizes) (s == Dynamic ? ++dynamic : fixed += s);
    if (dynamic > 1) {
      CheckBlock b;
      std::string types;
      for (int k = 0; k < count; ++k) types += (k ? ", " : "") + names[k];
      b.name = prefix + kind + " functors 1-" + std::to_string(count) + " (" +
               RowsText(0, total_rows) + ", types " + types +
               "; run-time sizes, checked together)";
      b.kind = kind;
      b.first_row = first_row;
      b.rows = total_rows;
      blocks->push_back(std::move(b));
      return;
    }
    int row = 0;
    for (int k = 0; k < count; ++k) {
      CheckBlock b;
      b.rows = sizes[k] == Dynamic ? total_rows - fixed : sizes[k];
      b.name = prefix + kind + " functor " + std::to_string(k + 1) + " of " +
               std::to_string(count) + " (" + RowsText(row, b.rows) + ", type " + names[k] +
               (analytic[k] ? ", analytic Jacobian" : "") + ")";
      b.kind = kind;
      b.index = k;
      b.analytic = analytic[k];
      b.first_row = first_row + row;
      blocks->push_back(std::move(b));
      row += b.rows;
    }
  }
}

template <class M>
struct IsCmc : std::false_type {};
template <class... Fs, class... Gs>
struct IsCmc<Cmc<Equalities<Fs...>, Inequalities<Gs...>>> : std::true_type {};
template <class M>
struct IsEuclidean : std::false_type {};
template <int N>
struct IsEuclidean<Euclidean<N>> : std::true_type {};

template <class... Fs, class... Gs>
void CheckCmc(const Cmc<Equalities<Fs...>, Inequalities<Gs...>>& m,
              const typename Cmc<Equalities<Fs...>, Inequalities<Gs...>>::Point& x,
              const std::string& prefix, int offset, const DerivativeCheckOptions& opt,
              std::vector<FunctorDerivativeCheck>* out) {
  using M = Cmc<Equalities<Fs...>, Inequalities<Gs...>>;
  const int ne = m.num_equalities(), ng = m.num_inequalities();
  std::vector<CheckBlock> blocks;
  AppendCmcBlocks<Fs...>("equality", 0, ne, prefix, &blocks);
  AppendCmcBlocks<Gs...>("inequality", ne, ng, prefix, &blocks);
  auto describe = [&m](const Eigen::VectorXd& z) {
    std::string where = "(no functor named)";
    const EvalStatus s = m.DescribeFailure(typename M::Point(z), &where);
    return s == EvalStatus::kOk ? std::string("the Jacobian is finite there but the values "
                                              "are not")
                                : where;
  };
  typename M::EqualityValues h;
  typename M::InequalityValues g;
  typename M::EqualityJacobian Jh;
  typename M::InequalityJacobian Jg;
  const int n = static_cast<int>(x.size());
  if (m.EvaluateJacobians(x, &h, &g, &Jh, &Jg) != EvalStatus::kOk) {
    ReportNotEvaluated(blocks, n, offset, describe(x), out);
    return;
  }
  Eigen::VectorXd y0(ne + ng);
  Eigen::MatrixXd J(ne + ng, n);
  if (ne > 0) y0.head(ne) = h, J.topRows(ne) = Jh;
  if (ng > 0) y0.tail(ng) = g, J.bottomRows(ng) = Jg;
  auto values = [&m, ne, ng](const Eigen::VectorXd& z, Eigen::VectorXd* y) {
    typename M::EqualityValues hz;
    typename M::InequalityValues gz;
    const EvalStatus s = m.Evaluate(typename M::Point(z), &hz, &gz);
    if (s != EvalStatus::kOk) return s;
    y->resize(ne + ng);
    if (ne > 0) y->head(ne) = hz;
    if (ng > 0) y->tail(ng) = gz;
    return EvalStatus::kOk;
  };
  CompareWithDifferences(x, y0, J, values, describe, blocks, offset, opt, out);
}

// Walks a manifold: a Cmc is checked, a Euclidean block has nothing to check, and a Product or
// Power recurses into its factors with "factor k: " prefixed, as Composite::DescribeFailure does.
template <class M, class P>
void CheckManifold(const M& m, const P& x, const std::string& prefix, int offset,
                   const DerivativeCheckOptions& opt, std::vector<FunctorDerivativeCheck>* out) {
  if constexpr (IsCmc<M>::value) {
    CheckCmc(m, typename M::Point(x), prefix, offset, opt, out);
  } else if constexpr (IsEuclidean<M>::value) {
    (void)m, (void)x, (void)prefix, (void)offset, (void)opt, (void)out;
  } else {
    int k = 0;
    m.ForEach([&](auto, const auto& mi, const Offsets& o) {
      using Mi = std::decay_t<decltype(mi)>;
      const typename Mi::Point xi = Segment<Mi::kAmbientSize>(x, o.ambient, mi.ambient_size());
      CheckManifold(mi, xi, prefix + "factor " + std::to_string(k) + ": ", offset + o.ambient,
                    opt, out);
      ++k;
    });
  }
}

// One functor over the point, checked through EvaluateJacobian / Evaluate directly.
template <class F>
void CheckOneFunctor(const F& f, const Vector<FunctorTraits<F>::kInputSize>& x,
                     const std::string& name, const char* kind, const DerivativeCheckOptions& opt,
                     std::vector<FunctorDerivativeCheck>* out) {
  constexpr int In = FunctorTraits<F>::kInputSize;
  constexpr int Out = FunctorTraits<F>::kOutputSize;
  CheckBlock b;
  b.analytic = UsesAnalyticJacobian<F>();
  b.kind = kind;
  b.rows = x.size() == InputSize(f) ? OutputSize(f) : 0;
  b.name = name + " (" + (b.rows > 1 ? RowsText(0, b.rows) + ", " : std::string()) + "type " +
           TypeName<F>() + (b.analytic ? ", analytic Jacobian" : "") + ")";
  std::vector<CheckBlock> blocks{b};
  Vector<Out> y;
  Matrix<Out, In> Jf;
  const EvalStatus s = EvaluateJacobian(f, x, &y, &Jf);
  if (s != EvalStatus::kOk) {
    ReportNotEvaluated(blocks, static_cast<int>(x.size()), 0, ToString(s), out);
    return;
  }
  auto values = [&f](const Eigen::VectorXd& z, Eigen::VectorXd* yz) {
    Vector<Out> v;
    const EvalStatus st = Evaluate(f, Vector<In>(z), &v);
    if (st == EvalStatus::kOk) *yz = v;
    return st;
  };
  auto describe = [&f](const Eigen::VectorXd& z) {
    Vector<Out> v;
    return std::string(ToString(Evaluate(f, Vector<In>(z), &v)));
  };
  CompareWithDifferences(x, y, Jf, values, describe, blocks, 0, opt, out);
}

template <class C>
void CheckCost(const C& cost, const Vector<kCostInputSize<C>>& x,
               const DerivativeCheckOptions& opt, std::vector<FunctorDerivativeCheck>* out) {
  if constexpr (IsSumOfSquares<C>::value) {
    CheckOneFunctor(cost.residual, x, "cost residual", "residual", opt, out);
  } else {
    CheckOneFunctor(cost, x, "cost", "cost", opt, out);
  }
}

}  // namespace internal

/// Checks every constraint functor of `manifold` (a Cmc, Product, Power; Euclidean blocks have
/// none) and the cost (its residual functor when it is a SumOfSquares) at x.
template <class M, class C>
DerivativeCheckReport CheckDerivatives(const M& manifold, const C& cost,
                                       const typename M::Point& x,
                                       const DerivativeCheckOptions& options = {}) {
  DerivativeCheckReport r;
  r.options = options;
  r.num_variables = static_cast<int>(x.size());
  internal::CheckManifold(manifold, x, "", 0, options, &r.functors);
  internal::CheckCost(cost, x, options, &r.functors);
  return r;
}

/// The constraint functors only.
template <class M>
DerivativeCheckReport CheckManifoldDerivatives(const M& manifold, const typename M::Point& x,
                                               const DerivativeCheckOptions& options = {}) {
  DerivativeCheckReport r;
  r.options = options;
  r.num_variables = static_cast<int>(x.size());
  internal::CheckManifold(manifold, x, "", 0, options, &r.functors);
  return r;
}

/// One functor on its own (e.g. while writing its Jacobian hook).
template <class F>
DerivativeCheckReport CheckFunctorDerivatives(const F& f,
                                              const Vector<FunctorTraits<F>::kInputSize>& x,
                                              const DerivativeCheckOptions& options = {}) {
  DerivativeCheckReport r;
  r.options = options;
  r.num_variables = static_cast<int>(x.size());
  internal::CheckOneFunctor(f, x, "functor", "functor", options, &r.functors);
  return r;
}

namespace internal {

/// For a driver's `check_derivatives` option: runs the check at the (feasible) start point and
/// on failure sets kInvalidInput with the report as the message, returning false.
template <class M, class C>
bool CheckDerivativesAtStart(const M& manifold, const C& cost, const typename M::Point& x,
                             const DerivativeCheckOptions& options, Summary* summary) {
  std::string why;
  if (!options.IsValid(&why)) {
    summary->termination = TerminationType::kInvalidInput;
    summary->message = why;
    return false;
  }
  const DerivativeCheckReport r = CheckDerivatives(manifold, cost, x, options);
  if (r.passed()) return true;
  summary->termination = TerminationType::kInvalidInput;
  summary->message = r.Report();
  return false;
}

}  // namespace internal

}  // namespace cmc
