// cmc/sparse/baselines.hpp: the CMC-Opt paper's baselines on a cmc::Problem, for comparisons
// on the same factor graph, the same machine and the same linear algebra as
// cmc::sparse::LevenbergMarquardt (settings as in the paper's reference implementation):
//
//  - PenaltyMethod:       LM on f + 0.5 mu |c_e|^2 + 0.5 mu |min(c_i, 0)|^2, mu x4 per round
//  - AugmentedLagrangian: LM on f plus shifted quadratic terms, with multiplier updates
//  - CmOpt:               cmc's LM on the equality manifold, the inequalities as hinge costs
//  - Sqp:                 a trust region on an l1 + l2 merit function, the linearized
//                         constraints (equalities and violated inequalities) in each step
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
// it); solve(relaxed, &y) solves round k's relaxed problem from y = x; after it, next(k, x)
// updates the method's state. Fills the Summary as the file comment says.
template <class Terms, class Solve, class Next>
Summary RunRounds(const char* name, const Problem& problem, const TrustRegionOptions& options,
                  int max_rounds, Eigen::VectorXd* x, Terms&& terms_of, Solve&& solve,
                  Next&& next) {
  cmc::internal::Stopwatch clock;
  Summary out;
  out.solver = name;
  out.feasibility_tolerance = options.tolerances.feasibility;
  out.gradient_tolerance = options.gradient_tolerance;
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
    const Summary round = solve(relaxed, &y);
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
      // A one-round method keeps its solve's reason to stop (a stationary point of the
      // relaxed problem that is not feasible is no convergence of the method); rounds that
      // ran out are an iteration cap.
      if (max_rounds > 1 || out.termination == TerminationType::kConvergence)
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

// A round's solve by the sparse LM.
template <class... Callbacks>
auto SolveWith(const LevenbergMarquardt& lm, Callbacks&... callbacks) {
  return [&lm, &callbacks...](const Problem& relaxed, Eigen::VectorXd* y) {
    return lm.Solve(relaxed, y, callbacks...);
  };
}

// The reference's LM (GTSAM's, default parameters): it counts accepted steps only, it stops
// after an accepted step that lowers the cost by at most 1e-5 of it (GTSAM's default relative
// error tolerance), and a rejected step raises the damping of the whole model (no
// kink_damping). Its retraction is the orthographic one, with no second-order correction.
inline LevenbergMarquardt InnerLm(int max_iterations) {
  LevenbergMarquardt lm;
  lm.options.max_iterations = max_iterations;
  lm.options.count_rejected_steps = false;
  lm.options.function_tolerance = 1e-5;
  lm.kink_damping = false;
  lm.retraction.mutable_options().graph = false;  // the orthographic retraction
  lm.model_metric = false;
  lm.second_order_correction = false;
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
    return internal::RunRounds("sparse-penalty", problem, lm.options, max_rounds, x, terms,
                               internal::SolveWith(lm, callbacks...), next);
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
    return internal::RunRounds("sparse-augmented-lagrangian", problem, lm.options, max_rounds, x,
                               terms, internal::SolveWith(lm, callbacks...), next);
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
    return internal::RunRounds("sparse-cm-opt", problem, lm.options, 1, x, terms,
                               internal::SolveWith(lm, callbacks...), next);
  }
};

namespace internal {

// The merit function of Sqp: f + l1_e |c_e| + 0.5 l2_e |c_e|^2 + l1_i |c_i-| + 0.5 l2_i |c_i-|^2
// (c in units of the tolerances, c_i- the inequalities' violations).
struct MeritWeights {
  double l1_e, l2_e, l1_i, l2_i;
  double operator()(double f, double e, double i) const {
    return f + l1_e * e + 0.5 * l2_e * e * e + l1_i * i + 0.5 * l2_i * i * i;
  }
};

// The Subproblem of Sqp for internal::RunTrustRegion: the sparse LM's on the problem with
// every constraint a least-squares cost (group 0: the costs, 1: the equalities' rows c / tol,
// 2: the inequalities' hinge rows min(c / tol, 0)), judged by the merit function. Its step
// minimizes the costs' Gauss-Newton model plus 0.5 w (|c_e + J_e v|^2 + |c_v + J_v v|^2),
// w = constrained_weight, over the equalities and the inequalities violated at x (a satisfied
// inequality's hinge row is zero with a zero Jacobian), plus the damping. When that step's
// merit model does not decrease, the step is that of the merit system instead: the same
// model with group weights l2 + l1 / |c| (the norm |v| majorized at v = c by
// (|v|^2 / |c| + |c|) / 2), whose minimizer does decrease the merit model.
class MeritSubproblem {
 public:
  MeritSubproblem(const Problem& relaxed, std::vector<int> groups, const MeritWeights& merit,
                  double constrained_weight, const TrustRegionOptions& options,
                  Eigen::VectorXd* x)
      : inner_(relaxed, options, policy_, 1, x), merit_(merit),
        qp_weights_{1.0, constrained_weight, constrained_weight} {
    inner_.SetCostGroups(std::move(groups), qp_weights_);
  }

