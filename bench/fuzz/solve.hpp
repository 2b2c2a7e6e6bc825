// bench/fuzz/solve.hpp: the only code that instantiates cmc. One run-time-size functor type
// (RowsFunctor: the family and its parameters are data), one cost type, three drivers, and
// three Cmc types (both packs, only equalities, only inequalities) with the default policy
// (solve_newton.cpp: 9 driver instantiations) or the first one only (solve_slsqp.cpp: 3).
#pragma once

#include <cmath>
#include <cstdio>
#include <cstring>
#include <exception>
#include <limits>
#include <vector>

#include <cmc/cmc.hpp>

#include "fuzz.hpp"

namespace fuzz {

inline double ValueOf(double v) { return v; }
template <class D>
double ValueOf(const Eigen::AutoDiffScalar<D>& v) {
  return v.value();
}

// Rows of Problem as a cmc functor. It evaluates the same formula as problem.cpp's EvalRow,
// in the order a user would write it, including the faults.
struct RowsFunctor {
  static constexpr int kInputSize = cmc::Dynamic;
  static constexpr int kOutputSize = cmc::Dynamic;
  static constexpr int kMaxInputSize = kMaxDim;
  const std::vector<Row>* rows = nullptr;
  int n = 0;
  int input_size() const { return n; }
  int output_size() const { return static_cast<int>(rows->size()); }

