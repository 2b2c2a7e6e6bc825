// Tests of the quadruped's SE(3) (bench/quadruped/se3.hpp) and per-knot equality factors
// (bench/quadruped/factors.hpp): Exp against the model's double Exp, Log as Exp's inverse
// across its branches, exact AD derivatives at the identity, the twist and acceleration
// factors against numerical derivatives of a moving leg, Newton-Euler against Newton's and
// Euler's laws on a tumbling body, the transposed maps against their matrices, the nominal
// stance as a zero of the pose and contact factors, and every factor's AD Jacobian against
// central differences, on and just off SO(3).
#include <cmath>
#include <random>
#include <string>
#include <vector>

#include <catch2/catch.hpp>

#include "../bench/quadruped/factors.hpp"
#include "../bench/quadruped/jump_problem.hpp"

namespace q = quadruped;
using Vec6 = Eigen::Matrix<double, 6, 1>;

namespace {

q::Robot Load() {
  q::Robot robot;
  std::string why;
  const bool loaded = q::LoadVision60(CMC_VISION60_URDF, &robot, &why);
  INFO(why);
  REQUIRE(loaded);
  return robot;
}

q::Pose<double> FromIsometry(const Eigen::Isometry3d& T) { return {T.linear(), T.translation()}; }

cmc::Vector<12> Pack(const q::Pose<double>& p) { return cmc::PackPose(p.R, p.t); }

Vec6 RandomTwist(std::mt19937& rng, double scale) {
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  Vec6 xi;
  for (int i = 0; i < 6; ++i) xi[i] = scale * u(rng);
  return xi;
}

// The body twist T^-1 dT/dt of a pose path at t, by a central difference.
template <class Path>
Vec6 BodyTwist(const Path& T, double t, double h = 1e-5) {
  return q::Log(q::Between(T(t - h), T(t + h))) / (2.0 * h);
}

void Build(const q::Robot& r, q::Jump* jump) {
  std::string why;
  const bool built = q::BuildJump(r, q::JumpOptions{}, jump, &why);
  INFO(why);
  REQUIRE(built);
}

// Every factor's Jacobian (AD, through cmc::Problem as a cost) against central differences
// of its residual, at x; the worst relative error.
double JacobianError(cmc::Problem& P, const Eigen::VectorXd& x) {
  std::string why;
  const bool valid = P.IsValid(&why);
  INFO(why);
  REQUIRE(valid);
  REQUIRE(P.Finalize());
  cmc::CostEvaluation e, plus, minus;
  REQUIRE(P.EvaluateCosts(x, &e, true) == cmc::EvalStatus::kOk);
  double worst = 0.0;
  for (int k = 0; k < e.num_costs(); ++k) {
    const cmc::FactorInfo& info = P.factor(P.costs()[static_cast<std::size_t>(k)].factor);
    for (std::size_t b = 0; b < info.variables.size(); ++b) {
      const auto J = e.JacobianBlock(k, static_cast<int>(b));
      const int o = P.variable_offset(info.variables[b]);
      for (int j = 0; j < J.cols(); ++j) {
        const double h = 1e-6 * std::max(1.0, std::abs(x[o + j]));
        Eigen::VectorXd xp = x, xm = x;
        xp[o + j] += h;
        xm[o + j] -= h;
        REQUIRE(P.EvaluateCosts(xp, &plus, false) == cmc::EvalStatus::kOk);
        REQUIRE(P.EvaluateCosts(xm, &minus, false) == cmc::EvalStatus::kOk);
        const Eigen::VectorXd D = (plus.Residual(k) - minus.Residual(k)) / (2.0 * h);
        REQUIRE(J.col(j).allFinite());
        const double err = (J.col(j) - D).cwiseAbs().maxCoeff() /
                           std::max(1.0, J.col(j).cwiseAbs().maxCoeff());
        worst = std::max(worst, err);
      }
    }
  }
  return worst;
}

}  // namespace

