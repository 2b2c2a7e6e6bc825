// Tests of the NLopt SLSQP retraction policy (cmc/slsqp_projection.hpp): the reference notes'
// cases, far starts, and every bad-input status (empty set, NaN functor, a functor failing inside NLopt's callbacks, more
// equalities than variables, NLopt's evaluation cap). Built only when NLopt is found.
#include <cmath>
#include <limits>
#include <random>
#include <vector>

#include <catch2/catch.hpp>

#include <cmc/cmc.hpp>
#include <cmc/slsqp_projection.hpp>

#include "invariants.hpp"
#include "test_problems.hpp"

using cmc::Vector;

namespace {

using cmc_test::FeasiblePoints;
// h(x) = |x|^2 - 1, refusing to evaluate where x_0 > 0.5: fine at the start of a retraction
// from the pole, failing on the way to a target on the x_0 side.
struct RefusesRight {
  static constexpr int kInputSize = 3, kOutputSize = 1;
  template <class T>
  bool operator()(const Vector<3, T>& x, Vector<1, T>& h) const {
    h[0] = x.squaredNorm() - 1.0;
    return !(x[0] > 0.5);
  }
};

}  // namespace

TEST_CASE("slsqp reference: half-sphere of radius 3 retraction", "[slsqp][reference]") {
  const auto m = cmc_test::MakeHalfSphere(3.0);
  decltype(m)::Frame frame;
  REQUIRE(m.Linearize(Vector<3>(3, 0, 0), cmc::Tolerances{}, &frame) == cmc::FrameStatus::kOk);
  Vector<3> y;
  const cmc::RetractionResult r = m.Retract(cmc::SlsqpProjection{}, frame, Vector<3>(0, 3, 0), &y);
  REQUIRE(r.ok());
  CHECK((y - Vector<3>(3 / std::sqrt(2.0), 3 / std::sqrt(2.0), 0)).norm() < 1e-10);
  CHECK(std::abs(y[2]) <= 1e-10);
  CHECK(r.violation <= cmc::Tolerances{}.feasibility);
  // Same answer when SLSQP starts at the frame's point instead of at x + v.
  cmc::SlsqpProjection from_x;
  from_x.mutable_options().start_at_frame_point = true;
  REQUIRE(m.Retract(from_x, frame, Vector<3>(0, 3, 0), &y).ok());
  CHECK((y - Vector<3>(3 / std::sqrt(2.0), 3 / std::sqrt(2.0), 0)).norm() < 1e-10);
}

TEST_CASE("slsqp reference: dome at (1, 0, 0)", "[slsqp][reference]") {
  const auto m = cmc_test::MakeDome();
  decltype(m)::Frame frame;
  REQUIRE(m.Linearize(Vector<3>(1, 0, 0), cmc::Tolerances{}, &frame) == cmc::FrameStatus::kOk);
  CHECK(frame.active.size() == 2);
  Vector<3> y;
  REQUIRE(m.Retract(cmc::SlsqpProjection{}, frame, Vector<3>(0, 1, 0), &y).ok());
  CHECK((y - Vector<3>(1 / std::sqrt(2.0), 1 / std::sqrt(2.0), 0)).norm() < 1e-10);
}

TEST_CASE("slsqp: a feasible target is returned exactly, R_x(0) = x", "[slsqp]") {
  const auto dome = cmc_test::MakeDome();
  decltype(dome)::Frame frame;
  REQUIRE(dome.Linearize(Vector<3>(0.2, 0.1, 0.3), cmc::Tolerances{}, &frame) ==
          cmc::FrameStatus::kOk);
  Vector<3> y;
  const Vector<3> v(0.1, -0.1, 0.1);
  const cmc::RetractionResult r = dome.Retract(cmc::SlsqpProjection{}, frame, v, &y);
  REQUIRE(r.ok());
  CHECK(y == Vector<3>(frame.x + v));
  CHECK(r.iterations == 0);  // NLopt was not needed
}

