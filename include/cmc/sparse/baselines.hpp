// cmc/sparse/baselines.hpp: the CMC-Opt paper's baselines on a cmc::Problem, for comparisons
// on the same factor graph, the same machine and the same linear algebra as
// cmc::sparse::LevenbergMarquardt (settings as in the paper's reference implementation):
//
//  - PenaltyMethod:       LM on f + 0.5 mu |c_e|^2 + 0.5 mu |min(c_i, 0)|^2, mu x4 per round
//  - AugmentedLagrangian: LM on f plus shifted quadratic terms, with multiplier updates
//  - CmOpt:               cmc's LM on the equality manifold, the inequalities as hinge costs
//
//   cmc::sparse::PenaltyMethod penalty;
//   Eigen::VectorXd x = problem.initial_point();         // problem: finalized cmc::Problem
//   cmc::Summary s = penalty.Solve(problem, &x);
//   // s.max_violation: the final point's; s.IsSolutionUsable() only when it is feasible
//
// Each round is one sparse LevenbergMarquardt solve of Problem::Relaxed(x, terms): the
// constraint factors become least-squares costs (c in units of its tolerance, `tolerances`
// per factor id, 1 by default), so there is one trust-region loop in cmc. The iterates of
// the penalty and augmented-Lagrangian methods are not feasible in general: their Summary
// reports the violation of the final point (max_violation), feasible_point only when it is at
// most the feasibility tolerance, and kConvergence only when, besides, the last round's LM
// passed its stationarity test. CmOpt's iterates satisfy the equalities (the LM's invariant)
// but not the inequalities.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <string>
#include <utility>
#include <vector>

#include <Eigen/Core>

#include "cmc/problem.hpp"
#include "cmc/solver_summary.hpp"
#include "cmc/sparse/levenberg_marquardt.hpp"