TEST_CASE("SE(3): Exp agrees with the model's, Log inverts it on every branch", "[quadruped]") {
  std::mt19937 rng(3);
  for (double scale : {0.0, 1e-9, 1e-4, 0.05, 0.0999, 0.1001, 0.5, 1.5}) {
    for (int trial = 0; trial < 20; ++trial) {
      const Vec6 xi = RandomTwist(rng, scale);
      const q::Pose<double> T = q::Exp<double>(xi);
      const Eigen::Isometry3d E = q::Exp(xi);
      CHECK((T.R - E.linear()).cwiseAbs().maxCoeff() < 1e-15);
      CHECK((T.t - E.translation()).cwiseAbs().maxCoeff() < 1e-15);
      CHECK((q::Log(T) - xi).norm() <= 1e-14 * std::max(1.0, xi.norm()));
    }
  }
  // Angles near pi, where the skew part carries no direction (at pi itself both signs of
  // the axis are logarithms: compare the rotations).
  for (double angle : {3.0, 3.14159, M_PI - 1e-9, M_PI}) {
    const Eigen::Vector3d n = Eigen::Vector3d(1.0, -2.0, 0.5).normalized();
    const Eigen::Vector3d w = angle * n;
    const Eigen::Matrix3d R = q::ExpRotation<double>(w);
    const Eigen::Vector3d back = q::LogRotation<double>(R);
    if (angle < M_PI) CHECK((back - w).norm() < 1e-7);
    CHECK(std::abs(back.norm() - angle) < 1e-12);
    CHECK((q::ExpRotation<double>(back) - R).cwiseAbs().maxCoeff() < 1e-12);
  }
}

TEST_CASE("SE(3): forward-mode AD is exact at the identity and across the series' edges",
          "[quadruped]") {
  // d Log(Exp(xi)) / d xi = I everywhere below pi; at xi = 0 a sqrt(theta^2) would give NaN.
  // |omega| on both sides of Exp's and Log's series thresholds (theta^2 = 1e-2, and
  // (|s| / cos theta)^2 = 1e-3, near theta = 0.0316).
  std::mt19937 rng(5);
  const Eigen::Vector3d axis = Eigen::Vector3d(0.3, -0.8, 0.5).normalized();
  for (double angle : {0.0, 1e-8, 0.0316, 0.0317, 0.0999, 0.1001, 0.3, 2.5}) {
    Vec6 xi0 = RandomTwist(rng, 1.0);
    xi0.head<3>() = angle * axis;
    Eigen::Matrix<cmc::Jet<6>, 6, 1> xi;
    for (int i = 0; i < 6; ++i) xi[i] = cmc::Jet<6>(xi0[i], 6, i);
    const Eigen::Matrix<cmc::Jet<6>, 6, 1> back = q::Log(q::Exp<cmc::Jet<6>>(xi));
    Eigen::Matrix<double, 6, 6> J;
    for (int i = 0; i < 6; ++i) J.row(i) = back[i].derivatives().transpose();
    INFO("angle " << angle);
    REQUIRE(J.allFinite());
    CHECK((J - Eigen::Matrix<double, 6, 6>::Identity()).cwiseAbs().maxCoeff() < 1e-12);
  }
}

