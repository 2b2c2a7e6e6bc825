// Tests of the Hock-Schittkowski problem layer (bench/hs/hs_problem.hpp): the expression parser,
// the three evaluation paths (double, Eigen AutoDiff, second-order forward mode) and the data file
// itself (values recorded in the file must be reproduced by our evaluator).
#include "../bench/hs/hs_problem.hpp"

#include <catch2/catch.hpp>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <set>
#include <string>
#include <vector>

#ifndef CMC_HS_PROBLEMS_FILE
#error "CMC_HS_PROBLEMS_FILE must be defined as a string literal naming bench/hs/hs_problems.json"
#endif

namespace {

const std::vector<hs::Problem>& Problems() {
  static const std::vector<hs::Problem> problems = hs::LoadProblems(CMC_HS_PROBLEMS_FILE);
  return problems;
}

double Eval(const std::string& text, std::vector<double> x) {
  return hs::Expression::Parse(text, static_cast<int>(x.size())).Evaluate(x.data());
}

// Every expression of a problem (objective first), with a label for failure messages.
std::vector<std::pair<std::string, const hs::Expression*>> AllExpressions(const hs::Problem& p) {
  std::vector<std::pair<std::string, const hs::Expression*>> out;
  out.push_back({p.name + " objective", &p.objective});
  for (std::size_t i = 0; i < p.eq.size(); ++i) out.push_back({p.name + " eq" + std::to_string(i + 1), &p.eq[i]});
  for (std::size_t i = 0; i < p.ineq.size(); ++i) out.push_back({p.name + " ineq" + std::to_string(i + 1), &p.ineq[i]});
  return out;
}

// Points where derivatives are checked: the start, the solution and half-way between them
// (all inside the domain of every expression, e.g. HS110's logarithms).
std::vector<std::vector<double>> TestPoints(const hs::Problem& p) {
  std::vector<double> mid(p.n);
  for (int i = 0; i < p.n; ++i) mid[i] = 0.5 * (p.x0[i] + p.xstar_refined[i]);
  return {p.x0, p.xstar_refined, mid};
}

double Step(double xi, double relative) { return relative * std::max(1.0, std::fabs(xi)); }

template <class Ad>
Eigen::VectorXd AdGradient(const hs::Expression& e, const std::vector<double>& x, double* value) {
  const int n = static_cast<int>(x.size());
  const int size = Ad::DerType::RowsAtCompileTime == Eigen::Dynamic
                       ? n : static_cast<int>(Ad::DerType::RowsAtCompileTime);
  std::vector<Ad> ax(n);
  for (int i = 0; i < n; ++i) {
    ax[i].value() = x[i];
    ax[i].derivatives() = Ad::DerType::Unit(size, i);
  }
  const Ad r = e.Evaluate(ax.data());
  *value = r.value();
  Eigen::VectorXd g = Eigen::VectorXd::Zero(n);
  // A purely constant expression may come back with an empty derivative vector.
  for (int i = 0; i < n && i < r.derivatives().size(); ++i) g[i] = r.derivatives()[i];
  return g;
}

}  // namespace

