// Tests of variable bounds: cmc::Bounds / LowerBounds / UpperBounds (cmc/bounds.hpp) on a Cmc
// and Problem::AddBounds on the factor graph. Each is checked against the same rows written as
// an ordinary AD inequality functor (values, Jacobians, whole solves), against a closed-form
// optimum with a bound active, and on bad bounds (infinite, reversed, NaN, wrong size).
#include <algorithm>
#include <cmath>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include <catch2/catch.hpp>

#include <cmc/cmc.hpp>
#include <cmc/sparse/levenberg_marquardt.hpp>

#include "test_problems.hpp"

using cmc::Vector;

namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

using UnitSphere = cmc_test::Sphere<3>;
// f = z - 0.5 y.
struct Height {
  static constexpr int kInputSize = 3, kOutputSize = 1;
  template <class T>
  bool operator()(const Vector<3, T>& x, Vector<1, T>& f) const {
    f[0] = x[2] - 0.5 * x[1];
    return true;
  }
};
// The rows of cmc::Bounds<3> written as a user would without it (differentiated by AD).
struct BoxByHand {
  Vector<3> lower, upper;
  static constexpr int kInputSize = 3, kOutputSize = 6;
  template <class T>
  bool operator()(const Vector<3, T>& x, Vector<6, T>& g) const {
    for (int i = 0; i < 3; ++i) {
      g[i] = x[i] - lower[i];
      g[3 + i] = upper[i] - x[i];
    }
    return true;
  }
};

const Vector<3> kLower(-2.0, -2.0, 0.2);
const Vector<3> kUpper(2.0, 2.0, 0.9);

}  // namespace

TEST_CASE("bounds: values and Jacobian are those of the same rows under AD", "[bounds]") {
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(-3.0, 3.0);
  const cmc::Bounds<3> box{kLower, kUpper};
  const BoxByHand by_hand{kLower, kUpper};
  for (int trial = 0; trial < 20; ++trial) {
    const Vector<3> x(u(rng), u(rng), u(rng));
    Vector<6> g, g_ad;
    cmc::Matrix<6, 3> J, J_ad;
    REQUIRE(cmc::EvaluateJacobian(box, x, &g, &J) == cmc::EvalStatus::kOk);
    REQUIRE(cmc::EvaluateJacobian(by_hand, x, &g_ad, &J_ad) == cmc::EvalStatus::kOk);
    CHECK(g == g_ad);
    CHECK(J == J_ad);
  }
  // One-sided bounds are the two halves of the box.
  const Vector<3> x(0.3, -0.7, 0.5);
  Vector<3> lo, hi;
  cmc::Matrix<3, 3> J_lo, J_hi;
  Vector<6> g;
  cmc::Matrix<6, 3> J;
  REQUIRE(cmc::EvaluateJacobian(cmc::LowerBounds<3>{kLower}, x, &lo, &J_lo) ==
          cmc::EvalStatus::kOk);
  REQUIRE(cmc::EvaluateJacobian(cmc::UpperBounds<3>{kUpper}, x, &hi, &J_hi) ==
          cmc::EvalStatus::kOk);
  REQUIRE(cmc::EvaluateJacobian(box, x, &g, &J) == cmc::EvalStatus::kOk);
  CHECK(lo == g.head<3>());
  CHECK(hi == g.tail<3>());
  CHECK(J_lo == J.topRows<3>());
  CHECK(J_hi == J.bottomRows<3>());
  // Run-time size.
  const cmc::Bounds<cmc::Dynamic> dyn{Eigen::VectorXd(kLower), Eigen::VectorXd(kUpper)};
  Eigen::VectorXd gd;
  Eigen::MatrixXd Jd;
  REQUIRE(cmc::EvaluateJacobian(dyn, Eigen::VectorXd(x), &gd, &Jd) == cmc::EvalStatus::kOk);
  CHECK(gd == g);
  CHECK(Jd == Eigen::MatrixXd(J));
}

