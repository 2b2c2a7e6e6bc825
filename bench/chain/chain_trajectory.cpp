// chain_trajectory: the scalable chain benchmark (bench/chain/chain_problem.hpp,
// docs/chain.md). Builds the chain of L links over K knots, checks that the initial guess is
// feasible, solves it with one solver and writes one JSON document.
//
//   chain_trajectory --links 5 --knots 100 --solver ipopt --threads 1 --json out.json
//
// JSON: {"problem": {variables, equality_rows, inequality_rows, components,
// manifold_dimension, ...}, "results": [{solver, threads, status, iterations, time_s,
// time_per_iteration_s, linearize_time_s, step_time_s, retract_time_s, cost, max_violation,
// max_iterate_violation, ...}]}; a field that a solver does not measure is null.
// Exit codes: 0 solved, 1 not solved (or bad arguments), 2 solver not available.
//
// A solver is one function with the signature of SolveFn, listed in kSolvers: `--solver ipopt`
// (IPOPT with MUMPS and exact Hessians), `--solver cmc` (cmc's sparse LM), and the paper's
// baselines on cmc's LM, `penalty`, `augl`, `sqp` and `cmopt` (cmc/sparse/baselines.hpp).
// Every row has the final point's equality_violation and inequality_violation (largest row,
// problem units) and equality_violation_scaled, inequality_violation_scaled (the paper's
// measure: 2-norms of the rows over their tolerances, every tolerance 1 on the chain).
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include <cmc/sparse/baselines.hpp>
#include <cmc/sparse/levenberg_marquardt.hpp>

#include "chain_problem.hpp"
#include "ipopt_adapter.hpp"

namespace {

struct Args {
  int links = 5, knots = 10, threads = 1;
  std::string solver = "ipopt", json;
  int print_level = 0, max_iter = 3000, curvature = 1, scaling = 1, step_qp_iterations = -1;
  double max_cpu_time = 3600.0;
};

/// One row of "results". std::nullopt is written as null.
struct ResultRow {
  std::string solver, status;
  int threads = 1;
  bool converged = false;
  std::optional<int> iterations;
  std::optional<double> time_s, time_per_iteration_s, linearize_time_s, step_time_s,
      retract_time_s, cost, max_violation, max_iterate_violation;
  // Solver-specific extras, already formatted as JSON values.
  std::vector<std::pair<std::string, std::string>> extra;
};

/// Fills `row` and returns true when the solver ran (whatever its status); false with `why`
/// when it is not available.
using SolveFn = bool (*)(const chain::Chain&, const Args&, ResultRow* row, std::string* why);

std::string Number(std::optional<double> v) {
  if (!v || !std::isfinite(*v)) return "null";
  char b[32];
  std::snprintf(b, sizeof b, "%.9g", *v);
  return b;
}
std::string Quote(const std::string& s) {
  std::string out = "\"";
  for (char ch : s) {
    if (ch == '"' || ch == '\\') out += '\\';
    out += ch;
  }
  return out + "\"";
}

// The largest |h| and max(-g, 0) over the problem's equality and inequality factors.
// The final point's violations: the largest equality row |h| and inequality violation
// max(-g, 0) in the problem's units, and the paper's measure, the 2-norms of h / tol and of
// max(-g, 0) / tol (every tolerance is 1 on the chain, so only the norm differs).
struct Violations {
  double equality = 0.0, inequality = 0.0, equality_scaled = 0.0, inequality_scaled = 0.0;
};
Violations KindViolations(const cmc::Problem& p, const Eigen::VectorXd& x) {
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
    if (kind == cmc::FactorKind::kEquality) {
      v.equality = std::max(v.equality, c.cwiseAbs().maxCoeff());
      e2 += c.squaredNorm();
    } else {
      v.inequality = std::max(v.inequality, (-c).maxCoeff());
      i2 += c.cwiseMin(0.0).squaredNorm();
    }
  }
  v.inequality = std::max(v.inequality, 0.0);
  v.equality_scaled = std::sqrt(e2);
  v.inequality_scaled = std::sqrt(i2);
  return v;
}