TEST_CASE("parser: precedence, associativity and exponents", "[hs]") {
  // '^' binds tighter than unary minus.
  CHECK(Eval("-x1^2", {3.0}) == -9.0);
  CHECK(Eval("-2^2", {0.0}) == -4.0);
  // '^' is right-associative: 2^(3^2).
  CHECK(Eval("2^3^2", {0.0}) == 512.0);
  CHECK(hs::Expression::Parse("2^3^2", 1).is_constant());
  // Negative and fractional exponents, with and without parentheses.
  CHECK(Eval("x1^(-1.3)", {2.0}) == Approx(std::pow(2.0, -1.3)).epsilon(1e-15));
  CHECK(Eval("x1^-2", {4.0}) == 1.0 / 16.0);
  CHECK(Eval("x1^0.5", {9.0}) == Approx(3.0).epsilon(1e-15));
  // Small integer powers are exact and keep the sign of a negative base.
  CHECK(Eval("x1^3", {-2.0}) == -8.0);
  CHECK(Eval("x1^4", {-1.5}) == 5.0625);
  CHECK(Eval("(x1 - 1)^6", {-1.0}) == 64.0);
  // Ordinary precedence and left associativity of - and /.
  CHECK(Eval("1 - 2 - 3", {0.0}) == -4.0);
  CHECK(Eval("8/4/2", {0.0}) == 1.0);
  CHECK(Eval("2 + 3*x1", {2.0}) == 8.0);
  CHECK(Eval("-x1*x2", {2.0, 3.0}) == -6.0);
  // Numbers, pi and functions.
  CHECK(Eval("1e-5*x1 + 2.5E+1", {1e5}) == 26.0);
  CHECK(Eval("(2/3)*1e-6", {0.0}) == (2.0 / 3.0) * 1e-6);
  CHECK(Eval("sin(pi/2) + cos(0) + exp(0) + log(1) + sqrt(16)", {0.0}) == 7.0);
  CHECK(Eval("log(x1)^2", {std::exp(3.0)}) == Approx(9.0).epsilon(1e-14));
  CHECK(Eval("x10 - x2", std::vector<double>{0, 1, 0, 0, 0, 0, 0, 0, 0, 5}) == 4.0);
  // Whitespace is insignificant.
  CHECK(Eval("  x1*( x2+1 ) ", {2.0, 3.0}) == 8.0);
}

TEST_CASE("parser: malformed input throws with the position", "[hs]") {
  const char* bad[] = {"", "x1 +", "x1 * (x2", "x1 x2", "3x1", "x0", "x3", "x", "foo(x1)",
                       "sin x1", "1.2.3", "1e", "x1 ^", ")", "2 ** 3", "pi(1)", "x1,x2"};
  for (const char* text : bad) {
    INFO("text: \"" << text << "\"");
    CHECK_THROWS_AS(hs::Expression::Parse(text, 2), std::runtime_error);
  }
  try {
    hs::Expression::Parse("x1 + x9", 2);
    FAIL("out-of-range variable accepted");
  } catch (const std::runtime_error& e) {
    const std::string what = e.what();
    CHECK(what.find("position 5") != std::string::npos);
    CHECK(what.find("x1 + x9") != std::string::npos);
  }
}

TEST_CASE("LoadProblems rejects a wrong format tag or a missing field", "[hs]") {
  const auto dir = std::filesystem::temp_directory_path();
  const std::string wrong_format = (dir / "hs_problem_test_format.json").string();
  const std::string missing_field = (dir / "hs_problem_test_missing.json").string();
  std::ofstream(wrong_format) << R"({"format": "hs-problems/2", "problems": []})";
  std::ofstream(missing_field)
      << R"({"format": "hs-problems/1", "problems": [{"name": "HSX", "number": 0, "n": 1,
            "objective": "x1", "eq": [], "ineq": [], "lb": [null], "ub": [null]}]})";
  CHECK_THROWS_WITH(hs::LoadProblems(wrong_format), Catch::Contains("hs-problems/1"));
  CHECK_THROWS_WITH(hs::LoadProblems(missing_field), Catch::Contains("x0"));
  CHECK_THROWS_AS(hs::LoadProblems((dir / "no_such_hs_file.json").string()), std::runtime_error);
  std::remove(wrong_format.c_str());
  std::remove(missing_field.c_str());
}

TEST_CASE("the problem file loads completely", "[hs]") {
  const auto& problems = Problems();
  REQUIRE(problems.size() == 32);
  std::set<std::string> names;
  for (const hs::Problem& p : problems) {
    INFO(p.name);
    names.insert(p.name);
    CHECK(p.name == "HS" + std::to_string(p.number));
    CHECK(p.n >= 1);
    CHECK(p.n <= 15);  // the second-order evaluator and fixed-size AD below assume it
    CHECK(p.objective.num_variables() == p.n);
    for (int i = 0; i < p.n; ++i) CHECK(p.lb[i] <= p.ub[i]);
  }
  CHECK(names.size() == problems.size());
}

