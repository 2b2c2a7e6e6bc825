// Tests of the CMC at a point and of the Newton-projection retraction: the invariant checker over
// random feasible points of several CMCs and products, the reference notes' cases, corners of
// the paper's Fig. 3, rank deficiency and empty sets.
#include <cmath>
#include <random>

#include <catch2/catch.hpp>

#include <cmc/cmc.hpp>

#include "invariants.hpp"
#include "test_problems.hpp"

using cmc::Vector;

using cmc_test::CheckRandomPoints;

TEST_CASE("invariants: half-sphere", "[manifold][invariants]") {
  const auto m = cmc_test::MakeHalfSphere();
  CheckRandomPoints(m, 25, 1);
  std::mt19937 rng(2);
  cmc_test::CheckInvariants(m, Vector<3>(1, 0, 0), rng);       // on the equator
  cmc_test::CheckInvariants(m, Vector<3>(0, 0, 1), rng);       // the pole
}

TEST_CASE("invariants: dome", "[manifold][invariants]") {
  const auto m = cmc_test::MakeDome();
  CheckRandomPoints(m, 25, 3);
  std::mt19937 rng(4);
  cmc_test::CheckInvariants(m, Vector<3>(1, 0, 0), rng);       // rim: both active
  cmc_test::CheckInvariants(m, Vector<3>(0.2, 0.1, 0.3), rng); // interior
}

TEST_CASE("invariants: the two sets of Fig. 3", "[manifold][invariants]") {
  CheckRandomPoints(cmc_test::MakeFig3Ball(), 25, 5);
  CheckRandomPoints(cmc_test::MakeFig3Sphere(), 25, 6);
}

TEST_CASE("invariants: a 12-dimensional CMC, fixed and Dynamic", "[manifold][invariants]") {
  CheckRandomPoints(cmc_test::MakeBig12(), 15, 7, 1.5);
  CheckRandomPoints(cmc_test::MakeBig12Dynamic(), 5, 8, 1.5);
}

TEST_CASE("invariants: products and powers", "[manifold][invariants][product]") {
  const auto hs = cmc_test::MakeHalfSphere();
  const auto dome = cmc_test::MakeDome();
  const cmc::Product p{hs, dome, cmc_test::MakeFig3Ball()};
  using P = decltype(p);
  static_assert(P::kAmbientSize == 9 && P::kTangentSize == 8);
  static_assert(P::kAmbientOffsets[1] == 3 && P::kAmbientOffsets[2] == 6);
  static_assert(P::kTangentOffsets[1] == 2 && P::kTangentOffsets[2] == 5);
  CheckRandomPoints(p, 10, 9);

  const cmc::Power<std::decay_t<decltype(hs)>, 4> fixed_power{hs};
  static_assert(decltype(fixed_power)::kAmbientSize == 12);
  CheckRandomPoints(fixed_power, 5, 10);
  const cmc::Power<std::decay_t<decltype(hs)>, cmc::Dynamic> dynamic_power{hs, 5};
  CHECK(dynamic_power.ambient_size() == 15);
  CHECK(dynamic_power.tangent_size() == 10);
  CheckRandomPoints(dynamic_power, 5, 11);
  // Nested: (half-sphere x dome) x half-sphere^2.
  const cmc::Product nested{cmc::Product{hs, dome}, cmc::Power<std::decay_t<decltype(hs)>, 2>{hs}};
  static_assert(decltype(nested)::kAmbientSize == 12);
  CheckRandomPoints(nested, 5, 12);
}

TEST_CASE("a product retraction fails as a whole and leaves the point untouched", "[product]") {
  const auto hs = cmc_test::MakeHalfSphere();
  const cmc::Product p{hs, hs};
  Vector<6> x;
  x << 1, 0, 0, 0, 0, 1;
  decltype(p)::Frame frame;
  REQUIRE(p.Linearize(x, cmc::Tolerances{}, &frame) == cmc::FrameStatus::kOk);
  Vector<6> v = Vector<6>::Zero();
  v[5] = std::numeric_limits<double>::quiet_NaN();
  Vector<6> y = Vector<6>::Constant(7.0);
  CHECK_FALSE(p.Retract(cmc::NewtonProjection{}, frame, v, &y).ok());
  CHECK(y == Vector<6>::Constant(7.0));
}

