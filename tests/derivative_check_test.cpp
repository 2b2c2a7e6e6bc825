// Tests of cmc/derivative_check.hpp: correct Jacobians (AD and analytic) pass, wrong ones are
// caught at the right functor, row and column, the error estimate matches the known truncation
// error of central differences, and functors that fail near x give statuses, not crashes.
// Few functor types on purpose: each new type instantiates AD and the manifold code again.
#include <cmath>
#include <limits>
#include <string>

#include <catch2/catch.hpp>

#include <cmc/derivative_check.hpp>
#include <cmc/manifold.hpp>
#include <cmc/product.hpp>

namespace {

struct UnitSphere {  // h = |x|^2 - 1
  static constexpr int kInputSize = 3, kOutputSize = 1;
  template <class T>
  bool operator()(const cmc::Vector<3, T>& x, cmc::Vector<1, T>& h) const {
    h[0] = x.squaredNorm() - 1.0;
    return true;
  }
};
struct UpperHalf {  // g = z >= 0
  static constexpr int kInputSize = 3, kOutputSize = 1;
  template <class T>
  bool operator()(const cmc::Vector<3, T>& x, cmc::Vector<1, T>& g) const {
    g[0] = x[2];
    return true;
  }
};

// y = c (x0^2 x1 + offset, sin(x1) x2) with an analytic Jacobian; `error` is added to
// J(wrong_row, wrong_col), the deliberate mistake of a hand-written Jacobian.
struct Curve {
  static constexpr int kInputSize = 3, kOutputSize = 2;
  double c = 1.0, offset = 0.0, error = 0.0;
  int wrong_row = 1, wrong_col = 2;
  template <class T>
  bool operator()(const cmc::Vector<3, T>& x, cmc::Vector<2, T>& y) const {
    using std::sin;
    y[0] = c * (x[0] * x[0] * x[1] + offset);
    y[1] = c * (sin(x[1]) * x[2]);
    return true;
  }
  bool Jacobian(const cmc::Vector<3>& x, cmc::Vector<2>& y, cmc::Matrix<2, 3>& J) const {
    (*this)(x, y);
    J << 2.0 * x[0] * x[1], x[0] * x[0], 0.0,  //
        0.0, std::cos(x[1]) * x[2], std::sin(x[1]);
    J *= c;
    J(wrong_row, wrong_col) += error;
    return true;
  }
};

// exp(x0) - lo, defined (true) only for lo <= x0 <= hi, NaN below nan_below: the domain edges
// a checker meets at x +/- h.
struct Edgy {
  static constexpr int kInputSize = 1, kOutputSize = 1;
  double lo = -1e300, hi = 1e300, nan_below = -1e300;
  template <class T>
  bool operator()(const cmc::Vector<1, T>& x, cmc::Vector<1, T>& y) const {
    using std::exp;
    if (x[0] < lo || x[0] > hi) return false;
    y[0] = x[0] < nan_below ? T(std::numeric_limits<double>::quiet_NaN()) : T(exp(x[0]));
    return true;
  }
};

// A scalar cost with a hand-written gradient that is wrong in column 1 when `wrong`.
struct Height {
  static constexpr int kInputSize = 6, kOutputSize = 1;
  bool wrong = false;
  template <class T>
  bool operator()(const cmc::Vector<6, T>& x, cmc::Vector<1, T>& f) const {
    f[0] = x[2] - 0.5 * x[1] + x[3] * x[4] * x[5];
    return true;
  }
  bool Jacobian(const cmc::Vector<6>& x, cmc::Vector<1>& f, cmc::Matrix<1, 6>& J) const {
    (*this)(x, f);
    J << 0.0, wrong ? 0.5 : -0.5, 1.0, x[4] * x[5], x[3] * x[5], x[3] * x[4];
    return true;
  }
};

// g = 0.8 - z, not defined (false) above z = 0.8.
struct Cap {
  static constexpr int kInputSize = 3, kOutputSize = 1;
  template <class T>
  bool operator()(const cmc::Vector<3, T>& x, cmc::Vector<1, T>& g) const {
    if (x[2] > 0.8) return false;
    g[0] = 0.8 - x[2];
    return true;
  }
};

using HalfSphere = cmc::Cmc<cmc::Equalities<UnitSphere>, cmc::Inequalities<UpperHalf, Curve>>;

HalfSphere MakeHalfSphere(const Curve& curve) {
  return HalfSphere{cmc::Equalities{UnitSphere{}}, cmc::Inequalities{UpperHalf{}, curve}};
}

const cmc::Vector<3> kPoint(0.6, 0.0, 0.8);

}  // namespace

