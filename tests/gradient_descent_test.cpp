// Tests of Riemannian gradient descent (Algorithm 1): the half-sphere against its closed form
// from several starts (interior and equator optima), products, feasibility of every iterate,
// stationarity, and every bad-input status.
#include <cmath>
#include <random>
#include <type_traits>
#include <vector>

#include <catch2/catch.hpp>

#include <cmc/cmc.hpp>

#include "test_problems.hpp"

using cmc::Vector;

namespace {

struct Recorder {
  const cmc::Cmc<cmc::Equalities<cmc_test::Sphere<3>>,
                 cmc::Inequalities<cmc_test::CoordinateNonNegative<2>>>* m;
  double worst = 0.0;
  int calls = 0;
  void operator()(const cmc::IterationSummary&, const Vector<3>& x) {
    worst = std::max(worst, m->MaxViolation(x));
    ++calls;
  }
};

}  // namespace

TEST_CASE("half-sphere: gradient descent reaches the closed-form minimizer",
          "[gd][half-sphere]") {
  const auto m = cmc_test::MakeHalfSphere();
  std::vector<cmc_test::PotentialEnergy> cases;
  cases.push_back({Vector<3>(0.0, -2.0, -1.0), 0.0, 1.0});   // reference toy: equator
  cases.push_back({Vector<3>(1.0, 1.0, 2.0), 1.0, 1.0});     // interior optimum
  cases.push_back({Vector<3>(2.0, -1.0, 0.5), 9.81, 1.0});   // gravity wins: equator
  cases.push_back({Vector<3>(-0.5, 0.3, 3.0), 2.0, 5.0});    // interior, stiff
  const std::vector<Vector<3>> starts = {Vector<3>(1, 1, 1).normalized(), Vector<3>(0, 0, 1),
                                         Vector<3>(-1, 0, 0), Vector<3>(0.6, -0.8, 0),
                                         Vector<3>(0.1, 0.2, 0.97).normalized()};
  for (const auto& energy : cases) {
    const Vector<3> expected = cmc_test::HalfSphereMinimizer(energy);
    for (const auto& start : starts) {
      Vector<3> x = start;
      Recorder rec{&m};
      cmc::GradientDescent<> gd;
      const cmc::Summary s = gd.Solve(m, energy, &x, rec);
      INFO("target " << energy.target.transpose() << " start " << start.transpose() << "\n"
                     << s.FullReport());
      CHECK(cmc_test::AtSolution(s));
      CHECK((x - expected).norm() < 1e-6);
      CHECK(rec.worst <= 1e-10);
      CHECK(s.max_violation <= 1e-10);
      CHECK(rec.calls == s.iterations + 1);
      // Equator optimum: z >= 0 must be reported active; interior: nothing active.
      CHECK(s.active_set.size() == (expected[2] < 1e-9 ? 1u : 0u));
    }
  }
}

TEST_CASE("reference toy: attracted to (0, -2, -1) from (1, 1, 1)/sqrt3", "[gd][reference]") {
  const auto m = cmc_test::MakeHalfSphere();
  Vector<3> x = Vector<3>(1, 1, 1).normalized();
  const cmc::Summary s = cmc::GradientDescent<>{}.Solve(m, cmc_test::PotentialEnergy{}, &x);
  CHECK(s.termination == cmc::TerminationType::kConvergence);
  CHECK((x - Vector<3>(0, -1, 0)).norm() < 1e-8);
}

TEST_CASE("stationarity: the cone-projected gradient vanishes at the result", "[gd]") {
  // On the dome at the rim the gradient is not zero, but its projection onto the cone is.
  const auto dome = cmc_test::MakeDome();
  Vector<3> x(0.1, 0.2, 0.3);
  const cmc::Summary s = cmc::GradientDescent<>{}.Solve(dome, cmc_test::PullToRim{}, &x);
  CHECK(s.termination == cmc::TerminationType::kConvergence);
  CHECK((x - Vector<3>(1, 0, 0)).norm() < 1e-8);
  CHECK(s.active_set.size() == 2);
  double f;
  Vector<3> grad;
  REQUIRE(cmc::EvaluateCostGradient(cmc_test::PullToRim{}, x, &f, &grad) == cmc::EvalStatus::kOk);
  CHECK(grad.norm() > 1.0);  // a corner optimum, not an unconstrained one
  CHECK(s.gradient_norm <= 1e-9);
}