TEST_CASE("bounds on a Cmc: the closed-form optimum, the same solve as the AD functor",
          "[bounds]") {
  // min z - 0.5 y on |x| = 1 with 0.2 <= z <= 0.9: the lower bound on z is active and the
  // minimizer is (0, sqrt(0.96), 0.2). grad f = nu grad h + mu e_z gives nu = -0.5 / (2 y),
  // mu = 1 - 2 nu z.
  const cmc::Cmc with_bounds{cmc::Equalities{UnitSphere{}},
                             cmc::Inequalities{cmc::Bounds<3>{kLower, kUpper}}};
  const cmc::Cmc by_hand{cmc::Equalities{UnitSphere{}},
                         cmc::Inequalities{BoxByHand{kLower, kUpper}}};
  const cmc::Cmc one_sided{cmc::Equalities{UnitSphere{}},
                           cmc::Inequalities{cmc::LowerBounds<3>{kLower},
                                             cmc::UpperBounds<3>{kUpper}}};
  const double y_star = std::sqrt(0.96);
  const Vector<3> expected(0.0, y_star, 0.2);
  const double nu = -0.5 / (2.0 * y_star);
  const double mu = 1.0 - 2.0 * nu * 0.2;

  for (const Vector<3>& start : {Vector<3>(0.6, 0.0, 0.8), Vector<3>(3.0, -4.0, 5.0)}) {
    Vector<3> x = start, y = start, z = start;
    const cmc::Summary a = cmc::TrustRegionNewton<>{}.Solve(with_bounds, Height{}, &x);
    const cmc::Summary b = cmc::TrustRegionNewton<>{}.Solve(by_hand, Height{}, &y);
    const cmc::Summary c = cmc::TrustRegionNewton<>{}.Solve(one_sided, Height{}, &z);
    INFO(a.FullReport());
    REQUIRE(a.converged());
    CHECK((x - expected).norm() < 1e-8);
    CHECK(with_bounds.MaxViolation(x) <= 1e-10);
    // Multipliers: the lower bound on z carries mu, every other bound row 0.
    REQUIRE(a.inequality_multipliers.size() == 6);
    CHECK(std::abs(a.inequality_multipliers[2] - mu) < 1e-6);
    for (int i : {0, 1, 3, 4, 5}) CHECK(std::abs(a.inequality_multipliers[i]) < 1e-8);
    REQUIRE(a.equality_multipliers.size() == 1);
    CHECK(std::abs(a.equality_multipliers[0] - nu) < 1e-6);
    // The same rows with and without AD: the same solve, bit for bit.
    CHECK(b.iterations == a.iterations);
    CHECK(x == y);
    CHECK(c.iterations == a.iterations);
    CHECK(x == z);
  }
}

TEST_CASE("bounds on a Cmc: infinite and reversed bounds get statuses", "[bounds][hard]") {
  Vector<3> start(0.6, 0.0, 0.8);
  {
    // An infinite bound makes a row Inf: reported, not used.
    const cmc::Cmc m{cmc::Equalities{UnitSphere{}},
                     cmc::Inequalities{cmc::Bounds<3>{Vector<3>(-kInf, -2.0, 0.2), kUpper}}};
    Vector<3> x = start;
    const cmc::Summary s = cmc::GradientDescent<>{}.Solve(m, Height{}, &x);
    INFO(s.FullReport());
    CHECK_FALSE(s.IsSolutionUsable());
    CHECK_FALSE(s.converged());
    CHECK(s.message.find("NaN or Inf") != std::string::npos);
  }
  {
    // lower > upper: the set is empty.
    const cmc::Cmc m{cmc::Equalities{UnitSphere{}},
                     cmc::Inequalities{cmc::Bounds<3>{Vector<3>(-2.0, -2.0, 0.6),
                                                      Vector<3>(2.0, 2.0, 0.4)}}};
    Vector<3> x = start;
    const cmc::Summary s = cmc::TrustRegionNewton<>{}.Solve(m, Height{}, &x);
    INFO(s.FullReport());
    CHECK_FALSE(s.IsSolutionUsable());
    CHECK_FALSE(s.converged());
  }
}

namespace {

// Sparse: points pulled to targets (a one-block functor is a factor).
using Pull = cmc_test::PullResidual<2>;
// -0.5 <= p_x <= 0.5 and p_y >= -0.25, by hand (the rows Problem::AddBounds makes).
struct PartialBoxByHand {
  static constexpr int kOutputSize = 3;
  using Blocks = cmc::BlockSizes<2>;
  template <class T>
  bool operator()(const Vector<2, T>& p, Vector<3, T>& g) const {
    g[0] = p[0] + 0.5;
    g[1] = p[1] + 0.25;
    g[2] = 0.5 - p[0];
    return true;
  }
};
const Vector<2> kBoxLower(-0.5, -0.25);
const Vector<2> kBoxUpper(0.5, kInf);

}  // namespace

// The bound rows are written directly in the factor graph too, not differentiated.
static_assert(cmc::internal::FactorModel<cmc::internal::VariableBounds<2>>::kAnalytic);
static_assert(cmc::internal::FactorModel<cmc::Bounds<2>>::kAnalytic);
static_assert(!cmc::internal::FactorModel<PartialBoxByHand>::kAnalytic);