TEST_CASE("slsqp: projection onto an empty set fails and leaves y untouched",
          "[slsqp][bad-input]") {
  const cmc::Cmc empty{cmc::Equalities{cmc_test::Sphere<3>{}},
                       cmc::Inequalities{cmc_test::AboveTwo{}}};
  Vector<3> y = Vector<3>::Constant(5.0);
  const cmc::RetractionResult r =
      empty.Project(cmc::SlsqpProjection{}, Vector<3>(0.3, 0.2, 0.9), &y);
  INFO("status " << cmc::ToString(r.status) << ", violation " << r.violation << ", "
                 << r.iterations << " evaluations");
  CHECK_FALSE(r.ok());
  CHECK(y == Vector<3>::Constant(5.0));
  CHECK(r.violation > 0.5);
  // The caps: NLopt's evaluations over all runs, plus each run's Gauss-Newton polishing steps.
  const cmc::SlsqpProjection::Options o;
  CHECK(r.iterations <= o.max_evaluations + (o.max_restarts + 1) * (o.polish_steps + 1));
}

TEST_CASE("slsqp: the half-sphere from the symmetric start (0, 0, -2)", "[slsqp][start]") {
  // Every point of the equator is nearest; the violation is stationary on the z axis at
  // (0, 0, -1/sqrt(2)), where only a step off the axis leads on.
  const auto half_sphere = cmc_test::MakeHalfSphere();
  const Vector<3> z(0.0, 0.0, -2.0);
  Vector<3> y;
  const cmc::RetractionResult r = half_sphere.Project(cmc::SlsqpProjection{}, z, &y);
  INFO("status " << cmc::ToString(r.status) << ", y " << y.transpose());
  REQUIRE(r.ok());
  CHECK(half_sphere.MaxViolation(y) <= 1e-10);
  CHECK(std::abs(y[2]) <= 1e-8);
  CHECK((y - z).norm() <= std::sqrt(5.0) + 1e-8);
}

TEST_CASE("slsqp: NaN and false functors are kEvaluationFailed", "[slsqp][bad-input]") {
  // sqrt(x_0) at x_0 < 0: NaN at the start.
  const cmc::Cmc nan{cmc::Equalities{cmc_test::SqrtFirst{}}};
  Vector<3> y = Vector<3>::Constant(5.0);
  CHECK(nan.Project(cmc::SlsqpProjection{}, Vector<3>(-1, 0, 0), &y).status ==
        cmc::RetractionStatus::kEvaluationFailed);
  CHECK(y == Vector<3>::Constant(5.0));
  const cmc::Cmc refuses{cmc::Equalities{cmc_test::RefusesBelow{}}};
  CHECK(refuses.Project(cmc::SlsqpProjection{}, Vector<3>(0, 0, -2), &y).status ==
        cmc::RetractionStatus::kEvaluationFailed);
  CHECK(y == Vector<3>::Constant(5.0));
  // A non-finite step.
  const auto hs = cmc_test::MakeHalfSphere();
  decltype(hs)::Frame frame;
  REQUIRE(hs.Linearize(Vector<3>(0, 0, 1), cmc::Tolerances{}, &frame) == cmc::FrameStatus::kOk);
  CHECK(hs.Retract(cmc::SlsqpProjection{}, frame,
                   Vector<3>(std::numeric_limits<double>::quiet_NaN(), 0, 0), &y)
            .status == cmc::RetractionStatus::kEvaluationFailed);
  CHECK(y == Vector<3>::Constant(5.0));
}

