// tests/invariants.hpp: the reusable invariant checker. Run it on any manifold type (a Cmc,
// Product or Power) at feasible points; every check is a property that a wrong kernel breaks.
//
//   std::mt19937 rng(7);
//   cmc_test::CheckInvariants(half_sphere, x, rng);       // uses CHECK / REQUIRE (Catch2)
//
// Checked at x:
//  1. the frame is usable; B is orthonormal and J_h B = 0                          (eq. 7)
//  2. AD Jacobians of h and g equal central differences (single Cmc only)
//  3. R_x(0) = x
//  4. projected directions lie in the cone, and the projection meets its KKT conditions
//     (theta = d + K^T mu, mu >= 0, K theta >= 0, mu_i (K theta)_i = 0)            (eq. 10)
//  5. DR_x(0)[v] = v for v = B theta in the cone (forward differences, two step sizes)
//  6. every successful retraction of random steps (tangent, normal, boundary-crossing, large) is
//     feasible and is a metric projection: no feasible direction at y gets closer to x + v
#pragma once

#include <random>
#include <type_traits>
#include <vector>

#include <catch2/catch.hpp>

#include <cmc/cmc.hpp>

namespace cmc_test {

template <class M>
struct IsSingleCmc : std::false_type {};
template <class E, class I>
struct IsSingleCmc<cmc::Cmc<E, I>> : std::true_type {};

template <class V>
V RandomVector(int n, std::mt19937& rng, double scale = 1.0) {
  std::normal_distribution<double> normal(0.0, scale);
  V v(n);
  for (int i = 0; i < n; ++i) v[i] = normal(rng);
  return v;
}

// Max |AD - central difference| over the constraint Jacobians at x (single Cmc).
template <class M>
double JacobianError(const M& m, const typename M::Point& x) {
  typename M::EqualityValues h, hp, hm;
  typename M::InequalityValues g, gp, gm;
  typename M::EqualityJacobian Jh;
  typename M::InequalityJacobian Jg;
  REQUIRE(m.EvaluateJacobians(x, &h, &g, &Jh, &Jg) == cmc::EvalStatus::kOk);
  double err = 0.0;
  const double eps = 1e-6;
  for (int j = 0; j < x.size(); ++j) {
    typename M::Point xp = x, xm = x;
    xp[j] += eps;
    xm[j] -= eps;
    REQUIRE(m.Evaluate(xp, &hp, &gp) == cmc::EvalStatus::kOk);
    REQUIRE(m.Evaluate(xm, &hm, &gm) == cmc::EvalStatus::kOk);
    for (int i = 0; i < h.size(); ++i)
      err = std::max(err, std::abs((hp[i] - hm[i]) / (2 * eps) - Jh(i, j)));
    for (int i = 0; i < g.size(); ++i)
      err = std::max(err, std::abs((gp[i] - gm[i]) / (2 * eps) - Jg(i, j)));
  }
  return err;
}

// Stationarity of y as the projection of z: |Proj_Omega(B^T (z - y))| at y.
template <class M>
double ProjectionOptimality(const M& m, const typename M::Point& y, const typename M::Point& z) {
  typename M::Frame frame{};
  const cmc::FrameStatus s = m.Linearize(y, cmc::Tolerances{}, &frame);
  REQUIRE(cmc::IsUsable(s));
  typename M::Tangent theta;
  const typename M::Point diff = z - y;
  m.ProjectOntoCone(&frame, m.ToTangent(frame, diff), &theta);
  return theta.norm();
}

// Checks the single-Cmc cone projection's KKT conditions directly.
template <class Frame, class T>
void CheckConeKkt(const Frame& frame, const T& d) {
  if (frame.active.size() == 0) return;
  T theta;
  auto working = frame.cone_working_set;
  cmc::BoundedVector<Frame::NG> mu;
  const cmc::QpInfo info = cmc::ProjectOntoCone(frame.cone, d, &theta, &working, &mu);
  REQUIRE(info.status == cmc::QpStatus::kSolved);
  const auto Kt = (frame.cone * theta).eval();
  const double scale = 1.0 + d.norm();
  CHECK(Kt.minCoeff() >= -1e-12 * scale);
  CHECK(mu.minCoeff() >= 0.0);
  CHECK((theta - d - frame.cone.transpose() * mu).norm() <= 1e-12 * scale);
  for (int i = 0; i < mu.size(); ++i) CHECK(std::abs(mu[i] * Kt[i]) <= 1e-12 * scale * scale);
}

template <class M, class Policy = cmc::NewtonProjection>
void CheckInvariants(const M& m, const typename M::Point& x, std::mt19937& rng,
                     const Policy& policy = Policy{}) {
  using Point = typename M::Point;
  using Tangent = typename M::Tangent;
  const cmc::Tolerances tol;
  INFO("x = " << x.transpose());
  REQUIRE(m.MaxViolation(x) <= tol.feasibility);

  typename M::Frame frame{};
  REQUIRE(cmc::IsUsable(m.Linearize(x, tol, &frame)));
  const int n = m.tangent_size();
  const int N = m.ambient_size();

  // 1. Orthonormal basis of the equality tangent space (checked through ToAmbient/ToTangent so
  // that products are covered: B^T B = I and h changes to second order only along B).
  for (int j = 0; j < n; ++j) {
    Tangent e = Tangent::Zero(n);
    e[j] = 1.0;
    const Point b = m.ToAmbient(frame, e);
    const Tangent back = m.ToTangent(frame, b);
    CHECK((back - e).norm() <= 1e-12);
  }
  if constexpr (IsSingleCmc<M>::value) {
    CHECK((frame.basis.transpose() * frame.basis -
           Eigen::MatrixXd::Identity(n, n)).norm() <= 1e-12);
    if (frame.J_h_x.rows() > 0)
      CHECK((frame.J_h_x * frame.basis).norm() <= 1e-12 * (1.0 + frame.J_h_x.norm()));
    // 2. AD = central differences.
    CHECK(JacobianError(m, x) <= 1e-7 * (1.0 + x.norm()));
  }

  // 3. R_x(0) = x.
  Point y;
  const Point zero = Point::Zero(N);
  REQUIRE(m.Retract(policy, frame, zero, &y).ok());
  CHECK((y - x).norm() <= 1e-12 * (1.0 + x.norm()));

  for (int trial = 0; trial < 4; ++trial) {
    // 4. Projection onto the cone.
    const Tangent d = RandomVector<Tangent>(n, rng);
    Tangent theta;
    REQUIRE(m.ProjectOntoCone(&frame, d, &theta).status == cmc::QpStatus::kSolved);
    // Moreau: theta . (theta - d) = 0 and |theta| <= |d| for a projection onto a cone.
    CHECK(std::abs(theta.dot(theta - d)) <= 1e-12 * (1.0 + d.squaredNorm()));
    CHECK(theta.norm() <= d.norm() * (1.0 + 1e-12));
    if constexpr (IsSingleCmc<M>::value) CheckConeKkt(frame, d);

    // 5. DR_x(0)[v] = v along a cone direction (a one-sided derivative).
    if (theta.norm() > 1e-6) {
      const Point v = m.ToAmbient(frame, Tangent(theta / theta.norm()));
      double err[2];
      const double ts[2] = {1e-3, 1e-4};
      for (int k = 0; k < 2; ++k) {
        Point yt;
        REQUIRE(m.Retract(policy, frame, Point(ts[k] * v), &yt).ok());
        err[k] = ((yt - x) / ts[k] - v).norm();
      }
      INFO("DR(0) errors " << err[0] << " " << err[1]);
      CHECK(err[1] <= 1e-3);
      CHECK(err[1] <= 0.2 * err[0] + 1e-9);  // first order in t: the error shrinks with t
    }
  }

  // 6. Random steps: tangent, normal and large ones.
  for (int trial = 0; trial < 12; ++trial) {
    const double scale = trial < 4 ? 0.05 : (trial < 8 ? 0.3 : 1.0);
    Point v = RandomVector<Point>(N, rng, scale);
    if (trial % 2 == 0) v = m.ToAmbient(frame, m.ToTangent(frame, v));  // tangent
    Point yt;
    const cmc::RetractionResult r = m.Retract(policy, frame, v, &yt);
    INFO("step " << v.transpose() << " status " << cmc::ToString(r.status));
    if (scale < 0.5) REQUIRE(r.ok());  // small and moderate steps must succeed
    if (!r.ok()) continue;
    CHECK(m.MaxViolation(yt) <= tol.feasibility);
    // Small and moderate steps land at the projection (to 1e-6, whatever the status says:
    // SLSQP certifies to 1e-10); a large step that ends kInexact promises feasibility only.
    if (scale < 0.5 || r.exact())
      CHECK(ProjectionOptimality(m, yt, Point(x + v)) <= 1e-6 * (1.0 + v.norm()));
  }
}

// Random feasible points: projections of random ambient points with the Newton policy (the
// invariants checked at them do not depend on how they were found).
template <class M>
std::vector<typename M::Point> FeasiblePoints(const M& m, int count, std::mt19937& rng,
                                              double spread = 1.0) {
  std::vector<typename M::Point> points;
  cmc::NewtonProjection projection;
  for (int i = 0; points.size() < static_cast<std::size_t>(count) && i < 20 * count; ++i) {
    const auto z = RandomVector<typename M::Point>(m.ambient_size(), rng, spread);
    typename M::Point y;
    if (m.Project(projection, z, &y).ok()) points.push_back(y);
  }
  REQUIRE(points.size() == static_cast<std::size_t>(count));
  return points;
}

// CheckInvariants with `policy` at `count` random feasible points.
template <class M, class Policy = cmc::NewtonProjection>
void CheckRandomPoints(const M& m, int count, unsigned seed, double spread = 1.0,
                       const Policy& policy = Policy{}) {
  std::mt19937 rng(seed);
  for (const auto& x : FeasiblePoints(m, count, rng, spread)) CheckInvariants(m, x, rng, policy);
}

}  // namespace cmc_test
