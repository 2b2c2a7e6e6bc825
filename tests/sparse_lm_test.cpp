// Tests of the sparse Levenberg-Marquardt driver (cmc/sparse/levenberg_marquardt.hpp): the same
// minimizer as the dense driver on a problem written both ways, a closed-form optimum with an
// active inequality, feasibility of every iterate, bitwise identical results with any number of
// threads, infeasible and empty starts, and the bad-input statuses.
#include <cmath>
#include <random>
#include <vector>

#include <catch2/catch.hpp>

#include <cmc/cmc.hpp>
#include <cmc/sparse/levenberg_marquardt.hpp>

using cmc::Vector;

namespace {

// |p|^2 - radius2 = 0 (radius2 = -1: the empty set).
struct OnCircle {
  double radius2 = 1.0;
  static constexpr int kOutputSize = 1;
  using Blocks = cmc::BlockSizes<2>;
  template <class T>
  bool operator()(const Vector<2, T>& p, Vector<1, T>& h) const {
    h[0] = p.squaredNorm() - radius2;
    return true;
  }
};
// p_y >= 0: the upper half circle.
struct Upper {
  static constexpr int kOutputSize = 1;
  using Blocks = cmc::BlockSizes<2>;
  template <class T>
  bool operator()(const Vector<2, T>& p, Vector<1, T>& g) const {
    g[0] = p[1];
    return true;
  }
};
// r = p - target.
struct Pull {
  Vector<2> target;
  static constexpr int kOutputSize = 2;
  using Blocks = cmc::BlockSizes<2>;
  template <class T>
  bool operator()(const Vector<2, T>& p, Vector<2, T>& r) const {
    r = p - target.cast<T>();
    return true;
  }
};
// r = p - q (a spring between two blocks).
struct Spring {
  static constexpr int kOutputSize = 2;
  using Blocks = cmc::BlockSizes<2, 2>;
  template <class T>
  bool operator()(const Vector<2, T>& p, const Vector<2, T>& q, Vector<2, T>& r) const {
    r = p - q;
    return true;
  }
};

constexpr int kPoints = 3;
constexpr double kSpringSigma = 2.0;
const Vector<2> kTargets[kPoints] = {Vector<2>(2.0, 0.5), Vector<2>(0.3, -1.0),
                                     Vector<2>(-1.5, 1.0)};
const Vector<2> kAnchor(3.0, 3.0);

// Three points on upper half circles (one component each), pulled to targets and joined by
// springs, and a free point q pulled to p_0 and to an anchor.
struct Chain3 {
  cmc::Problem problem;
  std::vector<cmc::Variable<2>> p;
  cmc::Variable<2> q;
};
void Build(Chain3* c, const Vector<2>& start, double radius2 = 1.0) {
  for (int i = 0; i < kPoints; ++i) {
    c->p.push_back(c->problem.AddVariable<2>(start));
    REQUIRE(c->problem.AddEquality(OnCircle{radius2}, c->p.back()).ok());
    REQUIRE(c->problem.AddInequality(Upper{}, c->p.back()).ok());
    REQUIRE(c->problem.AddCost(Pull{kTargets[i]}, 1.0, c->p.back()).ok());
  }
  for (int i = 0; i + 1 < kPoints; ++i)
    REQUIRE(c->problem.AddCost(Spring{}, kSpringSigma, c->p[static_cast<std::size_t>(i)],
                               c->p[static_cast<std::size_t>(i + 1)])
                .ok());
  c->q = c->problem.AddVariable<2>(Vector<2>(0.0, 0.0));
  REQUIRE(c->problem.AddCost(Spring{}, 1.0, c->q, c->p[0]).ok());
  REQUIRE(c->problem.AddCost(Pull{kAnchor}, 1.0, c->q).ok());
  std::string why;
  REQUIRE(c->problem.Finalize(&why));
}

// The same problem as one dense CMC over x = [p_0, p_1, p_2, q].
struct DenseCircles {
  static constexpr int kInputSize = 8, kOutputSize = kPoints;
  template <class T>
  bool operator()(const Vector<8, T>& x, Vector<kPoints, T>& h) const {
    for (int i = 0; i < kPoints; ++i) h[i] = x.template segment<2>(2 * i).squaredNorm() - 1.0;
    return true;
  }
};
struct DenseUpper {
  static constexpr int kInputSize = 8, kOutputSize = kPoints;
  template <class T>
  bool operator()(const Vector<8, T>& x, Vector<kPoints, T>& g) const {
    for (int i = 0; i < kPoints; ++i) g[i] = x[2 * i + 1];
    return true;
  }
};
struct DenseResidual {
  static constexpr int kInputSize = 8, kOutputSize = 2 * kPoints + 2 * (kPoints - 1) + 4;
  template <class T>
  bool operator()(const Vector<8, T>& x, Vector<kOutputSize, T>& r) const {
    int k = 0;
    for (int i = 0; i < kPoints; ++i, k += 2)
      r.template segment<2>(k) = x.template segment<2>(2 * i) - kTargets[i].cast<T>();
    for (int i = 0; i + 1 < kPoints; ++i, k += 2)
      r.template segment<2>(k) =
          (x.template segment<2>(2 * i) - x.template segment<2>(2 * i + 2)) / kSpringSigma;
    r.template segment<2>(k) = x.template segment<2>(6) - x.template segment<2>(0);
    r.template segment<2>(k + 2) = x.template segment<2>(6) - kAnchor.cast<T>();
    return true;
  }
};

}  // namespace

