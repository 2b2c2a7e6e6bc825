// cmc/solver_summary.hpp: what a driver reports: the termination type (each value states its
// exact test), the per-iteration record handed to callbacks, and the Summary of a solve with a
// brief and a full report.
//
//   cmc::Summary summary = solver.Solve(manifold, cost, &x);
//   std::printf("%s\n", summary.BriefReport().c_str());
//   if (summary.IsSolutionUsable()) use(x);   // x is feasible whenever this is true
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <string>

#include "cmc/small_vector.hpp"

namespace cmc {

enum class TerminationType {
  kConvergence,        // stationarity: |Proj_Omega(-B^T grad f)| <= gradient_tolerance (eq. 10)
                       // on the cone of the active, non-degenerate inequalities
  kFunctionTolerance,  // no longer improving (not a stationarity test): an accepted step
                       // changed f by <= function_tolerance * |f| (off by default), or
                       // (trust-region drivers) moved x by <= step_tolerance * (1 + |x|), or
                       // f's round-off hides every decrease and the projected gradient
                       // stopped shrinking (an accepted step within the round-off that did
                       // not reduce it; GD: a rejected trial whose first-order decrease
                       // alpha |theta|^2 was below it; trust region: a rejected step whose
                       // prediction and the best decrease along the projected gradient,
                       // |theta|^4 / (2 theta^T A theta), are both below it)
  kMaxIterations,      // the iteration cap was reached (GD: accepted steps; trust-region
                       // drivers: accepted and rejected steps together)
  kTimeLimit,          // max_solver_time_in_seconds passed; x is the last feasible iterate
  kLineSearchFailed,   // no step gave sufficient decrease with a successful retraction
                       // within the allowed step reductions; x is the last feasible iterate
  kDegenerate,         // as kLineSearchFailed, at a point where the active constraints are
                       // dependent or tangent to M (LICQ fails): the cone may not describe the
                       // feasible directions, so x may or may not be stationary
  kInfeasibleStart,    // x0 is infeasible and its projection onto M failed; x is unchanged
  kEvaluationFailed,   // the cost or a constraint returned false or NaN/Inf at an iterate
  kRankDeficient,      // the equality Jacobian is rank-deficient at an iterate (eq. 5)
  kQpFailed,           // a step or gradient QP failed (iteration cap or numerical trouble)
  kInvalidInput,       // invalid options, or manifold/point sizes that disagree (see message)
  kUserStop,           // a callback returned false
};

inline const char* ToString(TerminationType t) {
  switch (t) {
    case TerminationType::kConvergence: return "CONVERGENCE";
    case TerminationType::kFunctionTolerance: return "FUNCTION_TOLERANCE";
    case TerminationType::kMaxIterations: return "MAX_ITERATIONS";
    case TerminationType::kTimeLimit: return "TIME_LIMIT";
    case TerminationType::kLineSearchFailed: return "LINE_SEARCH_FAILED";
    case TerminationType::kDegenerate: return "DEGENERATE_ACTIVE_SET";
    case TerminationType::kInfeasibleStart: return "INFEASIBLE_START";
    case TerminationType::kEvaluationFailed: return "EVALUATION_FAILED";
    case TerminationType::kRankDeficient: return "RANK_DEFICIENT";
    case TerminationType::kQpFailed: return "QP_FAILED";
    case TerminationType::kInvalidInput: return "INVALID_INPUT";
    case TerminationType::kUserStop: return "USER_STOP";
  }
  return "UNKNOWN";
}

/// One row of the progress table; what callbacks receive.
struct IterationSummary {
  int iteration = 0;
  double cost = 0.0;
  double cost_change = 0.0;        // previous cost - this cost (0 at iteration 0)
  double gradient_norm = 0.0;      // |Proj_Omega(-B^T grad f)| at this iterate
  double step_norm = 0.0;          // |B theta| of the accepted step (ambient)
  double step_size = 0.0;          // GD: the line-search step alpha; trust-region drivers: the
                                   // damping lambda after the step
  int num_active = 0;              // active inequalities at this iterate
  double max_violation = 0.0;      // constraint violation at this iterate
  int retraction_iterations = 0;   // inner iterations spent on this step's retractions
  double time_s = 0.0;             // since the start of Solve
};

struct Summary {
  TerminationType termination = TerminationType::kInvalidInput;
  std::string message;                // what went wrong (failures only; empty otherwise)
  const char* solver = "";            // the driver's name (a string literal)
  int iterations = 0;                 // accepted steps
  int rejected_steps = 0;             // trial steps that were not taken (trust-region drivers)
  int corrected_steps = 0;            // accepted steps replaced by their second-order correction
  // Values that were never computed (a solve that stopped before the feasible start) are NaN.
  double initial_cost = kNotComputed;   // at the feasible start
  double final_cost = kNotComputed;
  double gradient_norm = kNotComputed;  // stationarity measure at the final point
  // The thresholds the solve was held to (its options'), so that a report can show each
  // measured value beside its test: converged() means gradient_norm <= gradient_tolerance,
  // a usable point max_violation <= feasibility_tolerance.
  double gradient_tolerance = kNotComputed;
  double feasibility_tolerance = kNotComputed;
  // Active inequalities at the final point (global indices). Up to 32 are kept inside the
  // Summary, so that a solve on fixed-size CMCs makes no heap allocation.
  SmallVector<int, 32> active_set;
  // Lagrange multipliers at the final point, for grad f = J_h^T nu + J_g^T mu with mu >= 0 (the
  // rows g >= 0; mu_i = 0 off the active set), one per constraint row in the order of the
  // Summary's indices (equalities, then inequalities, as the CMC or Problem stacks them).
  // Estimates from the last linearization: mu from the cone projection of -B^T grad f, nu by
  // least squares on grad f - J_g^T mu; they satisfy the KKT conditions to the stationarity
  // reached (gradient_norm). Empty when the solve ended before a feasible point was linearized.
  SmallVector<double, 32> equality_multipliers;
  SmallVector<double, 32> inequality_multipliers;
  int tangent_dimension = 0;
  double start_violation = kNotComputed;  // of x0 as given
  bool start_projected = false;           // x0 was projected onto M first
  int projection_iterations = 0;          // of that projection
  double max_violation = kNotComputed;    // over the feasible start and every accepted iterate
  int cost_evaluations = 0;
  int gradient_evaluations = 0;
  int retractions = 0;
  int failed_retractions = 0;
  int inexact_retractions = 0;        // feasible, but the projection did not settle
  double projection_time_s = 0.0;     // feasible start
  double total_time_s = 0.0;          // everything, the feasible start included
  // Where the iterations' time went (the trust-region drivers; 0 for GradientDescent):
  // linearizations (constraints, bases, cones, cost Jacobians, the model), step QPs, and
  // retractions with the cost at their result.
  double linearize_time_s = 0.0;
  double step_time_s = 0.0;
  double retraction_time_s = 0.0;