std::vector<std::pair<std::string, std::string>> ViolationFields(const Violations& v) {
  return {{"equality_violation", Number(v.equality)},
          {"inequality_violation", Number(v.inequality)},
          {"equality_violation_scaled", Number(v.equality_scaled)},
          {"inequality_violation_scaled", Number(v.inequality_scaled)}};
}

bool SolveIpopt(const chain::Chain& c, const Args& a, ResultRow* row, std::string*) {
  chain::IpoptSettings s;
  s.print_level = a.print_level;
  s.max_iter = a.max_iter;
  s.max_cpu_time = a.max_cpu_time;
  const chain::IpoptRun run =
      chain::SolveWithIpopt(c.problem, &c.hessians, c.problem.initial_point(), s);
  row->solver = "ipopt";
  row->threads = 1;  // IPOPT 3.11 with sequential MUMPS: one thread whatever --threads says
  row->status = run.status;
  row->converged = run.success;
  row->iterations = run.iterations;
  row->time_s = run.time_s;
  row->time_per_iteration_s = run.time_s / std::max(run.iterations, 1);
  row->cost = run.cost;
  row->max_violation = run.max_violation;
  row->max_iterate_violation = run.max_iterate_violation;
  const Eigen::Vector2d tip = chain::TipPosition(c, run.x, c.options.knots - 1);
  const Violations kinds = KindViolations(c.problem, run.x);
  row->extra = ViolationFields(kinds);
  row->extra.insert(row->extra.end(), {
      {"cpu_time_s", Number(run.cpu_time_s)},
      {"max_iterate_inf_pr", Number(run.max_iterate_inf_pr)},
      {"checked_iterates", std::to_string(run.checked_iterates)},
      {"restoration_iterations", std::to_string(run.restoration_iterations)},
      {"hessian", Quote(run.difference_hessian_factors == 0 ? "exact (nested AD per factor)"
                                                            : "exact AD + differences")},
      {"difference_hessian_factors", std::to_string(run.difference_hessian_factors)},
      {"jacobian_nonzeros", std::to_string(run.jacobian_nonzeros)},
      {"hessian_nonzeros", std::to_string(run.hessian_nonzeros)},
      {"tip_x", Number(tip[0])},
      {"tip_y", Number(tip[1])},
      {"linear_solver", Quote(s.linear_solver)},
      {"tol", Number(s.tol)},
  });
  return true;
}

// The inner LM's settings from the command line (cmc's own LM and the baselines' rounds).
void Configure(const Args& a, cmc::sparse::LevenbergMarquardt* lm) {
  lm->num_threads = a.threads;
  lm->options.constraint_curvature = a.curvature == 1;
  lm->jacobi_scaling = a.scaling == 1;
  if (a.step_qp_iterations >= 0) lm->step_qp.max_iterations = a.step_qp_iterations;
  lm->options.max_solver_time_in_seconds = a.max_cpu_time;
}