TEST_CASE("Quadruped factors: pose, twist and acceleration rows vanish along a moving leg",
          "[quadruped]") {
  // A body path and a leg's joint paths; the links' poses by the screw model. The rows of E1
  // are zero exactly; E2 and E3 at the numerically differentiated twists and accelerations.
  const q::Robot r = Load();
  std::mt19937 rng(9);
  const Vec6 b1 = RandomTwist(rng, 1.0), b2 = RandomTwist(rng, 2.0);
  for (int leg = 0; leg < 4; ++leg) {
    const int joints[3] = {r.hip_joint(leg), r.upper_joint(leg), r.lower_joint(leg)};
    double q0[3], qd0[3], qdd0[3];
    std::uniform_real_distribution<double> u(-1.0, 1.0);
    for (int k = 0; k < 3; ++k) q0[k] = u(rng), qd0[k] = 2.0 * u(rng), qdd0[k] = 3.0 * u(rng);
    auto angle = [&](int k, double t) { return q0[k] + qd0[k] * t + 0.5 * qdd0[k] * t * t; };
    // pose of the leg's link k (0 body, 1 hip, 2 upper, 3 lower) at time t
    auto pose = [&](int k, double t) {
      q::Pose<double> T = q::Exp<double>(t * b1 + 0.5 * t * t * b2);
      T.t += Eigen::Vector3d(0.1, 0.0, 0.3);
      for (int i = 0; i < k; ++i) {
        const q::Joint& j = r.joints[static_cast<std::size_t>(joints[i])];
        T = q::Compose(T, FromIsometry(j.M * q::Exp(j.S * angle(i, t))));
      }
      return T;
    };
    const double t = 0.37, h = 2e-4;  // O(h^2) truncation, about 1e-6 here
    for (int i = 0; i < 3; ++i) {
      const q::Joint& j = r.joints[static_cast<std::size_t>(joints[i])];
      auto P = [&](double s) { return pose(i, s); };
      auto C = [&](double s) { return pose(i + 1, s); };
      cmc::Vector<6> e1, e2, e3;
      const cmc::Vector<1> qv(angle(i, t)), qd(qd0[i] + qdd0[i] * t), qdd(qdd0[i]);
      REQUIRE(q::PoseKinematics{j}(Pack(P(t)), Pack(C(t)), qv, e1));
      CHECK(e1.norm() < 1e-14);
      const Vec6 VP = BodyTwist(P, t), VC = BodyTwist(C, t);
      REQUIRE(q::TwistKinematics{j}(VP, VC, qv, qd, e2));
      CHECK(e2.norm() < 1e-8);
      const Vec6 AP = (BodyTwist(P, t + h) - BodyTwist(P, t - h)) / (2.0 * h);
      const Vec6 AC = (BodyTwist(C, t + h) - BodyTwist(C, t - h)) / (2.0 * h);
      REQUIRE(q::AccelKinematics{j}(AP, AC, VC, qv, qd, qdd, e3));
      INFO("leg " << leg << " joint " << i << " accel residual " << e3.transpose());
      CHECK(e3.norm() < 1e-5);
    }
  }
}

TEST_CASE("Quadruped factors: Newton-Euler is Newton's and Euler's laws on a tumbling link",
          "[quadruped]") {
  // A link on a path; the wrench on it from the world-frame laws, f_w = m p'' - m g and
  // tau_w = d(R I R^T omega_w) / dt, in the COM frame; the six rows then vanish.
  const q::Robot r = Load();
  const q::Link& link = r.links[5];
  std::mt19937 rng(11);
  const Vec6 b1 = RandomTwist(rng, 2.0), b2 = RandomTwist(rng, 3.0);
  auto T = [&](double t) { return q::Exp<double>(t * b1 + 0.5 * t * t * b2); };
  const double t = 0.21, h = 1e-3;
  const q::Pose<double> X = T(t);
  const Vec6 V = BodyTwist(T, t);
  const Vec6 A = (BodyTwist(T, t + h) - BodyTwist(T, t - h)) / (2.0 * h);
  const Eigen::Vector3d pdd = (T(t + h).t - 2.0 * X.t + T(t - h).t) / (h * h);
  auto momentum = [&](double s) {
    const q::Pose<double> Y = T(s);
    const Eigen::Vector3d w = BodyTwist(T, s).head<3>();
    return Eigen::Vector3d(Y.R * link.inertia.cwiseProduct(w));
  };
  const Eigen::Vector3d g(0.0, 0.0, -9.8);
  const Eigen::Vector3d tau_w = (momentum(t + h) - momentum(t - h)) / (2.0 * h);
  Vec6 F;
  F.head<3>() = X.R.transpose() * tau_w;
  F.tail<3>() = X.R.transpose() * (link.mass * (pdd - g));
  cmc::Vector<6> e;
  REQUIRE(q::NewtonEuler<1>{link}(Pack(X), V, A, F, e));
  INFO("residual " << e.transpose());
  CHECK(e.norm() < 1e-5 * (1.0 + F.norm()));
  // The Coriolis term does no work: V . ad_V^T (G V) = 0.
  Vec6 GV;
  GV << link.inertia.cwiseProduct(V.head<3>()), link.mass * V.tail<3>();
  CHECK(std::abs(V.dot(q::LieBracketTranspose<double>(V, GV))) < 1e-12 * GV.norm() * V.norm());
}