TEST_CASE("derivative check: correct AD and analytic Jacobians pass, named as DescribeFailure") {
  const HalfSphere m = MakeHalfSphere(Curve{});
  const cmc::Vector<3> x(0.48, 0.6, 0.64);
  const cmc::DerivativeCheckReport r = cmc::CheckManifoldDerivatives(m, x);
  CAPTURE(r.Report());
  REQUIRE(r.functors.size() == 3);
  CHECK(r.passed());
  CHECK(r.num_failed() == 0);
  CHECK(r.functors[0].name.rfind("equality functor 1 of 1 (rows 0-0, type ", 0) == 0);
  CHECK(r.functors[1].name.rfind("inequality functor 1 of 2 (rows 0-0, type ", 0) == 0);
  CHECK(r.functors[2].name.rfind("inequality functor 2 of 2 (rows 1-2, type ", 0) == 0);
  CHECK(r.functors[2].name.find("Curve, analytic Jacobian)") != std::string::npos);
  CHECK(!r.functors[0].analytic);
  CHECK(r.functors[2].analytic);
  for (const auto& f : r.functors) {
    CHECK(f.status == cmc::DerivativeCheckStatus::kPassed);
    CHECK(f.rel_error < 1e-8);  // central differences are this good on smooth O(1) functions
    CHECK(f.unchecked_columns == 0);
    CHECK(f.one_sided_columns == 0);
  }
  CHECK(r.Report().find("passed") != std::string::npos);
}

TEST_CASE("derivative check: a wrong analytic Jacobian is caught at its functor, row, column") {
  Curve bad;
  bad.error = 1e-3;  // a small mistake, far above central-difference noise
  // Behind a correct factor: the name carries "factor 1: " and the column its offset.
  cmc::Vector<6> x;
  x << 0.48, 0.6, 0.64, 0.48, 0.6, 0.64;
  for (int wrong_row = 0; wrong_row < 2; ++wrong_row) {
    for (int wrong_col = 0; wrong_col < 3; ++wrong_col) {
      bad.wrong_row = wrong_row;
      bad.wrong_col = wrong_col;
      const cmc::Product p{MakeHalfSphere(Curve{}), MakeHalfSphere(bad)};
      const cmc::DerivativeCheckReport r = cmc::CheckManifoldDerivatives(p, x);
      CAPTURE(wrong_row, wrong_col, r.Report());
      REQUIRE(r.functors.size() == 6);
      CHECK(!r.passed());
      CHECK(r.num_failed() == 1);
      const cmc::FunctorDerivativeCheck& f = r.functors[5];
      CHECK(f.status == cmc::DerivativeCheckStatus::kFailed);
      CHECK(f.name.rfind("factor 1: inequality functor 2 of 2 (rows 1-2", 0) == 0);
      CHECK(f.row == wrong_row);
      CHECK(f.col == wrong_col);
      CHECK(f.offset == 3);
      CHECK(f.abs_error == Approx(1e-3).epsilon(1e-4));
      CHECK(r.worst() == &f);
      for (int k = 0; k < 5; ++k) CHECK(r.functors[k].passed());
      const std::string text = r.Report();
      CHECK(text.find("FAILED  factor 1: inequality functor 2 of 2") != std::string::npos);
      CHECK(text.find("worst entry (" + std::to_string(wrong_row) + ", " +
                      std::to_string(wrong_col) + ") [x[" + std::to_string(3 + wrong_col) +
                      "]]") != std::string::npos);
    }
  }
}

