// Tests of the drivers on hard input: inequalities tangent to the equality manifold (LICQ
// fails), flat and badly scaled constraints, active-set changes that fool Barzilai-Borwein,
// Powers whose factors differ in size, statuses that must not claim more than was checked,
// and diagnostics that name the cause. Every problem is one run-time-size Cmc type (the
// functors below take their shape from data), so that this file instantiates each driver
// once or twice.
#include <cmath>
#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Dense>
#include <catch2/catch.hpp>

#include <cmc/cmc.hpp>

#include "test_problems.hpp"

namespace {

using Vec = cmc::Vector<cmc::Dynamic>;
template <class T>
using VecT = cmc::Vector<cmc::Dynamic, T>;

// The equalities: the unit circle in the first two coordinates (times `scale`), or none.
struct Eq {
  static constexpr int kInputSize = cmc::Dynamic, kOutputSize = cmc::Dynamic;
  enum Kind {
    kNone,
    kCircle,  // x_0^2 + x_1^2 = 1
    kSphere,  // x_0^2 + x_1^2 + x_2^2 = 1
    kEmpty,   // x_0^2 + 1 = 0: no solution
    kAffine,  // A x + c = 0 (the members A, c)
  } kind = kNone;
  int n = 2;
  double scale = 1.0;
  Eigen::MatrixXd A;
  Vec c;
  int input_size() const { return n; }
  int output_size() const {
    return kind == kNone ? 0 : kind == kAffine ? static_cast<int>(A.rows()) : 1;
  }
  template <class T>
  bool operator()(const VecT<T>& x, VecT<T>& h) const {
    if (kind == kCircle) h[0] = scale * (x[0] * x[0] + x[1] * x[1] - 1.0);
    if (kind == kSphere) h[0] = scale * (x[0] * x[0] + x[1] * x[1] + x[2] * x[2] - 1.0);
    if (kind == kEmpty) h[0] = scale * (x[0] * x[0] + 1.0);
    if (kind == kAffine) Affine(A, c, x, h);
    return true;
  }
  // out = A x + c, in the order a user would write it (x[0] * 0 gives an AD scalar its
  // derivative size).
  template <class T>
  static void Affine(const Eigen::MatrixXd& A, const Vec& c, const VecT<T>& x, VecT<T>& out) {
    for (int i = 0; i < A.rows(); ++i) {
      T v = x[0] * 0.0 + c[i];
      for (int j = 0; j < A.cols(); ++j) v += A(i, j) * x[j];
      out[i] = v;
    }
  }
};

// The inequalities (g >= 0), each times `scale`.
struct Ineq {
  static constexpr int kInputSize = cmc::Dynamic, kOutputSize = cmc::Dynamic;
  enum Kind {
    kBox,          // |x_0| <= 1, |x_1| <= 1: touches the unit circle at four points
    kYAtMostM1,    // y <= -1: meets the unit circle only at (0, -1)
    kFlatZ,        // 1e-6 z >= 0 in 3-D: a constraint with a tiny gradient
    kX1NonNeg,     // x_1 >= 0
    kX2NonNeg,     // x_2 >= 0
    kTriangle,     // x_0 >= 0, x_1 >= 0, x_0 + x_1 <= 1
    kUnwritten,    // writes no output: a user bug
    kAffine,       // A x + c >= 0 (the members A, c)
  } kind = kBox;
  int n = 2;
  double scale = 1.0;
  Eigen::MatrixXd A;
  Vec c;
  int input_size() const { return n; }
  int output_size() const {
    return kind == kBox        ? 4
           : kind == kTriangle ? 3
           : kind == kAffine   ? static_cast<int>(A.rows())
                               : 1;
  }
  template <class T>
  bool operator()(const VecT<T>& x, VecT<T>& g) const {
    switch (kind) {
      case kBox:
        g[0] = scale * (1.0 - x[0]);
        g[1] = scale * (1.0 + x[0]);
        g[2] = scale * (1.0 - x[1]);
        g[3] = scale * (1.0 + x[1]);
        break;
      case kYAtMostM1: g[0] = scale * (-1.0 - x[1]); break;
      case kFlatZ: g[0] = scale * 1e-6 * x[2]; break;
      case kX1NonNeg: g[0] = scale * x[1]; break;
      case kX2NonNeg: g[0] = scale * x[2]; break;
      case kTriangle:
        g[0] = scale * x[0];
        g[1] = scale * x[1];
        g[2] = scale * (1.0 - x[0] - x[1]);
        break;
      case kUnwritten: break;
      case kAffine: Eq::Affine(A, c, x, g); break;
    }
    return true;
  }
};

using Manifold = cmc::Cmc<cmc::Equalities<Eq>, cmc::Inequalities<Ineq>>;

Manifold Make(Eq::Kind e, Ineq::Kind i, int n = 2, double scale = 1.0) {
  Eq eq;
  eq.kind = e;
  eq.n = n;
  eq.scale = scale;
  Ineq in;
  in.kind = i;
  in.n = n;
  in.scale = scale;
  return Manifold{cmc::Equalities{eq}, cmc::Inequalities{in}};
}

// The polyhedron {A_h x + c_h = 0, A_g x + c_g >= 0}.
Manifold MakeAffine(const Eigen::MatrixXd& A_h, const Vec& c_h, const Eigen::MatrixXd& A_g,
                    const Vec& c_g) {
  Eq eq;
  eq.kind = Eq::kAffine;
  eq.n = static_cast<int>(A_h.cols());
  eq.A = A_h;
  eq.c = c_h;
  Ineq in;
  in.kind = Ineq::kAffine;
  in.n = eq.n;
  in.A = A_g;
  in.c = c_g;
  return Manifold{cmc::Equalities{eq}, cmc::Inequalities{in}};
}

// Residuals (f = 0.5 |r|^2), times `scale`.
struct Res {
  static constexpr int kInputSize = cmc::Dynamic, kOutputSize = cmc::Dynamic;
  enum Kind {
    kPull,        // x - target
    kRosenbrock,  // (1 - x, 10 (y - x^2)): Rosenbrock's function
  } kind = kPull;
  Vec target = Vec::Zero(2);
  double scale = 1.0;
  int input_size() const { return static_cast<int>(target.size()); }
  int output_size() const { return kind == kPull ? static_cast<int>(target.size()) : 2; }
  template <class T>
  bool operator()(const VecT<T>& x, VecT<T>& r) const {
    if (x.size() != target.size()) return false;
    if (kind == kPull) {
      for (int i = 0; i < x.size(); ++i) r[i] = scale * (x[i] - target[i]);
    } else {
      r[0] = scale * (1.0 - x[0]);
      r[1] = scale * 10.0 * (x[1] - x[0] * x[0]);
    }
    return true;
  }
};

// Scalar costs.
struct Scalar {
  static constexpr int kInputSize = cmc::Dynamic, kOutputSize = 1;
  enum Kind {
    kDown,   // z + 0.1 (x^2 + y^2) in 3-D
    kBowl,   // 0.5 (2 x^2 + (y + 100)^2)
    kLog,    // log(1 - x_0) + x_1^2: unbounded below as x_0 -> 1, undefined beyond
  } kind = kDown;
  int n = 3;
  int size_override = -1;  // > 0: report a wrong input size (a user bug)
  int input_size() const { return size_override > 0 ? size_override : n; }
  template <class T>
  bool operator()(const VecT<T>& x, cmc::Vector<1, T>& f) const {
    using std::log;
    switch (kind) {
      case kDown: f[0] = x[2] + 0.1 * (x[0] * x[0] + x[1] * x[1]); break;
      case kBowl: f[0] = 0.5 * (2.0 * x[0] * x[0] + (x[1] + 100.0) * (x[1] + 100.0)); break;
      case kLog:
        if (!(x[0] < 1.0)) return false;
        f[0] = log(1.0 - x[0]) + x[1] * x[1];
        break;
    }
    return true;
  }
};

Vec V(std::initializer_list<double> v) {
  Vec out(static_cast<int>(v.size()));
  int i = 0;
  for (double e : v) out[i++] = e;
  return out;
}

cmc::SumOfSquares<Res> Pull(const Vec& target, double scale = 1.0) {
  Res r;
  r.kind = Res::kPull;
  r.target = target;
  r.scale = scale;
  return cmc::SumOfSquares<Res>{r};
}

// Runs one driver and checks, with the harness's own evaluation, that every iterate and the
// returned point (when usable) are feasible to the driver's tolerance, and that a claim of
// convergence comes with a gradient norm below the tolerance.
template <class Driver, class Cost>
cmc::Summary Run(const Driver& driver, const Manifold& m, const Cost& cost, Vec* x) {
  double worst = 0.0;
  const cmc::Summary s =
      driver.Solve(m, cost, x, [&](const cmc::IterationSummary&, const Vec& xi) {
        worst = std::max(worst, m.MaxViolation(xi));
      });
  INFO(s.FullReport());
  CHECK(worst <= driver.options.tolerances.feasibility);
  if (s.IsSolutionUsable()) CHECK(m.MaxViolation(*x) <= driver.options.tolerances.feasibility);
  if (s.converged()) CHECK(s.gradient_norm <= driver.options.gradient_tolerance);
  return s;
}

struct Drivers {
  cmc::GradientDescent<> gd;
  cmc::LevenbergMarquardt<> lm;
  cmc::TrustRegionNewton<> trn;
};

}  // namespace