// One of cmc's sparse solvers (the LM or a baseline built on it): every iterate is checked
// with the problem's own MaxViolation in the callback (outside the timed solve's statistics
// only in that it adds one constraint evaluation per iterate).
template <class Solver>
bool SolveSparse(const char* name, const Solver& solver, const chain::Chain& c, const Args& a,
                 ResultRow* row) {
  Eigen::VectorXd x = c.problem.initial_point();
  double worst = 0.0;
  const cmc::Summary s =
      solver.Solve(c.problem, &x, [&](const cmc::IterationSummary& it,
                                      const Eigen::VectorXd& xi) {
        worst = std::max(worst, c.problem.MaxViolation(xi));
        if (a.print_level > 0)
          std::printf("%4d  cost %.9e  |grad| %.3e  step %.3e  damping %.2e  active %d  %.3f s\n",
                      it.iteration, it.cost, it.gradient_norm, it.step_norm, it.step_size,
                      it.num_active, it.time_s);
      });
  row->solver = name;
  row->threads = a.threads;
  row->status = cmc::ToString(s.termination);
  row->converged = s.converged();
  row->iterations = s.iterations;
  row->time_s = s.total_time_s;
  row->time_per_iteration_s = s.total_time_s / std::max(s.iterations, 1);
  row->linearize_time_s = s.linearize_time_s;
  row->step_time_s = s.step_time_s;
  row->retract_time_s = s.retraction_time_s;
  row->cost = s.final_cost;
  row->max_violation = c.problem.MaxViolation(x);
  row->max_iterate_violation = worst;
  const Violations kinds = KindViolations(c.problem, x);
  const Eigen::Vector2d tip = chain::TipPosition(c, x, c.options.knots - 1);
  row->extra = ViolationFields(kinds);
  row->extra.insert(row->extra.end(), {
      {"gradient_norm", Number(s.gradient_norm)},
      {"rejected_steps", std::to_string(s.rejected_steps)},
      {"inexact_retractions", std::to_string(s.inexact_retractions)},
      {"active_inequalities", std::to_string(s.active_set.size())},
      {"tangent_dimension", std::to_string(s.tangent_dimension)},
      {"message", Quote(s.message)},
      {"tip_x", Number(tip[0])},
      {"tip_y", Number(tip[1])},
  });
  return true;
}

// cmc's sparse trust-region LM (cmc/sparse/levenberg_marquardt.hpp).
bool SolveCmc(const chain::Chain& c, const Args& a, ResultRow* row, std::string*) {
  cmc::sparse::LevenbergMarquardt lm;
  Configure(a, &lm);
  lm.options.max_iterations = a.max_iter;
  return SolveSparse("cmc", lm, c, a, row);
}
// The paper's baselines (cmc/sparse/baselines.hpp), with the reference's round and
// iteration counts (--max-iter is cmc's alone) and every constraint tolerance 1.
bool SolvePenalty(const chain::Chain& c, const Args& a, ResultRow* row, std::string*) {
  cmc::sparse::PenaltyMethod m;
  Configure(a, &m.lm);
  return SolveSparse("penalty", m, c, a, row);
}
bool SolveAugmentedLagrangian(const chain::Chain& c, const Args& a, ResultRow* row,
                              std::string*) {
  cmc::sparse::AugmentedLagrangian m;
  Configure(a, &m.lm);
  return SolveSparse("augl", m, c, a, row);
}
// The SQP keeps the reference's settings whole: it has no inner LM to configure.
bool SolveSqp(const chain::Chain& c, const Args& a, ResultRow* row, std::string*) {
  const cmc::sparse::Sqp m;
  return SolveSparse("sqp", m, c, a, row);
}
bool SolveCmOpt(const chain::Chain& c, const Args& a, ResultRow* row, std::string*) {
  cmc::sparse::CmOpt m;
  Configure(a, &m.lm);
  return SolveSparse("cmopt", m, c, a, row);
}

const std::pair<const char*, SolveFn> kSolvers[] = {{"ipopt", SolveIpopt},
                                                     {"cmc", SolveCmc},
                                                     {"penalty", SolvePenalty},
                                                     {"augl", SolveAugmentedLagrangian},
                                                     {"sqp", SolveSqp},
                                                     {"cmopt", SolveCmOpt}};