TEST_CASE("sparse LM reaches the dense LM's minimizer on the same problem", "[sparse][lm]") {
  Chain3 c;
  Build(&c, Vector<2>(0.0, 1.0));
  Eigen::VectorXd x = c.problem.initial_point();
  double worst = 0.0;
  cmc::sparse::LevenbergMarquardt lm;
  const cmc::Summary s = lm.Solve(c.problem, &x, [&](const cmc::IterationSummary&,
                                                     const Eigen::VectorXd& xi) {
    worst = std::max(worst, c.problem.MaxViolation(xi));
  });
  INFO(s.FullReport());
  REQUIRE(s.converged());
  CHECK(worst <= lm.options.tolerances.feasibility);
  CHECK(s.tangent_dimension == kPoints + 2);

  const auto dense = cmc::Cmc{cmc::Equalities{DenseCircles{}}, cmc::Inequalities{DenseUpper{}}};
  Vector<8> xd;
  for (int i = 0; i < kPoints; ++i) xd.segment<2>(2 * i) = Vector<2>(0.0, 1.0);
  xd.segment<2>(6).setZero();
  const cmc::Summary sd =
      cmc::LevenbergMarquardt<>{}.Solve(dense, cmc::SumOfSquares{DenseResidual{}}, &xd);
  INFO(sd.FullReport());
  REQUIRE(sd.converged());
  // The flat point stacks the variables in id order: p_0, p_1, p_2, q.
  CHECK((x - Eigen::VectorXd(xd)).norm() < 1e-8);
  CHECK(std::abs(s.final_cost - sd.final_cost) < 1e-10 * (1.0 + sd.final_cost));
  // p_1's target lies below the axis and the springs do not lift it: its inequality is active.
  CHECK(std::abs(x[3]) < 1e-9);
  CHECK(s.active_set.size() == 1);
  // The multipliers, per component in component order, are the dense ones (its rows stack
  // the points in the same order).
  REQUIRE(s.equality_multipliers.size() == kPoints);
  REQUIRE(s.inequality_multipliers.size() == kPoints);
  REQUIRE(sd.equality_multipliers.size() == kPoints);
  for (int i = 0; i < kPoints; ++i) {
    const std::size_t k = static_cast<std::size_t>(i);
    CHECK(std::abs(s.equality_multipliers[k] - sd.equality_multipliers[k]) < 1e-6);
    CHECK(std::abs(s.inequality_multipliers[k] - sd.inequality_multipliers[k]) < 1e-6);
  }
  CHECK(s.inequality_multipliers[1] > 0.0);  // the active row
  CHECK(s.inequality_multipliers[0] == 0.0);
}

