// quadruped_jump: the paper's benchmark (its Table I), the Vision 60 jump over a hurdle
// (bench/quadruped/jump_problem.hpp, quadruped-spec in bench/quadruped/README.md). Builds the
// 71-knot problem from the URDF, makes the per-knot feasible initial guess, solves it with one
// method and writes one JSON document (and, when asked, the trajectory as CSV).
//
//   quadruped_jump --solver cmc --threads 2 --json out.json --trajectory jump.csv
//
// JSON: {"problem": {variables, equality_rows, inequality_rows, components,
// manifold_dimension, ...}, "results": [{solver, threads, status, iterations, time_s, cost,
// max_violation, max_iterate_violation, equality_violation, inequality_violation (largest row,
// SI units), equality_violation_scaled, inequality_violation_scaled (the paper's measure:
// 2-norms of the rows over their tolerances), ...}]}. Exit codes: 0 solved (converged, or a
// baseline's final point feasible to 1e-9), 1 not (or bad arguments, or an infeasible guess).
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <type_traits>
#include <vector>

#include <cmc/sparse/baselines.hpp>
#include <cmc/sparse/levenberg_marquardt.hpp>

#include "../chain/ipopt_adapter.hpp"
#include "../common/bench_run.hpp"
#include "jump_problem.hpp"

#ifndef CMC_VISION60_URDF
#define CMC_VISION60_URDF "bench/quadruped/vision60.urdf"
#endif

