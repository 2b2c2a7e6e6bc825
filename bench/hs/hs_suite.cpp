// hs_suite: the Hock-Schittkowski problems (format hs-problems/1) solved from their standard x0
// by cmc's drivers and by the peers NLopt SLSQP and IPOPT, all in one process, each timed around
// its own solve.
//
//   hs_suite --problems bench/hs/hs_problems.json [--json OUT] [--only HS71]
//            [--require-solved N] [--require-iterate-violation TOL]
//
// Rows: `cmc` (the default solver: TrustRegionNewton with Newton projection), `cmc-gd`
// (gradient descent), `cmc-newton-slsqp` (TrustRegionNewton with the SLSQP retraction), `slsqp`,
// `ipopt` (when built with coinor-libipopt-dev). Success: |f - f*| <= 1e-6 max(1, |f*|) against
// fstar_refined and max violation <= 1e-8 (bounds count as inequalities).
// --require-* make the exit status fail when `cmc` solves fewer than N problems or when any
// iterate it reports after its feasible start violates the constraints by more than TOL: the
// CTest test uses them.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <functional>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include <cmc/cmc.hpp>
#include <cmc/slsqp_projection.hpp>

#include "hs_cmc.hpp"
#include "hs_peers.hpp"

namespace {

struct Row {
  std::string problem, solver, status;
  bool success = false;
  double f = 0, fstar = 0, max_violation = 0;
  std::optional<double> max_iterate_violation;
  int iterations = 0, evaluations = 0;
  double time_s = 0;
};

bool Solved(const hs::Problem& p, double f, double violation) {
  return std::abs(f - p.fstar_refined) <= 1e-6 * std::max(1.0, std::abs(p.fstar_refined)) &&
         violation <= 1e-8;
}

template <class Solver>
Row RunCmc(const hs::Problem& p, const std::string& name, const Solver& solver) {
  const hs::ProblemCmc m = hs::MakeCmc(p);
  const hs::ObjectiveCost cost = hs::MakeCost(p);
  Eigen::VectorXd x = Eigen::Map<const Eigen::VectorXd>(p.x0.data(), p.n);
  std::vector<Eigen::VectorXd> iterates;
  iterates.reserve(256);
  const auto t0 = std::chrono::steady_clock::now();
  const cmc::Summary s = solver.Solve(
      m, cost, &x,
      [&](const cmc::IterationSummary&, const Eigen::VectorXd& xi) { iterates.push_back(xi); });
  const double t = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  Row r;
  r.problem = p.name;
  r.solver = name;
  r.status = cmc::ToString(s.termination);
  r.iterations = s.iterations;
  r.evaluations = s.cost_evaluations + s.gradient_evaluations;
  r.time_s = t;
  r.fstar = p.fstar_refined;
  double f = 0.0;
  Eigen::VectorXd g;
  p.objective.EvaluateSecondOrder(x.data(), &f, &g, nullptr);
  r.f = f;
  r.max_violation = hs::MaxViolation(p, x.data());
  double worst = 0.0;
  for (const auto& xi : iterates) worst = std::max(worst, hs::MaxViolation(p, xi.data()));
  if (s.IsSolutionUsable()) r.max_iterate_violation = worst;
  // cmc must never claim success at an infeasible point: a usable summary means feasible x.
  r.success = s.IsSolutionUsable() && Solved(p, r.f, r.max_violation);
  return r;
}

Row FromPeer(const hs::Problem& p, const hs::PeerResult& pr, const std::string& name) {
  Row r;
  r.problem = p.name;
  r.solver = name;
  r.status = pr.status;
  r.f = pr.f;
  r.fstar = p.fstar_refined;
  r.max_violation = pr.max_violation;
  r.iterations = pr.iterations;
  r.evaluations = pr.evaluations;
  r.time_s = pr.time_s;
  r.success = Solved(p, pr.f, pr.max_violation);
  return r;
}

double Median(std::vector<double> v) {
  if (v.empty()) return std::nan("");
  std::sort(v.begin(), v.end());
  const std::size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

constexpr const char* kUsage =
    "usage: hs_suite --problems FILE [--json OUT] [--only NAME] [--require-solved N]\n"
    "                [--require-iterate-violation TOL] [--help]\n";

// What the table means (printed by --help; bench/hs/README.md says the same).
constexpr const char* kLegend =
    "Each problem is solved from its standard x0 by five solvers, one row each:\n"
    "  cmc               cmc::TrustRegionNewton with the Newton-projection retraction\n"
    "  cmc-gd            cmc::GradientDescent (at most 5000 iterations)\n"
    "  cmc-newton-slsqp  cmc::TrustRegionNewton with the NLopt SLSQP retraction\n"
    "  slsqp             NLopt's SLSQP on the same problem (a peer)\n"
    "  ipopt             IPOPT with exact Hessians (a peer; when built with IPOPT)\n"
    "Columns:\n"
    "  status   the solver's own termination status\n"
    "  f        the final objective; |f-f*| its distance to the verified optimum f*\n"
    "  viol     the final point's largest constraint violation (problem units)\n"
    "  it_viol  the largest violation over every iterate (cmc rows only; peers report none)\n"
    "  iter     iterations; evals: objective evaluations; time_ms: wall time of the solve\n"
    "  FAIL     marks a row that is not solved. Solved: |f - f*| <= 1e-6 max(1, |f*|) and\n"
    "           viol <= 1e-8 (and, for cmc rows, a usable final point)\n"
    "The summary lines count the solved problems per solver, the median solve time, and the\n"
    "median over problems of the time ratio to IPOPT (below 1: faster than IPOPT).\n"
    "--require-solved N fails (exit 1) when cmc solves fewer than N; --require-iterate-violation\n"
    "TOL fails when a cmc iterate violates a constraint by more than TOL.\n";

int Usage() {
  std::fprintf(stderr, "%s", kUsage);
  return 2;
}

}  // namespace

int main(int argc, char** argv) {
  std::string file, json_out, only;
  int require_solved = -1;
  double require_iterate_violation = -1.0;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto next = [&]() -> const char* { return i + 1 < argc ? argv[++i] : nullptr; };
    const char* v = nullptr;
    if (a == "--help" || a == "-h") {
      std::printf("%s\n%s", kUsage, kLegend);
      return 0;
    }
    if (a == "--problems" && (v = next())) file = v;
    else if (a == "--json" && (v = next())) json_out = v;
    else if (a == "--only" && (v = next())) only = v;
    else if (a == "--require-solved" && (v = next())) require_solved = std::atoi(v);
    else if (a == "--require-iterate-violation" && (v = next())) require_iterate_violation = std::atof(v);
    else return Usage();
  }
  if (file.empty()) return Usage();
  std::vector<hs::Problem> problems;
  try {
    problems = hs::LoadProblems(file);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "hs_suite: %s\n", e.what());
    return 2;
  }

  cmc::TrustRegionNewton<> newton;
  cmc::GradientDescent<> gd;
  gd.options.max_iterations = 5000;
  cmc::TrustRegionNewton<cmc::SlsqpProjection> newton_slsqp;

  std::vector<Row> rows;
  for (const hs::Problem& p : problems) {
    if (!only.empty() && p.name != only) continue;
    rows.push_back(RunCmc(p, "cmc", newton));
    rows.push_back(RunCmc(p, "cmc-gd", gd));
    rows.push_back(RunCmc(p, "cmc-newton-slsqp", newton_slsqp));
    rows.push_back(FromPeer(p, hs::SolveWithSlsqp(p), "slsqp"));
#ifdef CMC_HAVE_IPOPT
    rows.push_back(FromPeer(p, hs::SolveWithIpopt(p), "ipopt"));
#endif
  }

  std::printf("%-7s %-17s %-22s %15s %9s %9s %9s %6s %6s %10s\n", "problem", "solver", "status",
              "f", "|f-f*|", "viol", "it_viol", "iter", "evals", "time_ms");
  for (const Row& r : rows) {
    char iv[16] = "-";
    if (r.max_iterate_violation) std::snprintf(iv, sizeof iv, "%.1e", *r.max_iterate_violation);
    std::printf("%-7s %-17s %-22s %15.8g %9.2e %9.1e %9s %6d %6d %10.3f %s\n", r.problem.c_str(),
                r.solver.c_str(), r.status.substr(0, 22).c_str(), r.f, std::abs(r.f - r.fstar),
                r.max_violation, iv, r.iterations, r.evaluations, 1e3 * r.time_s,
                r.success ? "" : "FAIL");
  }

  // Per-solver summary: solved count, median time, median of per-problem time ratios to ipopt.
  std::map<std::string, double> ipopt_time;
  for (const Row& r : rows)
    if (r.solver == "ipopt") ipopt_time[r.problem] = r.time_s;
  std::vector<std::string> order;
  for (const Row& r : rows)
    if (std::find(order.begin(), order.end(), r.solver) == order.end()) order.push_back(r.solver);
  int cmc_solved = 0;
  double cmc_iterate_violation = 0.0;
  for (const std::string& solver : order) {
    int solved = 0, total = 0;
    std::vector<double> times, ratios;
    for (const Row& r : rows) {
      if (r.solver != solver) continue;
      ++total;
      solved += r.success;
      times.push_back(r.time_s);
      if (ipopt_time.count(r.problem) && ipopt_time[r.problem] > 0)
        ratios.push_back(r.time_s / ipopt_time[r.problem]);
      if (solver == "cmc" && r.max_iterate_violation)
        cmc_iterate_violation = std::max(cmc_iterate_violation, *r.max_iterate_violation);
    }
    if (solver == "cmc") cmc_solved = solved;
    std::printf("summary %-17s solved %2d/%d  median time %8.3f ms  median time ratio vs ipopt %s\n",
                solver.c_str(), solved, total, 1e3 * Median(times),
                ratios.empty() ? "n/a" : std::to_string(Median(ratios)).c_str());
  }

  if (!json_out.empty()) {
    nlohmann::json out;
    out["results"] = nlohmann::json::array();
    for (const Row& r : rows) {
      nlohmann::json j = {{"problem", r.problem}, {"solver", r.solver}, {"success", r.success},
                          {"status", r.status}, {"f", r.f}, {"fstar", r.fstar},
                          {"max_violation", r.max_violation}, {"iterations", r.iterations},
                          {"time_s", r.time_s}};
      j["max_iterate_violation"] =
          r.max_iterate_violation ? nlohmann::json(*r.max_iterate_violation) : nlohmann::json();
      out["results"].push_back(j);
    }
    std::ofstream(json_out) << out.dump(1) << "\n";
  }

  int status = 0;
  if (require_solved >= 0 && cmc_solved < require_solved) {
    std::fprintf(stderr, "hs_suite: cmc solved %d < required %d\n", cmc_solved, require_solved);
    status = 1;
  }
  if (require_iterate_violation >= 0 && cmc_iterate_violation > require_iterate_violation) {
    std::fprintf(stderr, "hs_suite: a cmc iterate violates the constraints by %.3g > %.3g\n",
                 cmc_iterate_violation, require_iterate_violation);
    status = 1;
  }
  return status;
}
