// Tests of cmc/functor.hpp and cmc/autodiff.hpp: AD Jacobians against central differences (fixed
// and Dynamic), the extra AD functions, and every failure channel of a functor.
#include <cmath>
#include <limits>

#include <catch2/catch.hpp>

#include <cmc/cmc.hpp>

#include "test_problems.hpp"

namespace {

struct Trig {
  static constexpr int kInputSize = 2;
  static constexpr int kOutputSize = 3;
  template <class T>
  bool operator()(const cmc::Vector<2, T>& x, cmc::Vector<3, T>& y) const {
    using std::atan;
    using std::exp;
    using std::hypot;
    using std::pow;
    using std::sin;
    y[0] = sin(x[0]) * exp(x[1]);
    y[1] = atan(x[0] * x[1]) + hypot(x[0], x[1]);
    y[2] = pow(x[0] * x[0] + 1.0, x[1]);
    return true;
  }
};

template <class F>
double MaxJacobianError(const F& f, const cmc::Vector<F::kInputSize>& x) {
  constexpr int In = cmc::FunctorTraits<F>::kInputSize;
  constexpr int Out = cmc::FunctorTraits<F>::kOutputSize;
  cmc::Vector<Out> y, yp, ym;
  cmc::Matrix<Out, In> J;
  REQUIRE(cmc::EvaluateJacobian(f, x, &y, &J) == cmc::EvalStatus::kOk);
  double err = 0.0;
  for (int j = 0; j < x.size(); ++j) {
    cmc::Vector<In> xp = x, xm = x;
    xp[j] += 1e-6;
    xm[j] -= 1e-6;
    REQUIRE(cmc::Evaluate(f, xp, &yp) == cmc::EvalStatus::kOk);
    REQUIRE(cmc::Evaluate(f, xm, &ym) == cmc::EvalStatus::kOk);
    err = std::max(err, ((yp - ym) / 2e-6 - J.col(j)).cwiseAbs().maxCoeff());
  }
  return err;
}

}  // namespace

TEST_CASE("AD Jacobians equal central differences", "[functor]") {
  CHECK(MaxJacobianError(Trig{}, cmc::Vector<2>(0.3, -0.7)) < 1e-8);
  CHECK(MaxJacobianError(Trig{}, cmc::Vector<2>(-1.2, 0.4)) < 1e-8);
  cmc::Vector<12> x = cmc::Vector<12>::LinSpaced(12, -1.0, 1.5);
  CHECK(MaxJacobianError(cmc_test::Big12Equalities{}, x) < 1e-7);
  CHECK(MaxJacobianError(cmc_test::Big12Inequalities{}, x) < 1e-7);
}

TEST_CASE("Dynamic twin gives the same values and Jacobian as the fixed functor", "[functor]") {
  const auto fixed = cmc_test::Big12Inequalities{};
  const auto dyn = cmc::AsDynamic(fixed);
  cmc::Vector<12> x = cmc::Vector<12>::LinSpaced(12, -0.5, 2.0);
  cmc::Vector<4> y;
  cmc::Matrix<4, 12> J;
  REQUIRE(cmc::EvaluateJacobian(fixed, x, &y, &J) == cmc::EvalStatus::kOk);
  cmc::Vector<cmc::Dynamic> yd;
  cmc::Matrix<cmc::Dynamic, cmc::Dynamic> Jd;
  REQUIRE(cmc::EvaluateJacobian(dyn, cmc::Vector<cmc::Dynamic>(x), &yd, &Jd) ==
          cmc::EvalStatus::kOk);
  CHECK((yd - y).norm() == 0.0);
  CHECK((Jd - J).norm() == 0.0);
  // A wrong run-time input length is a status.
  CHECK(cmc::Evaluate(dyn, cmc::Vector<cmc::Dynamic>::Zero(5), &yd) ==
        cmc::EvalStatus::kWrongSize);
}

TEST_CASE("functor failures become statuses", "[functor]") {
  cmc::Vector<1> y;
  cmc::Matrix<1, 3> J;
  // NaN from sqrt of a negative number, in values and in the AD pass.
  CHECK(cmc::Evaluate(cmc_test::SqrtFirst{}, cmc::Vector<3>(-1, 0, 0), &y) ==
        cmc::EvalStatus::kNonFinite);
  CHECK(cmc::EvaluateJacobian(cmc_test::SqrtFirst{}, cmc::Vector<3>(-1, 0, 0), &y, &J) ==
        cmc::EvalStatus::kNonFinite);
  // Infinite derivative at 0 (sqrt'(0) = inf) with a finite value.
  CHECK(cmc::EvaluateJacobian(cmc_test::SqrtFirst{}, cmc::Vector<3>(0, 0, 0), &y, &J) ==
        cmc::EvalStatus::kNonFinite);
  CHECK(cmc::Evaluate(cmc_test::SqrtFirst{}, cmc::Vector<3>(0.25, 0, 0), &y) ==
        cmc::EvalStatus::kOk);
  CHECK(y[0] == 0.0);
  // false from the functor.
  CHECK(cmc::Evaluate(cmc_test::RefusesBelow{}, cmc::Vector<3>(0, 0, -1), &y) ==
        cmc::EvalStatus::kFunctorFailed);
  CHECK(cmc::EvaluateJacobian(cmc_test::RefusesBelow{}, cmc::Vector<3>(0, 0, -1), &y, &J) ==
        cmc::EvalStatus::kFunctorFailed);
}

namespace {
struct LeavesOutputUnwritten {
  static constexpr int kInputSize = 2;
  static constexpr int kOutputSize = 2;
  template <class T>
  bool operator()(const cmc::Vector<2, T>& x, cmc::Vector<2, T>& y) const {
    y[0] = x[0];  // y[1] forgotten
    return true;
  }
};
}  // namespace

TEST_CASE("an unwritten output is reported, not read as garbage", "[functor]") {
  cmc::Vector<2> y;
  cmc::Matrix<2, 2> J;
  CHECK(cmc::Evaluate(LeavesOutputUnwritten{}, cmc::Vector<2>(1, 2), &y) ==
        cmc::EvalStatus::kNonFinite);
  CHECK(cmc::EvaluateJacobian(LeavesOutputUnwritten{}, cmc::Vector<2>(1, 2), &y, &J) ==
        cmc::EvalStatus::kNonFinite);
}