  static constexpr double kNotComputed = std::numeric_limits<double>::quiet_NaN();

  /// A stationarity test passed (kConvergence). A stall (kFunctionTolerance) is not
  /// convergence: check IsSolutionUsable() and gradient_norm.
  bool converged() const { return termination == TerminationType::kConvergence; }

  /// x holds a feasible point (the best one found) whenever this is true.
  bool IsSolutionUsable() const {
    return termination != TerminationType::kInfeasibleStart &&
           termination != TerminationType::kInvalidInput && feasible_point;
  }

  std::string BriefReport() const {
    char buf[320];
    if (!std::isfinite(initial_cost)) {  // stopped before the feasible start was evaluated
      std::snprintf(buf, sizeof buf, "%s: %s, %s, %.3g s", solver, ToString(termination),
                    message.empty() ? "no iterate" : message.c_str(), total_time_s);
      return buf;
    }
    // Each measured value beside the threshold of its test ("<=" where it passed).
    const char* grad_test = converged() ? "<=" : "vs tolerance";
    const char* viol_test = max_violation <= feasibility_tolerance ? "<=" : "vs tolerance";
    std::snprintf(buf, sizeof buf,
                  "%s: %s, %d iterations (%d rejected steps), cost %.9g -> %.9g, |grad| %.3g "
                  "%s %.3g, %zu active, max violation %.2g %s %.3g, %.3g s",
                  solver, ToString(termination), iterations, rejected_steps, initial_cost,
                  final_cost, gradient_norm, grad_test, gradient_tolerance, active_set.size(),
                  max_violation, viol_test, feasibility_tolerance, total_time_s);
    std::string out = buf;
    if (!message.empty()) out += " (" + message + ")";
    return out;
  }