TEST_CASE("an inequality tangent to the equality manifold does not stop the solve",
          "[hard][degenerate]") {
  // The unit circle with the redundant box |x_i| <= 1, pulled toward (2, 0) from
  // (-0.3, -0.954): the path passes (0, -1), where y >= -1 touches the circle (LICQ fails).
  // The minimizer is (1, 0) with f = 0.5 (where x <= 1 touches it too).
  const Manifold m = Make(Eq::kCircle, Ineq::kBox);
  const auto cost = Pull(V({2.0, 0.0}));
  Drivers d;
  const Vec start = V({-0.3, -0.954});
  std::vector<cmc::Summary> runs;
  Vec x = start;
  runs.push_back(Run(d.gd, m, cost, &x));
  CHECK((x - V({1.0, 0.0})).norm() < 1e-6);
  x = start;
  runs.push_back(Run(d.lm, m, cost, &x));
  CHECK((x - V({1.0, 0.0})).norm() < 1e-6);
  x = start;
  runs.push_back(Run(d.trn, m, cost, &x));
  CHECK((x - V({1.0, 0.0})).norm() < 1e-6);
  for (const cmc::Summary& s : runs) {
    INFO(s.BriefReport());
    CHECK(s.IsSolutionUsable());
    CHECK(std::abs(s.final_cost - 0.5) < 1e-10);
  }
}

