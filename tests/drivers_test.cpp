// Tests of the trust-region drivers (cmc/levenberg_marquardt.hpp, cmc/trust_region_newton.hpp):
// closed-form optima, KKT conditions with multiplier signs at corner optima, infeasible starts,
// products, and the bad-input statuses.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

#include <catch2/catch.hpp>

#include <cmc/cmc.hpp>

#include "test_problems.hpp"

using cmc::Vector;

namespace {

// Residual form of the half-sphere energy with gravity 0: r = x - target.
using Spring = cmc_test::PullResidual<3>;

// KKT at a dome point: grad f = sum_i mu_i grad g_i (active), mu >= 0, found by NNLS.
void CheckDomeKkt(const Vector<3>& x, const Vector<3>& grad) {
  const auto dome = cmc_test::MakeDome();
  decltype(dome)::Frame frame;
  REQUIRE(cmc::IsUsable(dome.Linearize(x, cmc::Tolerances{}, &frame)));
  Vector<3> theta;
  REQUIRE(dome.ProjectOntoCone(&frame, Vector<3>(-grad), &theta).status ==
          cmc::QpStatus::kSolved);
  CHECK(theta.norm() < 1e-8);  // -grad f is in the normal cone
  for (int k = 0; k < frame.cone_multipliers.size(); ++k) CHECK(frame.cone_multipliers[k] >= 0.0);
}

// x y >= 1 and x >= 0 (the branch in the positive quadrant), cost x + y: the minimizer (1, 1)
// with multiplier 1. The Hessian of the Lagrangian, -[[0, 1], [1, 0]], is +1 along the
// hyperbola and -1 across it.
struct Hyperbola {
  static constexpr int kInputSize = 2, kOutputSize = 2;
  template <class T>
  bool operator()(const Vector<2, T>& x, Vector<2, T>& g) const {
    g[0] = x[0] * x[1] - 1.0;
    g[1] = x[0];
    return true;
  }
};
struct SumOfCoordinates {
  static constexpr int kInputSize = 2, kOutputSize = 1;
  template <class T>
  bool operator()(const Vector<2, T>& x, Vector<1, T>& f) const {
    f[0] = x[0] + x[1];
    return true;
  }
};

}  // namespace

TEST_CASE("trust-region Newton converges fast on a face whose Lagrangian is indefinite across it",
          "[newton][convexify]") {
  // Damping alone would need lambda > 1 to make the model convex, which caps the rate at 1/2
  // per step (about 30 steps to 1e-8); convexifying across the face keeps Newton's rate.
  const auto m = cmc::Cmc{cmc::Inequalities{Hyperbola{}}};
  for (const Vector<2>& start : {Vector<2>(4.0, 1.0), Vector<2>(0.3, 5.0), Vector<2>(3.0, 3.0)}) {
    Vector<2> x = start;
    double worst = 0.0;
    const cmc::Summary s = cmc::TrustRegionNewton<>{}.Solve(
        m, SumOfCoordinates{}, &x, [&](const cmc::IterationSummary&, const Vector<2>& xi) {
          worst = std::max(worst, m.MaxViolation(xi));
        });
    INFO(s.FullReport());
    CHECK(cmc_test::AtSolution(s));
    CHECK((x - Vector<2>(1.0, 1.0)).norm() < 1e-8);
    CHECK(s.iterations <= 10);
    CHECK(worst <= 1e-10);
  }
}

TEST_CASE("trust-region Newton reaches the half-sphere closed form", "[newton][half-sphere]") {
  const auto m = cmc_test::MakeHalfSphere();
  const std::vector<cmc_test::PotentialEnergy> cases = {
      {Vector<3>(0.0, -2.0, -1.0), 0.0, 1.0},  // equator
      {Vector<3>(1.0, 1.0, 2.0), 1.0, 1.0},    // interior
      {Vector<3>(2.0, -1.0, 0.5), 9.81, 1.0}}; // equator, gravity
  for (const auto& e : cases) {
    for (const Vector<3>& start : {Vector<3>(0, 0, 1), Vector<3>(-1, 0, 0), Vector<3>(3, 1, -2)}) {
      Vector<3> x = start;
      std::vector<double> violations;
      const cmc::Summary s = cmc::TrustRegionNewton<>{}.Solve(
          m, e, &x,
          [&](const cmc::IterationSummary&, const Vector<3>& xi) {
            violations.push_back(m.MaxViolation(xi));
          });
      INFO(s.FullReport());
      CHECK(cmc_test::AtSolution(s));
      CHECK((x - cmc_test::HalfSphereMinimizer(e)).norm() < 1e-7);
      for (double v : violations) CHECK(v <= 1e-10);
      CHECK(s.iterations < 30);  // superlinear: a handful of steps, not hundreds
    }
  }
}

