// cmc/solver_summary.hpp: what a driver reports: the termination type (each value states its
// exact test), the per-iteration record handed to callbacks, and the Summary of a solve with a
// brief and a full report.
//
//   cmc::Summary summary = solver.Solve(manifold, cost, &x);
//   std::printf("%s\n", summary.BriefReport().c_str());
//   if (summary.IsSolutionUsable()) use(x);   // x is feasible whenever this is true
#pragma once

#include <cstdio>
#include <string>

#include "cmc/small_vector.hpp"

namespace cmc {

enum class TerminationType {
  kConvergence,        // stationarity: |Proj_Omega(-B^T grad f)| <= gradient_tolerance (eq. 10)
  kFunctionTolerance,  // an accepted step changed f by <= function_tolerance * max(1, |f|), or
                       // (trust-region drivers) moved x by <= step_tolerance * (1 + |x|), or,
                       // near stationarity, the decrease a step needs (GD: its Armijo term;
                       // trust region: the model's prediction) is at the round-off level of f
  kMaxIterations,      // the iteration cap was reached (GD: accepted steps; trust-region
                       // drivers: accepted and rejected steps together)
  kLineSearchFailed,   // no step gave sufficient decrease with a successful retraction
                       // within the allowed step reductions; x is the last feasible iterate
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
    case TerminationType::kLineSearchFailed: return "LINE_SEARCH_FAILED";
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
  double step_size = 0.0;          // line-search step (GD) or damping / radius (LM)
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
  double initial_cost = 0.0;          // at the feasible start
  double final_cost = 0.0;
  double gradient_norm = 0.0;         // stationarity measure at the final point
  // Active inequalities at the final point (global indices). Up to 32 are kept inside the
  // Summary, so that a solve on fixed-size CMCs makes no heap allocation.
  SmallVector<int, 32> active_set;
  int tangent_dimension = 0;
  double start_violation = 0.0;       // of x0 as given
  bool start_projected = false;       // x0 was projected onto M first
  double max_violation = 0.0;         // over the feasible start and every accepted iterate
  int cost_evaluations = 0;
  int gradient_evaluations = 0;
  int retractions = 0;
  int failed_retractions = 0;
  double projection_time_s = 0.0;     // feasible start
  double total_time_s = 0.0;          // everything, the feasible start included

  /// A stationary or no-longer-improving feasible point.
  bool converged() const {
    return termination == TerminationType::kConvergence ||
           termination == TerminationType::kFunctionTolerance;
  }

  /// x holds a feasible point (the best one found) whenever this is true.
  bool IsSolutionUsable() const {
    return termination != TerminationType::kInfeasibleStart &&
           termination != TerminationType::kInvalidInput && feasible_point;
  }

  std::string BriefReport() const {
    char buf[256];
    std::snprintf(buf, sizeof buf,
                  "%s: %s, %d iterations, cost %.9g -> %.9g, |grad| %.3g, %zu active, max "
                  "violation %.2g, %.3g s",
                  solver, ToString(termination), iterations, initial_cost, final_cost,
                  gradient_norm, active_set.size(), max_violation, total_time_s);
    return buf;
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
    line("solver", "%s", solver);
    line("termination", "%s", ToString(termination));
    if (!message.empty()) line("message", "%s", message.c_str());
    line("tangent dimension", "%d", tangent_dimension);
    line("iterations", "%d", iterations);
    line("initial cost", "%.12g", initial_cost);
    line("final cost", "%.12g", final_cost);
    line("stationarity |grad|", "%.6g", gradient_norm);
    std::string act;
    for (int i : active_set) act += std::to_string(i) + " ";
    line("active set", "%s", act.empty() ? "(none)" : act.c_str());
    line("start violation", "%.3g", start_violation);
    line("start projected", "%s", start_projected ? "yes" : "no");
    line("max violation", "%.3g", max_violation);
    line("cost evaluations", "%d", cost_evaluations);
    line("gradient evaluations", "%d", gradient_evaluations);
    line("retractions", "%d", retractions);
    line("failed retractions", "%d", failed_retractions);
    line("feasible start time s", "%.6f", projection_time_s);
    line("total time s", "%.6f", total_time_s);
    return out;
  }

  bool feasible_point = false;  // set by the driver: x satisfies the constraints
};

}  // namespace cmc