TEST_CASE("reference: half-sphere of radius 3 retraction", "[manifold][reference]") {
  const auto m = cmc_test::MakeHalfSphere(3.0);
  decltype(m)::Frame frame;
  REQUIRE(m.Linearize(Vector<3>(3, 0, 0), cmc::Tolerances{}, &frame) == cmc::FrameStatus::kOk);
  REQUIRE(frame.active.size() == 1);
  Vector<3> y;
  REQUIRE(m.Retract(cmc::NewtonProjection{}, frame, Vector<3>(0, 3, 0), &y).ok());
  CHECK((y - Vector<3>(3 / std::sqrt(2.0), 3 / std::sqrt(2.0), 0)).norm() < 1e-10);
  CHECK(std::abs(y[2]) <= 1e-10);  // lands on z = 0, still active
}

TEST_CASE("reference: dome at (1, 0, 0)", "[manifold][reference]") {
  const auto m = cmc_test::MakeDome();
  decltype(m)::Frame frame;
  REQUIRE(m.Linearize(Vector<3>(1, 0, 0), cmc::Tolerances{}, &frame) == cmc::FrameStatus::kOk);
  CHECK(frame.active.size() == 2);
  Vector<3> theta;
  // (0, 1, 0) is already in the cone.
  REQUIRE(m.ProjectOntoCone(&frame, Vector<3>(0, 1, 0), &theta).status == cmc::QpStatus::kSolved);
  CHECK((theta - Vector<3>(0, 1, 0)).norm() < 1e-14);
  Vector<3> y;
  REQUIRE(m.Retract(cmc::NewtonProjection{}, frame, Vector<3>(0, 1, 0), &y).ok());
  CHECK((y - Vector<3>(1 / std::sqrt(2.0), 1 / std::sqrt(2.0), 0)).norm() < 1e-10);
  // (1, 1, 0) leaves the ball: the cone projection removes the outward part.
  REQUIRE(m.ProjectOntoCone(&frame, Vector<3>(1, 1, 0), &theta).status == cmc::QpStatus::kSolved);
  CHECK((theta - Vector<3>(0, 1, 0)).norm() < 1e-14);
}

TEST_CASE("reference: unit sphere with z >= 0 at (0.6, 0.8, 0)", "[manifold][reference]") {
  const auto m = cmc_test::MakeHalfSphere();
  decltype(m)::Frame frame;
  REQUIRE(m.Linearize(Vector<3>(0.6, 0.8, 0), cmc::Tolerances{}, &frame) ==
          cmc::FrameStatus::kOk);
  REQUIRE(frame.active.size() == 1);
  CHECK(frame.active[0] == 0);
  CHECK(frame.basis.cols() == 2);
  // With z as an equality the dimension drops to 1.
  const cmc::Cmc eq{cmc::Equalities{cmc_test::Sphere<3>{}, cmc_test::CoordinateNonNegative<2>{}}};
  static_assert(decltype(eq)::kTangentSize == 1);
  // The tangent (1, -0.75, -1) projects onto the cone as (1, -0.75, 0).
  const Vector<3> v(1, -0.75, -1);
  Vector<2> theta;
  REQUIRE(m.ProjectOntoCone(&frame, m.ToTangent(frame, v), &theta).status ==
          cmc::QpStatus::kSolved);
  CHECK((m.ToAmbient(frame, theta) - Vector<3>(1, -0.75, 0)).norm() < 1e-14);
}

TEST_CASE("Fig. 3 corners: active sets and one-sided directions", "[manifold][fig3]") {
  const auto ball = cmc_test::MakeFig3Ball();
  decltype(ball)::Frame frame;
  // Interior point: nothing active, full 3-dimensional tangent space.
  REQUIRE(ball.Linearize(Vector<3>(0, 0, 0.5), cmc::Tolerances{}, &frame) ==
          cmc::FrameStatus::kOk);
  CHECK(frame.active.size() == 0);
  // Edge of z >= 0 and the cubic floor: at x = 0.1^(1/3) both vanish.
  const double xc = std::cbrt(0.1);
  REQUIRE(ball.Linearize(Vector<3>(xc, 0, 0), cmc::Tolerances{}, &frame) ==
          cmc::FrameStatus::kOk);
  CHECK(frame.active.size() == 2);
  // Corner where the sphere, the cubic floor and z = 0 meet is outside the unit ball for this
  // set (xc < 1), so take the sphere variant: |x| = 1, z = 0, z - x^3 + 0.1 = 0 at x = xc has
  // y = sqrt(1 - xc^2): a corner of the 1-dimensional sphere part with two active constraints.
  const auto sphere = cmc_test::MakeFig3Sphere();
  decltype(sphere)::Frame sf;
  REQUIRE(sphere.Linearize(Vector<3>(xc, std::sqrt(1 - xc * xc), 0), cmc::Tolerances{}, &sf) ==
          cmc::FrameStatus::kOk);
  CHECK(sf.active.size() == 2);
  // Both tangent directions are one-sided: the cone is a pointed 2-d cone.
  CHECK(sf.cone.rows() == 2);
  Vector<2> theta;
  for (int s = -1; s <= 1; s += 2) {
    for (int j = 0; j < 2; ++j) {
      Vector<2> e = Vector<2>::Zero();
      e[j] = s;
      sphere.ProjectOntoCone(&sf, e, &theta);
      // A direction and its negative cannot both survive the projection.
      Vector<2> back;
      sphere.ProjectOntoCone(&sf, Vector<2>(-e), &back);
      CHECK(std::min(theta.norm(), back.norm()) < 1.0 - 1e-9);
    }
  }
}