TEST_CASE("slsqp: a functor failing inside NLopt's callbacks stops NLopt", "[slsqp][bad-input]") {
  // Starting at the frame's point (0, 0, 1) (x_0 = 0: fine) towards z = (2, 0, 0): every path
  // to the projection (1, 0, 0) crosses x_0 = 0.5, where the functor refuses. (The inactive
  // y >= 0 keeps this a CMC with inequalities: see the note on equality-only frames below.)
  const cmc::Cmc m{cmc::Equalities{RefusesRight{}},
                   cmc::Inequalities{cmc_test::CoordinateNonNegative<1>{}}};
  decltype(m)::Frame frame;
  REQUIRE(m.Linearize(Vector<3>(0, 0, 1), cmc::Tolerances{}, &frame) == cmc::FrameStatus::kOk);
  cmc::SlsqpProjection from_x;
  from_x.mutable_options().start_at_frame_point = true;
  Vector<3> y = Vector<3>::Constant(5.0);
  const cmc::RetractionResult r = m.Retract(from_x, frame, Vector<3>(2, 0, -1), &y);
  CHECK(r.status == cmc::RetractionStatus::kEvaluationFailed);
  CHECK(y == Vector<3>::Constant(5.0));
  CHECK(r.iterations <= 5);  // stopped at once, not after maxeval
}

TEST_CASE("slsqp: a CMC with equalities only (fixed sizes)", "[slsqp]") {
  // sqrt(x_0) = 0.5: the plane x_0 = 0.25, NaN beyond x_0 < 0. (Project only: Linearize of a
  // fixed-size CMC without inequalities trips an Eigen debug assertion in tangent_space.hpp,
  // head() on a max-size-0 index list; reported, not this header's.)
  const cmc::Cmc m{cmc::Equalities{cmc_test::SqrtFirst{}}};
  for (const Vector<3>& z : {Vector<3>(0.5, 0.3, 0), Vector<3>(0.3, -1, 2), Vector<3>(0.05, 0, 0)}) {
    // (Closed form only: NewtonProjection trips an Eigen debug assertion on this CMC too.)
    Vector<3> ys = Vector<3>::Zero();
    const cmc::RetractionResult r = m.Project(cmc::SlsqpProjection{}, z, &ys);
    INFO("z = " << z.transpose() << ": " << cmc::ToString(r.status));
    REQUIRE(r.ok());
    CHECK((ys - Vector<3>(0.25, z[1], z[2])).norm() <= 1e-10);
  }
  // From x_0 = 1 SLSQP's first step lands exactly on x_0 = 0 (the linearized constraint says
  // so) and NLopt asks for the gradient there, which is infinite: kEvaluationFailed, y untouched
  // (Newton's line search evaluates only values at trial points).
  Vector<3> y = Vector<3>::Constant(5.0);
  const cmc::RetractionResult r = m.Project(cmc::SlsqpProjection{}, Vector<3>(1, 0.3, 0), &y);
  CHECK(r.status == cmc::RetractionStatus::kEvaluationFailed);
  CHECK(y == Vector<3>::Constant(5.0));
}

namespace {
// |x|^2 = 1, refusing to evaluate within 0.05 of (1.5, 0, 0) (off the sphere).
struct HoleAtTarget {
  static constexpr int kInputSize = 3, kOutputSize = 1;
  template <class T>
  bool operator()(const Vector<3, T>& x, Vector<1, T>& h) const {
    h[0] = x.squaredNorm() - 1.0;
    const T dx = x[0] - 1.5;
    return !(dx * dx + x[1] * x[1] + x[2] * x[2] < 0.05 * 0.05);
  }
};
}  // namespace

TEST_CASE("slsqp: Retract starts at the frame's point when z cannot be evaluated", "[slsqp]") {
  // (The far ball |x| <= 3 is inactive; it keeps the frame away from equality-only CMCs.)
  const cmc::Cmc m{cmc::Equalities{HoleAtTarget{}}, cmc::Inequalities{cmc_test::Ball{3.0}}};
  decltype(m)::Frame frame;
  REQUIRE(m.Linearize(Vector<3>(0, 0, 1), cmc::Tolerances{}, &frame) == cmc::FrameStatus::kOk);
  const Vector<3> v(1.5, 0, -1);  // z = (1.5, 0, 0): in the hole
  REQUIRE(m.MaxViolation(Vector<3>(frame.x + v)) == std::numeric_limits<double>::infinity());
  Vector<3> y = Vector<3>::Zero();
  const cmc::RetractionResult r = m.Retract(cmc::SlsqpProjection{}, frame, v, &y);
  INFO(cmc::ToString(r.status));
  REQUIRE(r.ok());
  CHECK((y - Vector<3>(1, 0, 0)).norm() <= 1e-10);
  // Project has no other start.
  CHECK(m.Project(cmc::SlsqpProjection{}, Vector<3>(1.5, 0, 0), &y).status ==
        cmc::RetractionStatus::kEvaluationFailed);
}