TEST_CASE("Rosenbrock on the unit circle with x in [-1, 1] passes the tangency at (1, 0)",
          "[hard][degenerate]") {
  // The minimizer of Rosenbrock's function on the unit disk is on its boundary, at
  // (0.7864, 0.6177) with f = 0.04567 (a published value: MATLAB's fmincon documentation,
  // "Nonlinear Inequality Constraints" example). From 20 degrees below the x axis the descent
  // along the circle climbs through (1, 0), where x <= 1 touches the circle. Here
  // f = 0.5 |r|^2 is half of Rosenbrock's function.
  const Manifold m = Make(Eq::kCircle, Ineq::kBox);
  Res r;
  r.kind = Res::kRosenbrock;
  const cmc::SumOfSquares<Res> cost{r};
  Drivers d;
  for (int driver = 0; driver < 3; ++driver) {
    Vec x = V({std::cos(-0.349), std::sin(-0.349)});
    const cmc::Summary s = driver == 0   ? Run(d.gd, m, cost, &x)
                           : driver == 1 ? Run(d.lm, m, cost, &x)
                                         : Run(d.trn, m, cost, &x);
    INFO(s.BriefReport());
    CHECK(s.IsSolutionUsable());
    CHECK((x - V({0.7864, 0.6177})).norm() < 2e-4);
    CHECK(std::abs(2.0 * s.final_cost - 0.04567) < 1e-4);
    // Stationary on the circle: the gradient is normal to it (its tangential part vanishes).
    const double gx = -2.0 * (1.0 - x[0]) - 400.0 * x[0] * (x[1] - x[0] * x[0]);
    const double gy = 200.0 * (x[1] - x[0] * x[0]);
    CHECK(std::abs(-x[1] * gx + x[0] * gy) < 1e-5);
  }
}

TEST_CASE("a set that is one point where a constraint touches M ends with its own status",
          "[hard][degenerate]") {
  // The unit circle with y <= -1 is the single point (0, -1), where the two gradients are
  // parallel; within the feasibility tolerance 1e-10 it is the arc |x| <= 1.4e-5. The drivers
  // must stop on that arc, feasible, with either the degenerate status or a stationarity test
  // that really passed on the arc's end (Run checks the gradient norm of a convergence).
  const Manifold m = Make(Eq::kCircle, Ineq::kYAtMostM1);
  const auto cost = Pull(V({2.0, 0.0}));
  Drivers d;
  for (int driver = 0; driver < 3; ++driver) {
    Vec x = V({0.6, -0.8});
    const cmc::Summary s = driver == 0   ? Run(d.gd, m, cost, &x)
                           : driver == 1 ? Run(d.lm, m, cost, &x)
                                         : Run(d.trn, m, cost, &x);
    INFO(s.FullReport());
    CHECK(s.IsSolutionUsable());
    CHECK((s.termination == cmc::TerminationType::kDegenerate || s.converged()));
    CHECK((x - V({0.0, -1.0})).norm() < 1.5e-5);
  }
}