void Usage() {
  std::fprintf(stderr,
               "usage: chain_trajectory [--links L] [--knots K] "
               "[--solver ipopt|cmc|penalty|augl|sqp|cmopt] "
               "[--threads T] [--json FILE] [--print-level N] [--max-iter N] "
               "[--max-cpu-time S] [--curvature 0|1] [--scaling 0|1] [--step-qp-iterations N]\n"
               "  --max-iter: cmc's LM only (the baselines keep the reference's round caps)\n"
               "  --curvature, --scaling, --step-qp-iterations: cmc's LM and the baselines' rounds\n"
               "    (not sqp, whose steps have no constraints)\n"
               "  --curvature: the constraints' curvature in the model (default 1)\n"
               "  --scaling: Jacobi scaling of the variables (default 1)\n"
               "  --step-qp-iterations: the step QP's active-set iterations per step\n"
               "    (default 20; 0: the QP's own cap, 3 (rows + variables) + 10)\n");
}

bool Parse(int argc, char** argv, Args* a) {
  for (int i = 1; i < argc; ++i) {
    const std::string k = argv[i];
    if (k == "--help" || k == "-h") return false;
    if (i + 1 >= argc) {
      std::fprintf(stderr, "chain_trajectory: %s needs a value\n", k.c_str());
      return false;
    }
    const char* v = argv[++i];
    char* end = nullptr;
    auto integer = [&](int* out) {
      const long n = std::strtol(v, &end, 10);
      if (*end != '\0' || n < 0) return false;
      *out = static_cast<int>(n);
      return true;
    };
    bool ok = true;
    if (k == "--links") ok = integer(&a->links);
    else if (k == "--knots") ok = integer(&a->knots);
    else if (k == "--threads") ok = integer(&a->threads) && a->threads >= 1;
    else if (k == "--solver") a->solver = v;
    else if (k == "--json") a->json = v;
    else if (k == "--print-level") ok = integer(&a->print_level);
    else if (k == "--max-iter") ok = integer(&a->max_iter);
    else if (k == "--curvature") ok = integer(&a->curvature) && a->curvature <= 1;
    else if (k == "--scaling") ok = integer(&a->scaling) && a->scaling >= 0 && a->scaling <= 1;
    else if (k == "--step-qp-iterations")
      ok = integer(&a->step_qp_iterations) && a->step_qp_iterations >= 0;
    else if (k == "--max-cpu-time") a->max_cpu_time = std::strtod(v, &end), ok = *end == '\0';
    else {
      std::fprintf(stderr, "chain_trajectory: unknown option %s\n", k.c_str());
      return false;
    }
    if (!ok) {
      std::fprintf(stderr, "chain_trajectory: bad value for %s: %s\n", k.c_str(), v);
      return false;
    }
  }
  return true;
}

}  // namespace

