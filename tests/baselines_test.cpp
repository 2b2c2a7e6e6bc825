// Tests of the paper's baselines (cmc/sparse/baselines.hpp) and of Problem::Relaxed, which they
// are built on: the relaxed cost against its definition, and each method on points pulled to
// targets on upper half circles, whose constrained minimizer is known in closed form; every
// status is checked against the violation the method really ends with.
#include <algorithm>
#include <cmath>
#include <random>
#include <string>
#include <vector>

#include <catch2/catch.hpp>

#include <cmc/sparse/baselines.hpp>

#include "test_problems.hpp"

using cmc::Vector;

namespace {

constexpr int kPoints = 25;

// Points on |p| = 1 with p_y >= 0, each pulled to a target; with_circle = false leaves only
// p_y >= 0.
struct HalfCircles {
  cmc::Problem problem;
  std::vector<Vector<2>> targets;
  std::vector<int> equalities, inequalities;  // factor ids

  HalfCircles(bool with_circle, double min_target_y) {
    std::mt19937 rng(7);
    std::uniform_real_distribution<double> u(-2.0, 2.0);
    for (int i = 0; i < kPoints; ++i) {
      targets.emplace_back(u(rng), std::max(min_target_y, u(rng)));
      const auto p = problem.AddVariable<2>(Vector<2>(0.0, 1.0));
      if (with_circle) equalities.push_back(problem.AddEquality(cmc_test::Sphere<2>{}, p).id);
      inequalities.push_back(
          problem.AddInequality(cmc_test::CoordinateNonNegative<1, 2>{}, p).id);
      problem.AddCost(cmc_test::PullResidual<2>{targets.back()}, 1.0, p);
    }
    REQUIRE(problem.Finalize());
  }

  // The minimizer on the half circle: t / |t|, or the end of the half circle on t's side.
  double Error(const Eigen::VectorXd& x) const {
    double e = 0.0;
    for (int i = 0; i < kPoints; ++i) {
      const Vector<2>& t = targets[static_cast<std::size_t>(i)];
      const Vector<2> expected =
          t[1] >= 0.0 ? Vector<2>(t / t.norm()) : Vector<2>(t[0] >= 0.0 ? 1.0 : -1.0, 0.0);
      e = std::max(e, (x.segment<2>(2 * i) - expected).norm());
    }
    return e;
  }
};

// The status a baseline reports matches the point it returns.
void CheckStatusMatchesViolation(const cmc::Problem& problem, const cmc::Summary& s,
                                 const Eigen::VectorXd& x) {
  INFO(s.FullReport());
  const double v = problem.MaxViolation(x);
  CHECK(s.max_violation == v);
  CHECK(s.feasible_point == (v <= 1e-10));
  CHECK(s.IsSolutionUsable() == (v <= 1e-10));
  if (s.converged()) CHECK(v <= 1e-10);
  if (v > 1e-10) CHECK(s.message.find("violation") != std::string::npos);
}

}  // namespace

TEST_CASE("Problem::Relaxed: the relaxed cost is f plus the terms as defined",
          "[baselines][problem]") {
  HalfCircles hc(true, -2.0);
  const cmc::Problem& P = hc.problem;
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> u(-1.5, 1.5);
  Eigen::VectorXd x(P.ambient_size());
  for (int i = 0; i < x.size(); ++i) x[i] = u(rng);

  // Equality k: tolerance 0.5, shift 0.3, sigma 0.2; inequality k: hinge, tolerance 0.1, sigma 2.
  const double mu_e = 1.0 / (0.2 * 0.2), mu_i = 1.0 / (2.0 * 2.0);
  std::vector<cmc::PenaltyTerm> terms;
  for (int k = 0; k < kPoints; ++k) {
    terms.push_back({hc.equalities[static_cast<std::size_t>(k)], false, 0.5, 0.2, {0.3}});
    terms.push_back({hc.inequalities[static_cast<std::size_t>(k)], true, 0.1, 2.0, {}});
  }
  const cmc::Problem R = P.Relaxed(x, terms);
  REQUIRE(R.IsValid());
  REQUIRE(R.finalized());
  CHECK(R.num_components() == 0);  // every constraint became a cost
  CHECK(R.initial_point() == x);

  cmc::CostEvaluation f, fr;
  REQUIRE(P.EvaluateCosts(x, &f, false) == cmc::EvalStatus::kOk);
  REQUIRE(R.EvaluateCosts(x, &fr, false) == cmc::EvalStatus::kOk);
  double expected = f.cost;
  for (int k = 0; k < kPoints; ++k) {
    const Vector<2> p = x.segment<2>(2 * k);
    const double h = (p.squaredNorm() - 1.0) / 0.5 - 0.3;
    const double g = std::min(p[1] / 0.1, 0.0);
    expected += 0.5 * mu_e * h * h + 0.5 * mu_i * g * g;
  }
  CHECK(std::abs(fr.cost - expected) <= 1e-12 * expected);

  // Relaxing the inequalities only keeps the circles as constraints (CM-Opt's problem).
  std::vector<cmc::PenaltyTerm> ineq(terms.begin(), terms.end());
  ineq.erase(std::remove_if(ineq.begin(), ineq.end(),
                            [](const cmc::PenaltyTerm& t) { return !t.hinge; }),
             ineq.end());
  const cmc::Problem C = P.Relaxed(x, ineq);
  REQUIRE(C.IsValid());
  CHECK(C.num_components() == kPoints);
  for (int c = 0; c < C.num_components(); ++c) {
    CHECK(C.component(c).num_equalities == 1);
    CHECK(C.component(c).num_inequalities == 0);
  }

  // A term on a cost factor, or with a wrong shift size, is refused.
  int cost_id = -1;
  for (int id = 0; id < P.num_factors(); ++id)
    if (P.factor(id).kind == cmc::FactorKind::kCost) cost_id = id;
  CHECK_FALSE(P.Relaxed(x, {{cost_id, false, 1.0, 1.0, {}}}).IsValid());
  CHECK_FALSE(P.Relaxed(x, {{hc.equalities[0], false, 1.0, 1.0, {0.0, 0.0}}}).IsValid());
}