TEST_CASE("product: two half-spheres pulled toward each other's targets", "[gd][product]") {
  const auto hs = cmc_test::MakeHalfSphere();
  const cmc::Product p{hs, hs};
  Vector<6> x;
  x << 0, 0, 1, 0, 0, 1;
  const cmc::Summary s = cmc::GradientDescent<>{}.Solve(p, cmc::SumOfSquares{cmc_test::CoupledPair{}}, &x);
  INFO(s.FullReport());
  CHECK(cmc_test::AtSolution(s));
  CHECK(p.MaxViolation(x) <= 1e-10);
  CHECK(s.gradient_norm <= 1e-8);
}

// The default PotentialEnergy (0.5 |x_i - (0, -2, -1)|^2) summed over K half-spheres: every
// factor's minimizer is on its equator (0, -1, 0), so all K inequalities end active.
struct PullEveryFactorDown {
  static constexpr int kInputSize = cmc::Dynamic;
  static constexpr int kOutputSize = 1;
  int factors = 0;
  int input_size() const { return 3 * factors; }
  template <class T>
  bool operator()(const Vector<cmc::Dynamic, T>& x, Vector<1, T>& f) const {
    const cmc_test::PotentialEnergy energy;
    f[0] = T(0.0);
    for (int i = 0; i < factors; ++i) {
      Vector<1, T> fi;
      energy(Vector<3, T>(x.template segment<3>(3 * i)), fi);
      f[0] += fi[0];
    }
    return true;
  }
};

TEST_CASE("SmallVector keeps order and contents across the move to the heap", "[summary]") {
  cmc::SmallVector<int, 4> v;
  CHECK(v.empty());
  for (int i = 0; i < 70; ++i) {
    v.push_back(3 * i);
    CHECK(v.is_inline() == (i < 4));
  }
  REQUIRE(v.size() == 70u);
  int k = 0;
  for (int e : v) CHECK(e == 3 * k++);
  CHECK(k == 70);
  const cmc::SmallVector<int, 4> copy = v;
  CHECK(copy == v);
  v[69] = -1;
  CHECK(copy != v);
  v.clear();
  CHECK(v.empty());
  v.push_back(7);
  CHECK((v.is_inline() && v.size() == 1u && v[0] == 7));
  CHECK(v == cmc::SmallVector<int, 4>{7});
}

TEST_CASE("a Summary reports an active set longer than it keeps inline", "[gd][product]") {
  constexpr int K = 40;  // > the 32 a Summary holds without the heap
  const cmc::Power<std::decay_t<decltype(cmc_test::MakeHalfSphere())>, cmc::Dynamic> power{
      cmc_test::MakeHalfSphere(), K};
  Vector<cmc::Dynamic> x(3 * K);
  for (int i = 0; i < K; ++i) x.segment<3>(3 * i) = Vector<3>(0.6, 0.0, 0.8);
  const cmc::Summary s = cmc::GradientDescent<>{}.Solve(power, PullEveryFactorDown{K}, &x);
  INFO(s.FullReport());
  REQUIRE(cmc_test::AtSolution(s));
  REQUIRE(s.active_set.size() == static_cast<std::size_t>(K));
  for (int i = 0; i < K; ++i) {
    CHECK(s.active_set[static_cast<std::size_t>(i)] == i);  // global index of factor i's z >= 0
    CHECK((x.segment<3>(3 * i) - Vector<3>(0.0, -1.0, 0.0)).norm() < 1e-6);
  }
}