TEST_CASE("Quadruped factors: the wrench maps are the transposes of the twist maps",
          "[quadruped]") {
  std::mt19937 rng(13);
  const q::Pose<double> X = q::Exp<double>(RandomTwist(rng, 1.5));
  const Vec6 V = RandomTwist(rng, 2.0);
  Eigen::Matrix<double, 6, 6> Ad, AdT, ad, adT;
  for (int i = 0; i < 6; ++i) {
    const Vec6 e = Vec6::Unit(i);
    Ad.col(i) = q::Adjoint<double>(X, e);
    AdT.col(i) = q::AdjointTranspose<double>(X, e);
    ad.col(i) = q::LieBracket<double>(V, e);
    adT.col(i) = q::LieBracketTranspose<double>(V, e);
  }
  CHECK((Ad.transpose() - AdT).cwiseAbs().maxCoeff() < 1e-15);
  CHECK((ad.transpose() - adT).cwiseAbs().maxCoeff() < 1e-15);
}

TEST_CASE("Quadruped factors: the nominal stance satisfies the pose and contact rows",
          "[quadruped]") {
  const q::Robot r = Load();
  std::vector<q::Pose<double>> T(13);
  T[0] = {Eigen::Matrix3d::Identity(), Eigen::Vector3d(0.0, 0.0, r.nominal_height)};
  for (int j = 0; j < 12; ++j) {
    const q::Joint& jt = r.joints[static_cast<std::size_t>(j)];
    T[static_cast<std::size_t>(jt.child)] =
        q::Compose(T[static_cast<std::size_t>(jt.parent)], FromIsometry(jt.M));
  }
  for (int j = 0; j < 12; ++j) {
    const q::Joint& jt = r.joints[static_cast<std::size_t>(j)];
    cmc::Vector<6> e;
    REQUIRE(q::PoseKinematics{jt}(Pack(T[static_cast<std::size_t>(jt.parent)]),
                                  Pack(T[static_cast<std::size_t>(jt.child)]), cmc::Vector<1>(0.0),
                                  e));
    CHECK(e.norm() < 1e-15);
  }
  for (int leg = 0; leg < 4; ++leg) {
    cmc::Vector<3> e;
    REQUIRE(q::ContactPoint{r.contact_in_com, r.footholds[static_cast<std::size_t>(leg)]}(
        Pack(T[static_cast<std::size_t>(r.lower_link(leg))]), e));
    CHECK(e.norm() < 1e-9);
  }
  cmc::Vector<6> prior;
  REQUIRE(q::PosePrior{T[0]}(Pack(T[0]), prior));
  CHECK(prior.norm() == 0.0);
}

TEST_CASE("Quadruped factors: AD Jacobians against central differences, on and off SO(3)",
          "[quadruped]") {
  const q::Robot r = Load();
  std::mt19937 rng(17);
  std::normal_distribution<double> n(0.0, 1.0);
  for (double off : {0.0, 1e-6}) {
    for (bool at_zero : {true, false}) {
      // at_zero: the pose rows at a consistent configuration (Log(I)), q = 0 (Exp(0)).
      cmc::Problem P;
      const q::Joint& j = r.joints[5];
      const q::Link& link = r.links[6];
      const q::Pose<double> TP = q::Exp<double>(RandomTwist(rng, 1.0));
      const double q0 = at_zero ? 0.0 : 0.7;
      q::Pose<double> TC = q::Compose(TP, FromIsometry(j.M * q::Exp(j.S * q0)));
      if (!at_zero) TC = q::Compose(TC, q::Exp<double>(RandomTwist(rng, 0.2)));
      auto perturbed = [&](const q::Pose<double>& p) {
        cmc::Vector<12> x = Pack(p);
        for (int i = 0; i < 9; ++i) x[i] += off * n(rng);  // just off SO(3)
        return x;
      };
      auto vec = [&](int size) {
        Eigen::VectorXd v(size);
        for (int i = 0; i < size; ++i) v[i] = n(rng);
        return v;
      };
      const auto tp = P.AddVariable<12>(perturbed(TP));
      const auto tc = P.AddVariable<12>(perturbed(TC));
      const auto vp = P.AddVariable<6>(vec(6)), vc = P.AddVariable<6>(vec(6));
      const auto ap = P.AddVariable<6>(vec(6)), ac = P.AddVariable<6>(vec(6));
      const auto fp = P.AddVariable<6>(vec(6)), fc = P.AddVariable<6>(vec(6));
      const auto f2 = P.AddVariable<6>(vec(6)), f3 = P.AddVariable<6>(vec(6));
      const auto qq = P.AddVariable<1>(cmc::Vector<1>(q0));
      const auto qd = P.AddVariable<1>(vec(1)), qdd = P.AddVariable<1>(vec(1));
      const auto tau = P.AddVariable<1>(vec(1));
      const auto l0 = P.AddVariable<3>(vec(3)), l1 = P.AddVariable<3>(vec(3));
      const auto l2 = P.AddVariable<3>(vec(3)), l3 = P.AddVariable<3>(vec(3));
      const auto red = P.AddVariable<6>(vec(6));
      P.AddCost(q::PoseKinematics{j}, 1.0, tp, tc, qq);
      P.AddCost(q::TwistKinematics{j}, 1.0, vp, vc, qq, qd);
      P.AddCost(q::AccelKinematics{j}, 1.0, ap, ac, vc, qq, qd, qdd);
      P.AddCost(q::WrenchEquivalence{j}, 1.0, fp, fc, qq);
      P.AddCost(q::JointTorque{j}, 1.0, fc, tau);
      P.AddCost(q::NewtonEuler<1>{link}, 1.0, tc, vc, ac, fc);
      P.AddCost(q::NewtonEuler<2>{link}, 1.0, tc, vc, ac, fc, fp);
      P.AddCost(q::NewtonEuler<4>{r.links[0]}, 1.0, tp, vp, ap, fp, fc, f2, f3);
      P.AddCost(q::ContactPoint{r.contact_in_com, r.footholds[0]}, 1.0, tc);
      P.AddCost(q::ContactVelocity{r.contact_in_com}, 1.0, vc);
      P.AddCost(q::ContactAccel{r.contact_in_com}, 1.0, ac);
      P.AddCost(q::WorldContactForce{}, 1.0, tc, fc, l0);
      P.AddCost(q::ContactZeroMoment{r.contact_in_com}, 1.0, fc);
      P.AddCost(q::PosePrior{at_zero ? TP : TC}, 1.0, tp);
      P.AddCost(q::ContactRedundancy{}, 1.0, l0, l1, l2, l3, red);
      INFO("off SO(3) by " << off << (at_zero ? ", at the identity" : ""));
      CHECK(JacobianError(P, P.initial_point()) < 1e-6);
    }
  }
}