TEST_CASE("sparse LM: the closed-form projection onto upper half circles", "[sparse][lm]") {
  // Pulls only (no springs): each point goes to target / |target|, or to the end of the half
  // circle on the target's side when the target is below the axis.
  cmc::Problem problem;
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(-2.0, 2.0);
  std::vector<Vector<2>> targets;
  for (int i = 0; i < 25; ++i) {
    targets.emplace_back(u(rng), u(rng));
    const auto p = problem.AddVariable<2>(Vector<2>(0.0, 1.0));
    REQUIRE(problem.AddEquality(OnCircle{}, p).ok());
    REQUIRE(problem.AddInequality(Upper{}, p).ok());
    REQUIRE(problem.AddCost(Pull{targets.back()}, 0.1, p).ok());
  }
  REQUIRE(problem.Finalize());
  Eigen::VectorXd x = problem.initial_point();
  const cmc::Summary s = cmc::sparse::LevenbergMarquardt{}.Solve(problem, &x);
  INFO(s.FullReport());
  REQUIRE(s.converged());
  for (int i = 0; i < 25; ++i) {
    const Vector<2>& t = targets[static_cast<std::size_t>(i)];
    const Vector<2> expected =
        t[1] >= 0.0 ? Vector<2>(t / t.norm()) : Vector<2>(t[0] >= 0.0 ? 1.0 : -1.0, 0.0);
    CHECK((x.segment<2>(2 * i) - expected).norm() < 1e-8);
  }
}

namespace {

// The half-circle problem with p_x in thousandths: (a / 1000)^2 + b^2 = 1, b >= 0, and the pull
// r = (a / 1000 - t_x, b - t_y). Its minimizer is the half circle's, with a = 1000 p_x.
constexpr double kMilli = 1000.0;
struct OnEllipse {
  static constexpr int kOutputSize = 1;
  using Blocks = cmc::BlockSizes<2>;
  template <class T>
  bool operator()(const Vector<2, T>& p, Vector<1, T>& h) const {
    h[0] = (p[0] / kMilli) * (p[0] / kMilli) + p[1] * p[1] - 1.0;
    return true;
  }
};
struct PullMilli {
  Vector<2> target;
  static constexpr int kOutputSize = 2;
  using Blocks = cmc::BlockSizes<2>;
  template <class T>
  bool operator()(const Vector<2, T>& p, Vector<2, T>& r) const {
    r[0] = p[0] / kMilli - target[0];
    r[1] = p[1] - target[1];
    return true;
  }
};

}  // namespace