TEST_CASE("Problem::AddBounds: rows, Jacobian and solves as the AD inequality", "[bounds]") {
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> u(-2.0, 2.0);
  cmc::Problem bounded, by_hand;
  std::vector<Vector<2>> targets;
  for (int i = 0; i < 12; ++i) {
    targets.emplace_back(u(rng), u(rng));
    const auto p = bounded.AddVariable<2>(Vector<2>(0.0, 0.0));
    const cmc::FactorId id = bounded.AddBounds(p, kBoxLower, kBoxUpper);
    REQUIRE(id.ok());
    REQUIRE(bounded.factor(id.id).num_rows == 3);
    REQUIRE(bounded.AddCost(Pull{targets.back()}, 0.5, p).ok());
    const auto q = by_hand.AddVariable<2>(Vector<2>(0.0, 0.0));
    REQUIRE(by_hand.AddInequality(PartialBoxByHand{}, q).ok());
    REQUIRE(by_hand.AddCost(Pull{targets.back()}, 0.5, q).ok());
  }
  REQUIRE(bounded.Finalize());
  REQUIRE(by_hand.Finalize());
  REQUIRE(bounded.num_components() == 12);  // a bound is a constraint: one component each
  REQUIRE(bounded.free_variables().empty());

  Eigen::VectorXd x0(bounded.ambient_size());
  for (int i = 0; i < x0.size(); ++i) x0[i] = u(rng);
  cmc::ComponentEvaluation a, b;
  for (int c = 0; c < bounded.num_components(); ++c) {
    REQUIRE(bounded.EvaluateComponent(c, x0, &a) == cmc::EvalStatus::kOk);
    REQUIRE(by_hand.EvaluateComponent(c, x0, &b) == cmc::EvalStatus::kOk);
    CHECK(a.g == b.g);
    CHECK(Eigen::MatrixXd(a.J_g_x) == Eigen::MatrixXd(b.J_g_x));
  }

  // Each point ends at its target clamped to the box (a separable closed form).
  Eigen::VectorXd x = bounded.initial_point(), y = by_hand.initial_point();
  const cmc::Summary s = cmc::sparse::LevenbergMarquardt{}.Solve(bounded, &x);
  const cmc::Summary t = cmc::sparse::LevenbergMarquardt{}.Solve(by_hand, &y);
  INFO(s.FullReport());
  REQUIRE(s.converged());
  for (int i = 0; i < 12; ++i) {
    const Vector<2>& target = targets[static_cast<std::size_t>(i)];
    const Vector<2> expected(std::clamp(target[0], -0.5, 0.5), std::max(target[1], -0.25));
    CHECK((x.segment<2>(2 * i) - expected).norm() < 1e-8);
  }
  CHECK(t.iterations == s.iterations);
  CHECK(x == y);
}

TEST_CASE("Problem::AddBounds: bad bounds are rejected, no bounds add nothing",
          "[bounds][hard]") {
  cmc::Problem problem;
  const auto p = problem.AddVariable<2>(Vector<2>(0.0, 0.0));
  const double nan = std::numeric_limits<double>::quiet_NaN();
  CHECK(problem.AddBounds(p, Vector<2>(1.0, 0.0), Vector<2>(0.0, 1.0)).status ==
        cmc::BuildStatus::kBadBounds);  // reversed
  CHECK(problem.AddBounds(p, Vector<2>(0.0, 0.0), Vector<2>(0.0, 1.0)).status ==
        cmc::BuildStatus::kBadBounds);  // equal: an equality's job
  CHECK(problem.AddBounds(p, Vector<2>(nan, 0.0), Vector<2>(1.0, 1.0)).status ==
        cmc::BuildStatus::kBadBounds);
  CHECK(problem.AddBounds(p, Vector<2>(kInf, 0.0), Vector<2>(kInf, 1.0)).status ==
        cmc::BuildStatus::kBadBounds);  // lower = +inf: empty
  CHECK(problem.AddBounds(p, Vector<3>(0.0, 0.0, 0.0), Vector<3>(1.0, 1.0, 1.0)).status ==
        cmc::BuildStatus::kBadBounds);  // wrong size
  CHECK(problem.errors().size() == 5);
  CHECK(problem.num_factors() == 0);
  CHECK_FALSE(problem.Finalize());  // a problem with rejected Adds does not finalize

  cmc::Problem unbounded;
  const auto q = unbounded.AddVariable<2>(Vector<2>(0.0, 0.0));
  const cmc::FactorId none =
      unbounded.AddBounds(q, Vector<2>(-kInf, -kInf), Vector<2>(kInf, kInf));
  CHECK(none.ok());
  CHECK(none.id == -1);
  CHECK(unbounded.num_factors() == 0);
  REQUIRE(unbounded.Finalize());
  CHECK(unbounded.free_variables().size() == 1);  // still unconstrained
}
