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

#include "../common/bench_run.hpp"
#include "chain_problem.hpp"
#include "ipopt_adapter.hpp"

namespace {

struct Args {
  int links = 5, knots = 10, threads = 1;
  std::string solver = "ipopt", json;
  int print_level = 0, max_iter = 3000, curvature = -1, scaling = 1, step_qp_iterations = -1;
  int kink_damping = -1;  // -1: each method's own (cmc on, the baselines' reference LM off)
  int graph = -1, metric = -1, soc = -1;  // -1: each method's own (cmc on, the baselines off)
  int split = -1, correct_accepted = -1;   // likewise
  double max_cpu_time = 3600.0;
  double torque_limit_ratio = -1.0, joint_limit = -1.0;  // -1: chain::ChainOptions' defaults
};

using bench::Number;
using bench::Quote;
using bench::ResultRow;

/// Fills `row` and returns true when the solver ran (whatever its status); false with `why`
/// when it is not available.
using SolveFn = bool (*)(const chain::Chain&, const Args&, ResultRow* row, std::string* why);

bool SolveIpopt(const chain::Chain& c, const Args& a, ResultRow* row, std::string*) {
  chain::IpoptSettings s;
  s.print_level = a.print_level;
  s.max_iter = a.max_iter;
  s.max_cpu_time = a.max_cpu_time;
  const chain::IpoptRun run =
      chain::SolveWithIpopt(c.problem, &c.hessians, c.problem.initial_point(), s);
  bench::IpoptRow(run, c.problem, {}, s.tol, row);
  const Eigen::Vector2d tip = chain::TipPosition(c, run.x, c.options.knots - 1);
  row->extra.insert(row->extra.end(), {
      {"jacobian_nonzeros", std::to_string(run.jacobian_nonzeros)},
      {"hessian_nonzeros", std::to_string(run.hessian_nonzeros)},
      {"tip_x", Number(tip[0])},
      {"tip_y", Number(tip[1])},
      {"linear_solver", Quote(s.linear_solver)},
  });
  return true;
}

// The inner LM's settings from the command line (cmc's own LM and the baselines' rounds).
void Configure(const Args& a, cmc::sparse::LevenbergMarquardt* lm) {
  lm->num_threads = a.threads;
  if (a.curvature >= 0) lm->options.constraint_curvature = a.curvature == 1;
  lm->jacobi_scaling = a.scaling == 1;
  if (a.kink_damping >= 0) lm->kink_damping = a.kink_damping == 1;
  if (a.graph >= 0) lm->retraction.mutable_options().graph = a.graph == 1;
  if (a.split >= 0) lm->retraction.mutable_options().frame.split_by_scale = a.split == 1;
  if (a.correct_accepted >= 0) lm->correct_accepted_steps = a.correct_accepted == 1;
  if (a.metric >= 0) lm->model_metric = a.metric == 1;
  if (a.soc >= 0) lm->second_order_correction = a.soc == 1;
  if (a.step_qp_iterations >= 0) lm->step_qp.max_iterations = a.step_qp_iterations;
  lm->options.max_solver_time_in_seconds = a.max_cpu_time;
}

// One of cmc's sparse solvers (the LM or a baseline built on it), from the chain's guess.
template <class Solver>
bool SolveSparse(const char* name, const Solver& solver, const chain::Chain& c, const Args& a,
                 ResultRow* row) {
  Eigen::VectorXd x = c.problem.initial_point();
  bench::RunSparse(name, solver, c.problem, {}, &x, a.print_level, a.threads, row);
  const Eigen::Vector2d tip = chain::TipPosition(c, x, c.options.knots - 1);
  row->extra.insert(row->extra.end(), {{"tip_x", Number(tip[0])}, {"tip_y", Number(tip[1])}});
  return true;
}

// cmc's sparse trust-region LM (cmc/sparse/levenberg_marquardt.hpp).
bool SolveCmc(const chain::Chain& c, const Args& a, ResultRow* row, std::string*) {
  cmc::sparse::LevenbergMarquardt lm;
  lm.options.constraint_curvature = false;  // cmc's model here (see Usage)
  // cmc's settings on this benchmark: the graph retraction, restored inequalities in the
  // model's metric, the second-order correction (docs/sparse.md, "The graph retraction").
  lm.retraction.mutable_options().graph = true;
  // The basic variables chosen by the Jacobi scale first (FrameOptions::split_by_scale): every
  // joint's q, qd, qdd are then tangent coordinates, under the stiff collocation costs.
  lm.retraction.mutable_options().frame.split_by_scale = true;
  lm.correct_accepted_steps = true;  // the correction also for accepted steps
  lm.model_metric = true;
  lm.second_order_correction = true;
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
               "[--kink-damping 0|1] [--graph 0|1] [--metric 0|1] [--soc 0|1] [--split 0|1]\n"
               "[--correct-accepted 0|1]\n"
               "[--torque-limit-ratio R] [--joint-limit Q]\n"
               "  --max-iter: cmc's LM only (the baselines keep the reference's round caps)\n"
               "  --curvature, --scaling, --step-qp-iterations: cmc's LM and the baselines' rounds\n"
               "    (not sqp, whose steps have no constraints)\n"
               "  --curvature: the constraints' curvature in the model (default: 0 for cmc,\n"
               "    the Gauss-Newton model, which converges here with the graph retraction; 1 for\n"
               "    the baselines' rounds)\n"
               "  --scaling: Jacobi scaling of the variables (default 1)\n"
               "  --kink-damping: more damping only on the blocks at a kink of the cost\n"
               "    after a rejected step (default: 1 for cmc, 0 for the baselines)\n"
               "  --graph: the graph retraction (non-basic variables keep their step)\n"
               "  --metric: inequalities restored in the model's metric by the retraction\n"
               "  --soc: the second-order correction of a rejected step\n"
               "  --split: basic variables chosen by their scale first (the costs' variables\n"
               "    stay tangent coordinates)\n"
               "  --correct-accepted: the second-order correction also for an accepted step\n"
               "    with a ratio below 0.75 (the better trial is taken)\n"
               "    (defaults: 1 for cmc, 0 for the baselines)\n"
               "  --step-qp-iterations: the step QP's active-set iterations per step\n"
               "    (default 20; 0: the QP's own cap, 3 (rows + variables) + 10)\n"
               "  --torque-limit-ratio, --joint-limit: the task's limits (defaults 0.5 and\n"
               "    2 rad, docs/chain.md); large values leave every limit inactive\n");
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
    else if (k == "--soc") ok = integer(&a->soc) && a->soc <= 1;
    else if (k == "--metric") ok = integer(&a->metric) && a->metric <= 1;
    else if (k == "--graph") ok = integer(&a->graph) && a->graph <= 1;
    else if (k == "--split") ok = integer(&a->split) && a->split <= 1;
    else if (k == "--correct-accepted")
      ok = integer(&a->correct_accepted) && a->correct_accepted <= 1;
    else if (k == "--kink-damping") ok = integer(&a->kink_damping) && a->kink_damping <= 1;
    else if (k == "--scaling") ok = integer(&a->scaling) && a->scaling >= 0 && a->scaling <= 1;
    else if (k == "--step-qp-iterations")
      ok = integer(&a->step_qp_iterations) && a->step_qp_iterations >= 0;
    else if (k == "--max-cpu-time") a->max_cpu_time = std::strtod(v, &end), ok = *end == '\0';
    else if (k == "--torque-limit-ratio")
      a->torque_limit_ratio = std::strtod(v, &end), ok = *end == '\0' && a->torque_limit_ratio > 0;
    else if (k == "--joint-limit")
      a->joint_limit = std::strtod(v, &end), ok = *end == '\0' && a->joint_limit > 0;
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
  if (a.torque_limit_ratio > 0) o.torque_limit_ratio = a.torque_limit_ratio;
  if (a.joint_limit > 0) o.joint_limit = a.joint_limit;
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
  bench::PrintRow(row);

  if (!a.json.empty()) {
    const bench::Fields problem = {
        {"links", std::to_string(a.links)},
        {"knots", std::to_string(a.knots)},
        {"variables", std::to_string(n.variables)},
        {"equality_rows", std::to_string(n.equality_rows)},
        {"inequality_rows", std::to_string(n.inequality_rows)},
        {"components", std::to_string(n.components)},
        {"manifold_dimension", std::to_string(n.manifold_dimension)},
        {"cost_rows", std::to_string(n.cost_rows)},
        {"initial_cost", Number(costs.cost)},
        {"initial_max_violation", Number(v0)},
    };
    if (!bench::WriteJson(a.json, "chain_trajectory", problem, row)) {
      std::fprintf(stderr, "chain_trajectory: cannot write %s\n", a.json.c_str());
      return 1;
    }
  }
  return row.converged ? 0 : 1;
}