TEST_CASE("derivative check: a wrong cost gradient is caught; the cost is checked on its own") {
  const cmc::Product p{cmc::Cmc{cmc::Equalities{UnitSphere{}}}, cmc::Euclidean<3>{}};
  cmc::Vector<6> x;
  x << 0.6, 0.0, 0.8, 0.3, -0.2, 1.5;
  Height cost;
  cmc::DerivativeCheckReport r = cmc::CheckDerivatives(p, cost, x);
  CAPTURE(r.Report());
  REQUIRE(r.functors.size() == 2);  // the Euclidean block has no functor
  CHECK(r.passed());
  CHECK(r.functors[0].name.rfind("factor 0: equality functor 1 of 1", 0) == 0);
  CHECK(r.functors[1].kind == "cost");
  CHECK(r.functors[1].name.rfind("cost (type ", 0) == 0);

  cost.wrong = true;
  r = cmc::CheckDerivatives(p, cost, x);
  CAPTURE(r.Report());
  CHECK(!r.passed());
  CHECK(r.functors[0].passed());
  CHECK(r.functors[1].status == cmc::DerivativeCheckStatus::kFailed);
  CHECK(r.functors[1].row == 0);
  CHECK(r.functors[1].col == 1);
  CHECK(r.functors[1].library == 0.5);
  CHECK(r.functors[1].central == Approx(-0.5).epsilon(1e-9));
  CHECK(r.functors[1].rel_error == Approx(2.0).epsilon(1e-8));

  // The driver hook: a failed check is invalid input with the report as the message.
  cmc::Summary summary;
  CHECK(!cmc::internal::CheckDerivativesAtStart(p, cost, x, cmc::DerivativeCheckOptions{},
                                                &summary));
  CHECK(summary.termination == cmc::TerminationType::kInvalidInput);
  CHECK(summary.message.find("FAILED  cost (type ") != std::string::npos);
  cost.wrong = false;
  CHECK(cmc::internal::CheckDerivativesAtStart(p, cost, x, cmc::DerivativeCheckOptions{},
                                               &summary));
}

TEST_CASE("derivative check: the error matches the truncation error of central differences") {
  // D = (e^(x+h) - e^(x-h)) / 2h = e^x sinh(h) / h, so the relative error is sinh(h)/h - 1,
  // about h^2 / 6. At x = 10 the step is scaled, h = cbrt(eps) * 10, and truncation (6e-10)
  // dominates rounding (~eps / h = 4e-12) by two orders of magnitude.
  const double cbrt_eps = std::cbrt(std::numeric_limits<double>::epsilon());
  for (const double x0 : {10.0, 3.0}) {
    const cmc::DerivativeCheckReport r =
        cmc::CheckFunctorDerivatives(Edgy{}, cmc::Vector<1>(x0));
    CAPTURE(r.Report());
    REQUIRE(r.functors.size() == 1);
    const cmc::FunctorDerivativeCheck& f = r.functors[0];
    const double h = cbrt_eps * x0;
    CHECK(f.step == Approx(h).epsilon(1e-12));
    CHECK(f.library == Approx(std::exp(x0)).epsilon(1e-15));
    CHECK(f.rel_error == Approx(std::sinh(h) / h - 1.0).epsilon(0.03));
    CHECK(f.passed());
  }
  // Below |x| = 1 the step is not scaled down: h = cbrt(eps).
  const cmc::DerivativeCheckReport small = cmc::CheckFunctorDerivatives(Edgy{}, cmc::Vector<1>(0.25));
  CHECK(small.functors[0].step == Approx(cbrt_eps).epsilon(1e-12));
  // A tolerance below the truncation error fails the same, correct, derivative: the verdict is
  // a comparison with the tolerance, not a property of the functor.
  cmc::DerivativeCheckOptions tight;
  tight.relative_tolerance = 1e-11;
  CHECK(!cmc::CheckFunctorDerivatives(Edgy{}, cmc::Vector<1>(10.0), tight).passed());
}