TEST_CASE("Levenberg-Marquardt: half-sphere spring, interior and equator", "[lm][half-sphere]") {
  const auto m = cmc_test::MakeHalfSphere();
  for (const Vector<3>& target : {Vector<3>(0.5, 0.5, 2.0), Vector<3>(1.0, -2.0, -0.5)}) {
    Vector<3> x(0, 0, 1);
    const cmc::Summary s =
        cmc::LevenbergMarquardt<>{}.Solve(m, cmc::SumOfSquares{Spring{target}}, &x);
    INFO(s.FullReport());
    CHECK(cmc_test::AtSolution(s));
    const cmc_test::PotentialEnergy e{target, 0.0, 1.0};
    // Large residuals (|r| ~ 1 at the optimum): Gauss-Newton converges linearly, and the ratio
    // test cannot verify decreases below the retraction's feasibility noise (~1e-13 in f), which
    // bounds |x - x*| near sqrt(1e-13 / curvature) ~ 3e-7. 1e-6 is the accuracy asked of cmc.
    CHECK((x - cmc_test::HalfSphereMinimizer(e)).norm() < 1e-6);
    CHECK(s.max_violation <= 1e-10);
  }
}

TEST_CASE("Newton at a dome corner: KKT with non-negative multipliers", "[newton][kkt]") {
  const auto dome = cmc_test::MakeDome();
  Vector<3> x(0.1, 0.2, 0.3);
  const cmc::Summary s = cmc::TrustRegionNewton<>{}.Solve(dome, cmc_test::PullToRim{}, &x);
  INFO(s.FullReport());
  CHECK(cmc_test::AtSolution(s));
  CHECK((x - Vector<3>(1, 0, 0)).norm() < 1e-8);
  CHECK(s.active_set.size() == 2);
  double f;
  Vector<3> grad;
  REQUIRE(cmc::EvaluateCostGradient(cmc_test::PullToRim{}, x, &f, &grad) == cmc::EvalStatus::kOk);
  CheckDomeKkt(x, grad);
}

TEST_CASE("a boundary is released when its multiplier would be negative", "[newton][lm]") {
  // Start on the equator with the optimum in the interior: z >= 0 is active at x0 and must be
  // left (the step QP drops it) rather than slid along.
  const auto m = cmc_test::MakeHalfSphere();
  const cmc_test::PotentialEnergy e{Vector<3>(0.0, 0.3, 2.0), 0.0, 1.0};
  Vector<3> x(1, 0, 0);
  const cmc::Summary s = cmc::TrustRegionNewton<>{}.Solve(m, e, &x);
  CHECK(cmc_test::AtSolution(s));
  CHECK(s.active_set.empty());
  CHECK((x - cmc_test::HalfSphereMinimizer(e)).norm() < 1e-7);
  Vector<3> y(1, 0, 0);
  const cmc::Summary l =
      cmc::LevenbergMarquardt<>{}.Solve(m, cmc::SumOfSquares{Spring{e.target}}, &y);
  CHECK(cmc_test::AtSolution(l));
  CHECK((y - x).norm() < 1e-6);  // LM's accuracy floor on this large-residual problem (above)
}

TEST_CASE("LM on a product: the coupled pair converges, every iterate feasible",
          "[lm][product]") {
  const auto hs = cmc_test::MakeHalfSphere();
  const cmc::Product p{hs, hs};
  Vector<6> x;
  x << 0, 0, 1, 0.3, 0.3, 0.3;  // second point infeasible: projected first
  int calls = 0;
  double worst = 0.0;
  const cmc::Summary s = cmc::LevenbergMarquardt<>{}.Solve(
      p, cmc::SumOfSquares{cmc_test::CoupledPair{}}, &x,
      [&](const cmc::IterationSummary&, const Vector<6>& xi) {
        ++calls;
        worst = std::max(worst, p.MaxViolation(xi));
      });
  INFO(s.FullReport());
  CHECK(cmc_test::AtSolution(s));
  CHECK(s.start_projected);
  CHECK(worst <= 1e-10);
  CHECK(calls == s.iterations + 1);
  // Same stationary point as gradient descent.
  Vector<6> z;
  z << 0, 0, 1, 0.3, 0.3, 0.3;
  const cmc::Summary g = cmc::GradientDescent<>{}.Solve(p, cmc::SumOfSquares{cmc_test::CoupledPair{}}, &z);
  CHECK(cmc_test::AtSolution(g));
  CHECK(std::abs(g.final_cost - s.final_cost) < 1e-9);
}