TEST_CASE("baselines: penalty, augmented Lagrangian, SQP and CM-Opt on the half circles",
          "[baselines]") {
  HalfCircles hc(true, -2.0);
  const cmc::Problem& P = hc.problem;

  SECTION("penalty: the minimizer to within its last weight's tolerance") {
    cmc::sparse::PenaltyMethod m;
    Eigen::VectorXd x = P.initial_point();
    const cmc::Summary s = m.Solve(P, &x);
    CheckStatusMatchesViolation(P, s, x);
    // The pull's force balances mu h at the last weight mu = 1e-4 4^15: h, and the distance
    // to the minimizer, are O(1 / mu).
    const double mu = m.initial_mu * std::pow(m.mu_factor, m.max_rounds - 1);
    CHECK(P.MaxViolation(x) < 10.0 / mu);
    CHECK(hc.Error(x) < 10.0 / mu);
    CHECK(P.MaxViolation(x) > 1e-10);  // a penalty does not reach the constraints
  }
  SECTION("augmented Lagrangian: the minimizer, with multipliers doing what weights cannot") {
    cmc::sparse::AugmentedLagrangian m;
    m.max_rounds = 30;
    m.lm.options.function_tolerance = 0.0;  // each round to its minimizer, not the reference's stop
    Eigen::VectorXd x = P.initial_point();
    const cmc::Summary s = m.Solve(P, &x);
    CheckStatusMatchesViolation(P, s, x);
    CHECK(P.MaxViolation(x) < 1e-7);
    CHECK(hc.Error(x) < 1e-6);
  }
  SECTION("SQP: the minimizer, to the O(1 / weight) its penalized step leaves") {
    // The l1 merit (weight 100 > |lambda|) is exact, so the iterates approach the minimizer;
    // the step's own fixed point, grad f + w J_c^T c = 0 (w = 1e8), is c = O(|lambda| / w).
    // The reference's 100 iterations end far from it here: the damping update keeps lambda
    // near 50 while the steps' ratios stay near 0.6 (the constraints' curvature is not in
    // the model), so the steps stay short.
    cmc::sparse::Sqp m;
    Eigen::VectorXd x = P.initial_point();
    const cmc::Summary capped = m.Solve(P, &x);
    CheckStatusMatchesViolation(P, capped, x);
    CHECK(capped.final_cost < capped.initial_cost);
    m.options.max_iterations = 3000;
    m.options.function_tolerance = 0.0;
    x = P.initial_point();
    int iterates = 0;
    const cmc::Summary s = m.Solve(P, &x, [&](const cmc::IterationSummary&,
                                                const Eigen::VectorXd&) {
      ++iterates;
      return true;
    });
    CheckStatusMatchesViolation(P, s, x);
    CHECK(iterates > 1);
    CHECK(P.MaxViolation(x) < 100.0 / m.constrained_weight);
    CHECK(hc.Error(x) < 100.0 / m.constrained_weight);
    CHECK(s.final_cost < s.initial_cost);
  }
  SECTION("CM-Opt: on the circles at every iterate, the inequalities to O(1 / mu)") {
    cmc::sparse::CmOpt m;
    m.lm.options.max_iterations = 2000;
    m.lm.options.function_tolerance = 0.0;  // to the minimizer, not the reference's stop
    Eigen::VectorXd x = P.initial_point();
    int iterates = 0;
    double worst_h = 0.0;
    const cmc::Summary s = m.Solve(P, &x, [&](const cmc::IterationSummary&,
                                                const Eigen::VectorXd& y) {
      ++iterates;
      for (int i = 0; i < kPoints; ++i)
        worst_h = std::max(worst_h, std::abs(y.segment<2>(2 * i).squaredNorm() - 1.0));
      return true;
    });
    CheckStatusMatchesViolation(P, s, x);
    CHECK(iterates > 1);
    CHECK(worst_h <= 1e-10);
    CHECK(hc.Error(x) < 10.0 / m.mu);
  }
}