  bool Linearize(Summary* summary) {
    if (merit_system_) inner_.SetGroupWeights(qp_weights_);
    merit_system_ = false;
    if (!inner_.Linearize(summary)) return false;
    inner_.GroupSquaredNorms(false, &norms_);
    e0_ = std::sqrt(norms_[1]);
    i0_ = std::sqrt(norms_[2]);
    merit0_ = merit_(0.5 * norms_[0], e0_, i0_);
    return true;
  }
  double cost() const { return merit0_; }
  QpInfo SolveStep(double lambda) {
    if (merit_system_) inner_.SetGroupWeights(qp_weights_);
    merit_system_ = false;
    QpInfo info = inner_.SolveStep(lambda);
    if (!Solved(info)) return info;
    predicted_ = merit0_ - ModelMerit();
    if (predicted_ > 0.0) return info;
    const auto weight = [&](double l1, double l2, double c) {
      return c > 0.0 ? l2 + l1 / c : qp_weights_[1];
    };
    inner_.SetGroupWeights({1.0, weight(merit_.l1_e, merit_.l2_e, e0_),
                            weight(merit_.l1_i, merit_.l2_i, i0_)});
    merit_system_ = true;
    info = inner_.SolveStep(lambda);
    if (Solved(info)) predicted_ = merit0_ - ModelMerit();
    return info;
  }
  double Predicted() const { return predicted_; }
  EvalStatus Decrease(double* merit_new, double* actual) {
    double f_new = 0.0, weighted = 0.0;
    const EvalStatus s = inner_.Decrease(&f_new, &weighted);  // evaluates the trial point
    if (s != EvalStatus::kOk) return s;
    inner_.GroupSquaredNorms(true, &norms_);
    *merit_new = merit_(0.5 * norms_[0], std::sqrt(norms_[1]), std::sqrt(norms_[2]));
    *actual = merit0_ - *merit_new;
    return EvalStatus::kOk;
  }

  // The rest is the sparse LM's; the gradient is that of f + 0.5 w (|c_e|^2 + |c_i-|^2).
  double CauchyDecrease() const { return inner_.CauchyDecrease(); }
  RetractionResult Retract() { return inner_.Retract(); }
  void StoreMultipliers(Summary* summary) { inner_.StoreMultipliers(summary); }
  double gradient_norm() const { return inner_.gradient_norm(); }
  double cost_gradient_norm() const { return inner_.cost_gradient_norm(); }
  // The damping is absolute, as the reference's (GTSAM's) is: in units of the 1e8-weighted
  // model, as the LM's relative damping would be, the first steps are 1e8 times too short.
  double scale() const { return 1.0; }
  int num_active() const { return inner_.num_active(); }
  FrameStatus frame_status() const { return inner_.frame_status(); }
  const Eigen::VectorXd& point() const { return inner_.point(); }
  double point_norm() const { return inner_.point_norm(); }
  double normal_motion() const { return inner_.normal_motion(); }
  double step_norm() const { return inner_.step_norm(); }
  void Accept() { inner_.Accept(); }
  // The merit's rejections keep the reference's rule (more damping on the whole model).
  bool DampKinks(double, double) { return false; }
  bool SecondOrderCorrection(double) { return false; }
  bool KeepTrial() { return false; }
  void RestoreTrial() {}
  int tangent_size() const { return inner_.tangent_size(); }

 private:
  static bool Solved(const QpInfo& q) {
    return q.status == QpStatus::kSolved || q.status == QpStatus::kMaxIterations;
  }
  double ModelMerit() const {
    return merit_(0.5 * inner_.GroupModelSquaredNorm(0),
                  std::sqrt(inner_.GroupModelSquaredNorm(1)),
                  std::sqrt(inner_.GroupModelSquaredNorm(2)));
  }