  template <class T>
  bool operator()(const cmc::Vector<cmc::Dynamic, T>& x, cmc::Vector<cmc::Dynamic, T>& out) const {
    for (std::size_t i = 0; i < rows->size(); ++i) {
      const Row& r = (*rows)[i];
      T v = x[0] * 0.0 + r.c;  // from x[0]: a Jet with derivatives of the right size
      for (int j = 0; j < n; ++j)
        if (r.a[j] != 0.0) v += r.a[j] * x[j];
      if (!r.Q.empty()) {
        for (int j = 0; j < n; ++j) {
          T row_j = x[0] * 0.0;
          bool any = false;
          for (int k = 0; k < n; ++k)
            if (r.Q[j * n + k] != 0.0) {
              row_j += r.Q[j * n + k] * x[k];
              any = true;
            }
          if (any) v += 0.5 * x[j] * row_j;
        }
      }
      v *= r.scale;
      if (r.fault != Fault::kNone && ValueOf(x[r.fault_coord]) > r.fault_threshold) {
        switch (r.fault) {
          case Fault::kReturnFalse: return false;
          case Fault::kNaN: v *= std::numeric_limits<double>::quiet_NaN(); break;
          case Fault::kInf: v += std::numeric_limits<double>::infinity(); break;
          case Fault::kHuge: v += r.huge_sign * kHugeValue; break;
          case Fault::kNone: break;
        }
      }
      out[static_cast<Eigen::Index>(i)] = v;
    }
    return true;
  }
};

using FullCmc = cmc::Cmc<cmc::Equalities<RowsFunctor>, cmc::Inequalities<RowsFunctor>>;
using EqOnlyCmc = cmc::Cmc<cmc::Equalities<RowsFunctor>, cmc::Inequalities<>>;
using IneqOnlyCmc = cmc::Cmc<cmc::Equalities<>, cmc::Inequalities<RowsFunctor>>;
using FuzzCost = cmc::SumOfSquares<RowsFunctor>;

template <class Retraction, class M>
void SolveOn(const M& manifold, const Case& c, Driver driver, bool trace, Outcome* o) {
  const Problem& p = c.problem;
  const FuzzCost cost{RowsFunctor{&p.residual, p.n}};
  Eigen::VectorXd x(static_cast<Eigen::Index>(c.x0.size()));
  for (std::size_t i = 0; i < c.x0.size(); ++i) x[static_cast<Eigen::Index>(i)] = c.x0[i];
  // Every iterate cmc reports, checked by the harness's own evaluation.
  auto check = [&](const cmc::IterationSummary& it, const Eigen::VectorXd& xi) {
    double raw = std::numeric_limits<double>::infinity();
    const double v =
        xi.size() == p.n ? Violation(p, xi.data(), &raw) : std::numeric_limits<double>::infinity();
    if (v <= kFeasibilityTolerance && raw > kFeasibilityTolerance) o->roundoff_only = 1;
    if (o->worst_iterate < 0 || v > o->worst_iterate_violation || std::isnan(v)) {
      o->worst_iterate_violation = std::isnan(v) ? std::numeric_limits<double>::infinity() : v;
      o->worst_iterate = o->iterates;
    }
    ++o->iterates;
    if (trace) {
      std::printf("    iterate %3d  cost %-12.6g own violation %-10.3g cmc violation %-10.3g x = (",
                  it.iteration, it.cost, v, it.max_violation);
      for (Eigen::Index j = 0; j < xi.size(); ++j) std::printf("%s%.17g", j ? ", " : "", xi[j]);
      std::printf(")\n");
    }
  };
  // Tolerances in the problem's units (Problem::constraint_unit, cost_unit), as a user who
  // scaled the functors would set them.
  cmc::Tolerances tol;
  tol.feasibility *= p.constraint_unit;
  cmc::Summary s;
  switch (driver) {
    case Driver::kGradientDescent: {
      cmc::GradientDescent<Retraction> gd;
      gd.options.tolerances = tol;
      gd.options.gradient_tolerance *= p.cost_unit;
      s = gd.Solve(manifold, cost, &x, check);
      break;
    }
    case Driver::kLevenbergMarquardt: {
      cmc::LevenbergMarquardt<Retraction> lm;
      lm.options.tolerances = tol;
      lm.options.gradient_tolerance *= p.cost_unit;
      s = lm.Solve(manifold, cost, &x, check);
      break;
    }
    case Driver::kTrustRegionNewton: {
      cmc::TrustRegionNewton<Retraction> trn;
      trn.options.tolerances = tol;
      trn.options.gradient_tolerance *= p.cost_unit;
      s = trn.Solve(manifold, cost, &x, check);
      break;
    }
  }
  o->status = static_cast<std::int32_t>(s.termination);
  std::snprintf(o->status_name, sizeof o->status_name, "%s", cmc::ToString(s.termination));
  std::snprintf(o->message, sizeof o->message, "%s", s.message.c_str());
  o->converged = s.converged();
  o->usable = s.IsSolutionUsable();
  o->start_projected = s.start_projected;
  o->returned_violation = std::numeric_limits<double>::infinity();
  o->returned_raw_violation = std::numeric_limits<double>::infinity();
  if (x.size() == p.n) {
    o->returned_violation = Violation(p, x.data(), &o->returned_raw_violation);
    o->cost = Cost(p, x.data());
  }
  if (o->usable && o->returned_violation <= kFeasibilityTolerance &&
      o->returned_raw_violation > kFeasibilityTolerance)
    o->roundoff_only = 1;
  if (s.termination == cmc::TerminationType::kInfeasibleStart) {
    // The documented contract: x is unchanged when the start cannot be projected.
    const bool same = x.size() == static_cast<Eigen::Index>(c.x0.size()) &&
                      std::memcmp(x.data(), c.x0.data(), sizeof(double) * c.x0.size()) == 0;
    o->x_moved_on_infeasible_start = !same;
    bool finite = true;
    for (double v : c.x0) finite = finite && std::isfinite(v);
    o->start_refused = finite && !p.empty && !p.faulty;
  }
  if (trace) {
    std::printf("    %s\n", s.BriefReport().c_str());
    if (!s.message.empty()) std::printf("    message: %s\n", s.message.c_str());
    std::printf("    returned x = (");
    for (Eigen::Index j = 0; j < x.size(); ++j) std::printf("%s%.17g", j ? ", " : "", x[j]);
    std::printf("), own violation %.3g (raw %.3g), own cost %.17g\n", o->returned_violation,
                o->returned_raw_violation, o->cost);
  }
}

// kSinglePackTypes: also instantiate the Cmc types with one pack (each Cmc type costs ~9 s of
// compile time per policy, measured with GCC 12 at -O2).
template <class Retraction, bool kSinglePackTypes>
Outcome RunSolveWith(const Case& c, Driver driver, Policy policy, bool trace) {
  Outcome o;
  const Problem& p = c.problem;
  try {
    const RowsFunctor eq{&p.eq, p.n};
    const RowsFunctor ineq{&p.ineq, p.n};
    o.padded = UsesPaddedType(c, policy);
    bool done = false;
    if constexpr (kSinglePackTypes) {
      if (!o.padded && !p.eq.empty() && p.ineq.empty()) {
        SolveOn<Retraction>(EqOnlyCmc{cmc::Equalities<RowsFunctor>{eq}}, c, driver, trace, &o);
        done = true;
      } else if (!o.padded && p.eq.empty() && !p.ineq.empty()) {
        SolveOn<Retraction>(IneqOnlyCmc{cmc::Inequalities<RowsFunctor>{ineq}}, c, driver, trace, &o);
        done = true;
      }
    }
    if (!done) {
      SolveOn<Retraction>(
          FullCmc{cmc::Equalities<RowsFunctor>{eq}, cmc::Inequalities<RowsFunctor>{ineq}}, c,
          driver, trace, &o);
    }
  } catch (const std::exception& e) {
    o.status = -1;
    o.failures |= kException;
    std::snprintf(o.status_name, sizeof o.status_name, "EXCEPTION");
    std::snprintf(o.detail, sizeof o.detail, "exception: %s", e.what());
    return o;
  } catch (...) {
    o.status = -1;
    o.failures |= kException;
    std::snprintf(o.status_name, sizeof o.status_name, "EXCEPTION");
    std::snprintf(o.detail, sizeof o.detail, "exception of unknown type");
    return o;
  }
  Judge(c, &o);
  return o;
}

}  // namespace fuzz