TEST_CASE("bad input: infeasible start is projected; empty sets and NaN are statuses",
          "[gd][bad-input]") {
  const auto m = cmc_test::MakeHalfSphere();
  SECTION("infeasible x0 is projected first") {
    Vector<3> x(3, 4, -1);
    const cmc::Summary s = cmc::GradientDescent<>{}.Solve(m, cmc_test::PotentialEnergy{}, &x);
    CHECK(s.start_projected);
    CHECK(s.start_violation > 1.0);
    CHECK(cmc_test::AtSolution(s));
    CHECK((x - Vector<3>(0, -1, 0)).norm() < 1e-7);
  }
  SECTION("empty set") {
    const cmc::Cmc empty{cmc::Equalities{cmc_test::Sphere<3>{}}, cmc::Inequalities{cmc_test::AboveTwo{}}};
    Vector<3> x(0, 0, 1);
    const Vector<3> x0 = x;
    const cmc::Summary s = cmc::GradientDescent<>{}.Solve(empty, cmc_test::PotentialEnergy{}, &x);
    CHECK(s.termination == cmc::TerminationType::kInfeasibleStart);
    CHECK_FALSE(s.IsSolutionUsable());
    CHECK_FALSE(s.converged());
    CHECK(x == x0);
  }
  SECTION("rank-deficient constraint pair") {
    const cmc::Cmc dep{cmc::Equalities{cmc_test::DependentPair{}}};
    Vector<3> x(1, 0, 0);
    const cmc::Summary s = cmc::GradientDescent<>{}.Solve(dep, cmc_test::PotentialEnergy{}, &x);
    CHECK(s.termination == cmc::TerminationType::kRankDeficient);
    CHECK_FALSE(s.converged());
  }
  SECTION("NaN from the cost") {
    Vector<3> x(0, 0, 1);
    const cmc::Summary s = cmc::GradientDescent<>{}.Solve(m, cmc_test::NanCost{}, &x);
    CHECK(s.termination == cmc::TerminationType::kEvaluationFailed);
    CHECK_FALSE(s.converged());
  }
  SECTION("NaN from a constraint at x0") {
    const cmc::Cmc nan{cmc::Equalities{cmc_test::SqrtFirst{}}};
    Vector<3> x(-1, 0, 0);
    const cmc::Summary s = cmc::GradientDescent<>{}.Solve(nan, cmc_test::PotentialEnergy{}, &x);
    // Nothing to project from: the failure is the functor's, and the message names it.
    CHECK(s.termination == cmc::TerminationType::kEvaluationFailed);
    CHECK(s.message.find("SqrtFirst") != std::string::npos);
    CHECK_FALSE(s.IsSolutionUsable());
  }
  SECTION("wrong run-time sizes") {
    const cmc::Cmc wrong{cmc::Equalities{cmc::AsDynamic(cmc_test::Sphere<3>{})},
                         cmc::Inequalities{cmc_test::WrongSizeDynamic{}}};
    Vector<cmc::Dynamic> x = Vector<3>(0, 0, 1);
    const cmc::Summary s = cmc::GradientDescent<>{}.Solve(wrong, cmc_test::FirstCoordinateDynamic{}, &x);
    CHECK(s.termination == cmc::TerminationType::kInvalidInput);
    CHECK(s.message.find("cmc:") == 0);
  }
  SECTION("invalid options") {
    cmc::GradientDescent<> gd;
    gd.options.armijo = 2.0;
    Vector<3> x(0, 0, 1);
    const cmc::Summary s = gd.Solve(m, cmc_test::PotentialEnergy{}, &x);
    CHECK(s.termination == cmc::TerminationType::kInvalidInput);
  }
}

TEST_CASE("callbacks can stop the solve; the progress table has one row per iteration",
          "[gd][callbacks]") {
  const auto m = cmc_test::MakeHalfSphere();
  Vector<3> x = Vector<3>(1, 1, 1).normalized();
  int rows = 0;
  const cmc::Summary s = cmc::GradientDescent<>{}.Solve(
      m, cmc_test::PotentialEnergy{}, &x, [&](const cmc::IterationSummary&) { ++rows; },
      [](const cmc::IterationSummary& it) { return it.iteration < 2; });
  CHECK(s.termination == cmc::TerminationType::kUserStop);
  CHECK(s.iterations == 2);
  CHECK(rows == 3);
  CHECK(s.IsSolutionUsable());
  CHECK(m.MaxViolation(x) <= 1e-10);
}