  std::string FullReport() const {
    std::string out = "cmc solver summary\n";
    char buf[160];
    auto line = [&](const char* name, const char* fmt, auto value) {
      std::snprintf(buf, sizeof buf, "  %-24s", name);
      out += buf;
      std::snprintf(buf, sizeof buf, fmt, value);
      out += buf;
      out += '\n';
    };
    auto value = [&](const char* name, const char* fmt, double v) {
      if (std::isnan(v)) {
        line(name, "%s", "(not computed)");
      } else {
        line(name, fmt, v);
      }
    };
    line("solver", "%s", solver);
    line("termination", "%s", ToString(termination));
    if (!message.empty()) line("message", "%s", message.c_str());
    line("tangent dimension", "%d", tangent_dimension);
    line("iterations", "%d", iterations);
    line("rejected steps", "%d", rejected_steps);
    line("corrected steps", "%d", corrected_steps);
    value("initial cost", "%.12g", initial_cost);
    value("final cost", "%.12g", final_cost);
    value("stationarity |grad|", "%.6g", gradient_norm);
    value("gradient tolerance", "%.3g", gradient_tolerance);
    std::string act = std::to_string(active_set.size());
    if (!active_set.empty()) {
      act += ":";
      for (int i : active_set) act += " " + std::to_string(i);
    }
    line("active set", "%s", act.c_str());
    if (!equality_multipliers.empty() || !inequality_multipliers.empty()) {
      double nu = 0.0, mu = 0.0;
      for (double v : equality_multipliers) nu = std::max(nu, std::abs(v));
      for (double v : inequality_multipliers) mu = std::max(mu, v);
      char counts[128];
      std::snprintf(counts, sizeof counts, "%zu equality (max |nu| %.3g), %zu inequality (max mu %.3g)",
                    equality_multipliers.size(), nu, inequality_multipliers.size(), mu);
      line("multipliers", "%s", counts);
    }
    value("start violation", "%.3g", start_violation);
    line("start projected", "%s", start_projected ? "yes" : "no");
    if (start_projected) line("projection iterations", "%d", projection_iterations);
    value("max violation", "%.3g", max_violation);
    value("feasibility tolerance", "%.3g", feasibility_tolerance);
    line("cost evaluations", "%d", cost_evaluations);
    line("gradient evaluations", "%d", gradient_evaluations);
    line("retractions", "%d", retractions);
    line("failed retractions", "%d", failed_retractions);
    line("inexact retractions", "%d", inexact_retractions);
    line("feasible start time s", "%.6f", projection_time_s);
    if (linearize_time_s + step_time_s + retraction_time_s > 0.0) {
      line("linearize time s", "%.6f", linearize_time_s);
      line("step time s", "%.6f", step_time_s);
      line("retraction time s", "%.6f", retraction_time_s);
    }
    line("total time s", "%.6f", total_time_s);
    return out;
  }

  bool feasible_point = false;  // set by the driver: x satisfies the constraints
};

}  // namespace cmc