TEST_CASE("sparse LM: badly scaled variables, with and without Jacobi scaling",
          "[sparse][lm][scaling]") {
  // The answer does not depend on the scaling, only the path does.
  cmc::Problem problem;
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> u(-2.0, 2.0);
  std::vector<Vector<2>> targets;
  for (int i = 0; i < 12; ++i) {
    const double tx = u(rng);
    targets.emplace_back(tx, u(rng));
    const auto p = problem.AddVariable<2>(Vector<2>(0.0, 1.0));
    REQUIRE(problem.AddEquality(OnEllipse{}, p).ok());
    REQUIRE(problem.AddInequality(Upper{}, p).ok());
    REQUIRE(problem.AddCost(PullMilli{targets.back()}, 0.1, p).ok());
  }
  REQUIRE(problem.Finalize());
  std::vector<Eigen::VectorXd> xs;
  for (bool scaled : {true, false}) {
    Eigen::VectorXd x = problem.initial_point();
    cmc::sparse::LevenbergMarquardt lm;
    lm.jacobi_scaling = scaled;
    lm.options.max_iterations = 2000;
    double worst = 0.0;
    const cmc::Summary s = lm.Solve(problem, &x, [&](const cmc::IterationSummary&,
                                                     const Eigen::VectorXd& xi) {
      worst = std::max(worst, problem.MaxViolation(xi));
    });
    INFO("jacobi_scaling " << scaled << "\n" << s.FullReport());
    REQUIRE(s.converged());
    CHECK(worst <= lm.options.tolerances.feasibility);
    xs.push_back(x);
  }
  // Both reach the closed form of the half circle in the unscaled coordinates (a / 1000, b).
  for (int i = 0; i < 12; ++i) {
    const Vector<2>& t = targets[static_cast<std::size_t>(i)];
    const Vector<2> expected =
        t[1] >= 0.0 ? Vector<2>(t / t.norm()) : Vector<2>(t[0] >= 0.0 ? 1.0 : -1.0, 0.0);
    for (const Eigen::VectorXd& x : xs) {
      const Vector<2> got(x[2 * i] / kMilli, x[2 * i + 1]);
      CHECK((got - expected).norm() < 1e-8);
    }
  }
}

TEST_CASE("sparse LM: any number of threads gives bitwise the same solve", "[sparse][lm]") {
  cmc::Problem problem;
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> u(-2.0, 2.0);
  std::vector<cmc::Variable<2>> p;
  for (int i = 0; i < 40; ++i) {
    p.push_back(problem.AddVariable<2>(Vector<2>(u(rng), u(rng))));  // infeasible: projected
    REQUIRE(problem.AddEquality(OnCircle{}, p.back()).ok());
    REQUIRE(problem.AddInequality(Upper{}, p.back()).ok());
    REQUIRE(problem.AddCost(Pull{Vector<2>(u(rng), u(rng))}, 1.0, p.back()).ok());
    if (i > 0) REQUIRE(problem.AddCost(Spring{}, 0.5, p[p.size() - 2], p.back()).ok());
  }
  REQUIRE(problem.Finalize());
  std::vector<Eigen::VectorXd> xs;
  std::vector<cmc::Summary> ss;
  for (int threads : {1, 2, 3}) {
    Eigen::VectorXd x = problem.initial_point();
    cmc::sparse::LevenbergMarquardt lm;
    lm.num_threads = threads;
    double worst = 0.0;
    ss.push_back(lm.Solve(problem, &x, [&](const cmc::IterationSummary&,
                                           const Eigen::VectorXd& xi) {
      worst = std::max(worst, problem.MaxViolation(xi));
    }));
    INFO(ss.back().FullReport());
    CHECK(ss.back().start_projected);
    CHECK(ss.back().IsSolutionUsable());
    CHECK(worst <= lm.options.tolerances.feasibility);
    xs.push_back(x);
  }
  for (std::size_t k = 1; k < xs.size(); ++k) {
    CHECK(ss[k].iterations == ss[0].iterations);
    CHECK(ss[k].final_cost == ss[0].final_cost);
    CHECK((xs[k].array() == xs[0].array()).all());
  }
}