namespace {

// Two half-sphere springs over x = [p; q] for a Product of two half-spheres.
struct TwoSprings {
  static constexpr int kInputSize = 6, kOutputSize = 6;
  Vector<3> tp, tq;
  template <class T>
  bool operator()(const Vector<6, T>& x, Vector<6, T>& r) const {
    r.template head<3>() = x.template head<3>() - tp.cast<T>();
    r.template tail<3>() = x.template tail<3>() - tq.cast<T>();
    return true;
  }
};

// The Summary's multipliers: grad f = J_h^T nu + J_g^T mu, checked against the closed form.
// p pulled to (0.3, 0.4, -2) ends on the equator at (0.6, 0.8, 0): grad f = (0.3, 0.4, 2) =
// 0.25 (1.2, 1.6, 0) + 2 (0, 0, 1), so nu = 0.25 and mu = 2 (active). q pulled to (0, 0, 2)
// ends at the pole: grad f = (0, 0, -1) = -0.5 (0, 0, 2), so nu = -0.5 and mu = 0.
void CheckMultipliers(const cmc::Summary& s, const std::vector<double>& nu,
                      const std::vector<double>& mu) {
  INFO(s.FullReport());
  CHECK(cmc_test::AtSolution(s));
  REQUIRE(s.equality_multipliers.size() == nu.size());
  REQUIRE(s.inequality_multipliers.size() == mu.size());
  for (std::size_t i = 0; i < nu.size(); ++i)
    CHECK(std::abs(s.equality_multipliers[i] - nu[i]) < 1e-6);
  for (std::size_t i = 0; i < mu.size(); ++i)
    CHECK(std::abs(s.inequality_multipliers[i] - mu[i]) < 1e-6);
}

}  // namespace

TEST_CASE("every driver reports the KKT multipliers (closed form)", "[gd][newton][lm][kkt]") {
  const auto hs = cmc_test::MakeHalfSphere();
  const Vector<3> tp(0.3, 0.4, -2.0), tq(0.0, 0.0, 2.0);
  const auto one = cmc::SumOfSquares{Spring{tp}};
  Vector<3> x(0, 0, 1);
  CheckMultipliers(cmc::LevenbergMarquardt<>{}.Solve(hs, one, &x), {0.25}, {2.0});
  x = Vector<3>(0, 0, 1);
  CheckMultipliers(cmc::TrustRegionNewton<>{}.Solve(hs, one, &x), {0.25}, {2.0});
  x = Vector<3>(0, 0, 1);
  cmc::GradientDescent<> gd;
  gd.options.gradient_tolerance = 1e-9;
  CheckMultipliers(gd.Solve(hs, one, &x), {0.25}, {2.0});
  CHECK((x - Vector<3>(0.6, 0.8, 0.0)).norm() < 1e-6);

  // A product stacks its factors' rows: equalities [p, q], inequalities [p, q].
  const cmc::Product p{hs, hs};
  Vector<6> y;
  y << 0, 0, 1, 0.6, 0, 0.8;
  CheckMultipliers(cmc::LevenbergMarquardt<>{}.Solve(p, cmc::SumOfSquares{TwoSprings{tp, tq}}, &y),
                   {0.25, -0.5}, {2.0, 0.0});
}

TEST_CASE("option presets: Fast stops sooner, Tight reaches its tolerances", "[gd][lm][presets]") {
  // The half-sphere pulled below the equator: nonzero residual, an active inequality.
  const auto hs = cmc_test::MakeHalfSphere();
  const auto cost = cmc::SumOfSquares{Spring{Vector<3>(0.3, 0.4, -2.0)}};
  const Vector<3> x0(0, 0, 1), xs(0.6, 0.8, 0.0);
  auto run_lm = [&](const cmc::TrustRegionOptions& o, Vector<3>* x) {
    cmc::LevenbergMarquardt<> lm;
    lm.options = o;
    *x = x0;
    return lm.Solve(hs, cost, x);
  };
  Vector<3> xf, xd, xt;
  const cmc::Summary fast = run_lm(cmc::TrustRegionOptions::Fast(), &xf);
  const cmc::Summary dflt = run_lm(cmc::TrustRegionOptions{}, &xd);
  const cmc::Summary tight = run_lm(cmc::TrustRegionOptions::Tight(), &xt);
  INFO(fast.FullReport() << dflt.FullReport() << tight.FullReport());
  REQUIRE(fast.converged());
  REQUIRE(tight.converged());
  CHECK(fast.gradient_norm <= 1e-6);
  CHECK(tight.gradient_norm <= 1e-12);
  CHECK(fast.iterations <= dflt.iterations);
  CHECK(tight.max_violation <= 1e-12);
  CHECK((xt - xs).norm() < 1e-9);
  // The report shows each measured value beside the threshold it passed.
  CHECK(tight.gradient_tolerance == 1e-12);
  CHECK(tight.feasibility_tolerance == 1e-12);
  char expect[64];
  std::snprintf(expect, sizeof expect, "|grad| %.3g <= 1e-12", tight.gradient_norm);
  CHECK(tight.BriefReport().find(expect) != std::string::npos);
  const std::string brief = tight.BriefReport();
  const std::size_t viol = brief.find("max violation");
  REQUIRE(viol != std::string::npos);
  CHECK(brief.find("<= 1e-12", viol) != std::string::npos);  // the violation beside its test

  auto run_gd = [&](const cmc::GradientDescent<>::Options& o, Vector<3>* x) {
    cmc::GradientDescent<> gd;
    gd.options = o;
    *x = x0;
    return gd.Solve(hs, cost, x);
  };
  const cmc::Summary gfast = run_gd(cmc::GradientDescent<>::Options::Fast(), &xf);
  const cmc::Summary gdflt = run_gd(cmc::GradientDescent<>::Options{}, &xd);
  INFO(gfast.FullReport() << gdflt.FullReport());
  REQUIRE(gfast.converged());
  REQUIRE(gdflt.converged());
  CHECK(gfast.gradient_norm <= 1e-6);
  CHECK(gdflt.gradient_norm <= 1e-10);  // the same default as the trust-region drivers
  CHECK(gfast.iterations <= gdflt.iterations);
}