namespace cmc::sparse {
namespace internal {

// The violations of a point in units of each factor's tolerance: the 2-norms of the equality
// rows and of the inequality rows' negative parts (the measures of the reference's updates),
// and, per constraint factor, its rows c / tolerance.
struct ScaledConstraints {
  double equality_norm = 0.0, inequality_norm = 0.0;
  std::vector<Eigen::VectorXd> rows;  // by factor id (empty for costs)
};

inline double FactorTolerance(const std::vector<double>& tolerances, int id) {
  return tolerances.empty() ? 1.0 : tolerances[static_cast<std::size_t>(id)];
}

inline bool Scale(const Problem& problem, const std::vector<double>& tolerances,
                  const Eigen::VectorXd& x, ScaledConstraints* out) {
  out->equality_norm = out->inequality_norm = 0.0;
  out->rows.assign(static_cast<std::size_t>(problem.num_factors()), Eigen::VectorXd());
  double e2 = 0.0, i2 = 0.0;
  for (int id = 0; id < problem.num_factors(); ++id) {
    const FactorKind kind = problem.factor(id).kind;
    if (kind == FactorKind::kCost) continue;
    Eigen::VectorXd& c = out->rows[static_cast<std::size_t>(id)];
    if (problem.EvaluateFactor(id, x, &c) != EvalStatus::kOk) return false;
    c /= FactorTolerance(tolerances, id);
    if (kind == FactorKind::kEquality) {
      e2 += c.squaredNorm();
    } else {
      i2 += c.cwiseMin(0.0).squaredNorm();
    }
  }
  out->equality_norm = std::sqrt(e2);
  out->inequality_norm = std::sqrt(i2);
  return true;
}

// Runs the rounds: round(k, x, &terms) gives the terms of round k at x (false: stop before
// it); after each LM solve, next(k, x) updates the method's state. Fills the Summary as the
// file comment says.
template <class Terms, class Next, class... Callbacks>
Summary RunRounds(const char* name, const Problem& problem, const LevenbergMarquardt& lm,
                  int max_rounds, Eigen::VectorXd* x, Terms&& terms_of, Next&& next,
                  Callbacks&&... callbacks) {
  cmc::internal::Stopwatch clock;
  Summary out;
  out.solver = name;
  out.feasibility_tolerance = lm.options.tolerances.feasibility;
  out.gradient_tolerance = lm.options.gradient_tolerance;
  if (!problem.finalized() || x == nullptr || x->size() != problem.ambient_size() ||
      max_rounds < 1) {
    out.termination = TerminationType::kInvalidInput;
    out.message = !problem.finalized() ? "the problem is not finalized (call Problem::Finalize)"
                                       : "x must have the problem's ambient size, and "
                                         "max_rounds must be at least 1";
    return out;
  }
  out.start_violation = problem.MaxViolation(*x);
  CostEvaluation costs;
  if (problem.EvaluateCosts(*x, &costs, false) == EvalStatus::kOk)
    out.initial_cost = costs.cost;
  // Statuses that end the rounds and are reported as they are.
  const auto fatal = [](TerminationType t) {
    return t == TerminationType::kUserStop || t == TerminationType::kInvalidInput ||
           t == TerminationType::kEvaluationFailed || t == TerminationType::kInfeasibleStart ||
           t == TerminationType::kRankDeficient || t == TerminationType::kQpFailed;
  };
  bool last_converged = false;
  for (int k = 0; k < max_rounds; ++k) {
    std::vector<PenaltyTerm> terms;
    if (!terms_of(k, *x, &terms)) break;
    const Problem relaxed = problem.Relaxed(*x, terms);
    std::string why;
    if (!relaxed.IsValid(&why)) {
      out.termination = TerminationType::kInvalidInput;
      out.message = why;
      return out;
    }
    Eigen::VectorXd y = *x;
    const Summary round = lm.Solve(relaxed, &y, callbacks...);
    out.iterations += round.iterations;
    out.rejected_steps += round.rejected_steps;
    out.cost_evaluations += round.cost_evaluations;
    out.linearize_time_s += round.linearize_time_s;
    out.step_time_s += round.step_time_s;
    out.retraction_time_s += round.retraction_time_s;
    if (round.IsSolutionUsable()) *x = y;  // else x stays the last round's point
    out.gradient_norm = round.gradient_norm;
    out.tangent_dimension = round.tangent_dimension;
    out.termination = round.termination;
    last_converged = round.converged();
    if (fatal(round.termination)) {
      out.message = "round " + std::to_string(k) + ": " + round.message;
      break;
    }
    if (!next(k, *x)) break;
  }
  out.max_violation = problem.MaxViolation(*x);
  out.feasible_point = out.max_violation <= out.feasibility_tolerance;
  if (problem.EvaluateCosts(*x, &costs, false) == EvalStatus::kOk) out.final_cost = costs.cost;
  if (!fatal(out.termination)) {
    if (out.feasible_point && last_converged) {
      out.termination = TerminationType::kConvergence;
    } else {
      out.termination = TerminationType::kMaxIterations;
      if (!out.feasible_point) {
        char buf[160];
        std::snprintf(buf, sizeof(buf),
                      "the last round ends at violation %.3g, above the feasibility tolerance "
                      "%.3g",
                      out.max_violation, out.feasibility_tolerance);
        out.message = buf;
      }
    }
  }
  out.total_time_s = clock.seconds();
  return out;
}

// The reference's LM (GTSAM's) counts accepted steps only.
inline LevenbergMarquardt InnerLm(int max_iterations) {
  LevenbergMarquardt lm;
  lm.options.max_iterations = max_iterations;
  lm.options.count_rejected_steps = false;
  return lm;
}

}  // namespace internal

/// min f + 0.5 mu |c_e|^2 + 0.5 mu |min(c_i, 0)|^2 (c: the constraint rows over their
/// tolerances), mu = initial_mu * mu_factor^k in round k, each round an LM of at most 30
/// iterations warm-started from the last. Stops early once the point is feasible and the
/// round's LM converged.
class PenaltyMethod {
 public:
  double initial_mu = 1e-4;
  double mu_factor = 4.0;
  int max_rounds = 16;
  std::vector<double> tolerances;  // per factor id (costs ignored); empty: all 1
  LevenbergMarquardt lm = internal::InnerLm(30);

  template <class... Callbacks>
  Summary Solve(const Problem& problem, Eigen::VectorXd* x, Callbacks&&... callbacks) const {
    double mu = initial_mu;
    bool done = false;
    auto terms = [&](int, const Eigen::VectorXd&, std::vector<PenaltyTerm>* t) {
      if (done) return false;
      for (int id = 0; id < problem.num_factors(); ++id) {
        const FactorKind kind = problem.factor(id).kind;
        if (kind == FactorKind::kCost) continue;
        t->push_back({id, kind == FactorKind::kInequality,
                      internal::FactorTolerance(tolerances, id), 1.0 / std::sqrt(mu), {}});
      }
      return true;
    };
    auto next = [&](int, const Eigen::VectorXd& y) {
      done = problem.MaxViolation(y) <= lm.options.tolerances.feasibility;
      mu *= mu_factor;
      return true;
    };
    return internal::RunRounds("sparse-penalty", problem, lm, max_rounds, x, terms, next,
                               callbacks...);
  }
};

/// The augmented Lagrangian of the reference: equality terms 0.5 mu_e |c_e - lambda_e /
/// mu_e|^2; per inequality 0.5 mu_i |min(c_i, 0)|^2 + 0.5 d |c_i - lambda_i / d|^2 (d small:
/// the second is the multiplier term -lambda_i c_i as a least-squares residual). After each
/// round lambda_e -= min(10, 0.1 mu_e) c_e and lambda_i = max(0, lambda_i - min(10, 0.1 mu_i)
/// c_i); mu_e (mu_i) doubles when |c_e| (|min(c_i, 0)|) fell by less than a factor 4.
/// The d term is also 0.5 d |c_i|^2 at lambda_i = 0, a pull of d c_i toward every inequality's
/// boundary, active or not: the reference's minimizer is off by O(d) (1e-6) there.
class AugmentedLagrangian {
 public:
  double initial_mu = 1.0;
  double d = 1e-6;
  double max_multiplier_step = 10.0, multiplier_step_fraction = 0.1;
  double sufficient_decrease = 0.25;
  int max_rounds = 10;
  std::vector<double> tolerances;  // per factor id (costs ignored); empty: all 1
  LevenbergMarquardt lm = internal::InnerLm(30);