TEST_CASE("sparse LM: steps whose retraction fails, the same for any number of threads",
          "[sparse][lm]") {
  // 40 components, in three of the retraction's groups of 16. A retraction of two Newton
  // iterations and no chord fails on all but short steps, so many steps are rejected after
  // the first group; which components were retracted must not depend on the thread count.
  cmc::Problem problem;
  std::mt19937 rng(17);
  std::uniform_real_distribution<double> u(-2.0, 2.0);
  std::vector<cmc::Variable<2>> p;
  for (int i = 0; i < 40; ++i) {
    const double a = 0.5 + 0.05 * i;
    p.push_back(problem.AddVariable<2>(Vector<2>(-std::cos(a), std::sin(a))));
    REQUIRE(problem.AddEquality(OnCircle{}, p.back()).ok());
    REQUIRE(problem.AddInequality(Upper{}, p.back()).ok());
    REQUIRE(problem.AddCost(Pull{Vector<2>(u(rng), u(rng))}, 1.0, p.back()).ok());
    if (i > 0) REQUIRE(problem.AddCost(Spring{}, 0.5, p[p.size() - 2], p.back()).ok());
  }
  REQUIRE(problem.Finalize());
  REQUIRE(problem.num_components() == 40);
  cmc::sparse::ComponentProjection::Options short_retraction;
  short_retraction.max_iterations = 2;
  short_retraction.orthographic = false;
  short_retraction.curvature = false;
  std::vector<Eigen::VectorXd> xs;
  std::vector<cmc::Summary> ss;
  std::vector<std::vector<int>> inner;
  for (int threads : {1, 2, 3}) {
    Eigen::VectorXd x = problem.initial_point();
    cmc::sparse::LevenbergMarquardt lm;
    lm.num_threads = threads;
    lm.options.max_iterations = 40;
    lm.retraction = cmc::sparse::ComponentProjection(short_retraction);
    double worst = 0.0;
    inner.emplace_back();
    ss.push_back(lm.Solve(problem, &x, [&](const cmc::IterationSummary& it,
                                           const Eigen::VectorXd& xi) {
      worst = std::max(worst, problem.MaxViolation(xi));
      inner.back().push_back(it.retraction_iterations);
    }));
    INFO(ss.back().FullReport());
    CHECK(ss.back().IsSolutionUsable());
    CHECK(ss.back().iterations > 0);
    CHECK(worst <= lm.options.tolerances.feasibility);
    CHECK(ss.back().failed_retractions > 0);
    xs.push_back(x);
  }
  for (std::size_t k = 1; k < xs.size(); ++k) {
    CHECK(ss[k].iterations == ss[0].iterations);
    CHECK(ss[k].failed_retractions == ss[0].failed_retractions);
    CHECK(ss[k].final_cost == ss[0].final_cost);
    CHECK(inner[k] == inner[0]);  // the inner iterations of every step, failed tries included
    CHECK((xs[k].array() == xs[0].array()).all());
  }
}

TEST_CASE("sparse LM: bad input and empty sets get statuses", "[sparse][lm][hard]") {
  SECTION("an empty component: the start cannot be made feasible") {
    Chain3 c;
    Build(&c, Vector<2>(0.5, 0.5), -1.0);  // |p|^2 = -1
    Eigen::VectorXd x = c.problem.initial_point();
    const Eigen::VectorXd x0 = x;
    const cmc::Summary s = cmc::sparse::LevenbergMarquardt{}.Solve(c.problem, &x);
    INFO(s.FullReport());
    CHECK(s.termination == cmc::TerminationType::kInfeasibleStart);
    CHECK_FALSE(s.IsSolutionUsable());
    CHECK((x.array() == x0.array()).all());
  }
  SECTION("NaN in x0, a wrong-size x, an unfinalized problem") {
    Chain3 c;
    Build(&c, Vector<2>(0.0, 1.0));
    Eigen::VectorXd x = c.problem.initial_point();
    x[1] = std::nan("");
    CHECK(cmc::sparse::LevenbergMarquardt{}.Solve(c.problem, &x).termination ==
          cmc::TerminationType::kInvalidInput);
    Eigen::VectorXd y(3);
    CHECK(cmc::sparse::LevenbergMarquardt{}.Solve(c.problem, &y).termination ==
          cmc::TerminationType::kInvalidInput);
    cmc::Problem open;
    const auto v = open.AddVariable<2>(Vector<2>(1.0, 0.0));
    REQUIRE(open.AddEquality(OnCircle{}, v).ok());
    Eigen::VectorXd z = open.initial_point();
    const cmc::Summary s = cmc::sparse::LevenbergMarquardt{}.Solve(open, &z);
    CHECK(s.termination == cmc::TerminationType::kInvalidInput);
    CHECK(s.message.find("Finalize") != std::string::npos);
  }
}