namespace {
// Two equalities per functor; two of them on R^3 give 4 equalities in 3 variables.
struct TwoSpheres {
  static constexpr int kInputSize = 3, kOutputSize = 2;
  template <class T>
  bool operator()(const Vector<3, T>& x, Vector<2, T>& h) const {
    h[0] = x.squaredNorm() - 1.0;
    h[1] = x.squaredNorm() - 4.0 * x[0];
    return true;
  }
};
}  // namespace

TEST_CASE("slsqp: more equalities than variables is kRankDeficient", "[slsqp][bad-input]") {
  // Fixed sizes reject this at compile time; with run-time sizes it reaches the policy, which
  // refuses before NLopt would throw invalid_argument.
  const cmc::Cmc m{cmc::Equalities{cmc::AsDynamic(TwoSpheres{}), cmc::AsDynamic(TwoSpheres{})}};
  REQUIRE(m.num_equalities() == 4);
  REQUIRE(m.ambient_size() == 3);
  Vector<cmc::Dynamic> y = Vector<cmc::Dynamic>::Constant(3, 5.0);
  const cmc::RetractionResult r =
      m.Project(cmc::SlsqpProjection{}, Vector<cmc::Dynamic>::Constant(3, 0.5), &y);
  CHECK(r.status == cmc::RetractionStatus::kRankDeficient);
  CHECK(y == Vector<cmc::Dynamic>::Constant(3, 5.0));
}

TEST_CASE("slsqp: the evaluation cap gives kNotConverged", "[slsqp][bad-input]") {
  const auto m = cmc_test::MakeBig12();
  std::mt19937 rng(31);
  const auto x = FeasiblePoints(m, 1, rng, 1.5)[0];
  decltype(m)::Frame frame{};
  REQUIRE(cmc::IsUsable(m.Linearize(x, cmc::Tolerances{}, &frame)));
  cmc::SlsqpProjection::Options o;
  o.max_evaluations = 1;  // NLopt evaluates the (infeasible) start z only
  o.polish_steps = 0;
  Vector<12> y = Vector<12>::Constant(5.0);
  const Vector<12> v = cmc_test::RandomVector<Vector<12>>(12, rng, 0.3);
  const cmc::RetractionResult r = m.Retract(cmc::SlsqpProjection{o}, frame, v, &y);
  CHECK(r.status == cmc::RetractionStatus::kNotConverged);
  CHECK(y == Vector<12>::Constant(5.0));
  CHECK(r.violation > 1e-6);
  // Non-positive caps still stop NLopt (maxeval 0 would mean "no limit").
  o.max_evaluations = 0;
  CHECK_FALSE(m.Retract(cmc::SlsqpProjection{o}, frame, v, &y).ok());
}

TEST_CASE("slsqp: projecting the sphere's centre", "[slsqp][bad-input]") {
  // grad h = 0 at the start and every point of the half-sphere is a nearest point: either a
  // status with y untouched, or a certified feasible point; never a NaN point.
  const auto hs = cmc_test::MakeHalfSphere();
  Vector<3> y = Vector<3>::Constant(5.0);
  const cmc::RetractionResult r = hs.Project(cmc::SlsqpProjection{}, Vector<3>(0, 0, 0), &y);
  INFO("centre: " << cmc::ToString(r.status) << ", y = " << y.transpose());
  if (r.ok()) {
    CHECK(hs.MaxViolation(y) <= cmc::Tolerances{}.feasibility);
  } else {
    CHECK(y == Vector<3>::Constant(5.0));
  }
}