TEST_CASE("recorded values are reproduced: f(x0), f(x*), feasibility", "[hs]") {
  for (const hs::Problem& p : Problems()) {
    INFO(p.name);
    const double f0 = p.objective.Evaluate(p.x0.data());
    CHECK(std::fabs(f0 - p.f_x0) <= 1e-9 * std::max(std::fabs(f0), std::fabs(p.f_x0)));

    const double fs = p.objective.Evaluate(p.xstar_refined.data());
    CHECK(std::fabs(fs - p.fstar_refined) <= 1e-8 * std::max(1.0, std::fabs(p.fstar_refined)));
    CHECK(hs::MaxViolation(p, p.xstar_refined.data()) <= 1e-7);

    // The file's x0_feasible flag is "violation at x0 <= 1e-8"; our MaxViolation must agree.
    CHECK((hs::MaxViolation(p, p.x0.data()) <= 1e-8) == p.x0_feasible);
  }
}

TEST_CASE("MaxViolation measures each kind of constraint", "[hs]") {
  hs::Problem p;
  p.n = 2;
  p.eq.push_back(hs::Expression::Parse("x1 + x2 - 1", 2));
  p.ineq.push_back(hs::Expression::Parse("x1", 2));
  p.lb = {-1.0, -std::numeric_limits<double>::infinity()};
  p.ub = {std::numeric_limits<double>::infinity(), 2.0};
  const double feasible[] = {0.5, 0.5}, eq_off[] = {0.5, 0.75}, ineq_off[] = {-0.25, 1.25},
               ub_off[] = {-1.5, 2.5};
  CHECK(hs::MaxViolation(p, feasible) == 0.0);
  CHECK(hs::MaxViolation(p, eq_off) == 0.25);
  CHECK(hs::MaxViolation(p, ineq_off) == 0.25);
  CHECK(hs::MaxViolation(p, ub_off) == 1.5);  // ineq -x1 = 1.5, lb 0.5, ub 0.5
  p.eq[0] = hs::Expression::Parse("log(x1)", 2);
  CHECK(std::isinf(hs::MaxViolation(p, ineq_off)));  // NaN counts as violated
}

TEST_CASE("gradient: second-order mode == AD == central differences", "[hs]") {
  using AdDynamic = Eigen::AutoDiffScalar<Eigen::VectorXd>;
  using AdFixed15 = Eigen::AutoDiffScalar<Eigen::Matrix<double, 15, 1>>;
  using AdFixed2 = Eigen::AutoDiffScalar<Eigen::Matrix<double, 2, 1>>;
  for (const hs::Problem& p : Problems()) {
    for (const auto& [label, e] : AllExpressions(p)) {
      for (std::vector<double> x : TestPoints(p)) {
        INFO(label);
        double f = 0.0;
        Eigen::VectorXd g, g_first_order;
        Eigen::MatrixXd h;
        e->EvaluateSecondOrder(x.data(), &f, &g, &h);
        e->EvaluateSecondOrder(x.data(), nullptr, &g_first_order, nullptr);
        REQUIRE(g.size() == p.n);
        CHECK(f == Approx(e->Evaluate(x.data())).epsilon(1e-14).margin(1e-300));
        CHECK((g - g_first_order).lpNorm<Eigen::Infinity>() == 0.0);

        const double scale = std::max({1.0, std::fabs(f), g.lpNorm<Eigen::Infinity>()});
        double f_ad = 0.0;
        const Eigen::VectorXd g_ad = AdGradient<AdDynamic>(*e, x, &f_ad);
        CHECK(std::fabs(f_ad - f) <= 1e-14 * scale);
        CHECK((g_ad - g).lpNorm<Eigen::Infinity>() <= 1e-12 * scale);
        const Eigen::VectorXd g_ad15 = AdGradient<AdFixed15>(*e, x, &f_ad);
        CHECK((g_ad15 - g).lpNorm<Eigen::Infinity>() <= 1e-12 * scale);
        if (p.n == 2) {
          const Eigen::VectorXd g_ad2 = AdGradient<AdFixed2>(*e, x, &f_ad);
          CHECK((g_ad2 - g).lpNorm<Eigen::Infinity>() <= 1e-12 * scale);
        }

        for (int i = 0; i < p.n; ++i) {
          const double xi = x[i], step = Step(xi, 1e-6);
          x[i] = xi + step;
          const double fp = e->Evaluate(x.data());
          x[i] = xi - step;
          const double fm = e->Evaluate(x.data());
          x[i] = xi;
          INFO("d/dx" << i + 1 << ": exact " << g[i] << ", fd " << (fp - fm) / (2 * step));
          CHECK(std::fabs((fp - fm) / (2 * step) - g[i]) <= 1e-6 * scale);
        }
      }
    }
  }
}