TEST_CASE("trust-region drivers: bad input gives statuses", "[newton][lm][bad-input]") {
  const auto m = cmc_test::MakeHalfSphere();
  Vector<3> x(0, 0, 1);
  CHECK(cmc::TrustRegionNewton<>{}.Solve(m, cmc_test::NanCost{}, &x).termination ==
        cmc::TerminationType::kEvaluationFailed);
  const cmc::Cmc empty{cmc::Equalities{cmc_test::Sphere<3>{}}, cmc::Inequalities{cmc_test::AboveTwo{}}};
  Vector<3> y(0, 0, 1);
  const cmc::Summary s = cmc::TrustRegionNewton<>{}.Solve(empty, cmc_test::PotentialEnergy{}, &y);
  CHECK(s.termination == cmc::TerminationType::kInfeasibleStart);
  CHECK(y == Vector<3>(0, 0, 1));
  const cmc::Cmc dep{cmc::Equalities{cmc_test::DependentPair{}}};
  Vector<3> z(1, 0, 0);
  CHECK(cmc::LevenbergMarquardt<>{}
            .Solve(dep, cmc::SumOfSquares{Spring{Vector<3>(0, 1, 0)}}, &z)
            .termination == cmc::TerminationType::kRankDeficient);
  cmc::TrustRegionNewton<> bad;
  bad.options.min_ratio = 0.5;
  CHECK(bad.Solve(m, cmc_test::PotentialEnergy{}, &x).termination ==
        cmc::TerminationType::kInvalidInput);
}

TEST_CASE("every driver stops at its time limit with a feasible point", "[gd][newton][lm][time]") {
  // A limit of 0 s has passed before the first step: the solve ends at the projected start,
  // which is feasible and reported as usable (not converged).
  const auto m = cmc_test::MakeHalfSphere();
  const cmc_test::PotentialEnergy energy{Vector<3>(1.0, -2.0, -0.5), 0.0, 1.0};
  const auto check = [&](const cmc::Summary& s, const Vector<3>& x) {
    INFO(s.FullReport());
    CHECK(s.termination == cmc::TerminationType::kTimeLimit);
    CHECK(std::string(cmc::ToString(s.termination)) == "TIME_LIMIT");
    CHECK(s.iterations == 0);
    CHECK(s.IsSolutionUsable());
    CHECK_FALSE(s.converged());
    CHECK(m.MaxViolation(x) <= 1e-10);
  };
  {
    cmc::GradientDescent<> gd;
    gd.options.max_solver_time_in_seconds = 0.0;
    Vector<3> x(2.0, 0.0, 1.0);  // infeasible: projected first
    check(gd.Solve(m, energy, &x), x);
  }
  {
    cmc::TrustRegionNewton<> trn;
    trn.options.max_solver_time_in_seconds = 0.0;
    Vector<3> x(2.0, 0.0, 1.0);
    check(trn.Solve(m, energy, &x), x);
  }
  {
    cmc::LevenbergMarquardt<> lm;
    lm.options.max_solver_time_in_seconds = 0.0;
    Vector<3> x(2.0, 0.0, 1.0);
    check(lm.Solve(m, cmc::SumOfSquares{Spring{Vector<3>(1.0, -2.0, -0.5)}}, &x), x);
  }
  cmc::LevenbergMarquardt<> bad;
  bad.options.max_solver_time_in_seconds = -1.0;
  Vector<3> x(0, 0, 1);
  CHECK(bad.Solve(m, cmc::SumOfSquares{Spring{Vector<3>(1.0, 0.0, 0.0)}}, &x).termination ==
        cmc::TerminationType::kInvalidInput);
}