namespace {
// The hexagon {x_0 + x_1 + x_2 = 1, |x_i| <= 1}.
struct HexagonPlane {
  static constexpr int kInputSize = 3, kOutputSize = 1;
  template <class T>
  bool operator()(const Vector<3, T>& x, Vector<1, T>& h) const {
    h[0] = x[0] + x[1] + x[2] - 1.0;
    return true;
  }
};
struct HexagonBox {
  static constexpr int kInputSize = 3, kOutputSize = 6;
  template <class T>
  bool operator()(const Vector<3, T>& x, Vector<6, T>& g) const {
    for (int i = 0; i < 3; ++i) {
      g[2 * i] = 1.0 - x[i];
      g[2 * i + 1] = 1.0 + x[i];
    }
    return true;
  }
};
// The wedge {x_1 >= 0, x_0 + 2 x_1 >= -3}.
struct Wedge {
  static constexpr int kInputSize = 2, kOutputSize = 2;
  template <class T>
  bool operator()(const Vector<2, T>& x, Vector<2, T>& g) const {
    g[0] = x[1];
    g[1] = x[0] + 2.0 * x[1] + 3.0;
    return true;
  }
};

// The SLSQP policy projects z feasibly onto the same point as the certified Newton projection
// (a convex set: the projection is unique), to 1e-12 of |z|.
template <class M>
void CheckProjectsLikeNewton(const M& m, const cmc::SlsqpProjection& slsqp,
                             const typename M::Point& z) {
  typename M::Point yn = M::Point::Zero(z.size()), ys = M::Point::Zero(z.size());
  REQUIRE(m.Project(cmc::NewtonProjection{}, z, &yn).exact());
  const cmc::RetractionResult r = m.Project(slsqp, z, &ys);
  INFO("z = " << z.transpose() << ": " << cmc::ToString(r.status) << " after "
              << r.iterations << " evaluations, y = " << ys.transpose());
  REQUIRE(r.ok());
  CHECK(m.MaxViolation(ys) <= cmc::Tolerances{}.feasibility);
  CHECK((ys - yn).norm() <= 1e-12 * (1.0 + z.norm()));
}

}  // namespace

TEST_CASE("slsqp: a polygon with an equality from 1e3 .. 1e12 away", "[slsqp][start][far]") {
  // From ~1e8 .. 1e10 away SLSQP stopped (XTOL_REACHED) a few ulps from its start, or at a
  // feasible point far from the polygon that it could not leave; every restart did the same,
  // and the projection ended kNotConverged. The Newton policy is the reference (the two agree
  // to 3e-16 |z|, measured over these starts).
  const cmc::Cmc m{cmc::Equalities{HexagonPlane{}}, cmc::Inequalities{HexagonBox{}}};
  const cmc::SlsqpProjection slsqp;
  for (int k = 0; k <= 36; ++k) {
    const double t = std::pow(10.0, 3.0 + 0.25 * k);
    for (const Vector<3>& dir : {Vector<3>(1, 0.3, -0.2), Vector<3>(-1, 2, 0.5),
                                 Vector<3>(0.2, 0.1, -3), Vector<3>(1, 1, 1),
                                 Vector<3>(-1, -1, 0.5)}) {
      const Vector<3> z = t * dir.normalized();
      CheckProjectsLikeNewton(m, slsqp, z);
    }
  }
}

TEST_CASE("slsqp: a wedge whose nearest point is up to 1e12 from the origin",
          "[slsqp][start][far]") {
  // Polished onto g_i = 0 exactly at |y| ~ 1e8, a point is below the row's round-off bound
  // there (16 eps |grad g_i| (1 + |y|) = 4e-7), and Resolvable refused it; the second
  // polishing aims such rows a little inside. Without it 48 of these 57 projections stalled.
  const cmc::Cmc m{cmc::Inequalities{Wedge{}}};
  const cmc::SlsqpProjection slsqp;
  for (int k = 0; k <= 18; ++k) {
    const double t = std::pow(10.0, 3.0 + 0.5 * k);
    for (const Vector<2>& z : {Vector<2>(t, -0.5 * t), Vector<2>(t, -5.0),
                               Vector<2>(-t, -0.1 * t)}) {
      CheckProjectsLikeNewton(m, slsqp, z);
    }
  }
}