namespace {

// max(1 / t, 1): not differentiable at t = 1, as the quadruped's jerk costs scale by
// max(0.02 / dt, 1).
template <class T>
T KinkScale(const T& t) {
  return t < 1.0 ? T(1.0 / t) : T(1.0);
}
// r = 3 (p_x + 2) s(t), with s(t) = max(1 / t, 1) (kinked) or 1 / t (its smooth counterpart).
struct ScaledPull {
  bool kinked = true;
  static constexpr int kOutputSize = 1;
  using Blocks = cmc::BlockSizes<2, 1>;
  template <class T>
  bool operator()(const Vector<2, T>& p, const Vector<1, T>& t, Vector<1, T>& r) const {
    r[0] = 3.0 * (p[0] + 2.0) * (kinked ? KinkScale(t[0]) : T(1.0 / t[0]));
    return true;
  }
};
// t - c: a lower bound (as g >= 0) or a pull towards c (as a cost).
struct Minus {
  double c = 0.0;
  static constexpr int kOutputSize = 1;
  using Blocks = cmc::BlockSizes<1>;
  template <class T>
  bool operator()(const Vector<1, T>& t, Vector<1, T>& r) const {
    r[0] = t[0] - c;
    return true;
  }
};

// Eight points p_i on unit circles, each pulled towards q_i (sigma 3) and by ScaledPull over
// (p_i, t); t >= 0.1 starts at t0 and is pulled towards t_target (sigma 0.1).
constexpr int kCircles = 8;
struct Circles {
  cmc::Problem problem;
  cmc::Variable<1> t;
  std::vector<cmc::Variable<2>> p;
  std::vector<Vector<2>> q;
};
void BuildCircles(bool kinked, double t0, double t_target, Circles* c) {
  const double kPi = std::acos(-1.0);
  c->t = c->problem.AddVariable<1>(Vector<1>(t0));
  REQUIRE(c->problem.AddInequality(Minus{0.1}, c->t).ok());
  REQUIRE(c->problem.AddCost(Minus{t_target}, 0.1, c->t).ok());
  for (int i = 0; i < kCircles; ++i) {
    const double a = 2.0 * kPi * i / kCircles;
    c->q.emplace_back(2.0 * std::cos(a), 2.0 * std::sin(a));
    c->p.push_back(c->problem.AddVariable<2>(Vector<2>(std::cos(a + 2.0), std::sin(a + 2.0))));
    REQUIRE(c->problem.AddEquality(OnCircle{}, c->p.back()).ok());
    REQUIRE(c->problem.AddCost(ScaledPull{kinked}, 1.0, c->p.back(), c->t).ok());
    REQUIRE(c->problem.AddCost(Pull{c->q.back()}, 3.0, c->p.back()).ok());
  }
  REQUIRE(c->problem.Finalize());
  REQUIRE(c->problem.num_components() == kCircles + 1);
}

}  // namespace