TEST_CASE("the active test is a distance: a flat constraint far from its boundary is inactive",
          "[hard][scaling]") {
  // g = 1e-6 z >= 0: at z = 0.005 the boundary is 0.005 away, not active. The minimizer of
  // z + 0.1 (x^2 + y^2) is the origin.
  const Manifold m = Make(Eq::kNone, Ineq::kFlatZ, 3);
  Scalar f;
  f.kind = Scalar::kDown;
  Drivers d;
  for (int driver = 0; driver < 2; ++driver) {
    Vec x = V({0.3, 0.2, 0.005});
    const cmc::Summary s = driver == 0 ? Run(d.gd, m, f, &x) : Run(d.trn, m, f, &x);
    INFO(s.FullReport());
    CHECK(s.iterations > 0);
    CHECK(s.converged());
    CHECK(x.norm() < 1e-6);
  }
}

TEST_CASE("constraints and costs scaled by 1e-6 ... 1e6 give the same minimizer",
          "[hard][scaling]") {
  Drivers d;
  for (double scale : {1e-6, 1e-3, 1.0, 1e3, 1e6}) {
    INFO("scale " << scale);
    const Manifold m = Make(Eq::kCircle, Ineq::kBox, 2, scale);
    // Pulled toward (-1, 2): the minimizer on the circle is (-1, 2) / sqrt(5), a corner-free
    // point; the cost is scaled too.
    const auto cost = Pull(V({-1.0, 2.0}), scale);
    const Vec expected = V({-1.0, 2.0}) / std::sqrt(5.0);
    for (int driver = 0; driver < 3; ++driver) {
      // The feasibility tolerance is in the functor's units: scale it with the constraint.
      cmc::Tolerances tol;
      tol.feasibility = 1e-10 * scale;
      d.gd.options.tolerances = d.lm.options.tolerances = d.trn.options.tolerances = tol;
      // The cost is 0.5 |scale r|^2: its gradient scales with scale^2 (the constraints' scale
      // does not reach the projected gradient).
      d.gd.options.gradient_tolerance = 1e-9 * scale * scale;
      d.lm.options.gradient_tolerance = d.trn.options.gradient_tolerance = 1e-10 * scale * scale;
      Vec x = V({0.6, -0.8});
      const cmc::Summary s = driver == 0   ? Run(d.gd, m, cost, &x)
                             : driver == 1 ? Run(d.lm, m, cost, &x)
                                           : Run(d.trn, m, cost, &x);
      INFO(s.FullReport());
      CHECK(s.IsSolutionUsable());
      CHECK((x - expected).norm() < 1e-6);
    }
  }
}

TEST_CASE("gradient descent after an active-set change does not stop on a tiny step",
          "[hard][gd]") {
  // g = y >= 0, f = 0.5 (2 x^2 + (y + 100)^2) from (3e-4, 1e-6): the first step lands on
  // y = 0, and a Barzilai-Borwein step across that change is ~1e-8. The minimizer is (0, 0).
  const Manifold m = Make(Eq::kNone, Ineq::kX1NonNeg);
  Scalar f;
  f.kind = Scalar::kBowl;
  f.n = 2;
  cmc::GradientDescent<> gd;
  Vec x = V({3e-4, 1e-6});
  const cmc::Summary s = Run(gd, m, f, &x);
  INFO(s.FullReport());
  CHECK(s.converged());
  CHECK(x.norm() < 1e-8);
}

TEST_CASE("a stall is not convergence", "[hard][status]") {
  // f = log(1 - x0) + x1^2 decreases without bound as x0 -> 1, where it cannot be evaluated:
  // any stop is a stall, never convergence.
  const Manifold m = Make(Eq::kNone, Ineq::kX1NonNeg);
  Scalar f;
  f.kind = Scalar::kLog;
  f.n = 2;
  Drivers d;
  for (int driver = 0; driver < 2; ++driver) {
    Vec x = V({0.0, 0.5});
    const cmc::Summary s = driver == 0 ? Run(d.gd, m, f, &x) : Run(d.trn, m, f, &x);
    INFO(s.FullReport());
    CHECK_FALSE(s.converged());
    CHECK(s.IsSolutionUsable());
    CHECK(x[0] < 1.0);
  }
}