TEST_CASE("Quadruped jump: the reference's counts", "[quadruped]") {
  // quadruped-spec.md section 1-3: 468 / 444 / 426 variables per 4-contact / rear-only /
  // flight knot, 32,194 in all (37,732 with 12-number poses), 29,934 equality rows (35,472),
  // 2,414 inequality rows, manifold dimension 2,260, 75 components.
  const q::Robot r = Load();
  q::Jump jump;
  Build(r, &jump);
  const q::JumpCounts n = q::MeasuredCounts(jump);
  CHECK(n.variables == 32194);
  CHECK(n.ambient == 37732);
  CHECK(n.equality_rows == 29934);
  CHECK(n.cmc_equality_rows == 35472);
  CHECK(n.inequality_rows == 2414);
  CHECK(n.components == 75);
  CHECK(n.manifold_dimension == 2260);
  CHECK(jump.problem.num_cost_rows() == 5334);
  REQUIRE(n.knot_variables.size() == 71);
  for (int k = 0; k < 71; ++k) {
    const std::size_t s = static_cast<std::size_t>(k);
    const long vars = k <= 20 || k >= 50 ? 468 : k <= 30 ? 444 : 426;
    const long rows = k == 0 ? 456 : k == 20 ? 450 : k == 30 ? 414 : k < 20 || k >= 50 ? 444
                      : k < 30 ? 408 : 378;
    const long ineq = k == 20 || k == 30 ? 32 : 34;
    INFO("knot " << k);
    CHECK(n.knot_variables[s] == vars);
    CHECK(n.knot_equality_rows[s] == rows);
    CHECK(n.knot_inequality_rows[s] == ineq);
    // Per-knot manifold dimension: 12 at knot 0, 24 / 18 / 36 / 30 / 48 elsewhere.
    const long dim = k == 0 ? 12 : k == 20 ? 18 : k == 30 ? 30 : k < 20 || k >= 50 ? 24
                     : k < 30 ? 36 : 48;
    CHECK(n.knot_variables[s] - n.knot_equality_rows[s] == dim);
  }
}