  template <class... Callbacks>
  Summary Solve(const Problem& problem, Eigen::VectorXd* x, Callbacks&&... callbacks) const {
    double mu_e = initial_mu, mu_i = initial_mu;
    std::vector<Eigen::VectorXd> lambda(static_cast<std::size_t>(problem.num_factors()));
    internal::ScaledConstraints c;
    double previous_e = std::numeric_limits<double>::infinity(), previous_i = previous_e;
    bool done = false;
    auto terms = [&](int, const Eigen::VectorXd&, std::vector<PenaltyTerm>* t) {
      if (done) return false;
      for (int id = 0; id < problem.num_factors(); ++id) {
        const FactorInfo& info = problem.factor(id);
        if (info.kind == FactorKind::kCost) continue;
        Eigen::VectorXd& l = lambda[static_cast<std::size_t>(id)];
        if (l.size() == 0) l.setZero(info.num_rows);
        const double tol = internal::FactorTolerance(tolerances, id);
        std::vector<double> s(static_cast<std::size_t>(info.num_rows));
        if (info.kind == FactorKind::kEquality) {
          for (int r = 0; r < info.num_rows; ++r) s[static_cast<std::size_t>(r)] = l[r] / mu_e;
          t->push_back({id, false, tol, 1.0 / std::sqrt(mu_e), std::move(s)});
        } else {
          t->push_back({id, true, tol, 1.0 / std::sqrt(mu_i), {}});
          for (int r = 0; r < info.num_rows; ++r) s[static_cast<std::size_t>(r)] = l[r] / d;
          t->push_back({id, false, tol, 1.0 / std::sqrt(d), std::move(s)});
        }
      }
      return true;
    };
    auto next = [&](int, const Eigen::VectorXd& y) {
      if (!internal::Scale(problem, tolerances, y, &c)) return false;
      const double se = std::min(max_multiplier_step, multiplier_step_fraction * mu_e);
      const double si = std::min(max_multiplier_step, multiplier_step_fraction * mu_i);
      for (int id = 0; id < problem.num_factors(); ++id) {
        const FactorKind kind = problem.factor(id).kind;
        if (kind == FactorKind::kCost) continue;
        Eigen::VectorXd& l = lambda[static_cast<std::size_t>(id)];
        const Eigen::VectorXd& cv = c.rows[static_cast<std::size_t>(id)];
        if (kind == FactorKind::kEquality) {
          l -= se * cv;
        } else {
          l = (l - si * cv).cwiseMax(0.0);
        }
      }
      if (c.equality_norm >= sufficient_decrease * previous_e) mu_e *= 2.0;
      if (c.inequality_norm >= sufficient_decrease * previous_i) mu_i *= 2.0;
      previous_e = c.equality_norm;
      previous_i = c.inequality_norm;
      done = problem.MaxViolation(y) <= lm.options.tolerances.feasibility;
      return true;
    };
    return internal::RunRounds("sparse-augmented-lagrangian", problem, lm, max_rounds, x, terms,
                               next, callbacks...);
  }
};

/// CM-Opt: cmc's LM on the manifold of the equalities alone, each inequality a hinge cost
/// 0.5 mu |min(c_i, 0)|^2 (mu = 1e4). Its iterates satisfy the equalities, not the
/// inequalities.
class CmOpt {
 public:
  double mu = 1e4;
  std::vector<double> tolerances;  // per factor id (costs ignored); empty: all 1
  LevenbergMarquardt lm = internal::InnerLm(100);

  template <class... Callbacks>
  Summary Solve(const Problem& problem, Eigen::VectorXd* x, Callbacks&&... callbacks) const {
    auto terms = [&](int, const Eigen::VectorXd&, std::vector<PenaltyTerm>* t) {
      for (int id = 0; id < problem.num_factors(); ++id) {
        if (problem.factor(id).kind != FactorKind::kInequality) continue;
        t->push_back(
            {id, true, internal::FactorTolerance(tolerances, id), 1.0 / std::sqrt(mu), {}});
      }
      return true;
    };
    auto next = [](int, const Eigen::VectorXd&) { return false; };
    return internal::RunRounds("sparse-cm-opt", problem, lm, 1, x, terms, next, callbacks...);
  }
};

}  // namespace cmc::sparse
