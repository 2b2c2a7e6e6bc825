// Tests of the NLopt SLSQP retraction policy (cmc/slsqp_projection.hpp) over random points:
// the invariant checker with SlsqpProjection at random feasible points of the test CMCs (fixed
// and Dynamic sizes, a product) and agreement with NewtonProjection on random steps. The
// policy's reference cases and bad-input statuses are in slsqp_projection_test.cpp. Built only
// when NLopt is found (and left out of the sanitizer build: see tests/CMakeLists.txt).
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

// The invariants with the SLSQP policy, at points found by the Newton policy.
template <class M>
void CheckRandomPointsWithSlsqp(const M& m, int count, unsigned seed, double spread = 1.0) {
  cmc_test::CheckRandomPoints(m, count, seed, spread, cmc::SlsqpProjection{});
}

// Retracts the same random steps with both policies at random feasible points: both succeed
// on small and moderate steps, and they agree to 1e-7 (the projection is unique for these).
template <class M>
void CheckAgreesWithNewton(const M& m, int count, unsigned seed, double spread = 1.0) {
  std::mt19937 rng(seed);
  const cmc::NewtonProjection newton;
  const cmc::SlsqpProjection slsqp;
  double worst = 0.0;
  for (const auto& x : FeasiblePoints(m, count, rng, spread)) {
    typename M::Frame frame{};
    REQUIRE(cmc::IsUsable(m.Linearize(x, cmc::Tolerances{}, &frame)));
    for (int trial = 0; trial < 8; ++trial) {
      const double scale = trial < 4 ? 0.05 : 0.3;
      const auto v = cmc_test::RandomVector<typename M::Point>(m.ambient_size(), rng, scale);
      typename M::Point yn = x, ys = x;
      const cmc::RetractionResult rn = m.Retract(newton, frame, v, &yn);
      const cmc::RetractionResult rs = m.Retract(slsqp, frame, v, &ys);
      INFO("x = " << x.transpose() << "  v = " << v.transpose() << "  slsqp: "
                  << cmc::ToString(rs.status) << " (violation " << rs.violation << ")");
      REQUIRE(rn.ok());
      REQUIRE(rs.ok());
      CHECK(m.MaxViolation(ys) <= cmc::Tolerances{}.feasibility);
      CHECK((ys - yn).norm() <= 1e-7 * (1.0 + v.norm()));
      worst = std::max(worst, (ys - yn).norm());
    }
  }
  INFO("largest |slsqp - newton| = " << worst);
  CHECK(worst <= 1e-7);
}

}  // namespace

TEST_CASE("slsqp invariants: half-sphere", "[slsqp][invariants]") {
  const auto m = cmc_test::MakeHalfSphere();
  CheckRandomPointsWithSlsqp(m, 25, 1);
  std::mt19937 rng(2);
  cmc_test::CheckInvariants(m, Vector<3>(1, 0, 0), rng, cmc::SlsqpProjection{});  // equator
  cmc_test::CheckInvariants(m, Vector<3>(0, 0, 1), rng, cmc::SlsqpProjection{});  // pole
  CheckRandomPointsWithSlsqp(cmc_test::MakeHalfSphereDynamic(), 10, 13);
}

TEST_CASE("slsqp invariants: dome", "[slsqp][invariants]") {
  const auto m = cmc_test::MakeDome();
  CheckRandomPointsWithSlsqp(m, 25, 3);
  std::mt19937 rng(4);
  cmc_test::CheckInvariants(m, Vector<3>(1, 0, 0), rng, cmc::SlsqpProjection{});        // rim
  cmc_test::CheckInvariants(m, Vector<3>(0.2, 0.1, 0.3), rng, cmc::SlsqpProjection{});  // inside
}

TEST_CASE("slsqp invariants: the two sets of Fig. 3", "[slsqp][invariants]") {
  CheckRandomPointsWithSlsqp(cmc_test::MakeFig3Ball(), 25, 5);
  CheckRandomPointsWithSlsqp(cmc_test::MakeFig3Sphere(), 25, 6);
}

TEST_CASE("slsqp invariants: a 12-dimensional CMC, fixed and Dynamic", "[slsqp][invariants]") {
  CheckRandomPointsWithSlsqp(cmc_test::MakeBig12(), 15, 7, 1.5);
  CheckRandomPointsWithSlsqp(cmc_test::MakeBig12Dynamic(), 5, 8, 1.5);
}

TEST_CASE("slsqp invariants: a product (each factor retracted by SLSQP)", "[slsqp][product]") {
  const cmc::Product p{cmc_test::MakeHalfSphere(), cmc_test::MakeDome()};
  CheckRandomPointsWithSlsqp(p, 5, 9);
}

TEST_CASE("slsqp and newton give the same retraction", "[slsqp][newton]") {
  CheckAgreesWithNewton(cmc_test::MakeHalfSphere(), 10, 21);
  CheckAgreesWithNewton(cmc_test::MakeDome(), 10, 22);
  CheckAgreesWithNewton(cmc_test::MakeFig3Ball(), 10, 23);
  CheckAgreesWithNewton(cmc_test::MakeFig3Sphere(), 10, 24);
  CheckAgreesWithNewton(cmc_test::MakeBig12(), 10, 25, 1.5);
  CheckAgreesWithNewton(cmc_test::MakeBig12Dynamic(), 4, 26, 1.5);
}

TEST_CASE("slsqp and newton agree on Project from far away", "[slsqp][newton]") {
  const auto m = cmc_test::MakeHalfSphere();
  Vector<3> ys = Vector<3>::Zero(), yn = Vector<3>::Zero();
  for (const Vector<3>& z : {Vector<3>(30, -40, 10), Vector<3>(0.3, 0.4, -2),
                             Vector<3>(-0.1, 0.2, 0.05)}) {
    INFO("z = " << z.transpose());
    REQUIRE(m.Project(cmc::NewtonProjection{}, z, &yn).ok());
    REQUIRE(m.Project(cmc::SlsqpProjection{}, z, &ys).ok());
    // 1e-7 as elsewhere: from (30, -40, 10) the polishing cannot improve on SLSQP (Gauss-Newton
    // diverges when |y - z| exceeds the radius), and SLSQP alone is accurate to ~1e-8 there.
    CHECK((ys - yn).norm() <= 1e-7);
  }
}