TEST_CASE("eq. 5 violations are detected and reported", "[manifold][bad-input]") {
  // Dependent equality gradients.
  const cmc::Cmc dep{cmc::Equalities{cmc_test::DependentPair{}}};
  decltype(dep)::Frame frame;
  CHECK(dep.Linearize(Vector<3>(1, 0, 0), cmc::Tolerances{}, &frame) ==
        cmc::FrameStatus::kEqualityRankDeficient);
  Vector<3> y;
  CHECK(dep.Project(cmc::NewtonProjection{}, Vector<3>(2, 0, 0), &y).status ==
        cmc::RetractionStatus::kRankDeficient);
  // Active inequalities that depend on the equalities: usable, but flagged. At (0, 0, 1) on the
  // sphere, g = 1 - z >= 0 is active with gradient parallel to grad h.
  const cmc::Cmc flagged{cmc::Equalities{cmc_test::Sphere<3>{}}, cmc::Inequalities{cmc_test::BelowPole{}}};
  decltype(flagged)::Frame ff;
  CHECK(flagged.Linearize(Vector<3>(0, 0, 1), cmc::Tolerances{}, &ff) ==
        cmc::FrameStatus::kActiveRankDeficient);
}

TEST_CASE("projection onto an empty set fails with a status", "[manifold][bad-input]") {
  // |x| = 1 and z >= 2 have no common point.
  const cmc::Cmc empty{cmc::Equalities{cmc_test::Sphere<3>{}}, cmc::Inequalities{cmc_test::AboveTwo{}}};
  Vector<3> y = Vector<3>::Constant(5.0);
  const cmc::RetractionResult r = empty.Project(cmc::NewtonProjection{}, Vector<3>(0.3, 0.2, 0.9), &y);
  CHECK_FALSE(r.ok());
  CHECK(y == Vector<3>::Constant(5.0));
  CHECK(r.violation > 0.5);
}

TEST_CASE("projection from far away and from the sphere's centre", "[manifold]") {
  const auto m = cmc_test::MakeHalfSphere();
  Vector<3> y;
  REQUIRE(m.Project(cmc::NewtonProjection{}, Vector<3>(30, -40, 10), &y).ok());
  CHECK((y - Vector<3>(30, -40, 10).normalized()).norm() < 1e-9);
  REQUIRE(m.Project(cmc::NewtonProjection{}, Vector<3>(0.3, 0.4, -2), &y).ok());
  CHECK((y - Vector<3>(0.6, 0.8, 0)).norm() < 1e-9);
  // At the centre grad h = 0 and every point of M is a nearest point: the projection must step
  // off the singular point (downhill for the given direction) and land on M at distance 1.
  const Vector<3> downhill(0.3, -0.2, 0.5);
  const cmc::RetractionResult r =
      m.Project(cmc::NewtonProjection{}, Vector<3>(0, 0, 0), &y, &downhill);
  REQUIRE(r.ok());
  CHECK(std::abs(y.norm() - 1.0) < 1e-10);
  CHECK(y[2] >= -1e-10);
  CHECK(y.dot(downhill) > 0.0);
}

TEST_CASE("constraint NaN and false are statuses in frames and retractions", "[bad-input]") {
  const cmc::Cmc nan{cmc::Equalities{cmc_test::SqrtFirst{}}};
  decltype(nan)::Frame frame;
  CHECK(nan.Linearize(Vector<3>(-1, 0, 0), cmc::Tolerances{}, &frame) ==
        cmc::FrameStatus::kEvaluationFailed);
  Vector<3> y;
  CHECK(nan.Project(cmc::NewtonProjection{}, Vector<3>(-1, 0, 0), &y).status ==
        cmc::RetractionStatus::kEvaluationFailed);
  const cmc::Cmc refuses{cmc::Equalities{cmc_test::RefusesBelow{}}};
  CHECK(refuses.Project(cmc::NewtonProjection{}, Vector<3>(0, 0, -2), &y).status ==
        cmc::RetractionStatus::kEvaluationFailed);
}