TEST_CASE("sparse LM: a kink of the cost does not stop the other blocks", "[sparse][lm][hard]") {
  // f = sum_i [0.5 (3 (p_ix + 2) s(t))^2 + 0.5 |p_i - q_i|^2 / 9] + 0.5 ((t - 0.5) / 0.1)^2
  // with |p_i| = 1, t >= 0.1, s(t) = max(1 / t, 1). Along t, f rises right of t = 1 (slope 50)
  // and falls left of it (slope 50 - sum_i a_i^2 < 0, a_i = 3 (p_ix + 2) >= 3, 8 points), so
  // every minimizer has t = 1, at the kink, with each p_i stationary on its circle for s = 1.
  Circles c;
  BuildCircles(true, 2.0, 0.5, &c);  // from t = 2, pulled towards 0.5
  const cmc::Problem& problem = c.problem;
  const cmc::Variable<1>& t = c.t;
  // The largest tangential gradient of f over the circles at x, with s(t) at x.
  auto circle_gradient = [&](const Eigen::VectorXd& x) {
    const double s = KinkScale(x[problem.variable_offset(t.id())]);
    double worst = 0.0;
    for (std::size_t i = 0; i < c.p.size(); ++i) {
      const Vector<2> pi = x.segment<2>(problem.variable_offset(c.p[i].id()));
      const Vector<2> grad =
          9.0 * s * s * (pi[0] + 2.0) * Vector<2>(1.0, 0.0) + (pi - c.q[i]) / 9.0;
      worst = std::max(worst, std::abs(Vector<2>(-pi[1], pi[0]).dot(grad)));
    }
    return worst;
  };
  auto solve = [&](bool kink_damping, Eigen::VectorXd* x) {
    cmc::sparse::LevenbergMarquardt lm;
    lm.kink_damping = kink_damping;
    lm.options.max_iterations = 500;
    *x = problem.initial_point();
    double worst = 0.0;
    const cmc::Summary s = lm.Solve(problem, x, [&](const cmc::IterationSummary&,
                                                    const Eigen::VectorXd& xi) {
      worst = std::max(worst, problem.MaxViolation(xi));
    });
    CHECK(worst <= lm.options.tolerances.feasibility);
    return s;
  };

  Eigen::VectorXd x;
  const cmc::Summary s = solve(true, &x);
  INFO(s.FullReport());
  CHECK(s.IsSolutionUsable());
  // No stationarity test can pass at the kink (f's slope along t is 50 on one side and below
  // 0 on the other), and none is claimed.
  CHECK_FALSE(s.converged());
  CHECK(std::abs(x[problem.variable_offset(t.id())] - 1.0) < 1e-8);
  // Stationary on the circles down to what f can measure: a step along a gradient g of the
  // circles lowers f by about |g|^2 / (2 * 9) (their curvature), which is below f's round-off
  // (8 eps f, f ~ 51) once |g| < 2e-6.
  CHECK(circle_gradient(x) < 1e-5);

  // The premise: with the whole model's damping raised instead, the solve stops at the kink
  // with the circles' blocks far from stationary.
  Eigen::VectorXd x_off;
  const cmc::Summary off = solve(false, &x_off);
  INFO(off.FullReport());
  CHECK(std::abs(x_off[problem.variable_offset(t.id())] - 1.0) < 1e-6);
  CHECK(circle_gradient(x_off) > 1e-3);
  CHECK(s.final_cost < off.final_cost);
}

TEST_CASE("sparse LM: on a smooth cost the kink damping changes nothing", "[sparse][lm]") {
  // The kink test's problem with s(t) = 1 / t, from t = 0.15, where 1 / t bends enough to
  // reject some steps: every residual is smooth, so the rejected steps' linearization errors
  // are quadratic and no block may be marked. The solves with and without kink damping are
  // then the same to the last bit.
  Circles c;
  BuildCircles(false, 0.15, 3.0, &c);
  std::vector<Eigen::VectorXd> xs;
  std::vector<cmc::Summary> ss;
  for (bool kink_damping : {true, false}) {
    cmc::sparse::LevenbergMarquardt lm;
    lm.kink_damping = kink_damping;
    Eigen::VectorXd x = c.problem.initial_point();
    ss.push_back(lm.Solve(c.problem, &x));
    INFO(ss.back().FullReport());
    CHECK(ss.back().converged());
    xs.push_back(x);
  }
  CHECK(ss[0].rejected_steps > 0);  // there were rejections to trace
  CHECK(ss[0].iterations == ss[1].iterations);
  CHECK(ss[0].rejected_steps == ss[1].rejected_steps);
  CHECK((xs[0].array() == xs[1].array()).all());
}