TEST_CASE("the driver's feasibility tolerance is the retraction's", "[hard][status]") {
  const Manifold m = Make(Eq::kCircle, Ineq::kBox);
  const auto cost = Pull(V({-1.0, 2.0}));
  Drivers d;
  for (double feasibility : {1e-14, 1e-6}) {
    cmc::Tolerances tol;
    tol.feasibility = feasibility;
    tol.active = std::max(tol.active, feasibility);
    d.gd.options.tolerances = d.lm.options.tolerances = d.trn.options.tolerances = tol;
    // The policy's own tolerances are looser: the driver's must win.
    cmc::NewtonProjection::Options loose;
    loose.tolerances.feasibility = 1e-3;
    loose.tolerances.active = 1e-3;
    d.gd.retraction = d.lm.retraction = d.trn.retraction = cmc::NewtonProjection(loose);
    for (int driver = 0; driver < 3; ++driver) {
      Vec x = V({1.3, 0.4});  // infeasible: projected first
      const cmc::Summary s = driver == 0   ? Run(d.gd, m, cost, &x)
                             : driver == 1 ? Run(d.lm, m, cost, &x)
                                           : Run(d.trn, m, cost, &x);
      INFO(s.FullReport());
      REQUIRE(s.IsSolutionUsable());
      CHECK(std::abs(x.squaredNorm() - 1.0) <= feasibility);
      CHECK(s.max_violation <= feasibility);
    }
  }
}

TEST_CASE("Levenberg-Marquardt sees the constraints' curvature", "[hard][lm]") {
  // The projection of (0, -2, -1) onto the unit half-sphere {|x| = 1, z >= 0} from
  // (1, 1, 1) / sqrt(3) (docs/drivers.md): the residual is not zero at the minimizer
  // (0, -1, 0), so a Gauss-Newton model without the sphere's curvature converges linearly.
  const auto half_sphere = cmc_test::MakeHalfSphere();
  const cmc_test::PullResidual<3> to_target{cmc::Vector<3>(0.0, -2.0, -1.0)};
  cmc::LevenbergMarquardt<> lm;
  cmc::Vector<3> x = cmc::Vector<3>(1.0, 1.0, 1.0).normalized();
  const cmc::Summary s = lm.Solve(half_sphere, cmc::SumOfSquares{to_target}, &x);
  INFO(s.FullReport());
  CHECK(s.converged());
  CHECK(s.iterations <= 10);
  CHECK((x - cmc::Vector<3>(0.0, -1.0, 0.0)).norm() < 1e-8);
}

TEST_CASE("a Power whose factors differ in run-time size", "[hard][power]") {
  // Three circles-with-box in R^2 would all be the same size; give the factors 2, 3 and 4
  // variables (the circle lives in the first two, the rest are free).
  std::vector<Manifold> factors = {Make(Eq::kCircle, Ineq::kBox, 2),
                                   Make(Eq::kCircle, Ineq::kBox, 3),
                                   Make(Eq::kCircle, Ineq::kBox, 4)};
  const cmc::Power<Manifold, cmc::Dynamic> power{factors};
  CHECK(power.ambient_size() == 9);
  CHECK(power.tangent_size() == 6);
  CHECK(power.num_inequalities() == 12);
  // The cost pulls each factor's point toward (-1, 2, 5, ...): the circle part ends at
  // (-1, 2) / sqrt(5), the free coordinates at their targets.
  Vec target(9);
  target << -1, 2, -1, 2, 5, -1, 2, 5, 6;
  Res r;
  r.target = target;
  const cmc::SumOfSquares<Res> cost{r};
  cmc::LevenbergMarquardt<> lm;
  Vec x(9);
  x << 0.6, -0.8, 0.6, -0.8, 0, 0.6, -0.8, 0, 0;
  const cmc::Summary s = lm.Solve(power, cost, &x);
  INFO(s.FullReport());
  CHECK(s.converged());
  const double c = 1.0 / std::sqrt(5.0);
  Vec expected(9);
  expected << -c, 2 * c, -c, 2 * c, 5, -c, 2 * c, 5, 6;
  CHECK((x - expected).norm() < 1e-8);
  // A point of the size that count x (first factor's size) would give is rejected.
  Vec wrong = Vec::Zero(6);
  const cmc::Summary bad = lm.Solve(power, cost, &wrong);
  CHECK(bad.termination == cmc::TerminationType::kInvalidInput);
  CHECK(bad.message.find("ambient size is 9") != std::string::npos);
}

