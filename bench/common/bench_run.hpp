// bench/common/bench_run.hpp: what the trajectory benchmarks (bench/chain/chain_trajectory.cpp,
// bench/quadruped/quadruped_jump.cpp) share: one result row per solve, the final point's
// violations in the problem's units and over the constraints' tolerances (the paper's
// measure), cmc's sparse solvers run with every iterate checked, and the JSON document.
//
//   bench::ResultRow row;
//   bench::RunSparse("cmc", lm, problem, tolerances, &x, print_level, threads, &row);
//   bench::WriteJson("out.json", "chain_trajectory", {{"knots", "100"}}, row);
//
// Benchmark code, not library code.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include <Eigen/Core>

#include <cmc/problem.hpp>
#include <cmc/solver_summary.hpp>

namespace bench {

using Fields = std::vector<std::pair<std::string, std::string>>;

/// One row of "results". std::nullopt is written as null.
struct ResultRow {
  std::string solver, status;
  int threads = 1;
  bool converged = false;
  std::optional<int> iterations;
  std::optional<double> time_s, linearize_time_s, step_time_s,
      retract_time_s, cost, max_violation, max_iterate_violation;
  Fields extra;  // solver- or problem-specific, already formatted as JSON values
};

inline std::string Number(std::optional<double> v) {
  if (!v || !std::isfinite(*v)) return "null";
  char b[32];
  std::snprintf(b, sizeof b, "%.9g", *v);
  return b;
}
inline std::string Quote(const std::string& s) {
  std::string out = "\"";
  for (char ch : s) {
    if (static_cast<unsigned char>(ch) < 0x20) {  // control characters: \u00XX
      char b[8];
      std::snprintf(b, sizeof b, "\\u%04x", static_cast<unsigned>(static_cast<unsigned char>(ch)));
      out += b;
      continue;
    }
    if (ch == '"' || ch == '\\') out += '\\';
    out += ch;
  }
  return out + "\"";
}

/// The final point's violations: the largest equality row |h| and inequality violation
/// max(-g, 0) in the problem's units, and the paper's measure, the 2-norms of h / tol and of
/// max(-g, 0) / tol over all rows (tolerances per factor id; empty: all 1).
struct Violations {
  double equality = 0.0, inequality = 0.0, equality_scaled = 0.0, inequality_scaled = 0.0;
};
inline Violations KindViolations(const cmc::Problem& p, const std::vector<double>& tolerances,
                                 const Eigen::VectorXd& x) {
  Violations v;
  double e2 = 0.0, i2 = 0.0;
  Eigen::VectorXd c;
  for (int id = 0; id < p.num_factors(); ++id) {
    const cmc::FactorKind kind = p.factor(id).kind;
    if (kind == cmc::FactorKind::kCost) continue;
    if (p.EvaluateFactor(id, x, &c) != cmc::EvalStatus::kOk) {
      const double inf = std::numeric_limits<double>::infinity();
      return {inf, inf, inf, inf};
    }
    if (c.size() == 0) continue;
    const double tol = tolerances.empty() ? 1.0 : tolerances[static_cast<std::size_t>(id)];
    if (kind == cmc::FactorKind::kEquality) {
      v.equality = std::max(v.equality, c.cwiseAbs().maxCoeff());
      e2 += c.squaredNorm() / (tol * tol);
    } else {
      v.inequality = std::max(v.inequality, (-c).maxCoeff());
      i2 += c.cwiseMin(0.0).squaredNorm() / (tol * tol);
    }
  }
  v.inequality = std::max(v.inequality, 0.0);
  v.equality_scaled = std::sqrt(e2);
  v.inequality_scaled = std::sqrt(i2);
  return v;
}

inline Fields ViolationFields(const Violations& v) {
  return {{"equality_violation", Number(v.equality)},
          {"inequality_violation", Number(v.inequality)},
          {"equality_violation_scaled", Number(v.equality_scaled)},
          {"inequality_violation_scaled", Number(v.inequality_scaled)}};
}

/// Runs one of cmc's sparse solvers (the LM or a baseline built on it) from *x; every iterate
/// is checked with the problem's own MaxViolation in the callback (which adds one constraint
/// evaluation per iterate to the measured time). print_level > 0 prints a line per iteration.
/// The row's "history" is [iteration, time_s, cost] per iterate.
template <class Solver>
void RunSparse(const char* name, const Solver& solver, const cmc::Problem& problem,
               const std::vector<double>& tolerances, Eigen::VectorXd* x, int print_level,
               int threads, ResultRow* row) {
  double worst = 0.0;
  std::string history = "[";
  const cmc::Summary s =
      solver.Solve(problem, x, [&](const cmc::IterationSummary& it, const Eigen::VectorXd& xi) {
        worst = std::max(worst, problem.MaxViolation(xi));
        history += (history.size() > 1 ? ",[" : "[") + std::to_string(it.iteration) + "," +
                   Number(it.time_s) + "," + Number(it.cost) + "]";
        if (print_level > 0) {
          std::printf("%4d  cost %.9e  |grad| %.3e  step %.3e  damping %.2e  active %d  "
                      "retraction iterations %d  %.3f s\n",
                      it.iteration, it.cost, it.gradient_norm, it.step_norm, it.step_size,
                      it.num_active, it.retraction_iterations, it.time_s);
          std::fflush(stdout);
        }
      });
  row->solver = name;
  row->threads = threads;
  row->status = cmc::ToString(s.termination);
  row->converged = s.converged();
  row->iterations = s.iterations;
  row->time_s = s.total_time_s;
  row->linearize_time_s = s.linearize_time_s;
  row->step_time_s = s.step_time_s;
  row->retract_time_s = s.retraction_time_s;
  row->cost = s.final_cost;
  row->max_violation = problem.MaxViolation(*x);
  row->max_iterate_violation = worst;
  row->extra = ViolationFields(KindViolations(problem, tolerances, *x));
  row->extra.insert(row->extra.end(),
                    {{"gradient_norm", Number(s.gradient_norm)},
                     {"rejected_steps", std::to_string(s.rejected_steps)},
                     {"corrected_steps", std::to_string(s.corrected_steps)},
                     {"inexact_retractions", std::to_string(s.inexact_retractions)},
                     {"active_inequalities", std::to_string(s.active_set.size())},
                     {"tangent_dimension", std::to_string(s.tangent_dimension)},
                     {"message", Quote(s.message)},
                     {"history", history + "]"}});
}

/// The row of an IPOPT run (bench/chain/ipopt_adapter.hpp's IpoptRun; a template so that this
/// header needs no IPOPT): one thread (IPOPT 3.11 with sequential MUMPS), its own status.
template <class IpoptRun>
void IpoptRow(const IpoptRun& run, const cmc::Problem& problem,
              const std::vector<double>& tolerances, double tol, ResultRow* row) {
  row->solver = "ipopt";
  row->threads = 1;
  row->status = run.status;
  row->converged = run.success;
  row->iterations = run.iterations;
  row->time_s = run.time_s;
  row->cost = run.cost;
  row->max_violation = run.max_violation;
  row->max_iterate_violation = run.max_iterate_violation;
  row->extra = ViolationFields(KindViolations(problem, tolerances, run.x));
  row->extra.insert(
      row->extra.end(),
      {{"cpu_time_s", Number(run.cpu_time_s)},
       {"max_iterate_inf_pr", Number(run.max_iterate_inf_pr)},
       {"checked_iterates", std::to_string(run.checked_iterates)},
       {"restoration_iterations", std::to_string(run.restoration_iterations)},
       {"hessian", Quote(run.difference_hessian_factors == 0
                             ? "exact (nested AD per factor)"
                             : "exact AD where registered, central differences of the AD "
                               "Jacobian elsewhere")},
       {"difference_hessian_factors", std::to_string(run.difference_hessian_factors)},
       {"tol", Number(tol)}});
}

/// time_s over the iterations (at least one), when both are known.
inline std::optional<double> TimePerIteration(const ResultRow& row) {
  if (!row.time_s || !row.iterations) return std::nullopt;
  return *row.time_s / std::max(*row.iterations, 1);
}

/// The one-line result a benchmark prints.
inline void PrintRow(const ResultRow& row) {
  std::printf("%s: %s, %s iterations, %s s (%s s/iteration), cost %s, max violation %s, "
              "max iterate violation %s\n",
              row.solver.c_str(), row.status.c_str(),
              row.iterations ? std::to_string(*row.iterations).c_str() : "?",
              Number(row.time_s).c_str(), Number(TimePerIteration(row)).c_str(),
              Number(row.cost).c_str(), Number(row.max_violation).c_str(),
              Number(row.max_iterate_violation).c_str());
  if (row.linearize_time_s) {
    std::printf("%s: time in linearizations %s s, step QPs %s s, retractions %s s\n",
                row.solver.c_str(), Number(row.linearize_time_s).c_str(),
                Number(row.step_time_s).c_str(), Number(row.retract_time_s).c_str());
  }
}

/// {"benchmark": name, "problem": {problem fields}, "results": [row]}. False when the file
/// cannot be written.
inline bool WriteJson(const std::string& path, const std::string& benchmark,
                      const Fields& problem, const ResultRow& row) {
  std::FILE* f = std::fopen(path.c_str(), "w");
  if (f == nullptr) return false;
  const auto object = [&](const Fields& fields, const char* indent) {
    for (std::size_t i = 0; i < fields.size(); ++i)
      std::fprintf(f, "%s%s: %s%s\n", indent, Quote(fields[i].first).c_str(),
                   fields[i].second.c_str(), i + 1 < fields.size() ? "," : "");
  };
  std::fprintf(f, "{\n  \"benchmark\": %s,\n  \"problem\": {\n", Quote(benchmark).c_str());
  object(problem, "    ");
  std::fprintf(f, "  },\n  \"results\": [\n    {\n");
  Fields fields = {
      {"solver", Quote(row.solver)},
      {"threads", std::to_string(row.threads)},
      {"status", Quote(row.status)},
      {"converged", row.converged ? "true" : "false"},
      {"iterations", row.iterations ? std::to_string(*row.iterations) : "null"},
      {"time_s", Number(row.time_s)},
      {"time_per_iteration_s", Number(TimePerIteration(row))},
      {"linearize_time_s", Number(row.linearize_time_s)},
      {"step_time_s", Number(row.step_time_s)},
      {"retract_time_s", Number(row.retract_time_s)},
      {"cost", Number(row.cost)},
      {"max_violation", Number(row.max_violation)},
      {"max_iterate_violation", Number(row.max_iterate_violation)},
  };
  fields.insert(fields.end(), row.extra.begin(), row.extra.end());
  object(fields, "      ");
  std::fprintf(f, "    }\n  ]\n}\n");
  return std::fclose(f) == 0;
}

}  // namespace bench