TEST_CASE("Hessian: symmetric and == central differences of the gradient", "[hs]") {
  for (const hs::Problem& p : Problems()) {
    for (const auto& [label, e] : AllExpressions(p)) {
      for (std::vector<double> x : TestPoints(p)) {
        INFO(label);
        double f = 0.0;
        Eigen::VectorXd g, gp, gm;
        Eigen::MatrixXd h;
        e->EvaluateSecondOrder(x.data(), &f, &g, &h);
        REQUIRE(h.rows() == p.n);
        REQUIRE(h.cols() == p.n);
        const double scale = std::max({1.0, g.lpNorm<Eigen::Infinity>(), h.lpNorm<Eigen::Infinity>()});
        CHECK((h - h.transpose()).lpNorm<Eigen::Infinity>() <= 1e-14 * scale);
        for (int j = 0; j < p.n; ++j) {
          const double xj = x[j], step = Step(xj, 1e-5);
          x[j] = xj + step;
          e->EvaluateSecondOrder(x.data(), nullptr, &gp, nullptr);
          x[j] = xj - step;
          e->EvaluateSecondOrder(x.data(), nullptr, &gm, nullptr);
          x[j] = xj;
          const Eigen::VectorXd column = (gp - gm) / (2 * step);
          INFO("column " << j + 1);
          CHECK((column - h.col(j)).lpNorm<Eigen::Infinity>() <= 1e-5 * scale);
        }
      }
    }
  }
}

TEST_CASE("derivatives of the special operations", "[hs]") {
  // Integer power of a negative base, a fractional power, a variable exponent and a quotient.
  struct Case { const char* text; double x1, x2, f, d1, d2, h11, h12, h22; };
  const double l2 = std::log(2.0);
  const Case cases[] = {
      {"x1^3", -2.0, 0.0, -8.0, 12.0, 0.0, -12.0, 0.0, 0.0},
      {"x1^(-1)", -2.0, 0.0, -0.5, -0.25, 0.0, -0.25, 0.0, 0.0},
      {"x1^1 + x2^0", 0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0},
      {"x1^1.5", 4.0, 0.0, 8.0, 3.0, 0.0, 0.375, 0.0, 0.0},
      {"x1^x2", 2.0, 3.0, 8.0, 12.0, 8.0 * l2, 12.0, 4.0 + 12.0 * l2, 8.0 * l2 * l2},
      {"x1/x2", 3.0, 2.0, 1.5, 0.5, -0.75, 0.0, -0.25, 0.75},
      {"sqrt(x1*x2)", 2.0, 8.0, 4.0, 1.0, 0.25, -0.25, 0.0625, -1.0 / 64.0},
  };
  for (const Case& c : cases) {
    INFO(c.text);
    const hs::Expression e = hs::Expression::Parse(c.text, 2);
    const double x[] = {c.x1, c.x2};
    double f;
    Eigen::VectorXd g;
    Eigen::MatrixXd h;
    e.EvaluateSecondOrder(x, &f, &g, &h);
    CHECK(f == Approx(c.f).epsilon(1e-14));
    CHECK(g[0] == Approx(c.d1).epsilon(1e-14).margin(1e-14));
    CHECK(g[1] == Approx(c.d2).epsilon(1e-14).margin(1e-14));
    CHECK(h(0, 0) == Approx(c.h11).epsilon(1e-14).margin(1e-14));
    CHECK(h(0, 1) == Approx(c.h12).epsilon(1e-14).margin(1e-14));
    CHECK(h(1, 0) == Approx(c.h12).epsilon(1e-14).margin(1e-14));
    CHECK(h(1, 1) == Approx(c.h22).epsilon(1e-14).margin(1e-14));
  }
}