int main(int argc, char** argv) {
  Args a;
  if (!Parse(argc, argv, &a)) {
    Usage();
    return 1;
  }
  SolveFn solve = nullptr;
  for (const auto& s : kSolvers) {
    if (a.solver == s.first) solve = s.second;
  }
  if (solve == nullptr) {
    std::fprintf(stderr,
                 "chain_trajectory: unknown solver '%s' (ipopt, cmc, penalty, augl, sqp, cmopt)\n",
                 a.solver.c_str());
    return 1;
  }

  chain::ChainOptions o;
  o.links = a.links;
  o.knots = a.knots;
  const auto t0 = std::chrono::steady_clock::now();
  const chain::Chain c = chain::BuildChain(o);
  const double build_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  if (!c.error.empty()) {
    std::fprintf(stderr, "chain_trajectory: %s\n", c.error.c_str());
    return 1;
  }
  const chain::ChainCounts n = chain::MeasuredCounts(c.problem);
  const Eigen::VectorXd x0 = c.problem.initial_point();
  const double v0 = c.problem.MaxViolation(x0);
  cmc::CostEvaluation costs;
  c.problem.EvaluateCosts(x0, &costs, false);
  std::printf("chain L=%d K=%d: %ld variables, %ld equality rows, %ld inequality rows, "
              "%ld components, manifold dimension %ld; built in %.3f s\n",
              a.links, a.knots, n.variables, n.equality_rows, n.inequality_rows, n.components,
              n.manifold_dimension, build_s);
  std::printf("initial guess: max violation %.2e, cost %.6g\n", v0, costs.cost);
  if (!(n == chain::ExpectedCounts(a.links, a.knots))) {
    std::fprintf(stderr, "chain_trajectory: the counts differ from docs/chain.md's formulas\n");
    return 1;
  }

  ResultRow row;
  row.threads = a.threads;
  std::string why;
  if (!solve(c, a, &row, &why)) {
    std::fprintf(stderr, "chain_trajectory: %s\n", why.c_str());
    return 2;
  }
  if (a.solver == "ipopt" && a.threads != 1) {
    std::printf("note: ipopt runs on one thread; --threads %d ignored\n", a.threads);
  }
  std::printf("%s: %s, %s iterations, %s s (%s s/iteration), cost %s, max violation %s, "
              "max iterate violation %s\n",
              row.solver.c_str(), row.status.c_str(),
              row.iterations ? std::to_string(*row.iterations).c_str() : "?",
              Number(row.time_s).c_str(), Number(row.time_per_iteration_s).c_str(),
              Number(row.cost).c_str(), Number(row.max_violation).c_str(),
              Number(row.max_iterate_violation).c_str());
  if (row.linearize_time_s) {
    std::printf("%s: time in linearizations %s s, step QPs %s s, retractions %s s\n",
                row.solver.c_str(), Number(row.linearize_time_s).c_str(),
                Number(row.step_time_s).c_str(), Number(row.retract_time_s).c_str());
  }

  if (!a.json.empty()) {
    std::FILE* f = std::fopen(a.json.c_str(), "w");
    if (f == nullptr) {
      std::fprintf(stderr, "chain_trajectory: cannot write %s\n", a.json.c_str());
      return 1;
    }
    std::fprintf(f, "{\n  \"benchmark\": \"chain_trajectory\",\n  \"problem\": {\n");
    std::fprintf(f,
                 "    \"links\": %d,\n    \"knots\": %d,\n    \"variables\": %ld,\n"
                 "    \"equality_rows\": %ld,\n    \"inequality_rows\": %ld,\n"
                 "    \"components\": %ld,\n    \"manifold_dimension\": %ld,\n"
                 "    \"cost_rows\": %ld,\n    \"initial_cost\": %s,\n"
                 "    \"initial_max_violation\": %s\n  },\n",
                 a.links, a.knots, n.variables, n.equality_rows, n.inequality_rows, n.components,
                 n.manifold_dimension, n.cost_rows, Number(costs.cost).c_str(),
                 Number(v0).c_str());
    std::fprintf(f, "  \"results\": [\n    {\n");
    std::vector<std::pair<std::string, std::string>> fields = {
        {"solver", Quote(row.solver)},
        {"threads", std::to_string(row.threads)},
        {"status", Quote(row.status)},
        {"converged", row.converged ? "true" : "false"},
        {"iterations", row.iterations ? std::to_string(*row.iterations) : "null"},
        {"time_s", Number(row.time_s)},
        {"time_per_iteration_s", Number(row.time_per_iteration_s)},
        {"linearize_time_s", Number(row.linearize_time_s)},
        {"step_time_s", Number(row.step_time_s)},
        {"retract_time_s", Number(row.retract_time_s)},
        {"cost", Number(row.cost)},
        {"max_violation", Number(row.max_violation)},
        {"max_iterate_violation", Number(row.max_iterate_violation)},
    };
    fields.insert(fields.end(), row.extra.begin(), row.extra.end());
    for (std::size_t i = 0; i < fields.size(); ++i) {
      std::fprintf(f, "      %s: %s%s\n", Quote(fields[i].first).c_str(),
                   fields[i].second.c_str(), i + 1 < fields.size() ? "," : "");
    }
    std::fprintf(f, "    }\n  ]\n}\n");
    std::fclose(f);
  }
  return row.converged ? 0 : 1;
}