TEST_CASE("diagnostics name the cause", "[hard][diagnostics]") {
  cmc::GradientDescent<> gd;
  cmc::LevenbergMarquardt<> lm;
  // An inequality that writes no output: named by kind, index and type.
  {
    const Manifold m = Make(Eq::kCircle, Ineq::kUnwritten);
    Vec x = V({1.0, 0.0});
    const cmc::Summary s = lm.Solve(m, Pull(V({2.0, 0.0})), &x);
    INFO(s.message);
    CHECK(s.termination == cmc::TerminationType::kEvaluationFailed);
    CHECK(s.message.find("inequality functor 1 of 1") != std::string::npos);
    CHECK(s.message.find("Ineq") != std::string::npos);
    CHECK(s.message.find("unwritten") != std::string::npos);
    CHECK_FALSE(s.IsSolutionUsable());
    // A failed solve reports no values it never computed.
    CHECK(s.BriefReport().find("cost") == std::string::npos);
  }
  const Manifold m = Make(Eq::kCircle, Ineq::kBox);
  // A NaN start is bad input, not a failed evaluation.
  {
    Vec x = V({std::nan(""), 0.0});
    const cmc::Summary s = lm.Solve(m, Pull(V({2.0, 0.0})), &x);
    CHECK(s.termination == cmc::TerminationType::kInvalidInput);
    CHECK(s.message.find("x0[0]") != std::string::npos);
  }
  // A cost whose run-time size disagrees with the point: bad input, and no usable solution.
  {
    Scalar f;
    f.kind = Scalar::kBowl;
    f.n = 2;
    f.size_override = 3;
    Vec x = V({1.0, 0.0});
    const cmc::Summary s = gd.Solve(m, f, &x);
    CHECK(s.termination == cmc::TerminationType::kInvalidInput);
    CHECK_FALSE(s.IsSolutionUsable());
  }
  // A retraction that may not iterate is invalid options, not "damping exceeded".
  {
    cmc::NewtonProjection::Options o;
    o.max_iterations = 0;
    cmc::LevenbergMarquardt<> capped;
    capped.retraction = cmc::NewtonProjection(o);
    Vec x = V({1.0, 0.0});
    const cmc::Summary s = capped.Solve(m, Pull(V({-1.0, 2.0})), &x);
    CHECK(s.termination == cmc::TerminationType::kInvalidInput);
    CHECK(s.message.find("retraction") != std::string::npos);
  }
  // MAX_ITERATIONS counts rejected steps too, and the summary says how many there were.
  {
    Res r;
    r.kind = Res::kRosenbrock;
    cmc::LevenbergMarquardt<> few;
    few.options.max_iterations = 3;
    Vec x = V({-0.1, std::sqrt(1.0 - 0.01)});
    const cmc::Summary s = few.Solve(m, cmc::SumOfSquares<Res>{r}, &x);
    INFO(s.FullReport());
    CHECK(s.termination == cmc::TerminationType::kMaxIterations);
    CHECK(s.iterations + s.rejected_steps == 3);
  }
}

TEST_CASE("the feasible start survives symmetric and far starts; an empty set says so",
          "[hard][start]") {
  const cmc::NewtonProjection newton;
  SECTION("the half-sphere from (0, 0, -2), where every point of the equator is nearest") {
    // J_h at x0 points straight down, so the Newton step stays on the z axis, where the set
    // is not: the projection must leave the symmetry axis by itself.
    const Manifold m = Make(Eq::kSphere, Ineq::kX2NonNeg, 3);
    Vec y;
    const cmc::RetractionResult r = m.Project(newton, V({0.0, 0.0, -2.0}), &y);
    INFO(cmc::ToString(r.status) << " y " << y.transpose());
    REQUIRE(r.ok());
    CHECK(m.MaxViolation(y) <= 1e-10);
    CHECK(std::abs(y[2]) <= 1e-8);  // on the equator: the nearest points
    CHECK((y - V({0.0, 0.0, -2.0})).norm() <= std::sqrt(5.0) + 1e-8);
    // The drivers start from it (docs/drivers.md's example).
    Scalar f;
    f.kind = Scalar::kDown;
    cmc::GradientDescent<> gd;
    Vec x = V({0.0, 0.0, -2.0});
    const cmc::Summary s = Run(gd, m, f, &x);
    INFO(s.FullReport());
    CHECK(s.IsSolutionUsable());
    CHECK(s.start_projected);
  }
  SECTION("an empty set is told apart from a stall") {
    const Manifold m = Make(Eq::kEmpty, Ineq::kX1NonNeg, 2);
    for (const Vec& x0 : {V({0.0, 1.0}), V({3.0, -2.0}), V({1e6, 1.0})}) {
      Vec y = V({7.0, 7.0});
      const cmc::RetractionResult r = m.Project(newton, x0, &y);
      INFO(x0.transpose() << ": " << cmc::ToString(r.status));
      CHECK(r.status == cmc::RetractionStatus::kInfeasible);
      CHECK(y == V({7.0, 7.0}));  // untouched on failure
    }
    Scalar f;
    f.kind = Scalar::kBowl;
    f.n = 2;
    Vec x = V({0.5, 0.5});
    const cmc::Summary s = cmc::GradientDescent<>{}.Solve(m, f, &x);
    CHECK(s.termination == cmc::TerminationType::kInfeasibleStart);
    CHECK(s.message.find("empty set") != std::string::npos);
    CHECK_FALSE(s.IsSolutionUsable());
  }
  SECTION("a triangle from up to 1e12 away: the projection is the nearest vertex or edge") {
    const Manifold m = Make(Eq::kNone, Ineq::kTriangle, 2);
    for (double t : {1e2, 1e4, 1e8, 1e12}) {
      // (t, t) -> (0.5, 0.5) on the long edge; (-t, -t) -> (0, 0); (1 + t, -2t) -> (1, 0),
      // in the normal cone of that vertex.
      const Vec starts[3] = {V({t, t}), V({-t, -t}), V({1.0 + t, -2.0 * t})};
      const Vec nearest[3] = {V({0.5, 0.5}), V({0.0, 0.0}), V({1.0, 0.0})};
      for (int k = 0; k < 3; ++k) {
        Vec y;
        const cmc::RetractionResult r = m.Project(newton, starts[k], &y);
        INFO("t " << t << " start " << k << ": " << cmc::ToString(r.status) << " y "
                  << y.transpose());
        REQUIRE(r.ok());
        CHECK(m.MaxViolation(y) <= 1e-10);
        CHECK((y - nearest[k]).norm() <= 1e-6);
      }
    }
  }
}