TEST_CASE("derivative check: large offsets and tiny scales judge the same (no absolute floor)") {
  const cmc::Vector<3> x(0.48, 0.6, 0.64);
  for (const double c : {1e-9, 1.0, 1e9}) {
    for (const double offset : {0.0, 1e8}) {
      Curve good;
      good.c = c;
      good.offset = offset;
      const cmc::DerivativeCheckReport ok = cmc::CheckFunctorDerivatives(good, x);
      CAPTURE(c, offset, ok.Report());
      CHECK(ok.passed());
      Curve bad = good;
      bad.wrong_row = 0;
      bad.wrong_col = 1;
      // J(0, 1) = 0.23 c. Without the offset a 1e-4 relative mistake is caught at every scale.
      // With it, y0 = c (1e8 + ...) rounds to eps 1e8 c and D to eps 1e8 c / h = 4e-3 c: a
      // smaller mistake cannot be told from rounding (the allowance says so), a 100% one can.
      bad.error = (offset == 0.0 ? 1e-4 : 1.0) * 0.23 * c;
      const cmc::DerivativeCheckReport caught = cmc::CheckFunctorDerivatives(bad, x);
      CAPTURE(caught.Report());
      CHECK(!caught.passed());
      CHECK(caught.functors[0].row == 0);
      CHECK(caught.functors[0].col == 1);
      // The allowance scales with the functor (no absolute floor in the user's units).
      CHECK(caught.functors[0].allowance < (offset == 0.0 ? 1e-6 : 0.1) * c);
    }
  }
}

TEST_CASE("derivative check: functors that fail or give NaN near x give statuses") {
  Edgy f;
  SECTION("false on one side: one-sided difference, still checked") {
    f.hi = 1.0;
    const auto r = cmc::CheckFunctorDerivatives(f, cmc::Vector<1>(1.0));
    CAPTURE(r.Report());
    CHECK(r.passed());
    CHECK(r.functors[0].status == cmc::DerivativeCheckStatus::kPassed);
    CHECK(r.functors[0].one_sided_columns == 1);
    CHECK(r.functors[0].rel_error < 1e-6);
    CHECK(r.functors[0].message.find("one-sided at x[0] + h: functor returned false") !=
          std::string::npos);
  }
  SECTION("NaN on one side") {
    f.nan_below = 1.0;
    const auto r = cmc::CheckFunctorDerivatives(f, cmc::Vector<1>(1.0));
    CAPTURE(r.Report());
    CHECK(r.passed());
    CHECK(r.functors[0].one_sided_columns == 1);
    CHECK(r.functors[0].message.find("x[0] - h: functor produced NaN or Inf") !=
          std::string::npos);
  }
  SECTION("fails on both sides: the column is reported, not checked") {
    f.lo = 1.0;
    f.hi = 1.0;
    const auto r = cmc::CheckFunctorDerivatives(f, cmc::Vector<1>(1.0));
    CAPTURE(r.Report());
    CHECK(r.functors[0].status == cmc::DerivativeCheckStatus::kIncomplete);
    CHECK(r.functors[0].unchecked_columns == 1);
    CHECK(r.passed());  // nothing wrong was found; the report says what was not checked
    CHECK(r.Report().find("INCOMPLETE") != std::string::npos);
  }
  SECTION("fails at x itself") {
    f.hi = 0.0;
    const auto r = cmc::CheckFunctorDerivatives(f, cmc::Vector<1>(1.0));
    CHECK(r.functors[0].status == cmc::DerivativeCheckStatus::kNotEvaluated);
    CHECK(!r.passed());
    CHECK(r.Report().find("NOT EVALUATED") != std::string::npos);
    CHECK(r.Report().find("functor returned false") != std::string::npos);
  }
  SECTION("inside a Cmc: the message names the functor that failed") {
    // Cap fails above z = 0.8 and x sits at z = 0.8: every functor of that Cmc gets column 2
    // one-sided, because the Cmc is evaluated as a whole.
    const cmc::Cmc m{cmc::Equalities{UnitSphere{}}, cmc::Inequalities{Cap{}}};
    const auto r = cmc::CheckManifoldDerivatives(m, kPoint);
    CAPTURE(r.Report());
    REQUIRE(r.functors.size() == 2);
    CHECK(r.passed());
    for (const auto& c : r.functors) {
      CHECK(c.one_sided_columns == 1);
      CHECK(c.message.find("inequality functor 1 of 1 (rows 0-0, type ") != std::string::npos);
    }
  }
}