TEST_CASE("baselines: the reference's stop, the first step that lowers the cost by at most "
          "1e-5 of it", "[baselines]") {
  // GTSAM's default relative error tolerance, which the reference's LMs stop by (CM-Opt's
  // LM here; the penalty and augmented-Lagrangian rounds use the same one).
  HalfCircles hc(true, -2.0);
  const cmc::sparse::CmOpt m;
  Eigen::VectorXd x = hc.problem.initial_point();
  std::vector<double> relative;  // per accepted step: (f_old - f) / |f_old|
  const cmc::Summary s =
      m.Solve(hc.problem, &x, [&](const cmc::IterationSummary& it, const Eigen::VectorXd&) {
        if (it.iteration > 0)
          relative.push_back(std::abs(it.cost_change) / std::abs(it.cost + it.cost_change));
        return true;
      });
  INFO(s.FullReport());
  REQUIRE(s.termination == cmc::TerminationType::kFunctionTolerance);
  REQUIRE(!relative.empty());
  CHECK(relative.back() <= 1e-5);
  for (std::size_t k = 0; k + 1 < relative.size(); ++k) CHECK(relative[k] > 1e-5);
}

TEST_CASE("count_rejected_steps: the iteration cap counts accepted steps only when false",
          "[baselines][lm]") {
  // CM-Opt's hinge costs make the LM reject many trials on the half circles.
  HalfCircles hc(true, -2.0);
  for (bool count_rejected : {true, false}) {
    cmc::sparse::CmOpt m;
    m.lm.options.max_iterations = 20;
    m.lm.options.count_rejected_steps = count_rejected;
    Eigen::VectorXd x = hc.problem.initial_point();
    const cmc::Summary s = m.Solve(hc.problem, &x);
    INFO(s.FullReport());
    REQUIRE(s.termination == cmc::TerminationType::kMaxIterations);
    CHECK(s.rejected_steps > 0);
    CHECK((count_rejected ? s.iterations + s.rejected_steps : s.iterations) == 20);
  }
}

TEST_CASE("baselines: where no constraint binds, every baseline converges to a usable point",
          "[baselines]") {
  // Targets above the axis and no circle: the minimizer is the targets, every penalty term is
  // zero there, so the methods reach the constraints exactly and may report CONVERGENCE.
  HalfCircles hc(false, 0.5);
  const cmc::Problem& P = hc.problem;
  auto check = [&](const cmc::Summary& s, const Eigen::VectorXd& x, double tolerance) {
    CheckStatusMatchesViolation(P, s, x);
    CHECK(s.converged());
    for (int i = 0; i < kPoints; ++i)
      CHECK((x.segment<2>(2 * i) - hc.targets[static_cast<std::size_t>(i)]).norm() < tolerance);
  };
  Eigen::VectorXd x = P.initial_point();
  check(cmc::sparse::PenaltyMethod{}.Solve(P, &x), x, 1e-8);
  x = P.initial_point();
  check(cmc::sparse::CmOpt{}.Solve(P, &x), x, 1e-8);
  x = P.initial_point();
  check(cmc::sparse::Sqp{}.Solve(P, &x), x, 1e-8);
  // The reference's multiplier term 0.5 d |g - lambda / d|^2 is also 0.5 d |g|^2 at
  // lambda = 0: it pulls each point toward the axis by d g / (1 + d), with g = t_y <= 2.
  x = P.initial_point();
  const cmc::sparse::AugmentedLagrangian augl;
  check(augl.Solve(P, &x), x, 2.0 * augl.d * 1.01);

  cmc::Problem unfinished;
  unfinished.AddVariable<2>();
  Eigen::VectorXd y = Eigen::VectorXd::Zero(2);
  CHECK(cmc::sparse::PenaltyMethod{}.Solve(unfinished, &y).termination ==
        cmc::TerminationType::kInvalidInput);
}