  const ComponentProjection policy_;  // unused: the relaxed problem has no components
  SparseSubproblem inner_;
  MeritWeights merit_;
  std::vector<double> qp_weights_;
  bool merit_system_ = false;  // the inner model has the merit system's weights
  std::vector<double> norms_;  // per group |r_g|^2 (scratch)
  double e0_ = 0.0, i0_ = 0.0, merit0_ = 0.0, predicted_ = 0.0;
};

}  // namespace internal

/// The reference's "vanilla" SQP: a Levenberg-Marquardt trust region on the merit function
/// f + 100 |c_e| + 50 |c_e|^2 + 10 |c_i-| + 5 |c_i-|^2 (c over its tolerances, c_i- the
/// inequalities' violations, |.| the 2-norm). Each step minimizes the costs' Gauss-Newton model
/// with the linearized equalities and the linearized currently violated inequalities as
/// quadratic penalties of weight 1e8, plus the damping; when that step's merit model does not
/// decrease, the merit system's step instead (internal::MeritSubproblem); a step is accepted
/// when the merit's actual decrease is more than min_ratio times the model's. At most 100
/// accepted steps; it stops when an accepted step lowers the merit by at most 1e-5 of it
/// (function_tolerance, GTSAM's default relative error tolerance, which the reference uses).
/// Its iterates are not feasible in general; its Summary is as the other baselines' (the
/// violation and the cost of the final point; kConvergence only when the final point is
/// feasible and the gradient of f + 0.5e8 (|c_e|^2 + |c_i-|^2) passed gradient_tolerance).
/// The progress table's cost column is the merit.
class Sqp {
 public:
  internal::MeritWeights merit{100.0, 100.0, 10.0, 10.0};
  double constrained_weight = 1e8;
  std::vector<double> tolerances;  // per factor id (costs ignored); empty: all 1
  TrustRegionOptions options = Defaults();

  template <class... Callbacks>
  Summary Solve(const Problem& problem, Eigen::VectorXd* x, Callbacks&&... callbacks) const {
    std::vector<char> hinge;
    auto terms = [&](int, const Eigen::VectorXd&, std::vector<PenaltyTerm>* t) {
      for (int id = 0; id < problem.num_factors(); ++id) {
        const FactorKind kind = problem.factor(id).kind;
        if (kind == FactorKind::kCost) continue;
        t->push_back({id, kind == FactorKind::kInequality,
                      internal::FactorTolerance(tolerances, id), 1.0, {}});
        hinge.push_back(kind == FactorKind::kInequality);
      }
      return true;
    };
    auto solve = [&](const Problem& relaxed, Eigen::VectorXd* y) {
      cmc::internal::Stopwatch clock;
      Summary summary;
      summary.solver = "sparse-sqp";
      std::string why;
      if (!options.IsValid(&why)) {
        summary.termination = TerminationType::kInvalidInput;
        summary.message = why;
        return summary;
      }
      // The relaxed problem's costs: the source's costs, then one per term, in order.
      const int kept = relaxed.num_factors() - static_cast<int>(hinge.size());
      std::vector<int> groups;
      for (const CostFactor& c : relaxed.costs())
        groups.push_back(c.factor < kept ? 0 : (hinge[static_cast<std::size_t>(c.factor - kept)]
                                                    ? 2 : 1));
      summary.feasible_point = true;  // the relaxed problem has no constraints
      internal::MeritSubproblem sub(relaxed, std::move(groups), merit, constrained_weight,
                                    options, y);
      Summary out = cmc::internal::RunTrustRegion(options, &sub, &summary, clock, callbacks...);
      out.tangent_dimension = sub.tangent_size();
      return out;
    };
    auto next = [](int, const Eigen::VectorXd&) { return false; };
    return internal::RunRounds("sparse-sqp", problem, options, 1, x, terms, solve, next);
  }

 private:
  static TrustRegionOptions Defaults() {
    TrustRegionOptions o;
    o.max_iterations = 100;
    o.count_rejected_steps = false;
    o.function_tolerance = 1e-5;
    o.constraint_curvature = false;  // the relaxed problem has no constraints
    o.min_ratio = 1e-3;              // the reference's minimum model fidelity
    o.initial_damping = 1e-5;        // absolute (MeritSubproblem::scale), GTSAM's default
    o.max_damping = 1e20;            // the reference's lambda upper bound
    return o;
  }
};

}  // namespace cmc::sparse