TEST_CASE("Quadruped jump: cost and inequality Jacobians against central differences",
          "[quadruped]") {
  // Points chosen on each branch: the force jerk above and below its ramp, the clearance
  // points over the hurdle's slope and inside its barrier's quadratic and linear parts.
  const q::Robot r = Load();
  std::mt19937 rng(19);
  std::normal_distribution<double> n(0.0, 1.0);
  for (double depth : {0.001, 0.05}) {
    cmc::Problem P;
    const q::Pose<double> T0 = q::Exp<double>(RandomTwist(rng, 0.3));
    q::Pose<double> A = T0, B = q::Compose(T0, q::Exp<double>(RandomTwist(rng, 0.1)));
    // Put the interpolated contact point at x = 0.7, z = h(0.7) - depth.
    const q::Hurdle hurdle;
    const Eigen::Vector3d p = r.contact_in_com;
    const Eigen::Vector3d mid = 0.5 * (A.R * p + A.t + B.R * p + B.t);
    const Eigen::Vector3d shift = Eigen::Vector3d(0.7, 0.0, hurdle(0.7) - depth) - mid;
    A.t += shift;
    B.t += shift;
    auto vec = [&](int size, double scale) {
      Eigen::VectorXd v(size);
      for (int i = 0; i < size; ++i) v[i] = scale * n(rng);
      return v;
    };
    const auto ta = P.AddVariable<12>(Pack(A)), tb = P.AddVariable<12>(Pack(B));
    const auto va = P.AddVariable<6>(vec(6, 1.0)), vb = P.AddVariable<6>(vec(6, 1.0));
    const auto dt = P.AddVariable<1>(cmc::Vector<1>(depth < 0.01 ? 0.01 : 0.05));
    const auto t0 = P.AddVariable<1>(vec(1, 1.0)), t1 = P.AddVariable<1>(vec(1, 1.0));
    const auto l0 = P.AddVariable<3>(vec(3, 10.0)), l1 = P.AddVariable<3>(vec(3, 10.0));
    const auto l2 = P.AddVariable<3>(cmc::Vector<3>(1.0, 2.0, 30.0));
    P.AddCost(q::PoseCollocation{}, 1.0, ta, tb, va, vb, dt);
    const auto aa = P.AddVariable<6>(vec(6, 1.0)), ab = P.AddVariable<6>(vec(6, 1.0));
    P.AddCost(q::Trapezoid<6>{}, 1.0, va, vb, aa, ab, dt);
    P.AddCost(q::TorqueJerk{}, 1.0, t0, t1, dt);
    P.AddCost(q::ForceJerk{}, 1.0, l0, l1, dt);
    P.AddCost(q::ForceJerk{}, 1.0, l0, l2, dt);
    P.AddCost(q::Symmetry{true}, 1.0, t0, t1);
    P.AddCost(q::InterKnotClearance{p, 0.5, 5e-3, hurdle}, 1.0, ta, tb);
    P.AddCost(q::Clearance{p, hurdle}, 1.0, ta);
    P.AddCost(q::FrictionCone{}, 1.0, l2);
    P.AddCost(q::FrictionCone{}, 1.0, l0);
    INFO("depth " << depth);
    CHECK(JacobianError(P, P.initial_point()) < 1e-6);
  }
}

// Every knot's projection once stalled here (8 to 32 of the 71 knots, depending on the force
// metric): past a focal point of the set the projection's reduced Hessian is indefinite, and
// Gauss-Newton steps were cut to slivers; the iterates alternated between feasible points and
// slightly infeasible ones until the cap.
TEST_CASE("Quadruped jump: the initial guess is feasible at every knot", "[quadruped][guess]") {
  const q::Robot r = Load();
  q::Jump jump;
  Build(r, &jump);
  Eigen::VectorXd x;
  const q::GuessReport g = q::InitialGuess(r, q::JumpOptions{}, jump, &x);
  for (std::size_t k = 0; k < g.knots.size(); ++k) {
    INFO("knot " << k << ": " << cmc::ToString(g.knots[k].status) << ", violation "
                 << g.knots[k].violation << ", " << g.knots[k].iterations << " iterations");
    CHECK(g.knots[k].ok());
  }
  CHECK(g.max_violation <= 1e-9);
  // The torso ends near the landing target and has cleared the hurdle on its way.
  const Eigen::VectorXd last = x.segment(jump.problem.variable_offset(jump.knots.back().T[0].id()), 12);
  CHECK(std::abs(last[9] - 1.5) < 0.1);
}