namespace {

using bench::Number;
using bench::Quote;
using bench::ResultRow;

struct Args {
  std::string solver = "cmc", json, trajectory, urdf = CMC_VISION60_URDF, guess = "feasible";
  int threads = 1, print_level = 0, max_iter = 1000, curvature = 0, step_qp_iterations = -1;
  int kink_damping = -1;  // -1: each method's own (cmc on, the baselines' reference LM off)
  double max_cpu_time = 3600.0, function_tolerance = 0.0;
  std::string retraction, stop = "stationarity";  // retraction "": each method's own
  int metric = -1, soc = -1;                       // -1: each method's own
  int correct_accepted = 0;                        // cmc's LM: correct_accepted_steps
  std::array<int, 4> steps{{20, 10, 20, 20}};
};

// The trajectory, one row per knot: time, phase, the torso's position, the stick figure's
// points in the world (the body's front and back edge, per leg its hip, thigh and knee joint
// and its foot), joint angles and torques, and the world contact forces (0 off contact).
bool WriteTrajectory(const std::string& path, const quadruped::Robot& robot,
                     const quadruped::Jump& jump, const Eigen::VectorXd& x) {
  std::FILE* f = std::fopen(path.c_str(), "w");
  if (f == nullptr) return false;
  const cmc::Problem& P = jump.problem;
  const auto block = [&](auto var) { return x.segment(P.variable_offset(var.id()), var.size()); };
  const auto world = [&](int knot, int link, const Eigen::Vector3d& p) {
    const auto& var = jump.knots[static_cast<std::size_t>(knot)].T[static_cast<std::size_t>(link)];
    const quadruped::Pose<double> T = quadruped::Unpack<double>(cmc::Vector<cmc::kPoseSize>(block(var)));
    return Eigen::Vector3d(T.R * p + T.t);
  };
  const char* legs[4] = {"fl", "fr", "rl", "rr"};
  std::fprintf(f, "knot,time,phase,torso_x,torso_y,torso_z");
  for (const char* e : {"front", "back"}) std::fprintf(f, ",body_%s_x,body_%s_z", e, e);
  for (const char* l : legs)
    for (const char* pt : {"hip", "thigh", "knee", "foot"})
      std::fprintf(f, ",%s_%s_x,%s_%s_y,%s_%s_z", l, pt, l, pt, l, pt);
  for (int j = 0; j < 12; ++j) std::fprintf(f, ",q%d", j);
  for (int j = 0; j < 12; ++j) std::fprintf(f, ",tau%d", j);
  for (const char* l : legs) std::fprintf(f, ",%s_fx,%s_fy,%s_fz", l, l, l);
  std::fprintf(f, "\n");
  double time = 0.0;
  for (std::size_t k = 0; k < jump.knots.size(); ++k) {
    const quadruped::Knot& kn = jump.knots[k];
    const int K = static_cast<int>(k);
    const Eigen::Vector3d torso = world(K, 0, Eigen::Vector3d::Zero());
    std::fprintf(f, "%zu,%.6f,%d,%.6f,%.6f,%.6f", k, time, kn.phase, torso[0], torso[1], torso[2]);
    for (double ex : {0.44, -0.44}) {
      const Eigen::Vector3d e = world(K, 0, Eigen::Vector3d(ex, 0.0, -0.095));
      std::fprintf(f, ",%.6f,%.6f", e[0], e[2]);
    }
    for (int leg = 0; leg < 4; ++leg) {
      // A revolute joint's screw axis (w, v) in its child's COM frame passes through w x v.
      std::vector<Eigen::Vector3d> pts;
      for (int j : {robot.hip_joint(leg), robot.upper_joint(leg), robot.lower_joint(leg)}) {
        const quadruped::Joint& jt = robot.joints[static_cast<std::size_t>(j)];
        const Eigen::Vector3d w = jt.S.head<3>(), v = jt.S.tail<3>();
        pts.push_back(world(K, jt.child, w.cross(v)));
      }
      pts.push_back(world(K, robot.lower_link(leg), robot.contact_in_com));
      for (const Eigen::Vector3d& p : pts) std::fprintf(f, ",%.6f,%.6f,%.6f", p[0], p[1], p[2]);
    }
    for (int j = 0; j < 12; ++j) std::fprintf(f, ",%.6f", block(kn.q[static_cast<std::size_t>(j)])[0]);
    for (int j = 0; j < 12; ++j) std::fprintf(f, ",%.6f", block(kn.tau[static_cast<std::size_t>(j)])[0]);
    for (int leg = 0; leg < 4; ++leg) {
      Eigen::Vector3d lam = Eigen::Vector3d::Zero();
      if (kn.in_contact(leg)) lam = block(kn.lambda[static_cast<std::size_t>(leg)]);
      std::fprintf(f, ",%.6f,%.6f,%.6f", lam[0], lam[1], lam[2]);
    }
    std::fprintf(f, "\n");
    if (k + 1 < jump.knots.size())
      time += block(jump.dt[static_cast<std::size_t>(kn.phase)])[0];
  }
  return std::fclose(f) == 0;
}

using SolveFn = bool (*)(const quadruped::Jump&, const Args&, Eigen::VectorXd* x, ResultRow*,
                         std::string* why);

// IPOPT with MUMPS, tol 1e-8. Its Hessian of the Lagrangian: central differences of each
// factor's AD Jacobian (the chain registers nested-AD Hessians; the quadruped's factors are
// differenced, which the JSON row says).
bool SolveIpopt(const quadruped::Jump& jump, const Args& a, Eigen::VectorXd* x, ResultRow* row,
                std::string*) {
  chain::IpoptSettings s;
  s.print_level = a.print_level;
  s.max_iter = a.max_iter;
  s.max_cpu_time = a.max_cpu_time;
  const chain::FactorHessians none;
  const chain::IpoptRun run = chain::SolveWithIpopt(jump.problem, &none, *x, s);
  *x = run.x;
  bench::IpoptRow(run, jump.problem, jump.tolerances, s.tol, row);
  row->extra.insert(row->extra.end(), {{"linear_solver", Quote(s.linear_solver)}});
  return true;
}

void Configure(const Args& a, cmc::sparse::LevenbergMarquardt* lm) {
  lm->num_threads = a.threads;
  lm->options.constraint_curvature = a.curvature == 1;
  lm->options.max_solver_time_in_seconds = a.max_cpu_time;
  if (!a.retraction.empty()) {
    lm->retraction.mutable_options().orthographic = a.retraction != "metric";
    lm->retraction.mutable_options().graph = a.retraction == "graph";
  }
  if (a.metric >= 0) lm->model_metric = a.metric == 1;
  if (a.soc >= 0) lm->second_order_correction = a.soc == 1;
  lm->correct_accepted_steps = a.correct_accepted == 1;
  if (a.step_qp_iterations >= 0) lm->step_qp.max_iterations = a.step_qp_iterations;
  if (a.kink_damping >= 0) lm->kink_damping = a.kink_damping == 1;
}

bool SolveCmc(const quadruped::Jump& jump, const Args& a, Eigen::VectorXd* x, ResultRow* row,
              std::string*) {
  // The reference's CMC-Opt stops as GTSAM's LM does by default (quadruped-spec section 4),
  // as the baselines here do: the LM of their rounds, internal::InnerLm, with their 100 steps.
  const bool reference = a.stop == "reference";
  cmc::sparse::LevenbergMarquardt lm =
      reference ? cmc::sparse::internal::InnerLm(100) : cmc::sparse::LevenbergMarquardt{};
  // cmc's own LM (the reference's stop only takes the reference's rule), with cmc's settings
  // on this benchmark: the graph retraction, restored inequalities in the model's metric, the
  // second-order correction (docs/sparse.md, "The graph retraction").
  lm.kink_damping = true;
  lm.retraction.mutable_options().graph = true;
  lm.model_metric = true;
  lm.second_order_correction = true;
  Configure(a, &lm);
  if (!reference) lm.options.max_iterations = a.max_iter;
  if (!reference || a.function_tolerance > 0.0)
    lm.options.function_tolerance = a.function_tolerance;
  bench::RunSparse("cmc", lm, jump.problem, jump.tolerances, x, a.print_level, a.threads, row);
  row->extra.insert(row->extra.end(), {{"stop", Quote(a.stop)}});
  return true;
}
// The paper's baselines with the reference's settings and its tolerances (constraints are
// divided by them, quadruped-spec section 4). The SQP has no inner LM: one thread.
template <class Method, const char* kName>
bool SolveBaseline(const quadruped::Jump& jump, const Args& a, Eigen::VectorXd* x,
                   ResultRow* row, std::string*) {
  Method m;
  int threads = 1;
  if constexpr (!std::is_same_v<Method, cmc::sparse::Sqp>) {
    Configure(a, &m.lm);
    threads = a.threads;
  }
  m.tolerances = jump.tolerances;
  bench::RunSparse(kName, m, jump.problem, jump.tolerances, x, a.print_level, threads, row);
  return true;
}
constexpr char kPenalty[] = "penalty", kAugl[] = "augl", kSqp[] = "sqp", kCmOpt[] = "cmopt";

const std::pair<const char*, SolveFn> kSolvers[] = {
    {"cmc", SolveCmc},
    {kPenalty, SolveBaseline<cmc::sparse::PenaltyMethod, kPenalty>},
    {kAugl, SolveBaseline<cmc::sparse::AugmentedLagrangian, kAugl>},
    {kSqp, SolveBaseline<cmc::sparse::Sqp, kSqp>},
    {kCmOpt, SolveBaseline<cmc::sparse::CmOpt, kCmOpt>},
    {"ipopt", SolveIpopt}};

void Usage() {
  std::fprintf(stderr,
               "usage: quadruped_jump [--solver cmc|penalty|augl|sqp|cmopt|ipopt] [--threads T]\n"
               "                      [--json FILE] [--trajectory FILE.csv] [--print-level N]\n"
               "                      [--max-iter N] [--max-cpu-time S] [--steps S0,S1,S2,S3]\n"
               "                      [--curvature 0|1] [--kink-damping 0|1]\n"
               "                      [--guess feasible|nearest] [--urdf FILE]\n"
               "                      [--retraction graph|orthographic|metric] [--function-tolerance F]\n"
               "                      [--metric 0|1] [--soc 0|1] [--correct-accepted 0|1]\n"
               "                      [--stop stationarity|reference] [--step-qp-iterations N]\n"
               "  --guess: each knot's first feasible iterate (default) or its nearest feasible\n"
               "    point\n"
               "  --curvature: the constraints' curvature in cmc's model (default 0: the\n"
               "               Gauss-Newton model, which reaches the lower cost here)\n"
               "  --kink-damping: more damping only on the blocks of variables at a kink of\n"
               "    the cost after a rejected step (default: 1 for cmc, 0 for the baselines,\n"
               "    whose reference LM raises the whole model's damping)\n"
               "  --retraction: Retract's graph start (cmc's default: the correction on the\n"
               "    basic variables), its orthographic start (the baselines' default) or the\n"
               "    metric projection always (cmc and the baselines on its LM)\n"
               "  --metric, --soc: binding inequalities restored in the model's metric, and\n"
               "    the second-order correction of a rejected step (default: 1 for cmc, 0 for\n"
               "    the baselines)\n"
               "  --correct-accepted: the correction also of an accepted step with a ratio\n"
               "    below 0.75 (default 0)\n"
               "  --function-tolerance: cmc stops when a step lowers the cost by at most F\n"
               "    times the cost (default 0: off; the reference's rule is 1e-5)\n"
               "  --max-iter: cmc's LM and IPOPT (the baselines keep the reference's caps)\n"
               "  --stop: cmc runs to its stationarity test (default, up to --max-iter\n"
               "    steps) or stops by the reference's rule, as CM-Opt and SQP do: 100\n"
               "    accepted steps (--max-iter is then ignored), or a step that lowers the\n"
               "    cost by at most 1e-5 of it (or F of it, with --function-tolerance F > 0)\n"
               "  --step-qp-iterations: the step QP's active-set iterations per step (cmc\n"
               "    and the baselines on its LM; default 20; 0: the QP's own cap,\n"
               "    3 (rows + variables) + 10)\n"
               "  --steps: steps per phase (stance, rear push, flight, landing; default\n"
               "    20,10,20,20: the paper's 71 knots)\n");
}

bool Parse(int argc, char** argv, Args* a) {
  for (int i = 1; i < argc; ++i) {
    const std::string k = argv[i];
    if (k == "--help" || k == "-h" || i + 1 >= argc) return false;
    const char* v = argv[++i];
    char* end = nullptr;
    const auto integer = [&](int* out) {
      const long n = std::strtol(v, &end, 10);
      if (end == v || *end != '\0' || n < 0 || n > 1000000000L) return false;
      *out = static_cast<int>(n);
      return true;
    };
    bool ok = true;
    if (k == "--solver") a->solver = v;
    else if (k == "--json") a->json = v;
    else if (k == "--trajectory") a->trajectory = v;
    else if (k == "--urdf") a->urdf = v;
    else if (k == "--guess") a->guess = v, ok = a->guess == "feasible" || a->guess == "nearest";
    else if (k == "--retraction")
      a->retraction = v, ok = a->retraction == "graph" || a->retraction == "orthographic" ||
                               a->retraction == "metric";
    else if (k == "--metric") ok = integer(&a->metric) && a->metric <= 1;
    else if (k == "--soc") ok = integer(&a->soc) && a->soc <= 1;
    else if (k == "--correct-accepted")
      ok = integer(&a->correct_accepted) && a->correct_accepted <= 1;
    else if (k == "--step-qp-iterations")
      ok = integer(&a->step_qp_iterations);
    else if (k == "--stop")
      a->stop = v, ok = a->stop == "stationarity" || a->stop == "reference";
    else if (k == "--threads") ok = integer(&a->threads) && a->threads >= 1;
    else if (k == "--print-level") ok = integer(&a->print_level);
    else if (k == "--curvature") ok = integer(&a->curvature) && a->curvature <= 1;
    else if (k == "--kink-damping") ok = integer(&a->kink_damping) && a->kink_damping <= 1;
    else if (k == "--max-iter") ok = integer(&a->max_iter);
    else if (k == "--max-cpu-time") a->max_cpu_time = std::strtod(v, &end), ok = *end == '\0';
    else if (k == "--function-tolerance")
      a->function_tolerance = std::strtod(v, &end), ok = *end == '\0' && a->function_tolerance >= 0.0;
    else if (k == "--steps") {
      ok = std::sscanf(v, "%d,%d,%d,%d", &a->steps[0], &a->steps[1], &a->steps[2],
                       &a->steps[3]) == 4;
      for (int s : a->steps) ok = ok && s >= 1;
    } else {
      std::fprintf(stderr, "quadruped_jump: unknown option %s\n", k.c_str());
      return false;
    }
    if (!ok) {
      std::fprintf(stderr, "quadruped_jump: bad value for %s: %s\n", k.c_str(), v);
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
  for (const auto& s : kSolvers)
    if (a.solver == s.first) solve = s.second;
  if (solve == nullptr) {
    std::fprintf(stderr, "quadruped_jump: unknown solver '%s'\n", a.solver.c_str());
    return 1;
  }
  quadruped::Robot robot;
  std::string why;
  if (!quadruped::LoadVision60(a.urdf, &robot, &why)) {
    std::fprintf(stderr, "quadruped_jump: %s\n", why.c_str());
    return 1;
  }
  quadruped::JumpOptions o;
  o.steps = a.steps;
  quadruped::Jump jump;
  const auto t0 = std::chrono::steady_clock::now();
  if (!quadruped::BuildJump(robot, o, &jump, &why)) {
    std::fprintf(stderr, "quadruped_jump: %s\n", why.c_str());
    return 1;
  }
  const auto t1 = std::chrono::steady_clock::now();
  Eigen::VectorXd x;
  const quadruped::GuessReport guess =
      quadruped::InitialGuess(robot, o, jump, &x, a.guess == "nearest");
  const auto t2 = std::chrono::steady_clock::now();
  const double build_s = std::chrono::duration<double>(t1 - t0).count();
  const double guess_s = std::chrono::duration<double>(t2 - t1).count();
  const quadruped::JumpCounts n = quadruped::MeasuredCounts(jump);
  cmc::CostEvaluation costs;
  jump.problem.EvaluateCosts(x, &costs, false);
  std::printf("Vision 60 jump, %zu knots: %ld variables (%ld stored), %ld equality rows, "
              "%ld inequality rows, %ld components, manifold dimension %ld; built in %.2f s\n",
              jump.knots.size(), n.variables, n.ambient, n.equality_rows, n.inequality_rows,
              n.components, n.manifold_dimension, build_s);
  std::printf("initial guess (%s, %.2f s, %d projection iterations): max violation %.2e, "
              "cost %.6g\n", a.guess.c_str(), guess_s, guess.iterations(), guess.max_violation,
              costs.cost);
  if (!guess.ok()) {
    for (std::size_t k = 0; k < guess.knots.size(); ++k)
      if (!guess.knots[k].ok())
        std::fprintf(stderr, "quadruped_jump: knot %zu's guess: %s (violation %.2e)\n", k,
                     cmc::ToString(guess.knots[k].status), guess.knots[k].violation);
    return 1;
  }

  ResultRow row;
  if (!solve(jump, a, &x, &row, &why)) {
    std::fprintf(stderr, "quadruped_jump: %s\n", why.c_str());
    return 2;
  }
  bench::PrintRow(row);
  for (const auto& [key, value] : row.extra)
    if (key.rfind("equality_violation", 0) == 0 || key.rfind("inequality_violation", 0) == 0)
      std::printf("%s: %s %s\n", row.solver.c_str(), key.c_str(), value.c_str());

  if (!a.json.empty()) {
    const bench::Fields problem = {
        {"knots", std::to_string(jump.knots.size())},
        {"variables", std::to_string(n.variables)},
        {"stored_variables", std::to_string(n.ambient)},
        {"equality_rows", std::to_string(n.equality_rows)},
        {"stored_equality_rows", std::to_string(n.cmc_equality_rows)},
        {"inequality_rows", std::to_string(n.inequality_rows)},
        {"components", std::to_string(n.components)},
        {"manifold_dimension", std::to_string(n.manifold_dimension)},
        {"initial_cost", Number(costs.cost)},
        {"initial_max_violation", Number(guess.max_violation)},
        {"guess", Quote(a.guess)},
        {"guess_time_s", Number(guess_s)},
        {"guess_iterations", std::to_string(guess.iterations())},
    };
    if (!bench::WriteJson(a.json, "quadruped_jump", problem, row)) {
      std::fprintf(stderr, "quadruped_jump: cannot write %s\n", a.json.c_str());
      return 1;
    }
  }
  if (!a.trajectory.empty() && !WriteTrajectory(a.trajectory, robot, jump, x)) {
    std::fprintf(stderr, "quadruped_jump: cannot write %s\n", a.trajectory.c_str());
    return 1;
  }
  const bool feasible = row.max_violation && *row.max_violation <= 1e-9;
  return row.converged || (a.solver != "cmc" && a.solver != "ipopt" && feasible) ? 0 : 1;
}