// The test's own evaluation of a polyhedron's violation, in long double and independent of the
// functors: max(|A_h y + c_h|, max(-(A_g y + c_g), 0)).
double AffineViolation(const Eigen::MatrixXd& A_h, const Vec& c_h, const Eigen::MatrixXd& A_g,
                       const Vec& c_g, const Vec& y) {
  const auto row = [&](const Eigen::MatrixXd& A, const Vec& c, int i) {
    long double v = c[i];
    for (int j = 0; j < A.cols(); ++j) v += static_cast<long double>(A(i, j)) * y[j];
    return static_cast<double>(v);
  };
  double worst = 0.0;
  for (int i = 0; i < A_h.rows(); ++i) worst = std::max(worst, std::abs(row(A_h, c_h, i)));
  for (int i = 0; i < A_g.rows(); ++i) worst = std::max(worst, -row(A_g, c_g, i));
  return worst;
}

TEST_CASE("far starts onto polyhedra with equalities project to the nearest point",
          "[hard][start][far]") {
  const cmc::NewtonProjection newton;
  SECTION("a half-plane of a plane, written with a row at a small angle to the plane") {
    // {x_2 = 0, a (1 - x_0) - x_2 >= 0}: on the plane the row is x_0 <= 1, and its gradient is
    // a away from the plane's normal, below Tolerances::degenerate. The projection of z is
    // (min(z_0, 1), z_1, 0). (The step QP once left the row out as tangent to the plane, ran
    // past it, came back the next step, and did so to the iteration cap.)
    for (double a : {3e-6, 1e-8, 1e-10}) {
      Eigen::MatrixXd A_h = Eigen::MatrixXd::Zero(1, 3), A_g = Eigen::MatrixXd::Zero(1, 3);
      A_h(0, 2) = 1.0;
      A_g(0, 0) = -a;
      A_g(0, 2) = -1.0;
      const Vec c_h = V({0.0}), c_g = V({a});
      const Manifold m = MakeAffine(A_h, c_h, A_g, c_g);
      for (double t : {1e1, 1e4, 1e8, 1e12}) {
        for (const Vec& z : {V({t, 0.0, 0.0}), V({t, 0.5 * t, 0.0}), V({t, -t, 0.3 * t})}) {
          Vec y;
          const cmc::RetractionResult r = m.Project(newton, z, &y);
          INFO("a " << a << " z " << z.transpose() << ": " << cmc::ToString(r.status) << " y "
                    << y.transpose());
          REQUIRE(r.ok());
          CHECK(AffineViolation(A_h, c_h, A_g, c_g, y) <= 1e-10);
          CHECK((y - V({1.0, z[1], 0.0})).norm() <= 1e-12 * (1.0 + z.norm()));
        }
      }
    }
  }
  SECTION("bounded polytopes with equalities and rows at a small angle to them") {
    // In n = 3..7: random equalities through an interior point x_f, the box |x_i| <= B, random
    // half-spaces containing x_f, and a row at angle 1e-6 .. 1e-9 to an equality whose boundary
    // cuts the box. The nearest point comes from the QP in the null space of the equalities
    // (cmc::SolveConvexQp); both carry the round-off of z - y, eps |z| times the conditioning.
    std::uint64_t state = 0x9e3779b97f4a7c15ULL;
    const auto uniform = [&]() {  // splitmix64: the same numbers on every platform
      std::uint64_t x = (state += 0x9e3779b97f4a7c15ULL);
      x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ULL;
      x = (x ^ (x >> 27)) * 0x94d049bb133111ebULL;
      return static_cast<double>((x ^ (x >> 31)) >> 11) * 0x1.0p-53;  // [0, 1)
    };
    const auto symmetric = [&]() { return 2.0 * uniform() - 1.0; };
    for (int instance = 0; instance < 24; ++instance) {
      const int n = 3 + instance % 5;
      const int ne = 1 + instance % (n - 2);
      const double B = std::pow(10.0, 3.0 * uniform());
      Vec x_f(n);
      for (int j = 0; j < n; ++j) x_f[j] = 0.5 * B * symmetric();
      Eigen::MatrixXd A_h(ne, n);
      for (int i = 0; i < ne; ++i)
        for (int j = 0; j < n; ++j) A_h(i, j) = symmetric();
      const Vec c_h = -A_h * x_f;
      const int nr = 1 + instance % 3;
      Eigen::MatrixXd A_g = Eigen::MatrixXd::Zero(2 * n + nr + 1, n);
      Vec c_g(A_g.rows());
      for (int j = 0; j < n; ++j) {
        A_g(2 * j, j) = -1.0;
        A_g(2 * j + 1, j) = 1.0;
        c_g[2 * j] = c_g[2 * j + 1] = B;
      }
      for (int i = 2 * n; i < 2 * n + nr; ++i) {
        for (int j = 0; j < n; ++j) A_g(i, j) = symmetric();
        c_g[i] = -A_g.row(i).dot(x_f) + 0.1 * B * uniform();
      }
      // The row at a small angle: grad h_0 + angle u, u a unit vector; on {h = 0} it is
      // angle (u.x + s) >= 0 with its boundary 0.1 B .. 0.5 B from x_f.
      const double angle = std::pow(10.0, -6.0 - 3.0 * uniform());
      Vec u(n);
      for (int j = 0; j < n; ++j) u[j] = symmetric();
      u /= u.norm();
      const int last = 2 * n + nr;
      A_g.row(last) = A_h.row(0) + angle * u.transpose();
      c_g[last] = -A_g.row(last).dot(x_f) + angle * B * (0.1 + 0.4 * uniform());
      const Manifold m = MakeAffine(A_h, c_h, A_g, c_g);
      REQUIRE(AffineViolation(A_h, c_h, A_g, c_g, x_f) <= 1e-10);
      // y = x_f + N w with N an orthonormal basis of the null space of A_h.
      const Eigen::HouseholderQR<Eigen::MatrixXd> qr(A_h.transpose());
      const Eigen::MatrixXd Q = qr.householderQ() * Eigen::MatrixXd::Identity(n, n);
      const Eigen::MatrixXd N = Q.rightCols(n - ne);
      const Eigen::MatrixXd G = A_g * N;
      const Vec b = -(A_g * x_f + c_g);
      for (double t : {1e4, 1e6, 1e8, 1e10, 1e12}) {
        Vec dir(n);
        for (int j = 0; j < n; ++j) dir[j] = symmetric();
        const Vec z = x_f + (t / dir.norm()) * dir;
        Vec w;
        cmc::FlagList<cmc::Dynamic> working(G.rows());
        working.setConstant(false);
        const cmc::QpInfo qp = cmc::SolveConvexQp(Eigen::MatrixXd::Identity(n - ne, n - ne),
                                                  Vec(-N.transpose() * (z - x_f)), G, b, &w,
                                                  &working);
        REQUIRE(qp.status == cmc::QpStatus::kSolved);
        const Vec nearest = x_f + N * w;
        Vec y;
        const cmc::RetractionResult r = m.Project(newton, z, &y);
        INFO("instance " << instance << " (n " << n << ", " << ne << " equalities, angle "
                         << angle << ") t " << t << ": " << cmc::ToString(r.status) << " after "
                         << r.iterations << " iterations");
        REQUIRE(r.ok());
        CHECK(AffineViolation(A_h, c_h, A_g, c_g, y) <= 1e-10);
        CHECK((y - nearest).norm() <= 1e-10 * (1.0 + z.norm()));
      }
    }
  }
}
